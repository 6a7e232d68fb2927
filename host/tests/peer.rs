//! The OpenCV peer (`tests/python/peer_sgbm.py`): its own synthetic self-test, and the Rust
//! side's export read back through it: a textured plane at a known height seen by three ideal
//! cameras in a row, rectified with the maps `host::reconstruction::peer::export` writes, must come back at
//! that height on the composite grid. Skipped without python3's cv2 and numpy unless
//! `MCAM_REQUIRE_PYTHON` is set, as `.ci/run` does.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use crate::common;

use std::path::Path;

use host::reconstruction::peer::{PeerCamera, export, run};
use recon::camera::{Camera, CameraParams};
use recon::canvas::Canvas;
use recon::image::Gray;
use recon::instrument::Instrument;

fn script() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/peer_sgbm.py")
}

#[test]
fn the_peer_passes_its_self_test() {
    if !common::python_has("cv2, numpy") {
        return;
    }
    let out = std::process::Command::new("python3")
        .arg(script())
        .arg("--self-test")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Speckle: smooth value noise with ~0.1 mm features.
fn texture(x: f64, y: f64) -> f32 {
    let cell = |ix: i64, iy: i64| {
        let mut z = (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        (z >> 40) as f64 / (1u64 << 24) as f64
    };
    let mut v = 0.0;
    for (k, size) in [0.08, 0.16, 0.32].iter().enumerate() {
        let (u, w) = (x / size + k as f64 * 17.0, y / size);
        let (iu, iw) = (u.floor(), w.floor());
        let (fu, fw) = (u - iu, w - iw);
        let (su, sw) = (fu * fu * (3.0 - 2.0 * fu), fw * fw * (3.0 - 2.0 * fw));
        let (iu, iw) = (iu as i64, iw as i64);
        let a = cell(iu, iw) + su * (cell(iu + 1, iw) - cell(iu, iw));
        let b = cell(iu, iw + 1) + su * (cell(iu + 1, iw + 1) - cell(iu, iw + 1));
        v += (a + sw * (b - a) - 0.5) / (1.0 + k as f64);
    }
    (0.5 + 0.6 * v) as f32
}

#[test]
fn the_exported_geometry_brings_a_plane_back_at_its_height() {
    if !common::python_has("cv2, numpy") {
        return;
    }
    let h = 0.8;
    let ins = Instrument::mcam(1, 3, (56, 792), 4, (1024, 384));
    let params = [
        CameraParams {
            dx: 0.05,
            roll: 0.002,
            ..Default::default()
        },
        CameraParams {
            dz: 0.2,
            k1: 0.2,
            ..Default::default()
        },
        CameraParams {
            dy: -0.04,
            pitch: 0.001,
            ..Default::default()
        },
    ];
    let cams: Vec<Camera> = (0..3).map(|c| Camera::new(ins, 0, c, params[c])).collect();
    let canvas = Canvas::covering(&cams);
    let cameras: Vec<PeerCamera> = cams
        .iter()
        .map(|cam| {
            let mut g = Gray::new(1024, 384);
            for v in 0..384 {
                for u in 0..1024 {
                    // A little area averaging, as a pixel does.
                    let mut s = 0.0;
                    for (du, dv) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                        let p = cam.unproject(u as f64 + du, v as f64 + dv, h);
                        s += texture(p[0], p[1]);
                    }
                    g.data[v * 1024 + u] = s / 4.0;
                }
            }
            PeerCamera {
                row: cam.row,
                col: cam.col,
                lens_mm: cam.lens(),
                image: Some(g),
            }
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let project = |i: usize, x: f64, y: f64| Some(cams[i].project(x, y, 0.0));
    export(dir.path(), &canvas, &cameras, (-0.4, 2.0), &project).unwrap();
    let r = run(&script(), dir.path(), "lk", &canvas).unwrap();
    assert_eq!(r.method, "sgbm+lk");
    let mut v: Vec<f64> = r
        .height
        .data
        .iter()
        .filter(|h| h.is_finite())
        .map(|&h| f64::from(h))
        .collect();
    assert!(
        v.len() > canvas.width * canvas.height / 4,
        "{} heights",
        v.len()
    );
    v.sort_by(f64::total_cmp);
    let median = v[v.len() / 2];
    assert!(
        (median - h).abs() < 0.01,
        "median {median} mm, expected {h}"
    );
}
