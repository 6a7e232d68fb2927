//! A run reconstructed in parts: `mcam reconstruct --prepare`, then `--shard`/`--frames`
//! processes and `--resume`, each frame equal to one process's; `mcam slurm`'s scripts
//! (`--dry-run`), its resubmission of what a cancelled task left (against the library's fake
//! scheduler), and the same on a real one-node Slurm cluster (`.ci/slurm-up`; required in CI
//! through `MCAM_REQUIRE_SLURM`, skipped elsewhere with a note).

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::common::{Store, mcam, mcam_json};
use crate::reconstruct::Shared;
use host::reconstruction::store::ReconStore;

/// A six-snapshot gauge-block run of the shared 1x3 instrument, and its reconstruction by one
/// process (direct), made once per test binary beside the shared files (under a lock, as
/// [`Shared`] is: nextest runs each test in a process of its own).
struct Run6 {
    run: PathBuf,
    whole: PathBuf,
}

fn run6() -> &'static Run6 {
    static RUN: OnceLock<Run6> = OnceLock::new();
    RUN.get_or_init(|| {
        let shared = Shared::get();
        let run = PathBuf::from(shared.path("run6.zarr"));
        let whole = PathBuf::from(shared.path("whole6.zarr"));
        let lock = std::fs::File::create(shared.path("run6.lock")).unwrap();
        lock.lock().unwrap();
        let done = PathBuf::from(shared.path("run6.done"));
        if !done.is_file() {
            for p in [&run, &whole] {
                if p.exists() {
                    std::fs::remove_dir_all(p).unwrap();
                }
            }
            let v = mcam_json(&[
                "acquire",
                "--connect",
                "sim?cameras=1x3&scene=gauge-blocks",
                "--mode",
                "230fps",
                "--frames",
                "6",
                "--out",
                run.to_str().unwrap(),
                "--json",
            ]);
            assert_eq!(v["frames_incomplete"], 0, "{v}");
            let r = reconstruct(&run, &whole, &[]);
            assert_eq!(r["frames"], 6, "{r}");
            assert_eq!(r["finished"], true, "{r}");
            std::fs::write(&done, b"").unwrap();
        }
        lock.unlock().unwrap();
        Run6 { run, whole }
    })
}

/// Every array of two reconstructions, value for value (NaN bits included), whatever their
/// layout: every array node in either store is opened in both and read whole.
fn assert_same_frames(a: &Path, b: &Path) {
    fn arrays(root: &Path, dir: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if !p.is_dir() {
                continue;
            }
            if let Ok(text) = std::fs::read_to_string(p.join("zarr.json")) {
                if text.contains("\"node_type\": \"array\"") {
                    out.push(p.strip_prefix(root).unwrap().display().to_string());
                } else {
                    arrays(root, &p, out);
                }
            }
        }
    }
    let (mut x, mut y) = (Vec::new(), Vec::new());
    arrays(a, a, &mut x);
    arrays(b, b, &mut y);
    x.sort();
    y.sort();
    assert_eq!(x, y, "the arrays present");
    assert!(x.iter().any(|n| n == "height/height"), "{x:?}");
    let (sa, sb) = (Store::open(a), Store::open(b));
    for name in &x {
        let (p, q) = (sa.array(name), sb.array(name));
        assert_eq!(p.shape(), q.shape(), "{name}");
        let (p, q): (
            zarrs::array::ArrayBytes<'static>,
            zarrs::array::ArrayBytes<'static>,
        ) = (
            p.retrieve_array_subset(&p.subset_all()).unwrap(),
            q.retrieve_array_subset(&q.subset_all()).unwrap(),
        );
        assert!(p == q, "{name} differs");
    }
    let (a, b) = (ReconStore::open(a).unwrap(), ReconStore::open(b).unwrap());
    assert_eq!(a.done, b.done);
}

/// `mcam reconstruct RUN --calibration C --out OUT --method direct --json EXTRA...`.
fn reconstruct_args(run: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let shared = Shared::get();
    let mut args = vec![
        "reconstruct",
        run.to_str().unwrap(),
        "--calibration",
        &shared.calibration(),
        "--out",
        out.to_str().unwrap(),
        "--method",
        "direct",
        "--json",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn reconstruct(run: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let args = reconstruct_args(run, out, extra);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    mcam_json(&refs)
}

fn fails(args: &[&str], needle: &str) {
    let out = mcam(args);
    assert_eq!(out.status.code(), Some(1), "{args:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "{args:?}: {err}");
}

#[test]
fn shards_and_resume_write_what_one_process_writes() {
    let r6 = run6();
    let dir = tempfile::tempdir().unwrap();
    let parts = dir.path().join("parts.zarr");
    let cal = Shared::get().calibration();

    // `mcam reconstruct RUN --calibration C --out parts.zarr` and `extra` fails, saying `needle`.
    let p = parts.to_str().unwrap();
    let run = r6.run.to_str().unwrap();
    let part_fails = |out: &str, extra: &[&str], needle: &str| {
        let mut args = vec!["reconstruct", run, "--calibration", &cal, "--out", out];
        args.extend(extra);
        fails(&args, needle);
    };
    // A part before the store is made says how to make it.
    part_fails(p, &["--method", "direct", "--shard", "0/3"], "--prepare");

    let made = reconstruct(&r6.run, &parts, &["--prepare"]);
    assert_eq!(
        (
            made["frames"].as_u64(),
            made["frames_done"].as_u64(),
            made["store_frames"].as_u64()
        ),
        (Some(0), Some(0), Some(6)),
        "{made}"
    );
    assert_eq!(made["finished"], false);

    // Shard 2 of 3 (frames 4, 5), then frames 0..2, in separate processes.
    let s2 = reconstruct(&r6.run, &parts, &["--shard", "2/3"]);
    assert_eq!(
        (s2["frames"].as_u64(), s2["frames_done"].as_u64()),
        (Some(2), Some(2)),
        "{s2}"
    );
    let f01 = reconstruct(&r6.run, &parts, &["--frames", "0..2"]);
    assert_eq!(f01["frames_done"], 4, "{f01}");
    assert_eq!(f01["finished"], false);
    // --resume does only what is left (frames 2, 3), and the store is finished.
    let rest = reconstruct(&r6.run, &parts, &["--resume"]);
    assert_eq!(
        (
            rest["frames"].as_u64(),
            rest["skipped"].as_u64(),
            rest["finished"].as_bool()
        ),
        (Some(2), Some(4), Some(true)),
        "{rest}"
    );
    let attrs = crate::common::recon_attrs(&parts);
    assert_eq!(
        (attrs["finished"].as_bool(), attrs["frames_done"].as_u64()),
        (Some(true), Some(6))
    );
    assert_same_frames(&r6.whole, &parts);
    // Nothing left: a resume writes nothing.
    let again = reconstruct(&r6.run, &parts, &["--resume"]);
    assert_eq!(
        (again["frames"].as_u64(), again["skipped"].as_u64()),
        (Some(0), Some(6))
    );

    // A part that would write other work is refused, naming what differs; so are parts
    // outside the run.
    let direct = |extra: &[&'static str]| [&["--method", "direct"][..], extra].concat();
    for (extra, needle) in [
        (
            direct(&["--h-max", "1.5", "--shard", "0/3"]),
            "was not made by this reconstruction: the direct method's settings differ",
        ),
        (direct(&["--shard", "3/3"]), "shard `3/3` does not exist"),
        (
            direct(&["--frames", "4..9"]),
            "frames 4..9 are not inside the run's 0..6",
        ),
        // The CNN's parts apply a saved network.
        (
            vec!["--shard", "0/3"],
            "applies a saved network: give --model",
        ),
    ] {
        part_fails(p, &extra, needle);
    }
    // A store whose own writer runs is refused, naming it; one whose writer was killed (its
    // lock left, its pid gone) is resumed and the stale lock removed.
    let lock = parts.join(".mcam-writer.json");
    let record = |pid: u32| {
        serde_json::json!({"pid": pid, "command": "mcam reconstruct (test)"}).to_string()
    };
    std::fs::write(&lock, record(std::process::id())).unwrap();
    part_fails(
        p,
        &["--method", "direct", "--resume"],
        &format!("is being written by pid {}", std::process::id()),
    );
    std::fs::write(&lock, record(u32::MAX - 1)).unwrap();
    let resumed = reconstruct(&r6.run, &parts, &["--resume"]);
    assert_eq!(resumed["skipped"], 6, "{resumed}");
    assert!(!lock.exists(), "the stale lock of a killed writer is left");
    // Frames of a finished store written again (no --resume) are redone and it is finished
    // again.
    let redo = reconstruct(&r6.run, &parts, &["--frames", "1..2"]);
    assert_eq!(
        (redo["frames"].as_u64(), redo["finished"].as_bool()),
        (Some(1), Some(true))
    );
    assert_same_frames(&r6.whole, &parts);
    // A live part blocks even --force; a writer named on another machine blocks unless
    // --force (it cannot be asked whether it still runs).
    let part = parts.join(".mcam-part-test.json");
    std::fs::write(&part, record(std::process::id())).unwrap();
    part_fails(
        p,
        &["--method", "direct", "--force"],
        &format!("is being written by pid {}", std::process::id()),
    );
    std::fs::remove_file(&part).unwrap();
    let elsewhere = serde_json::json!({"pid": 1, "command": "mcam reconstruct", "host": "node-17"});
    std::fs::write(&lock, elsewhere.to_string()).unwrap();
    part_fails(p, &["--method", "direct"], "pid 1 on node-17");
    let replaced = reconstruct(&r6.run, &parts, &["--force"]);
    assert_eq!(replaced["finished"], true, "{replaced}");
    // The CNN's --prepare must save the network it trains for the parts.
    let fresh = dir.path().join("cnn.zarr");
    part_fails(
        fresh.to_str().unwrap(),
        &["--prepare"],
        "give --save-model FILE",
    );
    assert!(
        !fresh.exists(),
        "a refused --prepare left {}",
        fresh.display()
    );
}

#[test]
fn a_frame_that_cannot_be_read_stops_the_run_and_keeps_the_frames_before() {
    // Frame 3 of the six-snapshot run damaged (one camera's chunk cut short): the
    // reconstruction's pipeline (reading, heights and writing of neighbouring frames at once)
    // fails naming it, with frames 0-2 written and marked done and nothing after; mended, a
    // `--resume` does only frames 3-5, and the store equals one process's.
    let r6 = run6();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run.zarr");
    crate::common::copy_dir(&r6.run, &run);
    let chunk = run.join("raw/c/3/0/1/0/0");
    let bytes = std::fs::read(&chunk).unwrap();
    std::fs::write(&chunk, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.path().join("recon.zarr");
    let args = reconstruct_args(&run, &out, &[]);
    let failed = mcam(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(failed.status.code(), Some(1));
    let err = String::from_utf8_lossy(&failed.stderr);
    assert!(
        err.contains("frame 3") || err.contains("snapshot 3"),
        "{err}"
    );
    let done: Vec<bool> = {
        let s = Store::open(&out);
        let d = s.array("done");
        d.retrieve_array_subset(&d.subset_all()).unwrap()
    };
    assert_eq!(done, [true, true, true, false, false, false], "{err}");
    std::fs::write(&chunk, &bytes).unwrap();
    let r = reconstruct(&run, &out, &["--resume"]);
    assert_eq!(
        (r["frames"].as_u64(), r["skipped"].as_u64()),
        (Some(3), Some(3)),
        "{r}"
    );
    assert_eq!(r["finished"], true, "{r}");
    assert_same_frames(&out, &r6.whole);
}

#[test]
fn slurm_dry_run_shows_the_array_and_makes_nothing() {
    let r6 = run6();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.zarr");
    let o = out.to_str().unwrap();
    let run = r6.run.to_str().unwrap();
    let cal = Shared::get().calibration();
    // `mcam slurm RUN --calibration C --out r.zarr --dry-run` and `extra`.
    let slurm = |extra: &[&str]| {
        let mut a = vec!["slurm", run, "--calibration", &cal, "--out", o, "--dry-run"];
        a.extend(extra);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let json = |extra: &[&str]| {
        let a = slurm(&[&["--json"][..], extra].concat());
        mcam_json(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let v = json(&[
        "--shards",
        "3",
        "--partition",
        "short",
        "--time",
        "00:30:00",
        "--sbatch=--gpus=1",
        "--",
        "--method",
        "direct",
    ]);
    let scripts = v["scripts"].as_array().unwrap();
    assert_eq!(scripts.len(), 1, "{v}");
    let text = scripts[0][1].as_str().unwrap();
    for needle in [
        "#SBATCH --array=0-2\n",
        "#SBATCH --partition=short\n",
        "#SBATCH --time=00:30:00\n",
        "#SBATCH --gpus=1\n",
        ".slurm\n",
        "#SBATCH --chdir=/",
        "shard-%a-%A.log",
        " reconstruct ",
        "--method direct --shard \"${SLURM_ARRAY_TASK_ID}/3\" --resume\n",
    ] {
        assert!(text.contains(needle), "{needle:?} not in\n{text}");
    }
    assert!(text.contains(&format!("--out {o} ")), "{text}");
    assert!(!out.exists() && !dir.path().join("r.zarr.slurm").exists());
    // A CNN without a network trains first, in a job of its own the array waits for.
    let v = json(&["--shards", "2", "--", "--steps", "5"]);
    let scripts = v["scripts"].as_array().unwrap();
    assert_eq!(scripts.len(), 2, "{v}");
    let (prepare, array) = (
        scripts[0][1].as_str().unwrap(),
        scripts[1][1].as_str().unwrap(),
    );
    assert!(
        prepare.contains("--steps 5 --prepare --save-model ") && prepare.contains("model.bpk"),
        "{prepare}"
    );
    assert!(
        array.contains("--model ") && array.contains("model.bpk --shard"),
        "{array}"
    );
    // Options it sets itself, bad reconstruct options and too many shards fail at once.
    for (extra, needle) in [
        (
            vec!["--shards", "3", "--", "--out", "x"],
            "--out after -- is mcam slurm's to set",
        ),
        (
            vec!["--shards", "3", "--", "--bogus"],
            "the options after -- are not mcam reconstruct's",
        ),
        (
            vec!["--shards", "3", "--", "--method", "direct", "--h-min", "3"],
            "--h-min must be below --h-max",
        ),
        (
            vec!["--shards", "7", "--", "--method", "direct"],
            "--shards 7 is more than the run's 6 frames",
        ),
        (
            vec![
                "--shards", "3", "--sbatch", "gpus=1", "--", "--method", "direct",
            ],
            "--sbatch `gpus=1` is not one sbatch option",
        ),
    ] {
        let a = slurm(&extra);
        fails(&a.iter().map(String::as_str).collect::<Vec<_>>(), needle);
    }
}

/// `mcam slurm`'s bookkeeping against the fake scheduler: a shard cancelled is resubmitted
/// alone; a job still running is followed with `--wait` and refused without it.
#[test]
fn a_cancelled_shard_is_resubmitted_alone() {
    use host::reconstruction::{FrameSet, Method, Stage, reconstruct_stage};
    use host::slurm::{FakeScheduler, SlurmOptions, Task, submit};

    let r6 = run6();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.zarr");
    let cal_path = PathBuf::from(Shared::get().calibration());
    let calibration =
        recon::calibration::Calibration::parse(&std::fs::read_to_string(&cal_path).unwrap())
            .unwrap();
    let mut config = recon::direct::DirectConfig::for_readout(calibration.instrument.downsample);
    let d = recon::direct::DirectConfig::default();
    (config.h_min, config.h_max, config.step, config.refinements) =
        (d.h_min, d.h_max, d.step, d.refinements);
    let method = Method::Direct(config);
    let mut options = SlurmOptions {
        run: r6.run.clone(),
        calibration_file: cal_path,
        calibration: calibration.clone(),
        out: out.clone(),
        shards: 3,
        method: method.clone(),
        reconstruct_args: vec!["--method".into(), "direct".into()],
        mcam: PathBuf::from(env!("CARGO_BIN_EXE_mcam")),
        partition: None,
        time: None,
        cpus_per_task: Some(2),
        mem: None,
        sbatch: Vec::new(),
        dry_run: false,
        wait: false,
        poll: std::time::Duration::from_secs(5),
    };
    let task = |i: u64, s: &str| Task {
        index: Some(i),
        state: s.into(),
    };
    let mut fake = FakeScheduler::starting_at(40);
    let mut slept = 0;
    let first = submit(&options, &mut fake, &mut |_| slept += 1).unwrap();
    assert_eq!(first.submitted.len(), 1);
    assert_eq!(
        (
            first.submitted[0].job.as_str(),
            first.submitted[0].shards.clone()
        ),
        ("41", vec![0, 1, 2])
    );
    assert!(fake.submitted[0].script.contains("#SBATCH --array=0-2\n"));
    assert!(
        out.join("zarr.json").is_file(),
        "the store is made before the array runs"
    );

    // The array ran shards 0 and 2 (done here as its tasks would), shard 1 was cancelled; the
    // scheduler still lists the job for a while.
    for shard in [0, 2] {
        reconstruct_stage(
            &r6.run,
            &calibration,
            &out,
            &Stage::Frames {
                set: FrameSet::Shard {
                    index: shard,
                    count: 3,
                },
                resume: true,
            },
            &method,
            None,
            &mut |_| (),
        )
        .unwrap();
    }
    // Still running: refused without --wait, naming the job.
    fake.answer(
        "41",
        vec![vec![
            task(0, "COMPLETED"),
            task(1, "CANCELLED"),
            task(2, "RUNNING"),
        ]],
    );
    let e = submit(&options, &mut fake, &mut |_| ())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("job 41 of an earlier `mcam slurm`") && e.contains("scancel 41"),
        "{e}"
    );
    // With --wait: found running, followed (running once more, then ended), then shard 1
    // alone is resubmitted; the fake runs nothing, so the store is found incomplete and says
    // so.
    let running = vec![
        task(0, "COMPLETED"),
        task(1, "CANCELLED"),
        task(2, "RUNNING"),
    ];
    fake.answer(
        "41",
        vec![
            running.clone(),
            running,
            vec![
                task(0, "COMPLETED"),
                task(1, "CANCELLED"),
                task(2, "COMPLETED"),
            ],
        ],
    );
    options.wait = true;
    fake.answer("42", vec![vec![task(1, "FAILED")]]);
    let e = submit(&options, &mut fake, &mut |_| slept += 1)
        .unwrap_err()
        .to_string();
    assert_eq!(fake.submitted.len(), 2);
    assert!(
        fake.submitted[1].script.contains("#SBATCH --array=1\n"),
        "{}",
        fake.submitted[1].script
    );
    assert!(slept >= 1, "the running job was not polled");
    assert!(
        e.contains("2 of 6 frames are not done (shards [1]; shard 1 FAILED (log ")
            && e.contains("shard-1-42.log")
            && e.contains("run the same command again"),
        "{e}"
    );
    let record = std::fs::read_to_string(dir.path().join("r.zarr.slurm/jobs.json")).unwrap();
    assert!(
        record.contains("\"41\"") && record.contains("\"42\""),
        "{record}"
    );
}

/// Whether a Slurm cluster answers here. Without one the test is skipped with a note, unless
/// `MCAM_REQUIRE_SLURM` is set (as `.ci/run` does after starting one).
fn slurm_is_up() -> bool {
    let up = std::process::Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| {
            o.status.success()
                && String::from_utf8_lossy(&o.stdout)
                    .lines()
                    .any(|l| ["idle", "mixed", "allocated"].contains(&l.trim()))
        });
    if !up {
        assert!(
            std::env::var_os("MCAM_REQUIRE_SLURM").is_none(),
            "MCAM_REQUIRE_SLURM is set but no Slurm node answers (start one with .ci/slurm-up)"
        );
        eprintln!("note: no Slurm cluster here (sinfo); skipping (.ci/slurm-up starts one)");
    }
    up
}

/// On a real cluster: three shards, one cancelled while it waits, the command run again
/// with `--wait` follows the first array, resubmits that shard alone, and every frame equals
/// one process's.
#[test]
fn slurm_reconstructs_in_shards_and_resubmits_a_cancelled_one() {
    if !slurm_is_up() {
        return;
    }
    let r6 = run6();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.zarr");
    let o = out.to_str().unwrap();
    let run = r6.run.to_str().unwrap();
    let cal = Shared::get().calibration();
    // Each task takes every CPU of the one node, so the tasks run one after another and the
    // last ones wait: one of them is cancelled before it starts.
    let cpus = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .to_string();
    let args = |wait: bool| {
        let mut a = vec![
            "slurm",
            run,
            "--calibration",
            &cal,
            "--out",
            o,
            "--shards",
            "3",
            "--cpus-per-task",
            &cpus,
            "--poll-seconds",
            "0.5",
            "--json",
        ];
        if wait {
            a.push("--wait");
        }
        a.extend(["--", "--method", "direct"]);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let a = args(false);
    let first = mcam_json(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let job = first["submitted"][0]["job"].as_str().unwrap().to_string();
    let cancel = std::process::Command::new("scancel")
        .arg(format!("{job}_2"))
        .status()
        .unwrap();
    assert!(cancel.success());
    let a = args(true);
    let second = mcam_json(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(second["followed"][0], job.as_str(), "{second}");
    let resubmitted = &second["submitted"][0];
    assert_eq!(resubmitted["shards"], serde_json::json!([2]), "{second}");
    assert_eq!(second["complete"], true, "{second}");
    assert_eq!(second["frames_done"], 6, "{second}");
    assert_same_frames(&r6.whole, &out);
    let logs = dir.path().join("r.zarr.slurm/logs");
    let names: Vec<String> = std::fs::read_dir(&logs)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let resub = resubmitted["job"].as_str().unwrap();
    assert!(names.contains(&format!("shard-2-{resub}.log")), "{names:?}");
    // Once complete, the command says so and submits nothing.
    let third = mcam_json(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(third["submitted"], serde_json::json!([]), "{third}");
    assert_eq!(third["complete"], true);
}
