//! The shipped example scripts run as users run them, and a failing script says where and
//! leaves its stores whole.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::common;

use std::path::Path;
use std::process::Command;

use common::{Store, pattern};
use serde_json::{Value, json};

const SIM: &str = "uri=sim?cameras=1x2&pixels=pattern";

fn script(file: &Path, out_dir: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mcam"))
        .arg("script")
        .arg(file)
        .arg("--out-dir")
        .arg(out_dir)
        .args(["--set", SIM, "--json"])
        .args(extra)
        .output()
        .unwrap()
}

fn shipped(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scripts")
        .join(name)
}

fn assert_whole(store: &Path, frames: u64) {
    let s = Store::open(store);
    assert_eq!(s.shape()[0], frames, "{}", store.display());
    for f in 0..frames {
        assert_eq!(s.complete(f), vec![true, true], "{}", store.display());
    }
    let w = s.shape()[4] as usize;
    assert_eq!(s.frame(0, 0, 1)[3 * w + 2], pattern(1, 3, 2));
    assert_eq!(s.attrs(store)["finished"], json!(true));
}

#[test]
fn the_exposure_series_example_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = script(&shipped("exposure-series.rhai"), dir.path(), &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["stores"].as_array().unwrap().len(), 4);
    for (ms, lines) in [("2.5", 250), ("3.0", 300), ("3.5", 350), ("4.0", 400)] {
        let store = dir.path().join(format!("exposure-{ms}ms.zarr"));
        assert_whole(&store, 2);
        let attrs = Store::open(&store).attrs(&store);
        assert_eq!(attrs["plan"]["exposure_lines"], json!(lines));
    }
    let log: Vec<&str> = v["log"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect();
    assert!(log.iter().any(|l| l.contains("0 rows dropped")), "{log:?}");
    // The exposure reached both sensors' registers.
    assert!(
        log.iter().any(|l| l.contains("sensors report [350, 350]")),
        "{log:?}"
    );
}

#[test]
fn the_timed_multi_mode_example_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = script(
        &shipped("timed-multi-mode.rhai"),
        dir.path(),
        &["--set", "pause_ms=10"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (mode, frames) in [("230fps", 4), ("60fps", 2), ("15fps", 1)] {
        assert_whole(&dir.path().join(format!("{mode}.zarr")), frames);
    }
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let last = v["log"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .as_str()
        .unwrap();
    assert_eq!(last, "done: 14 complete camera frames");
}

#[test]
fn a_script_error_names_file_and_line_and_keeps_stores_whole() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("broken.rhai");
    std::fs::write(
        &file,
        "let cam = connect(arg(\"uri\", \"sim\"));\n\
         cam.apply(\"230fps\");\n\
         cam.acquire(2, \"first.zarr\");\n\
         cam.set_exposure_ms(50);\n",
    )
    .unwrap();
    let out = script(&file, dir.path(), &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let want = format!("{}:4:", file.display());
    assert!(err.contains(&want), "{err}");
    assert!(err.contains("longer than the frame"), "{err}");
    assert_whole(&dir.path().join("first.zarr"), 2);
    // A syntax error is reported before anything runs.
    std::fs::write(&file, "let cam = connect(\"sim\");\nlet x = ;\n").unwrap();
    let out = script(&file, dir.path(), &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains(":2:"));
    // Unknown modes and bad custom maps are script errors too.
    std::fs::write(
        &file,
        "let cam = connect(arg(\"uri\", \"sim\"));\ncam.apply(#{ crop: \"9000x10\" });\n",
    )
    .unwrap();
    let out = script(&file, dir.path(), &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(":2:") && err.contains("pixel array"), "{err}");
}

/// Run the script `text` (written to `dir`), with `extra` arguments.
fn script_text(dir: &Path, text: &str, extra: &[&str]) -> std::process::Output {
    let file = dir.join("s.rhai");
    std::fs::write(&file, text).unwrap();
    Command::new(env!("CARGO_BIN_EXE_mcam"))
        .arg("script")
        .arg(&file)
        .arg("--out-dir")
        .arg(dir)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn consecutive_acquisitions_on_one_connection_each_start_whole() {
    // Issue 19, case 3: the second acquisition's first snapshot was the tail of a frame the
    // first one's stop left in flight (6 of 12 camera frames incomplete). Scene pixels, so
    // that the renderer is slow enough to leave one.
    let dir = tempfile::tempdir().unwrap();
    let out = script_text(
        dir.path(),
        r#"
        let cam = connect("sim");
        cam.apply("230fps");
        for name in ["a.zarr", "b.zarr", "c.zarr"] {
            let s = cam.acquire(2, name);
            log(`${name} ${s.snapshots_complete} ${s.assembly.stale_packets}`);
        }
        "#,
        &["--json"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in ["a.zarr", "b.zarr", "c.zarr"] {
        let s = Store::open(&dir.path().join(name));
        for f in 0..2 {
            assert_eq!(s.complete(f), vec![true; 6], "{name} snapshot {f}");
        }
    }
}

#[test]
fn a_script_whose_acquisition_was_incomplete_does_not_exit_0_unless_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"
        let cam = connect("sim?cameras=1x2&pixels=pattern&link_ber=1e-5");
        cam.apply("230fps");
        cam.acquire(2, "bad.zarr");
    "#;
    let out = script_text(dir.path(), text, &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("1 acquisition(s) incomplete")
            && err.contains("bad.zarr: 0 of 2 snapshots whole"),
        "{err}"
    );
    // Asked to tolerate it, the script succeeds; the store holds what arrived either way.
    let _ = std::fs::remove_dir_all(dir.path().join("bad.zarr"));
    let out = script_text(dir.path(), text, &["--allow-incomplete", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["incomplete"].as_array().map(Vec::len), Some(1), "{v}");
    assert_eq!(Store::open(&dir.path().join("bad.zarr")).shape()[0], 2);
}

#[test]
fn log_takes_numbers_and_scripts_are_bounded() {
    // Issue 19, case 9: Rhai's base-10 `log` took numbers (`log(100)` was 2, logged nowhere),
    // and a doubling string grew until the process was killed for memory.
    let dir = tempfile::tempdir().unwrap();
    let out = script_text(
        dir.path(),
        r#"log(100); log(2.5); log("text"); log(ln(1.0));"#,
        &["--json"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["log"], json!(["100", "2.5", "text", "0.0"]), "{v}");
    for (text, limit) in [
        (r#"let s = "x"; loop { s += s; }"#, "string"),
        (r#"let a = [0]; loop { a += a; }"#, "array"),
    ] {
        let out = script_text(dir.path(), text, &[]);
        assert_eq!(out.status.code(), Some(1), "{text}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("s.rhai:1:") && err.to_lowercase().contains(limit),
            "{text}: {err}"
        );
    }
}
