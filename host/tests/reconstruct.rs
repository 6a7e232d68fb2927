//! The reconstruction verbs as a user runs them on the simulated instrument: acquire a target
//! and a gauge-block run, calibrate, reconstruct with the CNN (training it and saving the
//! model, then applying the saved model), evaluate; and the one-line errors of bad arguments.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

mod common;

use std::path::Path;

use common::{mcam, mcam_json as ok_json};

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

/// `target.zarr` and `run.zarr` (gauge blocks) acquired in `dir`, and `calib.json` from the
/// target.
fn acquire_and_calibrate(dir: &Path) {
    acquire("calibration-target", &dir.join("target.zarr"));
    acquire("gauge-blocks", &dir.join("run.zarr"));
    let p = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let cal = ok_json(&[
        "calibrate",
        &p("target.zarr"),
        "--out",
        &p("calib.json"),
        "--json",
    ]);
    assert!(cal["loss_after"].as_f64().unwrap() < cal["loss_before"].as_f64().unwrap());
}

#[test]
fn calibrate_train_save_load_and_evaluate_on_the_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    acquire_and_calibrate(dir.path());
    let first = ok_json(&[
        "reconstruct",
        &p("run.zarr"),
        "--calibration",
        &p("calib.json"),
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
        &p("calib.json"),
        "--out",
        &p("b.zarr"),
        "--model",
        &p("net.bpk"),
        "--json",
    ]);
    assert!(second["training"].is_null(), "{second}");
    let eval = |store: &str| ok_json(&["evaluate", &p(store), "--truth", &p("run.zarr"), "--json"]);
    let (ea, eb) = (eval("a.zarr"), eval("b.zarr"));
    let gauge = &ea["frames"][0]["gauge"];
    assert!(gauge["mean_accuracy_um"].as_f64().is_some(), "{ea}");
    assert_eq!(ea["frames"], eb["frames"]);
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
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    acquire("gauge-blocks", &dir.path().join("run.zarr"));
    // Argument checks come first: no calibration exists yet.
    std::fs::write(dir.path().join("junk.bpk"), b"not a network").unwrap();
    let base = |extra: &[&str]| {
        let mut v: Vec<String> = [
            "reconstruct",
            &p("run.zarr"),
            "--calibration",
            &p("calib.json"),
            "--out",
            &p("r.zarr"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    for (args, needle) in [
        (
            base(&["--method", "magic"]),
            "--method must be cnn or direct",
        ),
        (base(&["--steps", "0"]), "--steps must be at least 1"),
        (
            base(&["--norm", "group"]),
            "--norm must be encoder, batch or none",
        ),
        (base(&["--train-frames", "3..1"]), "is empty"),
        (base(&["--train-frames", "x"]), "is not a frame number"),
        (base(&[]), "cannot read"),
    ] {
        fails_with(&args, needle);
    }
    // With a calibration in place: problems of the model and the training settings.
    let target = dir.path().join("target.zarr");
    acquire("calibration-target", &target);
    ok_json(&[
        "calibrate",
        &p("target.zarr"),
        "--out",
        &p("calib.json"),
        "--json",
    ]);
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
}

/// On a simulated gauge-block run, the evaluation without ground truth (`--gauge-heights`:
/// blocks found in the height map, matched by rank) agrees with the ground-truth evaluation.
#[test]
fn gauge_heights_agree_with_the_ground_truth_on_the_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    acquire_and_calibrate(dir.path());
    ok_json(&[
        "reconstruct",
        &p("run.zarr"),
        "--calibration",
        &p("calib.json"),
        "--out",
        &p("r.zarr"),
        "--method",
        "direct",
        "--json",
    ]);
    let truth = ok_json(&[
        "evaluate",
        &p("r.zarr"),
        "--truth",
        &p("run.zarr"),
        "--json",
    ]);
    let found = ok_json(&[
        "evaluate",
        &p("r.zarr"),
        "--gauge-heights",
        "1,1.02,1.05,1.1,1.2,1.4",
        "--png",
        &p("png"),
        "--json",
    ]);
    eprintln!("truth: {truth}\nfound: {found}");
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    // Measured: 68.9 / 32.9 um with the truth, 69.8 / 33.1 um without.
    for k in ["mean_accuracy_um", "mean_precision_um"] {
        let (a, b) = (f(&truth, k), f(&found, k));
        assert!((a - b).abs() < 3.0, "{k}: truth {a}, found {b}");
    }
    let (tb, fb) = (
        truth["gauge_blocks"].as_array().unwrap(),
        found["gauge_blocks"].as_array().unwrap(),
    );
    assert_eq!(tb.len(), 7);
    assert_eq!(fb.len(), 7);
    for (t, b) in tb.iter().zip(fb) {
        assert_eq!(t["nominal_mm"], b["nominal_mm"]);
        let (a, c) = (f(t, "accuracy_um"), f(b, "accuracy_um"));
        assert!((a - c).abs() < 10.0, "{t} vs {b}");
    }
    assert!(dir.path().join("png/segmentation-0000.png").is_file());
}
