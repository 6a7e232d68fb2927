//! The reconstruction verbs as a user runs them on the simulated instrument: acquire a target
//! and a gauge-block run, calibrate, reconstruct with the CNN (training it and saving the
//! model, then applying the saved model), evaluate; and the one-line errors of bad arguments.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use crate::common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::{copy_dir, mcam, mcam_json as ok_json};

fn acquire(scene: &str, out: &Path) {
    let uri = format!("sim?cameras=1x3&scene={scene}");
    let v = ok_json(&[
        "acquire",
        "--connect",
        &uri,
        "--mode",
        "230fps",
        "--frames",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(v["frames_incomplete"], 0, "{v}");
}

/// What several tests read and none changes, made once: `target.zarr` and `run.zarr` (gauge
/// blocks) acquired from the same simulated 1x3 instrument, and the target's calibration,
/// written into `new/dir/`, which did not exist (`calibrate` makes it). The simulator is
/// deterministic, so each test would make the same files. A test that damages one copies it.
///
/// Made once per test binary, whether its tests run as threads of one process (`cargo test`)
/// or as one process each (`cargo nextest`): the first to take the lock makes the files and
/// marks them done; the others wait on the lock and read them. The folder is named after
/// the binary (its size and time), so a rebuilt test binary makes them afresh.
pub(crate) struct Shared {
    dir: PathBuf,
}

impl Shared {
    pub(crate) fn get() -> &'static Self {
        static SHARED: OnceLock<Shared> = OnceLock::new();
        SHARED.get_or_init(|| {
            let exe = std::fs::metadata(std::env::current_exe().unwrap()).unwrap();
            let stamp = exe
                .modified()
                .unwrap()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos();
            let root = Path::new(env!("CARGO_TARGET_TMPDIR"));
            std::fs::create_dir_all(root).unwrap();
            let name = format!("reconstruct-shared-{:x}-{stamp:x}", exe.len());
            let lock = std::fs::File::create(root.join(format!("{name}.lock"))).unwrap();
            lock.lock().unwrap();
            let shared = Shared {
                dir: root.join(&name),
            };
            let done = shared.dir.join("done");
            if !done.is_file() {
                if shared.dir.exists() {
                    std::fs::remove_dir_all(&shared.dir).unwrap();
                }
                std::fs::create_dir_all(&shared.dir).unwrap();
                acquire("calibration-target", Path::new(&shared.target()));
                acquire("gauge-blocks", Path::new(&shared.run()));
                let cal = ok_json(&[
                    "calibrate",
                    &shared.target(),
                    "--out",
                    &shared.calibration(),
                    "--json",
                ]);
                assert!(cal["loss_after"].as_f64().unwrap() < cal["loss_before"].as_f64().unwrap());
                assert!(Path::new(&shared.calibration()).is_file());
                std::fs::write(&done, b"").unwrap();
            }
            lock.unlock().unwrap();
            shared
        })
    }

    pub(crate) fn path(&self, name: &str) -> String {
        self.dir.join(name).to_str().unwrap().to_string()
    }

    /// The flat target.
    fn target(&self) -> String {
        self.path("target.zarr")
    }

    /// The gauge blocks (two snapshots).
    fn run(&self) -> String {
        self.path("run.zarr")
    }

    /// The target's calibration.
    pub(crate) fn calibration(&self) -> String {
        self.path("new/dir/calib.json")
    }
}

#[test]
fn a_calibration_at_4x_serves_the_2x_readout_of_the_same_region() {
    // The shared calibration is of the 230fps readout (4x); the 60fps (2x) and 15fps (1x)
    // presets read the same crop, binned less. Carried to the 2x readout, it reconstructs
    // the gauge blocks (within a 4x pixel's parallax of the truth; 4.4 um when written, and
    // 4.2 um at 1x, left out here for its time), and the store records the calibration as
    // carried (its instrument at the run's readout).
    let shared = Shared::get();
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let (mode, downsample) = ("60fps", 2);
    {
        let run = p(&format!("{mode}.zarr"));
        let out = p(&format!("{mode}-recon.zarr"));
        let v = ok_json(&[
            "acquire",
            "--connect",
            "sim?cameras=1x3&scene=gauge-blocks",
            "--mode",
            mode,
            "--frames",
            "1",
            "--out",
            &run,
            "--json",
        ]);
        assert_eq!(v["frames_incomplete"], 0, "{v}");
        let r = ok_json(&[
            "reconstruct",
            &run,
            "--calibration",
            &shared.calibration(),
            "--out",
            &out,
            "--method",
            "direct",
            "--json",
        ]);
        assert_eq!(r["finished"], true, "{r}");
        let a = common::recon_attrs(Path::new(&out));
        assert_eq!(
            a["calibration"]["instrument"]["downsample"], downsample,
            "{}",
            a["calibration"]["instrument"]
        );
        let e = ok_json(&["evaluate", &out, "--truth", &run, "--json"]);
        let gauge = &e["frames"][0]["gauge"];
        let accuracy = gauge["mean_accuracy_um"].as_f64().unwrap();
        eprintln!("{mode}: gauge accuracy {accuracy:.1} um, {gauge}");
        assert!(accuracy < 40.0, "{mode}: {accuracy} um: {e}");
    }
    // Another region is not the same calibration: refused, saying so.
    let other = p("other.zarr");
    ok_json(&[
        "acquire",
        "--connect",
        "sim?cameras=1x3&scene=gauge-blocks",
        "--mode",
        "full",
        "--frames",
        "1",
        "--out",
        &other,
        "--json",
    ]);
    fails_with(
        &[
            "reconstruct",
            &other,
            "--calibration",
            &shared.calibration(),
            "--out",
            &p("no.zarr"),
            "--method",
            "direct",
        ]
        .map(String::from),
        "another instrument or sensor region",
    );
    assert!(!dir.path().join("no.zarr").exists());
}

#[test]
fn calibrate_train_save_load_and_evaluate_on_the_simulator() {
    let shared = Shared::get();
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    // This test tears a chunk of its run: its own copy.
    copy_dir(Path::new(&shared.run()), &dir.path().join("run.zarr"));
    let calibration = shared.calibration();
    let first = ok_json(&[
        "reconstruct",
        &p("run.zarr"),
        "--calibration",
        &calibration,
        "--out",
        &p("a.zarr"),
        "--steps",
        "12",
        "--save-model",
        &p("net.bpk"),
        "--png",
        &p("png"),
        "--json",
    ]);
    assert_eq!(first["method"], "cnn");
    assert_eq!(first["frames"], 2);
    assert_eq!(first["training"]["steps"], 12);
    assert_eq!(first["training"]["frames"], serde_json::json!([0, 1]));
    assert!(dir.path().join("net.bpk").exists());
    assert!(dir.path().join("png/height-0001.png").exists());
    // The saved model, applied to the same run, gives the same heights without training.
    let second = ok_json(&[
        "reconstruct",
        &p("run.zarr"),
        "--calibration",
        &calibration,
        "--out",
        &p("b.zarr"),
        "--model",
        &p("net.bpk"),
        "--json",
    ]);
    assert!(second["training"].is_null(), "{second}");
    // What a progress display is told: training starts and each step ends, then the frames
    // start and each one ends, in order.
    let cal =
        recon::calibration::Calibration::parse(&std::fs::read_to_string(&calibration).unwrap())
            .unwrap();
    let mut options = host::reconstruction::CnnOptions::default();
    options.train.rounds.truncate(1);
    options.train.rounds[0].steps = 3;
    let mut seen = Vec::new();
    host::reconstruction::reconstruct_into(
        Path::new(&p("run.zarr")),
        &cal,
        Path::new(&p("c.zarr")),
        host::store::output::Overwrite::Refuse,
        &host::reconstruction::Method::Cnn(options),
        None,
        &mut |e| seen.push(e),
    )
    .unwrap();
    use host::reconstruction::Progress;
    assert_eq!(
        seen,
        vec![
            Progress::Training { step: 0, steps: 3 },
            Progress::Training { step: 1, steps: 3 },
            Progress::Training { step: 2, steps: 3 },
            Progress::Training { step: 3, steps: 3 },
            Progress::Frame { done: 0, total: 2 },
            Progress::Frame { done: 1, total: 2 },
            Progress::Frame { done: 2, total: 2 },
        ]
    );
    let eval = |store: &str| ok_json(&["evaluate", &p(store), "--truth", &p("run.zarr"), "--json"]);
    let (ea, eb) = (eval("a.zarr"), eval("b.zarr"));
    let gauge = &ea["frames"][0]["gauge"];
    assert!(gauge["mean_accuracy_um"].as_f64().is_some(), "{ea}");
    assert_eq!(ea["frames"], eb["frames"]);
    assert_eq!(ea["frames_not_done"], serde_json::json!([]));
    // Issue 19, case 6: the truth of another scene was accepted.
    fails_with(
        &["evaluate", &p("a.zarr"), "--truth", &shared.target()].map(String::from),
        "is the truth of another scene or instrument than the run reconstructed",
    );
    let a = common::recon_attrs(&dir.path().join("a.zarr"));
    assert_eq!(
        (&a["finished"], &a["frames_done"]),
        (&serde_json::json!(true), &serde_json::json!(2))
    );

    // Issue 19, case 2: a reconstruction that fails part-way used to evaluate its unwritten
    // frames as NaN (averaged into -0.0 um, exit 0). Frame 1 of the run made unreadable: the
    // reconstruction fails after frame 0, which alone is marked done and evaluated.
    let chunk = dir.path().join("run.zarr/raw/c/1/0/1/0/0");
    assert!(chunk.exists(), "{}", chunk.display());
    std::fs::write(&chunk, b"torn").unwrap();
    let into_torn = |extra: &[&str]| {
        let mut args = vec![
            "reconstruct".to_string(),
            p("run.zarr"),
            "--calibration".into(),
            calibration.clone(),
            "--out".into(),
            p("torn.zarr"),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        mcam(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let out = into_torn(&["--method", "direct"]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "the reconstruction fails at frame 1"
    );
    let torn = common::recon_attrs(&dir.path().join("torn.zarr"));
    assert_eq!(torn["finished"], false, "{torn}");
    let out = mcam(&[
        "evaluate",
        &p("torn.zarr"),
        "--truth",
        &p("run.zarr"),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(e["frames_not_done"], serde_json::json!([1]), "{e}");
    assert_eq!(e["frames"].as_array().map(Vec::len), Some(1), "{e}");
    assert_eq!(e["frames"][0]["frame"], 0);
    let rmse = e["height_rmse_um"].as_f64().unwrap();
    assert!(
        rmse.is_finite() && rmse > 1.0,
        "a real error, not -0.0: {rmse}"
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("1 of 2 frames"));
    // A second writer into a store being written, or an existing one, is refused at once.
    let out = into_torn(&[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("already exists"));
}

/// `args` exit 1 with one line of stderr containing `needle`.
fn fails_with(args: &[String], needle: &str) {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = mcam(&refs);
    assert_eq!(out.status.code(), Some(1), "{args:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}

#[test]
fn bad_reconstruction_arguments_fail_in_one_line() {
    let shared = Shared::get();
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    // Argument checks come first: no calibration exists yet.
    std::fs::write(dir.path().join("junk.bpk"), b"not a network").unwrap();
    let with = |calibration: &str, extra: &[&str]| {
        let mut v: Vec<String> = [
            "reconstruct",
            &shared.run(),
            "--calibration",
            calibration,
            "--out",
            &p("r.zarr"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let missing = p("calib.json");
    let base = |extra: &[&str]| with(&missing, extra);
    for (args, needle) in [
        (
            base(&["--method", "magic"]),
            "[possible values: cnn, direct]",
        ),
        (base(&["--steps", "0"]), "--steps must be at least 1"),
        (
            base(&["--norm", "group"]),
            "[possible values: encoder, batch, none]",
        ),
        (
            base(&["--input", "grey"]),
            "[possible values: sweep, rgb, high-pass]",
        ),
        (
            base(&["--lambda-height", "-1"]),
            "--lambda-height must be a number 0 or more",
        ),
        (
            base(&["--lambda-support", "nan"]),
            "--lambda-support must be a number 0 or more",
        ),
        (
            base(&["--lambda-smooth", "-0.5"]),
            "--lambda-smooth must be a number 0 or more",
        ),
        (base(&["--depth", "9"]), "--depth must be 1 to 7"),
        (
            base(&["--registration", "rgb"]),
            "[possible values: high-pass, intensity]",
        ),
        (base(&["--train-frames", "3..1"]), "is empty"),
        (base(&["--train-frames", "x"]), "is not a frame number"),
        (base(&[]), "cannot read"),
    ] {
        fails_with(&args, needle);
    }
    // With a calibration in place: problems of the model and the training settings.
    let good_path = shared.calibration();
    let base = |extra: &[&str]| with(&good_path, extra);
    for (args, needle) in [
        (base(&["--model", &p("missing.bpk")]), "model file"),
        (base(&["--model", &p("junk.bpk")]), "model file"),
        (
            base(&["--train-frames", "5"]),
            "training frame 5 does not exist",
        ),
        (base(&["--patch", "60"]), "not a multiple of 2^depth = 8"),
    ] {
        fails_with(&args, needle);
        assert!(!dir.path().join("r.zarr").exists(), "{args:?} left a store");
    }
    // Issue 19, case 6: calibration files were checked only for their header (2 or 12
    // entries, dx = 1e308, pitch_mm = 0 all ran, one panicked).
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&good_path).unwrap()).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let edits: [(&str, Edit, &str); 4] = [
        (
            "two.json",
            |c| {
                c["cameras"].as_array_mut().unwrap().truncate(2);
            },
            "2 camera entries for a 1x3 grid (need 3)",
        ),
        (
            "twelve.json",
            |c| {
                let one = c["cameras"][0].clone();
                c["cameras"] = serde_json::Value::Array(vec![one; 12]);
            },
            "12 camera entries for a 1x3 grid",
        ),
        (
            "far.json",
            |c| c["cameras"][1]["dx"] = 1e308.into(),
            "camera (0, 1): dx = 1e308 is outside",
        ),
        (
            "pitch.json",
            |c| c["instrument"]["pitch_mm"] = 0.0.into(),
            "pitch_mm = 0 is not a positive length",
        ),
    ];
    for (name, edit, needle) in edits {
        let mut c = good.clone();
        edit(&mut c);
        std::fs::write(p(name), c.to_string()).unwrap();
        let mut args = base(&["--method", "direct"]);
        args[3] = p(name);
        fails_with(&args, needle);
        assert!(!dir.path().join("r.zarr").exists(), "{name} left a store");
    }
    // The flat target given as the raised one.
    fails_with(
        &[
            "calibrate",
            &shared.target(),
            "--raised",
            &shared.target(),
            "--raised-mm",
            "1.0",
            "--out",
            &p("raised.json"),
        ]
        .map(String::from),
        "holds the same pixels as the flat target",
    );
    // An output that exists is refused before any work (a missing directory is made: the
    // shared calibration was written into one).
    fails_with(
        &["calibrate", &shared.target(), "--out", &good_path].map(String::from),
        "calib.json already exists (use --force to replace it)",
    );
}

/// On a simulated gauge-block run, the evaluations without ground truth: the layout file the
/// simulator's scene ships matches the blocks by position and agrees with the ground-truth
/// evaluation exactly; matching by rank (`--gauge-heights`) refuses, since the 1.00, 1.02 and
/// 1.05 mm blocks are measured closer together than their spread.
#[test]
fn gauge_layout_matches_the_truth_and_rank_matching_refuses_close_blocks() {
    let shared = Shared::get();
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    ok_json(&[
        "reconstruct",
        &shared.run(),
        "--calibration",
        &shared.calibration(),
        "--out",
        &p("r.zarr"),
        "--method",
        "direct",
        "--json",
    ]);
    let truth = ok_json(&["evaluate", &p("r.zarr"), "--truth", &shared.run(), "--json"]);
    let layout =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../sensor-sim/scenes/gauge-blocks.layout.toml");
    let by_position = ok_json(&[
        "evaluate",
        &p("r.zarr"),
        "--gauge-layout",
        layout.to_str().unwrap(),
        "--png",
        &p("figures"),
        "--json",
    ]);
    // Table S1 as a chart: the bars in their colours, the paper's 4x figures as dashed lines.
    let chart = std::fs::read(p("figures/gauge-blocks.png")).unwrap();
    let decoder = png::Decoder::new(std::io::Cursor::new(chart));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (1000, 560));
    let n = info.color_type.samples();
    let of = |rgb: [u8; 3]| buf.chunks_exact(n).filter(|p| p[..3] == rgb).count();
    assert!(
        of([31, 119, 180]) > 500 && of([255, 127, 14]) > 500,
        "accuracy and precision bars"
    );
    eprintln!("truth: {truth}\nby position: {by_position}");
    assert_eq!(by_position["matched_by"], "position");
    assert_eq!(by_position["gauge_blocks"], truth["gauge_blocks"]);
    let blocks = truth["gauge_blocks"].as_array().unwrap();
    assert_eq!(blocks.len(), 7);
    for b in blocks {
        for k in ["precision_um", "robust_precision_um"] {
            assert!(b[k].as_f64().is_some(), "{b}");
        }
    }
    let out = mcam(&[
        "evaluate",
        &p("r.zarr"),
        "--gauge-heights",
        "1,1.02,1.05,1.1,1.2,1.4",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("closer than their spread") && err.contains("--gauge-layout"),
        "{err}"
    );
}

/// The photometric-only pass as a user runs it: a back-lit zebrafish video recalibrated on its
/// own background (the maximum over time), keeping the target calibration's geometry; its
/// one-line errors.
#[test]
fn photometric_pass_flattens_a_transmission_video() {
    let shared = Shared::get();
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let v = ok_json(&[
        "acquire",
        "--connect",
        "sim?cameras=1x3&scene=zebrafish",
        "--mode",
        "230fps",
        "--fps",
        "2",
        "--frames",
        "3",
        "--out",
        &p("fish.zarr"),
        "--json",
    ]);
    assert_eq!(v["frames_incomplete"], 0, "{v}");
    // The target's calibration (what `calibrate --json` prints is the file).
    let geometry: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(shared.calibration()).unwrap()).unwrap();
    let cal = ok_json(&[
        "calibrate",
        &p("fish.zarr"),
        "--photometric-only",
        "--calibration",
        &shared.calibration(),
        "--out",
        &p("fish-calib.json"),
        "--json",
    ]);
    let pass = &cal["photometric_pass"];
    assert_eq!(pass["frames"], 3, "{pass}");
    let (before, after) = (
        pass["nonuniformity_before_pct"].as_f64().unwrap(),
        pass["nonuniformity_after_pct"].as_f64().unwrap(),
    );
    eprintln!("background non-uniformity {before:.2} % -> {after:.2} %");
    assert!(after < 3.0 && after < before / 2.0, "{pass}");
    assert!(
        pass["loss_after"].as_f64() < pass["loss_before"].as_f64(),
        "{pass}"
    );
    // The geometry is the target calibration's, the photometry is new.
    for (a, b) in cal["cameras"]
        .as_array()
        .unwrap()
        .iter()
        .zip(geometry["cameras"].as_array().unwrap())
    {
        for k in ["dx", "dy", "dz", "roll", "pitch", "yaw", "k1", "k2"] {
            assert_eq!(a[k], b[k], "{k}");
        }
        assert_ne!(a["photometric"], b["photometric"]);
    }
    // The file written is the one printed, and reconstruction takes it.
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("fish-calib.json")).unwrap()).unwrap();
    // The printed calibration names its file `out`, as every verb's --json does.
    let mut printed = cal.clone();
    assert_eq!(
        printed.as_object_mut().unwrap().remove("out"),
        Some(serde_json::json!(p("fish-calib.json")))
    );
    assert_eq!(written, printed);
    let r = ok_json(&[
        "reconstruct",
        &p("fish.zarr"),
        "--calibration",
        &p("fish-calib.json"),
        "--out",
        &p("fish-recon.zarr"),
        "--method",
        "direct",
        "--json",
    ]);
    assert_eq!(r["frames"], 3, "{r}");
    // The evaluation measures the heights on the fish themselves, not only over the whole
    // (mostly empty) field.
    let e = ok_json(&[
        "evaluate",
        &p("fish-recon.zarr"),
        "--truth",
        &p("fish.zarr"),
        "--json",
    ]);
    for f in e["frames"].as_array().unwrap() {
        assert!(f["organism_points"].as_u64().unwrap() > 100, "{f}");
        let (all, fish) = (
            f["height_rmse_um"].as_f64().unwrap(),
            f["organism_rmse_um"].as_f64().unwrap(),
        );
        assert!(fish > all, "{f}");
    }
    assert!(e["organism_rmse_um"].as_f64().is_some(), "{e}");

    let photometric = |extra: &[&str]| {
        let mut v: Vec<String> = ["calibrate", &p("fish.zarr"), "--out", &p("x.json")]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    // A valid calibration of another grid (one camera entry per camera of its 1x2 grid).
    let mut other = written.clone();
    other["instrument"]["cols"] = serde_json::json!(2);
    other["cameras"].as_array_mut().unwrap().truncate(2);
    std::fs::write(p("other.json"), other.to_string()).unwrap();
    for (args, needle) in [
        (
            photometric(&[
                "--photometric-only",
                "--calibration",
                &shared.calibration(),
                "--frames",
                "2..9",
            ]),
            "snapshot 3 does not exist",
        ),
        (
            photometric(&[
                "--photometric-only",
                "--calibration",
                &shared.calibration(),
                "--frames",
                "2..2",
            ]),
            "--frames 2..2 is empty",
        ),
        (
            photometric(&["--photometric-only", "--calibration", &p("missing.json")]),
            "cannot read",
        ),
        (
            photometric(&["--photometric-only", "--calibration", &p("other.json")]),
            "the calibration is for a 1x2 grid",
        ),
    ] {
        fails_with(&args, needle);
        assert!(
            !dir.path().join("x.json").exists(),
            "{args:?} wrote a calibration"
        );
    }
    // Flags that only make sense together are refused by the parser (exit 1, as every failure).
    for args in [
        photometric(&["--photometric-only"]),
        photometric(&["--frames", "0..2"]),
        photometric(&[
            "--photometric-only",
            "--calibration",
            &shared.calibration(),
            "--frame",
            "1",
        ]),
    ] {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_eq!(mcam(&refs).status.code(), Some(1), "{args:?}");
    }
}

/// Calibration with a second snapshot of the target raised on a stage, from the command line,
/// and its argument errors.
#[test]
fn raised_target_calibration_from_the_command_line() {
    let shared = Shared::get();
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    acquire("calibration-target-raised", &dir.path().join("raised.zarr"));
    let cal = ok_json(&[
        "calibrate",
        &shared.target(),
        "--raised",
        &p("raised.zarr"),
        "--raised-mm",
        "3",
        "--out",
        &p("calib.json"),
        "--json",
    ]);
    assert_eq!(cal["raised_mm"], serde_json::json!([3.0]), "{cal}");
    assert!(
        cal["loss_after"].as_f64() < cal["loss_before"].as_f64(),
        "{cal}"
    );
    // The wrong height is refused, and so is a raised acquisition of another grid.
    let other = dir.path().join("other.zarr");
    let v = ok_json(&[
        "acquire",
        "--connect",
        "sim?cameras=1x2&scene=calibration-target-raised",
        "--mode",
        "230fps",
        "--frames",
        "1",
        "--out",
        other.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(v["frames_incomplete"], 0, "{v}");
    let with = |raised: &str, mm: &str| -> Vec<String> {
        [
            "calibrate",
            &shared.target(),
            "--raised",
            raised,
            "--raised-mm",
            mm,
            "--out",
            &p("x.json"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    fails_with(&with(&p("raised.zarr"), "0"), "must be non-zero");
    fails_with(&with(&p("other.zarr"), "3"), "is a 1x2 grid");
    fails_with(&with(&p("missing.zarr"), "3"), "missing.zarr");
    assert!(!dir.path().join("x.json").exists());
    for args in [
        vec![
            "calibrate",
            &shared.target(),
            "--raised",
            &p("raised.zarr"),
            "--out",
            &p("x.json"),
        ],
        vec![
            "calibrate",
            &shared.target(),
            "--raised-mm",
            "3",
            "--out",
            &p("x.json"),
        ],
    ] {
        assert_eq!(mcam(&args).status.code(), Some(1), "{args:?}");
    }
}

/// `mcam track` on a simulated video as a user runs it: acquire the tracking larvae, reconstruct,
/// track with both linkers, score against the simulator's organisms with `mcam evaluate`, beside
/// trackpy linking the same detections; and a tracks table whose identities were swapped
/// halfway (a linker's failure, injected) must score worse.
#[test]
fn tracking_follows_the_simulated_larvae() {
    let shared = Shared::get();
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let v = ok_json(&[
        "acquire",
        "--connect",
        "sim?cameras=1x3&scene=zebrafish-tracking",
        "--mode",
        "230fps",
        "--fps",
        "20",
        "--frames",
        "6",
        "--out",
        &p("fish.zarr"),
        "--json",
    ]);
    assert_eq!(v["frames_incomplete"], 0, "{v}");
    ok_json(&[
        "reconstruct",
        &p("fish.zarr"),
        "--calibration",
        &shared.calibration(),
        "--method",
        "direct",
        "--out",
        &p("fish-recon.zarr"),
        "--json",
    ]);
    let score = |table: &str| ok_json(&["evaluate", table, "--truth", &p("fish.zarr"), "--json"]);
    let mut scores = Vec::new();
    for method in ["lap", "paper"] {
        let out = p(&format!("tracks-{method}"));
        let s = ok_json(&[
            "track",
            &p("fish-recon.zarr"),
            "--out",
            &out,
            "--method",
            method,
            "--json",
        ]);
        assert_eq!(s["snapshots"], 6, "{s}");
        for f in [
            "tracks.csv",
            "tracks.parquet",
            "detections.csv",
            "summary.json",
        ] {
            assert!(Path::new(&out).join(f).is_file(), "{f}");
        }
        // The Parquet table scores as the CSV does.
        if method == "lap" {
            // The figures, and the video in both formats.
            let figs = s["figures"].as_array().unwrap();
            assert!(figs.len() >= 4, "{s}");
            let png = std::fs::read(Path::new(&out).join("figures/height-elevation.png")).unwrap();
            assert_eq!(&png[1..4], b"PNG");
            let apng = p("video.png");
            let v = ok_json(&[
                "track",
                &p("fish-recon.zarr"),
                "--out",
                &p("tracks-video"),
                "--no-figures",
                "--video",
                &apng,
                "--json",
            ]);
            assert_eq!(v["video"]["frames"], 6, "{v}");
            let bytes = std::fs::read(&apng).unwrap();
            let actl = bytes
                .windows(4)
                .position(|w| w == b"acTL")
                .expect("animated");
            assert_eq!(&bytes[actl + 4..actl + 8], &6u32.to_be_bytes(), "6 frames");
            let has_ffmpeg = std::process::Command::new("ffmpeg")
                .arg("-version")
                .output()
                .is_ok_and(|o| o.status.success());
            if has_ffmpeg {
                let mp4 = p("video.mp4");
                ok_json(&[
                    "track",
                    &p("fish-recon.zarr"),
                    "--out",
                    &p("tracks-mp4"),
                    "--no-figures",
                    "--video",
                    &mp4,
                    "--json",
                ]);
                assert!(std::fs::metadata(&mp4).unwrap().len() > 10_000);
            } else {
                eprintln!("no ffmpeg: the MP4 video is not tried");
            }
            fails_with(
                &[
                    "track".into(),
                    p("fish-recon.zarr"),
                    "--out".into(),
                    p("t3"),
                    "--video".into(),
                    p("video.avi"),
                ],
                ".mp4",
            );
        }
        let (csv, parquet) = (score(&out), score(&format!("{out}/tracks.parquet")));
        assert_eq!(csv["idf1"], parquet["idf1"]);
        scores.push((method.to_string(), csv));
    }
    let lap = scores[0].1.clone();
    assert!(lap["ground_truth"].as_u64().unwrap() >= 18, "{lap}");
    for key in ["precision", "recall", "idf1"] {
        assert!(lap[key].as_f64().unwrap() >= 0.95, "{key}: {lap}");
    }
    // Within two composite pixels (38.4 um), heading right, elevation near.
    assert!(
        lap["position_um"]["median_abs"].as_f64().unwrap() < 77.0,
        "{lap}"
    );
    assert!(lap["heading_deg"]["rmse"].as_f64().unwrap() < 5.0, "{lap}");
    assert!(
        lap["elevation_deg"]["median_abs"].as_f64().unwrap() < 15.0,
        "{lap}"
    );
    // Heads are 0.4 to 1.3 mm up: a height map that did not raise them is 0.4 mm or more off.
    assert!(
        lap["head_height_um"]["median_abs"].as_f64().unwrap() < 300.0,
        "{lap}"
    );
    // The peer: trackpy on the same detections, scored the same way.
    if common::python_has("trackpy, pandas") {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/track_peer.py");
        let out = std::process::Command::new("python3")
            .arg(script)
            .args([
                &p("tracks-lap/detections.csv"),
                &p("trackpy.csv"),
                "1.5",
                "5",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        scores.push(("trackpy".into(), score(&p("trackpy.csv"))));
        assert!(
            scores[2].1["recall"].as_f64().unwrap() >= 0.9,
            "{}",
            scores[2].1
        );
    }
    eprintln!("linker    precision recall  MOTA   IDF1  switches  position um (median)");
    for (name, s) in &scores {
        eprintln!(
            "{name:<9} {:>8.4} {:>6.4} {:>6.4} {:>6.4} {:>8} {:>10.1}",
            s["precision"].as_f64().unwrap(),
            s["recall"].as_f64().unwrap(),
            s["mota"].as_f64().unwrap(),
            s["idf1"].as_f64().unwrap(),
            s["id_switches"],
            s["position_um"]["median_abs"].as_f64().unwrap()
        );
    }
    // Injected: from snapshot 3 on, every track takes the next track's id.
    let table = std::fs::read_to_string(p("tracks-lap/tracks.csv")).unwrap();
    let tracks = lap["tracks"].as_u64().unwrap();
    let mut lines = table.lines();
    let mut swapped = vec![lines.next().unwrap().to_string()];
    for line in lines {
        let mut cols: Vec<String> = line.split(',').map(str::to_string).collect();
        let (frame, track): (u64, u64) = (cols[0].parse().unwrap(), cols[2].parse().unwrap());
        if frame >= 3 {
            cols[2] = ((track + 1) % tracks).to_string();
        }
        swapped.push(cols.join(","));
    }
    std::fs::write(p("swapped.csv"), swapped.join("\n") + "\n").unwrap();
    let bad = score(&p("swapped.csv"));
    assert!(bad["id_switches"].as_u64().unwrap() >= 3, "{bad}");
    assert!(bad["idf1"].as_f64().unwrap() < 0.8, "{bad}");
    assert_eq!(bad["recall"], lap["recall"]);
    // Bad input, one line each.
    let fails = |args: &[&str], needle: &str| {
        let out = mcam(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(needle),
            "{args:?}: {err}"
        );
    };
    fails(
        &["track", &p("fish-recon.zarr"), "--out", &p("tracks-lap")],
        "exists",
    );
    fails(
        &[
            "track",
            &p("fish-recon.zarr"),
            "--out",
            &p("t2"),
            "--search-mm",
            "0",
        ],
        "--search-mm",
    );
    fails(
        &[
            "track",
            &p("fish-recon.zarr"),
            "--out",
            &p("t2"),
            "--low-threshold",
            "nan",
        ],
        "--low-threshold must be a finite number",
    );
    fails(&["evaluate", &p("tracks-lap")], "--truth");
    fails(
        &["evaluate", &p("tracks-lap"), "--truth", &shared.run()],
        "no organisms",
    );
    std::fs::write(p("junk.csv"), "frame,track\n1,2\n").unwrap();
    fails(
        &["evaluate", &p("junk.csv"), "--truth", &p("fish.zarr")],
        "junk.csv",
    );
    // The same chain from the shipped script: acquire, reconstruct, track, evaluate.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/track-larvae.rhai");
    let out = mcam(&[
        "script",
        script.to_str().unwrap(),
        "--out-dir",
        &p("script"),
        "--set",
        &format!("calibration={}", shared.calibration()),
        "--set",
        "frames=3",
    ]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("IDF1 1") || log.contains("IDF1 0.9"), "{log}");
    assert!(Path::new(&p("script/tracks/tracks.parquet")).is_file());
    // The script's option maps reached the commands: a zstd store, no figures.
    let meta = std::fs::read_to_string(p("script/larvae.zarr/raw/zarr.json")).unwrap();
    assert!(meta.contains("zstd"), "{meta}");
    assert!(!Path::new(&p("script/tracks/figures")).exists());
    // An option the command does not have is refused, naming it, even set to false.
    let bad = p("bad.rhai");
    std::fs::write(&bad, "track(\"x\", \"y\", #{ figures: false });").unwrap();
    let out = mcam(&["script", &bad, "--out-dir", &p("bad")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--figures"), "{err}");
}
