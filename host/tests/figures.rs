//! The figures as a user makes them: `mcam timeline` on runs with and without faults (its
//! counts against the acquisition's own account, its marks in the picture), and `mcam
//! evaluate --png`'s Table S1 chart.

use crate::common;

use std::path::Path;

use common::{mcam, mcam_json};

/// The PNG at `path`: (width, height, RGB pixels).
fn read_png(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    let pixels = buf[..info.buffer_size()]
        .chunks_exact(channels)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, pixels)
}

/// How many pixels of `pixels` are `colour`.
fn count(pixels: &[[u8; 3]], colour: [u8; 3]) -> usize {
    pixels.iter().filter(|p| **p == colour).count()
}

const RED: [u8; 3] = [214, 39, 40];
const BLUE: [u8; 3] = [31, 119, 180];

#[test]
fn the_timeline_shows_what_the_acquisition_lost() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    // Camera 4 absent, bit errors on the link: incomplete frames and a missing camera.
    let faulty = mcam_json(&[
        "acquire",
        "--connect",
        "sim?cameras=2x3&missing=4&link_ber=2e-7&pixels=pattern",
        "--mode",
        "230fps",
        "--frames",
        "6",
        "--out",
        &d("faulty.zarr"),
        "--json",
    ]);
    let t = mcam_json(&[
        "timeline",
        &d("faulty.zarr"),
        "--out",
        &d("faulty.png"),
        "--json",
    ]);
    assert_eq!(t["out"], d("faulty.png"));
    assert_eq!(t["snapshots"], 6);
    assert_eq!(t["cameras"], 6);
    assert_eq!(
        t["missing"], 6,
        "camera 4 sent nothing in any snapshot: {t}"
    );
    assert_eq!(
        t["incomplete"], faulty["frames_incomplete"],
        "{t}\n{faulty}"
    );
    assert!(
        t["incomplete"].as_u64().unwrap() > 0,
        "the bit errors broke frames: {faulty}"
    );
    assert_eq!(t["whole"], faulty["frames_complete"]);
    let (w, h, pixels) = read_png(Path::new(&d("faulty.png")));
    assert_eq!(w, 1100);
    assert!(h >= 220);
    assert!(count(&pixels, RED) > 100, "the losses are drawn in red");
    assert!(count(&pixels, BLUE) > 100, "the whole frames in blue");
    // A clean run draws no red but the legend's swatch.
    mcam_json(&[
        "acquire",
        "--connect",
        "sim?cameras=2x3&pixels=pattern",
        "--mode",
        "230fps",
        "--frames",
        "6",
        "--out",
        &d("clean.zarr"),
        "--json",
    ]);
    let t = mcam_json(&[
        "timeline",
        &d("clean.zarr"),
        "--out",
        &d("clean.png"),
        "--json",
    ]);
    assert_eq!(
        (t["incomplete"].as_u64(), t["missing"].as_u64()),
        (Some(0), Some(0))
    );
    let (_, _, clean) = read_png(Path::new(&d("clean.png")));
    assert!(
        count(&clean, RED) < count(&pixels, RED) / 4,
        "red only in the legend"
    );
    // The figure is not overwritten without --force; a bad range is refused in one line.
    let out = mcam(&["timeline", &d("clean.zarr"), "--out", &d("clean.png")]);
    assert_eq!(out.status.code(), Some(1));
    let out = mcam(&[
        "timeline",
        &d("clean.zarr"),
        "--out",
        &d("x.png"),
        "--frames",
        "3..9",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("3..9"));
}

#[test]
fn the_residual_map_shows_the_calibration_fitting_the_target() {
    let shared = crate::reconstruct::Shared::get();
    let text = std::fs::read_to_string(shared.calibration()).unwrap();
    let fitted = recon::calibration::Calibration::parse(&text).unwrap();
    let target = std::path::PathBuf::from(shared.path("target.zarr"));
    let maps = host::reconstruction::calibrate::residuals(&target, None, &fitted).unwrap();
    assert_eq!(maps.len(), 3);
    // The nominal lenses (no calibration) disagree far more in the overlaps.
    let nominal = recon::calibration::Calibration {
        cameras: vec![recon::camera::CameraParams::default(); fitted.cameras.len()],
        ..fitted.clone()
    };
    let before = host::reconstruction::calibrate::residuals(&target, None, &nominal).unwrap();
    let rms = |m: &[recon::calibrate::residual::ResidualMap]| {
        m.iter().map(|m| m.rms).sum::<f64>() / m.len() as f64
    };
    eprintln!(
        "residual RMS {} fitted, {} nominal",
        rms(&maps) * 255.0,
        rms(&before) * 255.0
    );
    assert!(
        rms(&maps) * 1.5 < rms(&before),
        "{} vs {}",
        rms(&maps),
        rms(&before)
    );
    // The middle camera overlaps both neighbours, the outer ones one each.
    assert!(maps[1].overlap > maps[0].overlap && maps[1].overlap > maps[2].overlap);
    assert!(maps.iter().all(|m| m.overlap > 0.05 && m.overlap < 1.0));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("residuals.png");
    host::charts::residual_figure(&path, &maps, (1, 3), "residuals").unwrap();
    let (w, _, pixels) = read_png(&path);
    assert_eq!(w, 1200);
    assert!(
        count(&pixels, [190, 190, 190]) > 1000,
        "grey outside the overlaps"
    );
}
