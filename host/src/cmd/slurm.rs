//! `mcam slurm`: reconstruct a run as a Slurm job array ([`host::slurm`]).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Args;

use host::reconstruction::options::ReconstructOptions;

/// Options of `mcam slurm`.
#[derive(Debug, Args)]
pub struct SlurmArgs {
    /// The acquisition to reconstruct.
    run: PathBuf,
    /// Calibration from `mcam calibrate`.
    #[arg(long)]
    calibration: PathBuf,
    /// Output store: made with room for every frame before the tasks run (by a training job
    /// first where the CNN has no `--model`), then filled by them.
    #[arg(long)]
    out: PathBuf,
    /// Shards (array tasks) to cut the run's frames into.
    #[arg(long)]
    shards: u64,
    /// Slurm partition.
    #[arg(long)]
    partition: Option<String>,
    /// Time limit per task, in Slurm's forms (`30`, `01:00:00`, `1-00`).
    #[arg(long)]
    time: Option<String>,
    /// CPUs per task (each task reconstructs its frames on all of them).
    #[arg(long)]
    cpus_per_task: Option<u32>,
    /// Memory per task, in Slurm's form (`8G`).
    #[arg(long)]
    mem: Option<String>,
    /// A further `#SBATCH` option for every job, as sbatch takes it (`--sbatch=--gpus=1`,
    /// `--sbatch=--account=lab`); repeatable.
    #[arg(long, allow_hyphen_values = true)]
    sbatch: Vec<String>,
    /// Print the batch scripts; make and submit nothing.
    #[arg(long)]
    dry_run: bool,
    /// Follow the jobs to their end, then check that every frame is done.
    #[arg(long)]
    wait: bool,
    /// Seconds between questions to the scheduler while following.
    #[arg(long, default_value_t = 10.0)]
    poll_seconds: f64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// `mcam reconstruct` options for every task (after `--`): the method and its settings,
    /// `--model`.
    #[arg(last = true)]
    reconstruct: Vec<String>,
}

/// The options `mcam slurm` sets itself, refused after `--`.
const OWN: [&str; 10] = [
    "--calibration",
    "--out",
    "--prepare",
    "--shard",
    "--frames",
    "--resume",
    "--force",
    "--json",
    "--save-model",
    "--png",
];

/// Run `mcam slurm`.
pub fn run(args: &SlurmArgs) -> anyhow::Result<()> {
    for word in &args.reconstruct {
        let flag = word.split('=').next().unwrap_or(word);
        if OWN.contains(&flag) {
            bail!("{flag} after -- is mcam slurm's to set, not a reconstruct option it forwards");
        }
    }
    if !(args.poll_seconds.is_finite() && args.poll_seconds > 0.0) {
        bail!("--poll-seconds must be a positive number");
    }
    // The forwarded options are parsed as `mcam reconstruct` would, so a bad one fails here
    // and not in every task on the cluster.
    let resolved = ReconstructOptions::from_words(&args.reconstruct)
        .and_then(|o| o.resolve(&args.calibration))
        .context("the options after -- are not mcam reconstruct's")?;
    let (method, calibration) = (resolved.method, resolved.calibration);
    // The network's path made absolute: a task starts elsewhere.
    let mut forwarded = Vec::new();
    let mut words = args.reconstruct.iter();
    while let Some(w) = words.next() {
        if w == "--model" {
            forwarded.push(w.clone());
            if let Some(p) = words.next() {
                forwarded.push(std::path::absolute(p)?.display().to_string());
            }
        } else if let Some(p) = w.strip_prefix("--model=") {
            forwarded.push(format!("--model={}", std::path::absolute(p)?.display()));
        } else {
            forwarded.push(w.clone());
        }
    }
    let options = host::slurm::SlurmOptions {
        run: args.run.clone(),
        calibration_file: args.calibration.clone(),
        calibration,
        out: args.out.clone(),
        shards: args.shards,
        method,
        reconstruct_args: forwarded,
        mcam: std::env::current_exe().context("cannot tell where this mcam is")?,
        partition: args.partition.clone(),
        time: args.time.clone(),
        cpus_per_task: args.cpus_per_task,
        mem: args.mem.clone(),
        sbatch: args.sbatch.clone(),
        dry_run: args.dry_run,
        wait: args.wait,
        poll: Duration::from_secs_f64(args.poll_seconds),
    };
    let mut slurm = host::slurm::Slurm::default();
    let report = host::slurm::submit(&options, &mut slurm, &mut std::thread::sleep)
        .with_context(|| format!("mcam slurm for {}", args.out.display()))?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    if args.dry_run {
        for (path, text) in &report.scripts {
            outln!("# {}", path.display());
            out!("{text}");
        }
        return Ok(());
    }
    for job in &report.followed {
        outln!("followed job {job} of an earlier submission to its end");
    }
    for s in &report.submitted {
        match s.what.as_str() {
            "prepare" => outln!(
                "submitted job {} (training the CNN, making the store)",
                s.job
            ),
            _ => outln!(
                "submitted job {} (array: shards {}; logs in {})",
                s.job,
                host::slurm::script::array_spec(&s.shards),
                report.work.join("logs").display()
            ),
        }
    }
    match (report.complete, report.frames_done) {
        (Some(true), _) => outln!("{} frames done -> {}", report.frames, report.out.display()),
        (_, Some(n)) => outln!("{n} of {} frames done", report.frames),
        _ => outln!(
            "follow it with: mcam slurm ... --wait (or squeue); run the command again to resubmit what did not finish"
        ),
    }
    Ok(())
}
