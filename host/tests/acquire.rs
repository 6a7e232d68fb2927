//! End-to-end acquisitions on the in-process simulated instrument (`sim`): every preset on a
//! small sub-array into a Zarr store, read back by Rust and by Python; an interrupted
//! acquisition; the device API.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use common::{Store, pattern, python_check};
use host::acquire::{self, AcquireOptions, MemorySink};
use host::device::Mcam;
use host::plan::{ModeRequest, PIXEL_RATE_HZ, PRESETS};
use host::store::{StoreConfig, ZarrSink, acquisition_attributes};
use serde_json::json;

fn store_for(mcam: &mut Mcam, path: &std::path::Path) -> ZarrSink {
    let identity = mcam.identify().unwrap();
    let plan = mcam.plan().unwrap();
    ZarrSink::create(StoreConfig {
        path: path.to_path_buf(),
        grid: mcam.grid(),
        width: plan.width,
        height: plan.height,
        attributes: acquisition_attributes(mcam, &identity, plan),
        overwrite: host::store::output::Overwrite::Refuse,
        compression: host::store::Compression::None,
    })
    .unwrap()
}

/// Acquire `n` snapshots into memory.
fn acquire_in_memory(mcam: &mut Mcam, n: u64) -> (acquire::AcquireStats, Vec<acquire::Snapshot>) {
    let sink = MemorySink::default();
    let stats = acquire::acquire(
        mcam,
        n,
        Box::new(sink.clone()),
        &AcquireOptions::default(),
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    (stats, sink.take())
}

#[test]
fn every_preset_acquires_whole_frames_through_sim() {
    let dir = tempfile::tempdir().unwrap();
    let mut mcam = Mcam::open("sim?cameras=1x2&pixels=pattern").unwrap();
    let id = mcam.identify().unwrap();
    assert_eq!(id.models, vec![(0, 0x0214), (1, 0x0214)]);
    for name in PRESETS {
        let plan = mcam.plan_for(&ModeRequest::preset(name).unwrap()).unwrap();
        mcam.apply(&plan).unwrap();
        let path = dir.path().join(format!("{name}.zarr"));
        let sink = store_for(&mut mcam, &path);
        let stats = acquire::acquire(
            &mut mcam,
            2,
            Box::new(sink),
            &AcquireOptions::default(),
            Arc::new(AtomicBool::new(false)),
        )
        .unwrap();
        assert_eq!(
            (
                stats.snapshots,
                stats.frames_complete,
                stats.frames_incomplete
            ),
            (2, 4, 0),
            "{name}: {stats:?}"
        );
        assert_eq!(stats.decoder.problems(), 0, "{name}");
        // Measured on the FPGA's clock: within the I2C masters' 1 us start jitter, not 0.
        assert!(
            stats.start_skew_s > 0.0 && stats.start_skew_s <= 1.01e-6,
            "{name}: {}",
            stats.start_skew_s
        );
        let s = Store::open(&path);
        let (w, h) = (plan.width as usize, plan.height as usize);
        assert_eq!(s.shape(), vec![2, 1, 2, h as u64, w as u64], "{name}");
        for f in 0..2 {
            assert_eq!(s.complete(f), vec![true, true]);
            for cam in 0..2 {
                let px = s.frame(f, 0, cam as u64);
                for (y, x) in [(0, 0), (h / 2, w / 3), (h - 1, w - 1)] {
                    assert_eq!(
                        px[y * w + x],
                        pattern(cam, y, x),
                        "{name} {f} {cam} {y} {x}"
                    );
                }
            }
        }
        // The sensors run at the planned rate: consecutive frame starts are one frame apart.
        let period = s.starts(1)[0] - s.starts(0)[0];
        assert_eq!(
            period,
            u64::from(plan.line_length_pck) * u64::from(plan.frame_length_lines),
            "{name}"
        );
        assert!((PIXEL_RATE_HZ / period as f64 - plan.fps).abs() < 1e-9);
        let attrs = s.attrs(&path);
        assert_eq!(attrs["plan"]["name"], json!(name));
        assert_eq!(attrs["frames_written"], json!(2));
        assert_eq!(attrs["timestamp_hz"], json!(230.4e6));
        assert_eq!(attrs["ground_truth"]["simulated"], json!(true));
        assert_eq!(attrs["acquisition"]["frames_complete"], json!(4));
        if *name == "230fps" {
            python_check(
                &path,
                &json!({
                    "frames": 2, "grid": [1, 2], "size": [w, h],
                    "complete": [[[true, true]], [[true, true]]],
                    "pixels": [
                        [0, 0, 0, 0, 0, pattern(0, 0, 0)],
                        [1, 0, 1, 17, 100, pattern(1, 17, 100)],
                        [1, 0, 1, h - 1, w - 1, pattern(1, h - 1, w - 1)],
                    ],
                }),
            );
        }
    }
}

#[test]
fn exposure_and_gain_changes_are_checked_and_reach_the_sensors() {
    let mut mcam = Mcam::open("sim?cameras=1x1&pixels=pattern").unwrap();
    let plan = mcam
        .plan_for(&ModeRequest::preset("230fps").unwrap())
        .unwrap();
    mcam.apply(&plan).unwrap();
    let p = mcam.set_exposure(3e-3).unwrap();
    assert_eq!(p.exposure_lines, 300);
    let coarse = ccs::reg::COARSE_INTEGRATION_TIME;
    assert_eq!(mcam.read_register(coarse).unwrap(), vec![(0, 300)]);
    // Too long for a 230 fps frame: refused before any register is written.
    let e = mcam.set_exposure(10e-3).unwrap_err();
    assert!(e.to_string().contains("longer than the frame"), "{e}");
    assert_eq!(mcam.plan().unwrap().exposure_lines, 300);
    assert_eq!(mcam.read_register(coarse).unwrap(), vec![(0, 300)]);
    // So is a whole mode the link or the sensor cannot carry.
    let fll = ccs::reg::FRAME_LENGTH_LINES;
    let before = mcam.read_register(fll).unwrap();
    let too_fast = ModeRequest {
        rate: host::plan::Rate::Fps(300.0),
        ..ModeRequest::preset("230fps").unwrap()
    };
    assert!(mcam.plan_for(&too_fast).is_err());
    assert_eq!(mcam.read_register(fll).unwrap(), before);
    assert_eq!(before, vec![(0, 434)]);
    let p = mcam.set_gain(2.0).unwrap();
    assert_eq!(p.gain, 2.0);
    // The registers reached the sensor: acquire a frame and read the counters.
    let (stats, _) = acquire_in_memory(&mut mcam, 1);
    assert_eq!(stats.frames_complete, 1);
    let status = mcam.status().unwrap();
    assert!(status.packets_sent > 0);
    assert_eq!(status.fifo_overflows, 0);
}

#[test]
fn an_interrupted_acquisition_leaves_a_readable_store() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.zarr");
    let mut mcam = Mcam::open("sim?cameras=1x2&pixels=pattern").unwrap();
    let plan = mcam
        .plan_for(&ModeRequest::preset("230fps").unwrap())
        .unwrap();
    mcam.apply(&plan).unwrap();
    let sink = store_for(&mut mcam, &path);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let watch = path.join("complete/zarr.json");
    let stopper = std::thread::spawn(move || {
        // Wait until a few snapshots are in, then "press Ctrl-C".
        for _ in 0..2000 {
            let n = std::fs::read_to_string(&watch)
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .and_then(|v| v["shape"][0].as_u64())
                .unwrap_or(0);
            if n >= 3 {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        flag.store(true, Ordering::Relaxed);
    });
    let stats = acquire::acquire(
        &mut mcam,
        100_000,
        Box::new(sink),
        &AcquireOptions::default(),
        stop,
    )
    .unwrap();
    stopper.join().unwrap();
    assert!(stats.interrupted);
    assert!(stats.snapshots >= 3 && stats.snapshots < 100_000);
    let s = Store::open(&path);
    let n = s.shape()[0];
    assert_eq!(n, stats.snapshots);
    // Every snapshot in the store is accounted for; the complete ones are whole.
    let mut complete = 0;
    for f in 0..n {
        for (cam, ok) in s.complete(f).into_iter().enumerate() {
            if ok {
                complete += 1;
                let px = s.frame(f, 0, cam as u64);
                assert_eq!(px[383 * 1024 + 1023], pattern(cam, 383, 1023));
            }
        }
    }
    assert_eq!(complete, stats.frames_complete);
    let attrs = s.attrs(&path);
    assert_eq!(attrs["finished"], json!(true));
    assert_eq!(attrs["acquisition"]["interrupted"], json!(true));
    // The instrument is usable again afterwards.
    let (again, _) = acquire_in_memory(&mut mcam, 1);
    assert_eq!(again.frames_complete, 2);
}

#[test]
fn a_missing_camera_is_named_in_every_snapshot() {
    let mut mcam = Mcam::open("sim?cameras=1x3&pixels=pattern&missing=1").unwrap();
    assert_eq!(mcam.present(), 0b101);
    let plan = mcam
        .plan_for(&ModeRequest::preset("230fps").unwrap())
        .unwrap();
    mcam.apply(&plan).unwrap();
    let (stats, snapshots) = acquire_in_memory(&mut mcam, 2);
    assert_eq!((stats.frames_complete, stats.frames_incomplete), (4, 0));
    // The account names it.
    assert_eq!(stats.cameras_absent, vec![1]);
    assert!(
        stats
            .warnings
            .iter()
            .any(|w| w.contains("cameras [1] of the 1x3 grid"))
    );
    for s in snapshots {
        assert!(s.frames[1].is_none());
        assert!(s.is_complete(), "only present cameras are expected");
    }
}

#[test]
fn compressed_raw_frames_read_back_the_same_in_rust_and_python() {
    let dir = tempfile::tempdir().unwrap();
    let store = |c: &str| dir.path().join(format!("run-{c}.zarr"));
    for c in ["none", "zstd:3"] {
        let out = common::mcam(&[
            "acquire",
            "--connect",
            "sim?cameras=1x2&pixels=pattern",
            "--mode",
            "230fps",
            "--frames",
            "2",
            "--compress",
            c,
            "--out",
            store(c).to_str().unwrap(),
            "--json",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let meta = std::fs::read_to_string(store("zstd:3").join("raw/zarr.json")).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&meta).unwrap();
    let codecs = meta["codecs"].to_string();
    assert!(
        codecs.contains("zstd") && codecs.contains("\"level\":3"),
        "{codecs}"
    );
    let size = |p: &std::path::Path| -> u64 { walk(p) };
    fn walk(p: &std::path::Path) -> u64 {
        std::fs::read_dir(p)
            .unwrap()
            .flatten()
            .map(|e| {
                if e.path().is_dir() {
                    walk(&e.path())
                } else {
                    e.metadata().unwrap().len()
                }
            })
            .sum()
    }
    // The test pattern is smooth: zstd shrinks it many times over.
    let (plain, zstd) = (
        size(&store("none").join("raw")),
        size(&store("zstd:3").join("raw")),
    );
    assert!(zstd * 4 < plain, "{zstd} of {plain} bytes");
    let a = host::store::reader::RunReader::open(&store("none")).unwrap();
    let b = host::store::reader::RunReader::open(&store("zstd:3")).unwrap();
    for f in 0..2 {
        for cam in 0..2 {
            assert_eq!(a.frame(f, 0, cam).unwrap(), b.frame(f, 0, cam).unwrap());
        }
    }
    let (w, h) = (b.width, b.height);
    python_check(
        &store("zstd:3"),
        &json!({
            "frames": 2, "grid": [1, 2], "size": [w, h],
            "complete": [[[true, true]], [[true, true]]],
            "pixels": [
                [0, 0, 0, 0, 0, pattern(0, 0, 0)],
                [1, 0, 1, h - 1, w - 1, pattern(1, h - 1, w - 1)],
            ],
        }),
    );
    let out = common::mcam(&[
        "acquire",
        "--connect",
        "sim",
        "--mode",
        "230fps",
        "--frames",
        "1",
        "--compress",
        "zstd:0",
        "--out",
        dir.path().join("x.zarr").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("1 to 22"));
    assert!(!dir.path().join("x.zarr").exists());
}
