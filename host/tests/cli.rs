//! The `mcam` command as scripts use it: exit codes, one-line errors, JSON output.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use crate::common;

use common::mcam;

#[test]
fn version_and_help() {
    let out = mcam(&["--version"]);
    assert!(out.status.success());
    let version = String::from_utf8_lossy(&out.stdout).trim().to_string();
    // `mcam 0.1.0 (COMMIT)`: the short hash this build came from (or `unknown` outside git).
    let commit = version
        .strip_prefix(concat!("mcam ", env!("CARGO_PKG_VERSION"), " ("))
        .and_then(|r| r.strip_suffix(')'))
        .unwrap_or_else(|| panic!("{version}"));
    assert!(
        commit == "unknown"
            || (commit.len() == 12 && commit.chars().all(|c| c.is_ascii_hexdigit())),
        "{version}"
    );
    let out = mcam(&["demo", "--help"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("--bit-error-rate"));
}

#[test]
fn a_closed_pipe_ends_the_output_quietly_and_usage_errors_exit_1() {
    // Issue 19, case 9: `mcam modes | head -1` panicked on the broken pipe (exit 101). The
    // reader is gone before `mcam` has started, so its first line already meets the pipe.
    for args in [
        &["modes"][..],
        &["modes", "--json"],
        &["plan", "--mode", "60fps"],
    ] {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_mcam"))
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    // The README promises exit 1 for every failure, clap's usage errors included.
    let out = mcam(&["modes", "--no-such-flag"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--no-such-flag"));
}

#[test]
fn demo_json_reports_complete_frames_on_a_clean_link() {
    let out = mcam(&[
        "demo",
        "--synthetic",
        "--cameras",
        "6",
        "--frames",
        "2",
        "--width",
        "256",
        "--height",
        "64",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["frames_complete"], 12);
    assert_eq!(v["frames_incomplete"], 0);
    assert_eq!(v["decoder"]["bad_payload_crc"], 0);
}

#[test]
fn demo_with_link_faults_marks_damaged_frames_incomplete() {
    let out = mcam(&[
        "demo",
        "--synthetic",
        "--cameras",
        "6",
        "--frames",
        "4",
        "--width",
        "512",
        "--height",
        "128",
        "--bit-error-rate",
        "2e-6",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let incomplete = v["frames_incomplete"].as_u64().unwrap();
    let complete = v["frames_complete"].as_u64().unwrap();
    assert_eq!(complete + incomplete, 24);
    assert!(incomplete > 0, "bit errors must cost frames: {v}");
    let lost = v["decoder"]["bad_payload_crc"].as_u64().unwrap()
        + v["decoder"]["bad_headers"].as_u64().unwrap();
    assert!(lost > 0);
}

#[test]
fn bad_arguments_fail_with_one_line() {
    let out = mcam(&["demo", "--synthetic", "--cameras", "0"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("--cameras"), "{err}");
    let out = mcam(&["demo", "--frames", "many"]);
    assert!(!out.status.success());
    let out = mcam(&["demo", "--grid", "10x6", "--out", "/tmp/mcam-demo-bad"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not fit"));
    assert!(!out.status.success());
}

#[test]
fn demo_runs_the_simulated_instrument_and_writes_previews() {
    let dir = std::env::temp_dir().join(format!("mcam-demo-{}", std::process::id()));
    let out = mcam(&[
        "demo",
        "--grid",
        "1x2",
        "--snapshots",
        "1",
        "--method",
        "direct",
        "--json",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["cameras"], 2);
    assert_eq!(v["frames_incomplete"], 0, "{v}");
    assert_eq!(v["frames_complete"], 2, "{v}");
    // Measured on the FPGA's clock: within the I2C masters' 1 us start jitter.
    let skew = v["start_skew_s"].as_f64().unwrap();
    assert!(skew > 0.0 && skew <= 1.01e-6, "{skew}");
    assert_eq!(v["stats"]["decoder"]["bad_payload_crc"], 0);
    // The acquisition went into a store, with the ground truth of the simulation.
    let store = dir.join("demo.zarr");
    let attrs = crate::common::raw_attributes(&store);
    assert_eq!(attrs["ground_truth"]["scene"]["name"], "gauge-blocks");
    assert_eq!(attrs["frames_written"], 1);
    // Then calibration on the target and the reconstruction with previews.
    let rec = &v["reconstruction"];
    let loss = rec["calibration_loss"].as_array().unwrap();
    assert!(
        loss[1].as_f64().unwrap() < loss[0].as_f64().unwrap(),
        "{rec}"
    );
    assert!(dir.join("calib.json").exists());
    for p in ["height-0000.png", "composite-0000.png"] {
        assert!(dir.join(p).exists(), "{p}");
    }
    for p in ["camera-0-0.png", "camera-0-1.png"] {
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(dir.join(p)).unwrap(),
        ));
        let mut reader = decoder.read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (1024, 384));
        // A rendered scene, not a blank: the gauge blocks' speckle has contrast.
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        reader.next_frame(&mut buf).unwrap();
        let (lo, hi) = (buf.iter().min().unwrap(), buf.iter().max().unwrap());
        assert!(hi - lo > 40, "{p}: {lo}..{hi}");
    }
    // Running again replaces the demo's own store.
    let again = mcam(&[
        "demo",
        "--no-reconstruction",
        "--grid",
        "1x1",
        "--snapshots",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn modes_json_has_the_table_keys() {
    let out = mcam(&["modes", "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v.as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["15fps", "60fps", "230fps", "full"]);
    for key in [
        "name",
        "downsample",
        "width",
        "height",
        "fps",
        "exposure_s",
        "line_time_s",
        "sensor_limited_fps",
        "link_limited_fps",
        "exposure_overlap",
        "raw_pixel_rate",
        "composite_width",
        "composite_height",
    ] {
        assert!(rows.iter().all(|r| r.get(key).is_some()), "{key}");
    }
    assert!((rows[0]["exposure_s"].as_f64().unwrap() - 0.02).abs() < 1e-9);
    // The table form names every preset.
    let out = mcam(&["modes"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(names.iter().all(|n| text.contains(n)));
}

#[test]
fn plan_json_adds_registers_and_i2c_time() {
    let out = mcam(&["plan", "--mode", "230fps", "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let regs = v["registers"].as_array().unwrap();
    let fll = regs.iter().find(|r| r["addr"] == 0x0340).unwrap();
    assert_eq!(fll["value"], 434);
    assert!(v["i2c_time_s"].as_f64().unwrap() > 0.008);
    // A custom mode from options.
    let out = mcam(&[
        "plan",
        "--crop",
        "2048x1024",
        "--downsample",
        "2",
        "--fps",
        "max",
        "--plan-cameras",
        "3x3",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["width"].as_u64(), v["height"].as_u64()),
        (Some(1024), Some(512))
    );
    assert_eq!(v["cameras"], 9);
}

#[test]
fn impossible_plans_fail_with_one_line_naming_the_constraint() {
    for (args, needle) in [
        (
            &["plan", "--mode", "15fps", "--fps", "30"][..],
            "link limit",
        ),
        (
            &["plan", "--mode", "230fps", "--exposure-ms", "10"][..],
            "longer than the frame",
        ),
        (
            &["plan", "--crop", "9000x100"][..],
            "leaves the 4208x3120 pixel array",
        ),
        (
            &["plan", "--mode", "120fps"][..],
            "[possible values: 15fps, 60fps, 230fps, full]",
        ),
        (&["plan", "--fps", "fast"][..], "neither a number nor `max`"),
        (&["plan"][..], "give --mode"),
    ] {
        let out = mcam(args);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(out.stdout.is_empty());
    }
}

/// `bench cnn` names the device it ran on (backend, adapter, kind), times every method on
/// one frame of an object every camera sees (the direct method finds it where it is), with
/// the OpenCV peer beside them where python3 has OpenCV; the software-adapter switch needs
/// `--gpu`.
#[test]
fn bench_cnn_names_its_device_and_times_the_peer_beside() {
    let peer = crate::common::python_has("cv2, numpy");
    // The shortest bench: one training step on small crops, each method timed once.
    let bench = |extra: &[&str]| {
        let mut args = vec![
            "bench",
            "cnn",
            "--steps",
            "1",
            "--patch",
            "32",
            "--repeats",
            "1",
        ];
        args.extend(extra);
        args.push("--json");
        mcam(&args)
    };
    let out = bench(if peer { &[] } else { &["--no-peer"] });
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["device"]["backend"], "flex", "{v}");
    assert_eq!(v["device"]["kind"], "cpu", "{v}");
    assert!(v["training_step_s"].as_f64().unwrap() > 0.0);
    let s = &v["seconds_per_frame"];
    let (cnn, refined) = (
        s["cnn"].as_f64().unwrap(),
        s["cnn_refined"].as_f64().unwrap(),
    );
    assert!(cnn > 0.0 && refined > cnn, "{v}");
    // The frame is what the timings claim: the direct method finds the object.
    let object = v["object_mm"].as_f64().unwrap();
    let found = v["direct_median_mm"].as_f64().unwrap();
    assert!(
        (found - object).abs() < 0.02,
        "direct median {found} mm, object {object} mm"
    );
    if peer {
        let runs = v["peer"].as_array().unwrap();
        let methods: Vec<&str> = runs.iter().map(|r| r["method"].as_str().unwrap()).collect();
        assert_eq!(methods, ["sgbm", "sgbm+lk"], "{v}");
        for r in runs {
            assert!(r["seconds"].as_f64().unwrap() > 0.0, "{r}");
            let m = r["median_mm"].as_f64().unwrap();
            assert!((m - object).abs() < 0.2, "{r}");
        }
        assert!(v["peer_error"].is_null(), "{v}");
    }
    // A peer script that cannot run is a warning with the reason, not a failure.
    let out = bench(&["--peer-script", "/nonexistent/peer.py"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["peer"].as_array().unwrap().is_empty(), "{v}");
    assert!(v["peer_error"].as_str().unwrap().contains("peer.py"), "{v}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("the peer did not run"));
    let bad = mcam(&["bench", "cnn", "--gpu-allow-software"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--gpu"), "{err}");
}

#[test]
fn bench_ingest_json_has_its_keys() {
    let out = mcam(&[
        "bench",
        "ingest",
        "--snapshots",
        "1",
        "--repeats",
        "1",
        "--rows-per-packet",
        "16",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "ingest_bytes_per_s",
        "crc_bytes_per_s",
        "memcpy_bytes_per_s",
        "crc_packets_bytes_per_s",
        "decode_bytes_per_s",
        "decode_vs_crc",
    ] {
        assert!(v[key].as_f64().unwrap() > 0.0, "{key}");
    }
    // 54 cameras x 384 rows in packets of 16, and a start and an end record per frame.
    assert_eq!(v["rows_per_packet"], 16);
    assert_eq!(v["packets"], 54 * (384 / 16 + 2));
    let bad = mcam(&["bench", "ingest", "--rows-per-packet", "0"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--rows-per-packet must be 1 to 384"), "{err}");
    let required = v["required"].as_object().unwrap();
    for name in ["15fps", "60fps", "230fps", "full"] {
        assert!(required[name].as_f64().unwrap() > 4e9, "{name}");
    }
    assert_eq!(v["snapshots"], 1);
}

#[test]
fn acquire_and_replay_refuse_bad_arguments_in_one_line() {
    let dir = std::env::temp_dir().join(format!("mcam-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let store = dir.join("x.zarr");
    let s = store.to_str().unwrap();
    for (args, needle) in [
        (
            vec![
                "acquire",
                "--connect",
                "tcp:1",
                "--mode",
                "230fps",
                "--frames",
                "1",
                "--out",
                s,
            ],
            "unknown scheme",
        ),
        (
            vec![
                "acquire",
                "--connect",
                "usb:1d50:6018",
                "--mode",
                "230fps",
                "--frames",
                "1",
                "--out",
                s,
            ],
            "cannot open usb:1d50:6018",
        ),
        (
            vec![
                "acquire",
                "--connect",
                "unix:/nonexistent/ctl",
                "--mode",
                "230fps",
                "--frames",
                "1",
                "--out",
                s,
            ],
            "cannot open unix:/nonexistent/ctl",
        ),
        (
            vec!["acquire", "--mode", "230fps", "--frames", "0", "--out", s],
            "--frames must be at least 1",
        ),
        (
            vec![
                "acquire",
                "--connect",
                "sim?pixels=pattern",
                "--mode",
                "15fps",
                "--fps",
                "40",
                "--frames",
                "1",
                "--out",
                s,
            ],
            // Planned for the device's 2x3 grid: the sensor, not the link, is the bound.
            "exceeds the sensor limit of 32.383 fps",
        ),
        (
            vec!["replay", "/nonexistent.bin", "--out", s],
            "no recording",
        ),
    ] {
        let out = mcam(&args);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    }
    // A store that exists is never overwritten.
    std::fs::create_dir_all(store.join("raw")).unwrap();
    let out = mcam(&args_1x1(s));
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("already exists (use --force to replace it)"),
        "{err}"
    );
    assert!(store.join("raw").exists());
    // Nor is a directory that is not a store, even with --force.
    let mut forced = args_1x1(s);
    forced.push("--force");
    let out = mcam(&forced);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a Zarr store"), "{err}");
    assert!(store.join("raw").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `mcam acquire` of one 1x1 snapshot into `out`.
fn args_1x1(out: &str) -> Vec<&str> {
    vec![
        "acquire",
        "--connect",
        "sim?pixels=pattern&cameras=1x1",
        "--mode",
        "230fps",
        "--frames",
        "1",
        "--out",
        out,
    ]
}

#[test]
fn two_acquisitions_into_one_store_one_wins_and_the_other_is_refused() {
    // Issue 19, case 1: both used to pass the exists-check, and the loser's metadata over the
    // winner's left a store neither mcam nor Python could open.
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_mcam");
    for attempt in 0..6 {
        let store = dir.path().join(format!("s{attempt}.zarr"));
        let s = store.to_str().unwrap();
        let run = |grid: &str| {
            std::process::Command::new(bin)
                .args([
                    "acquire",
                    "--connect",
                    &format!("sim?pixels=pattern&cameras={grid}"),
                    "--mode",
                    "230fps",
                    "--frames",
                    "20",
                    "--out",
                    s,
                    "--json",
                ])
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        };
        let (a, b) = (run("2x3"), run("2x2"));
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        let won: Vec<_> = [&a, &b]
            .into_iter()
            .filter(|o| o.status.success())
            .collect();
        assert_eq!(won.len(), 1, "attempt {attempt}: exactly one writer wins");
        let lost = if a.status.success() { &b } else { &a };
        assert_eq!(lost.status.code(), Some(1));
        let err = String::from_utf8_lossy(&lost.stderr);
        assert!(
            err.contains("is being written by pid") || err.contains("already exists"),
            "{err}"
        );
        // The winner's store is whole: its grid throughout, every snapshot readable.
        let v: serde_json::Value = serde_json::from_slice(&won[0].stdout).unwrap();
        assert_eq!(v["snapshots_complete"], 20, "{v}");
        let st = common::Store::open(&store);
        let shape = st.shape();
        assert_eq!(shape[0], 20);
        for f in 0..20 {
            let complete = st.complete(f);
            assert_eq!(complete.len() as u64, shape[1] * shape[2]);
            assert!(complete.iter().all(|c| *c));
        }
        assert!(
            !store.join(host::store::output::LOCK_FILE).exists(),
            "the lock is released"
        );
    }
}

#[test]
fn replay_refuses_sizes_the_recording_or_the_instrument_cannot_have() {
    // Issue 19, cases 4 and 5: a --size smaller than the recorded frames printed "complete"
    // and wrote no pixel; a sidecar claiming 1e9 or 4e9 pixel rows aborted or panicked.
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let out = mcam(&[
        "acquire",
        "--connect",
        "sim?pixels=pattern&cameras=1x2",
        "--mode",
        "230fps",
        "--frames",
        "2",
        "--out",
        &p("live.zarr"),
        "--record-raw",
        &p("rec.bin"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let one_line = |args: &[&str], needle: &str| {
        let out = mcam(args);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    };
    one_line(
        &[
            "replay",
            &p("rec.bin"),
            "--size",
            "512x384",
            "--out",
            &p("small.zarr"),
        ],
        "holds 1024x384 frames, not 512x384 (--size)",
    );
    assert!(!dir.path().join("small.zarr").exists());
    one_line(
        &[
            "replay",
            &p("rec.bin"),
            "--size",
            "5000x384",
            "--out",
            &p("wide.zarr"),
        ],
        "is not a frame dimension (1 to 4208)",
    );
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("rec.bin.json")).unwrap()).unwrap();
    for width in [1_000_000_000u64, 4_000_000_000] {
        let mut s = sidecar.clone();
        s["width"] = width.into();
        let name = format!("big{width}.bin");
        std::fs::copy(p("rec.bin"), p(&name)).unwrap();
        std::fs::write(p(&format!("{name}.json")), s.to_string()).unwrap();
        one_line(
            &["replay", &p(&name), "--out", &p("big.zarr")],
            &format!("frames of {width}x384 are not 1x1 to the sensor's 4208x3120"),
        );
        assert!(!dir.path().join("big.zarr").exists());
    }
    // Case 9: `--cameras 99x99` exited 0, `--frames 0` wrote one snapshot.
    one_line(
        &[
            "replay",
            &p("rec.bin"),
            "--cameras",
            "99x99",
            "--out",
            &p("grid.zarr"),
        ],
        "--cameras 99x99 does not fit the 9x6 MCAM",
    );
    let out = mcam(&[
        "replay",
        &p("rec.bin"),
        "--frames",
        "0",
        "--out",
        &p("none.zarr"),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("'0' for '--frames"), "{err}");
    for name in ["grid.zarr", "none.zarr"] {
        assert!(!dir.path().join(name).exists(), "{name}");
    }
    // And a correct replay still works.
    let out = mcam(&["replay", &p("rec.bin"), "--out", &p("ok.zarr"), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn record_raw_never_overwrites_a_recording_unasked_and_a_failed_one_blocks_nothing() {
    // Issue 19, case 8: `--record-raw` overwrote an existing recording and its sidecar without
    // a word, and a failed one left an empty store that blocked the retry.
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let acquire = |raw: &str, out: &str, force: bool| {
        let mut args = vec![
            "acquire",
            "--connect",
            "sim?pixels=pattern&cameras=1x2",
            "--mode",
            "230fps",
            "--frames",
            "2",
            "--out",
            out,
            "--record-raw",
            raw,
        ];
        if force {
            args.push("--force");
        }
        mcam(&args)
    };
    std::fs::write(p("old.bin"), b"keep").unwrap();
    std::fs::write(p("side.bin.json"), b"keep").unwrap();
    for raw in ["old.bin", "side.bin"] {
        let out = acquire(&p(raw), &p("a.zarr"), false);
        assert_eq!(out.status.code(), Some(1), "{raw}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--record-raw") && err.contains("already exists"),
            "{raw}: {err}"
        );
        assert!(
            !dir.path().join("a.zarr").exists(),
            "{raw}: a store was left"
        );
    }
    assert_eq!(std::fs::read(p("old.bin")).unwrap(), b"keep");
    assert_eq!(std::fs::read(p("side.bin.json")).unwrap(), b"keep");
    assert!(!dir.path().join("side.bin").exists());
    // A recording that cannot be made (its directory is a file) leaves nothing behind.
    std::fs::write(p("file"), b"").unwrap();
    let out = acquire(&p("file/rec.bin"), &p("a.zarr"), false);
    assert_eq!(out.status.code(), Some(1));
    assert!(!dir.path().join("a.zarr").exists());
    // The retry into the same store works, and --force replaces a recording.
    let out = acquire(&p("old.bin"), &p("a.zarr"), true);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::metadata(p("old.bin")).unwrap().len() > 4);
    assert!(
        std::fs::read_to_string(p("old.bin.json"))
            .unwrap()
            .contains("\"grid\"")
    );
}

#[test]
fn completions_and_manual_pages_come_from_the_parser() {
    let out = mcam(&["completions", "bash"]);
    assert!(out.status.success());
    let script = String::from_utf8_lossy(&out.stdout);
    for word in [
        "reconstruct",
        "--calibration",
        "--h-max",
        "export",
        "--netcdf",
    ] {
        assert!(
            script.contains(word),
            "{word} missing from the bash completions"
        );
    }
    let out = mcam(&["completions", "tcsh"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("tcsh"));
    let dir = tempfile::tempdir().unwrap();
    let out = mcam(&["man", "--out", dir.path().to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let page = std::fs::read_to_string(dir.path().join("mcam-reconstruct.1")).unwrap();
    assert!(
        page.starts_with(".ie") || page.contains(".TH"),
        "{}",
        &page[..200.min(page.len())]
    );
    assert!(
        page.contains("calibration") && page.contains("h\\-max"),
        "the options are in the page"
    );
    assert!(dir.path().join("mcam.1").is_file() && dir.path().join("mcam-track.1").is_file());
}

#[test]
fn json_failures_are_json_on_stdout_and_exit_1() {
    // A failure inside a verb: the error and its causes.
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.zarr");
    let out = mcam(&[
        "reconstruct",
        missing.to_str().unwrap(),
        "--calibration",
        dir.path().join("none.json").to_str().unwrap(),
        "--out",
        dir.path().join("r.zarr").to_str().unwrap(),
        "--method",
        "direct",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let error = v["error"].as_str().unwrap();
    assert!(error.contains("none.json"), "{v}");
    assert!(v["causes"].is_array());
    // A usage error, as clap finds it.
    let out = mcam(&["plan", "--mode", "99fps", "--json"]);
    assert_eq!(out.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["error"].as_str().unwrap().contains("99fps"), "{v}");
    // Without --json, stdout stays empty: the message is on stderr alone.
    let out = mcam(&["plan", "--mode", "99fps"]);
    assert!(out.stdout.is_empty());
    assert!(String::from_utf8_lossy(&out.stderr).contains("99fps"));
}
