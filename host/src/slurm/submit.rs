//! `mcam slurm`: one run reconstructed by a job array.
//!
//! The job's folder, `OUT.slurm/` beside the store, keeps the scripts, the tasks' logs
//! (`logs/shard-I-JOB.log`), the network a training job saved (`model.bpk`) and the jobs
//! submitted (`jobs.json`), so that running the command again follows what still runs and
//! resubmits only the shards with frames not marked done.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use recon::calibration::Calibration;
use serde::{Deserialize, Serialize};

use super::script::{Script, path_word};
use super::{Scheduler, SlurmError, Task};
use crate::reconstruction::part::{Stage, shard_range, shards_holding};
use crate::reconstruction::store::ReconStore;
use crate::reconstruction::{Method, reconstruct_stage};
use crate::store::output::Overwrite;

/// What `mcam slurm` is asked to do.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    /// The acquisition.
    pub run: PathBuf,
    /// Its calibration file.
    pub calibration_file: PathBuf,
    /// The calibration, read.
    pub calibration: Calibration,
    /// The store to write.
    pub out: PathBuf,
    /// Shards (array tasks) the run is cut into.
    pub shards: u64,
    /// The method, for making the store here.
    pub method: Method,
    /// The `mcam reconstruct` options every task gets (method and settings; not the paths,
    /// the network or the shard, which this adds).
    pub reconstruct_args: Vec<String>,
    /// The executable the tasks run.
    pub mcam: PathBuf,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time`.
    pub time: Option<String>,
    /// `--cpus-per-task`.
    pub cpus_per_task: Option<u32>,
    /// `--mem`.
    pub mem: Option<String>,
    /// Further `#SBATCH` options for every job (`--gpus=1`, `--account=lab`).
    pub sbatch: Vec<String>,
    /// Show the scripts; make and submit nothing.
    pub dry_run: bool,
    /// Follow the jobs to their end and check the store.
    pub wait: bool,
    /// How often to ask the scheduler while following.
    pub poll: Duration,
}

/// A job submitted.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Submitted {
    /// Its id.
    pub job: String,
    /// `prepare` (training the network and making the store) or `array`.
    pub what: String,
    /// The shards it runs (none for `prepare`).
    pub shards: Vec<u64>,
}

/// The jobs' record in the job's folder.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Jobs {
    jobs: Vec<Submitted>,
}

/// What `mcam slurm` did.
#[derive(Debug, Clone, Serialize)]
pub struct SlurmReport {
    /// The store.
    pub out: PathBuf,
    /// The job's folder (scripts, logs, record).
    pub work: PathBuf,
    /// Shards in all.
    pub shards: u64,
    /// The run's frames.
    pub frames: u64,
    /// Jobs of earlier submissions followed to their end first (`--wait`).
    pub followed: Vec<String>,
    /// Jobs submitted now.
    pub submitted: Vec<Submitted>,
    /// The scripts written (or, with `--dry-run`, that would be), with their text.
    pub scripts: Vec<(PathBuf, String)>,
    /// Frames marked done at the end (after following, with `--wait`).
    pub frames_done: Option<u64>,
    /// Whether every frame is done (known with `--wait`, or where nothing was left to do).
    pub complete: Option<bool>,
}

fn file_err(path: &Path) -> impl FnOnce(std::io::Error) -> SlurmError + '_ {
    move |source| SlurmError::File {
        path: path.to_path_buf(),
        source,
    }
}

/// Mark the store at `out`, every frame of which is done, finished, where no task did (a
/// filesystem that showed a task the others' marks late).
fn finalize(out: &Path) -> Result<(), SlurmError> {
    if ReconStore::open(out)?.attributes.finished {
        return Ok(());
    }
    let (writer, _) = crate::reconstruction::store::ReconWriter::join(out, "finish")?;
    writer.finish()?;
    Ok(())
}

/// The job's folder of the store `out`.
pub fn work_dir(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".slurm");
    out.with_file_name(name)
}

fn absolute(p: &Path) -> Result<PathBuf, SlurmError> {
    std::path::absolute(p).map_err(file_err(p))
}

/// Follow `jobs` until every task has ended; the tasks last seen, by job.
fn follow(
    scheduler: &mut dyn Scheduler,
    jobs: &[String],
    poll: Duration,
    sleep: &mut dyn FnMut(Duration),
) -> Result<BTreeMap<String, Vec<Task>>, SlurmError> {
    loop {
        let mut seen = BTreeMap::new();
        let mut running = false;
        for job in jobs {
            let tasks = scheduler.tasks(job)?;
            running |= tasks.iter().any(|t| !t.ended());
            seen.insert(job.clone(), tasks);
        }
        if !running {
            return Ok(seen);
        }
        sleep(poll);
    }
}

/// Make the store (here, or in a training job), submit the shards whose frames are not all
/// done, and with `wait` follow them and check the store ([`super`]).
pub fn submit(
    options: &SlurmOptions,
    scheduler: &mut dyn Scheduler,
    sleep: &mut dyn FnMut(Duration),
) -> Result<SlurmReport, SlurmError> {
    let o = options;
    if o.shards == 0 {
        return Err(SlurmError::Input("--shards must be at least 1".into()));
    }
    let run =
        crate::store::reader::RunReader::open(&o.run).map_err(|e| SlurmError::Recon(e.into()))?;
    let frames = run.frames;
    drop(run);
    if o.shards > frames {
        return Err(SlurmError::Input(format!(
            "--shards {} is more than the run's {frames} frames",
            o.shards
        )));
    }
    for opt in &o.sbatch {
        if !opt.starts_with("--") || opt.chars().any(char::is_control) {
            return Err(SlurmError::Input(format!(
                "--sbatch `{opt}` is not one sbatch option (--name=value)"
            )));
        }
    }
    let out = absolute(&o.out)?;
    let work = work_dir(&out);
    // `#SBATCH` lines are not shell words: their paths cannot be quoted.
    let shown = work.display().to_string();
    if shown
        .chars()
        .any(|c| c.is_whitespace() || c.is_control() || c == '%')
    {
        return Err(SlurmError::Input(format!(
            "{shown}: Slurm's #SBATCH lines take no path with spaces or `%`; choose an --out \
             without them"
        )));
    }
    let record = work.join("jobs.json");
    let mut jobs: Jobs = match std::fs::read_to_string(&record) {
        Ok(text) => serde_json::from_str(&text).map_err(|e| {
            SlurmError::Input(format!("{} is not a job record: {e}", record.display()))
        })?,
        Err(_) => Jobs::default(),
    };
    let mut report = SlurmReport {
        out: out.clone(),
        work: work.clone(),
        shards: o.shards,
        frames,
        followed: Vec::new(),
        submitted: Vec::new(),
        scripts: Vec::new(),
        frames_done: None,
        complete: None,
    };

    // What an earlier submission still runs: followed (--wait) or left alone.
    if !o.dry_run {
        let mut live = Vec::new();
        for j in &jobs.jobs {
            let tasks = scheduler.tasks(&j.job)?;
            if tasks.iter().any(|t| !t.ended()) {
                live.push(j.job.clone());
            }
        }
        if !live.is_empty() {
            if !o.wait {
                return Err(SlurmError::Input(format!(
                    "job {} of an earlier `mcam slurm` for {} still has tasks pending or \
                     running: follow it with --wait, or cancel it (scancel {})",
                    live.join(", "),
                    out.display(),
                    live.join(" ")
                )));
            }
            follow(scheduler, &live, o.poll, sleep)?;
            report.followed = live;
        }
    }

    // The network the tasks apply: the one given, or the one a training job saves.
    let trains = matches!(&o.method, Method::Cnn(c) if c.model.is_none());
    let model = work.join("model.bpk");
    let store_made = out.join("zarr.json").is_file();
    let pending: Vec<u64> = if store_made {
        let store = ReconStore::open(&out)?;
        if store.frames != frames {
            return Err(SlurmError::Input(format!(
                "{} has room for {} frames, the run has {frames}",
                out.display(),
                store.frames
            )));
        }
        shards_holding(&store.not_done(), o.shards, frames)
    } else {
        (0..o.shards).collect()
    };
    if pending.is_empty() {
        finalize(&out)?;
        report.frames_done = Some(frames);
        report.complete = Some(true);
        return Ok(report);
    }
    if trains && store_made && !model.is_file() {
        return Err(SlurmError::Input(format!(
            "{} was made with a network trained in its own run; its parts need it at {}: \
             give --model",
            out.display(),
            model.display()
        )));
    }

    let mcam = absolute(&o.mcam)?;
    let run_path = absolute(&o.run)?;
    let cal_path = absolute(&o.calibration_file)?;
    let base = |extra: &[String]| {
        let mut w = vec![
            path_word(&mcam),
            "reconstruct".into(),
            path_word(&run_path),
            "--calibration".into(),
            path_word(&cal_path),
            "--out".into(),
            path_word(&out),
        ];
        w.extend(o.reconstruct_args.iter().cloned());
        w.extend(extra.iter().cloned());
        w
    };
    let logs = work.join("logs");
    let common = |name: &str, output: String| Script {
        job_name: name.into(),
        output,
        partition: o.partition.clone(),
        time: o.time.clone(),
        cpus_per_task: o.cpus_per_task,
        mem: o.mem.clone(),
        chdir: Some(path_word(&work)),
        extra: o.sbatch.clone(),
        ..Script::default()
    };
    let prepare = (!store_made && trains).then(|| Script {
        about: vec![
            format!(
                "Written by mcam slurm: trains the CNN on {}, saves it",
                run_path.display()
            ),
            format!("and makes {} with room for every frame.", out.display()),
        ],
        command: base(&["--prepare".into(), "--save-model".into(), path_word(&model)]),
        ..common("mcam-train", path_word(&logs.join("prepare-%j.log")))
    });
    let task_model = if trains {
        vec!["--model".into(), path_word(&model)]
    } else {
        Vec::new()
    };
    let ranges: Vec<String> = pending
        .iter()
        .map(|&s| {
            let r = shard_range(s, o.shards, frames);
            format!("{s}: {}..{}", r.start, r.end)
        })
        .collect();
    let array = Script {
        about: vec![
            format!(
                "Written by mcam slurm: reconstructs {} into {}",
                run_path.display(),
                out.display()
            ),
            format!(
                "in {} shards of its {frames} frames, one per array task (shard: frames {}).",
                o.shards,
                ranges.join(", ")
            ),
            "Each task redoes only its frames not marked done; to resubmit the shards a failed"
                .into(),
            "or cancelled task left, run the same mcam slurm command again.".into(),
        ],
        array: Some(pending.clone()),
        command: base(&task_model),
        shards: Some(o.shards),
        ..common("mcam-recon", path_word(&logs.join("shard-%a-%A.log")))
    };
    let prepare_path = work.join("prepare.sbatch");
    let array_path = work.join("array.sbatch");
    if let Some(p) = &prepare {
        report.scripts.push((prepare_path.clone(), p.render()));
    }
    report.scripts.push((array_path.clone(), array.render()));
    if o.dry_run {
        return Ok(report);
    }

    std::fs::create_dir_all(&logs).map_err(file_err(&logs))?;
    for (path, text) in &report.scripts {
        std::fs::write(path, text).map_err(file_err(path))?;
    }
    // Each job is recorded as soon as it is submitted, so that a run cut short between two
    // submissions is followed, not submitted again, next time.
    let record_job = |jobs: &mut Jobs, s: &Submitted| -> Result<(), SlurmError> {
        jobs.jobs.push(s.clone());
        let text = serde_json::to_string_pretty(jobs).unwrap_or_default();
        crate::store::output::publish(&record, text.as_bytes(), Overwrite::Replace)
            .map_err(|e| SlurmError::Input(e.to_string()))
    };
    let mut extra = Vec::new();
    if prepare.is_some() {
        let job = scheduler.submit(&prepare_path, &[])?;
        // A failed training job cancels the array instead of leaving it pending for ever.
        extra.push(format!("--dependency=afterok:{job}"));
        extra.push("--kill-on-invalid-dep=yes".into());
        let s = Submitted {
            job,
            what: "prepare".into(),
            shards: Vec::new(),
        };
        record_job(&mut jobs, &s)?;
        report.submitted.push(s);
    } else if !store_made {
        // Made here (metadata only; the network, where given, read once).
        reconstruct_stage(
            &run_path,
            &o.calibration,
            &out,
            &Stage::Prepare(Overwrite::Refuse.into()),
            &o.method,
            None,
            &mut |_| (),
        )?;
    }
    let job = scheduler.submit(&array_path, &extra)?;
    let s = Submitted {
        job,
        what: "array".into(),
        shards: pending,
    };
    record_job(&mut jobs, &s)?;
    report.submitted.push(s);
    if !o.wait {
        return Ok(report);
    }

    let ids: Vec<String> = report.submitted.iter().map(|s| s.job.clone()).collect();
    let seen = follow(scheduler, &ids, o.poll, sleep)?;
    let array_job = ids.last().cloned().unwrap_or_default();
    let store = ReconStore::open(&out)?;
    let missing = store.not_done();
    report.frames_done = Some(frames - missing.len() as u64);
    report.complete = Some(missing.is_empty());
    if missing.is_empty() {
        finalize(&out)?;
        return Ok(report);
    }
    let failed: Vec<String> = seen
        .values()
        .flatten()
        .filter(|t| t.state != "COMPLETED")
        .map(|t| match t.index {
            Some(i) => format!(
                "shard {i} {} (log {})",
                t.state,
                logs.join(format!("shard-{i}-{array_job}.log")).display()
            ),
            None => format!("the training job {} (logs in {})", t.state, logs.display()),
        })
        .collect();
    Err(SlurmError::Incomplete {
        missing: missing.len() as u64,
        frames,
        shards: shards_holding(&missing, o.shards, frames),
        tasks: if failed.is_empty() {
            "every task reported COMPLETED".into()
        } else {
            failed.join(", ")
        },
    })
}
