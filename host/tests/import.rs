//! Recordings `mcam` did not capture: frames drawn by an independent script
//! (`tests/python/make_recording.py`: numpy ray casting through ideal pinholes, not
//! `sensor-sim`) in netCDF-4 and Zarr, imported with an instrument file, calibrated,
//! reconstructed and evaluated with `--gauge-heights`; and the errors of bad input.
//!
//! Needs python3 with numpy, zarr and netCDF4; skipped without them unless
//! `MCAM_REQUIRE_PYTHON` is set, as `.ci/run` does.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{mcam, mcam_json as ok_json};
use host::store::reader::RunReader;

/// The script's recording in a temporary directory, or `None` (skipped) without Python.
fn recording() -> Option<(tempfile::TempDir, PathBuf)> {
    if !common::python_has("numpy, zarr, netCDF4") {
        return None;
    }
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/make_recording.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "make_recording.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some((dir, rec))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `mcam ARGS` fails with one line on stderr that contains every one of `says`.
fn fails(args: &[&str], says: &[&str]) {
    let out = mcam(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "mcam {args:?} succeeded");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    for w in says {
        assert!(err.contains(w), "mcam {args:?}: {err:?} lacks {w:?}");
    }
}

fn all_frames(store: &Path) -> Vec<u8> {
    let r = RunReader::open(store).unwrap();
    let mut out = Vec::new();
    for f in 0..r.frames {
        for gy in 0..r.grid.0 {
            for gx in 0..r.grid.1 {
                out.extend(r.frame(f, gy, gx).unwrap());
            }
        }
    }
    out
}

#[test]
fn an_independent_recording_imports_calibrates_reconstructs_and_evaluates() {
    let Some((dir, rec)) = recording() else {
        return;
    };
    let r = |name: &str| rec.join(name);
    let o = |name: &str| dir.path().join(name);
    let ins = r("instrument.toml");
    // netCDF-4 target; the gauge run from Zarr v3 (odd chunks) and from netCDF agree byte for
    // byte, and so do the target's netCDF and bare Zarr v2 array.
    let v = ok_json(&[
        "import",
        s(&r("target.nc")),
        "--instrument",
        s(&ins),
        "--out",
        s(&o("t.zarr")),
        "--json",
    ]);
    assert_eq!(v["format"], "netcdf4");
    assert_eq!(v["shape"], serde_json::json!([1, 2, 3, 384, 512]));
    let v = ok_json(&[
        "import",
        s(&r("blocks.zarr")),
        "--instrument",
        s(&ins),
        "--out",
        s(&o("b.zarr")),
        "--json",
    ]);
    assert_eq!(v["format"], "zarr");
    ok_json(&[
        "import",
        s(&r("blocks.nc")),
        "--instrument",
        s(&ins),
        "--out",
        s(&o("bn.zarr")),
        "--frames",
        "0..2",
        "--json",
    ]);
    ok_json(&[
        "import",
        s(&r("target_v2.zarr")),
        "--instrument",
        s(&ins),
        "--out",
        s(&o("tv2.zarr")),
        "--json",
    ]);
    let v = ok_json(&[
        "import",
        s(&r("target_classic.nc")),
        "--instrument",
        s(&ins),
        "--out",
        s(&o("tc.zarr")),
        "--json",
    ]);
    assert_eq!(v["format"], "netcdf-classic");
    assert_eq!(all_frames(&o("b.zarr")), all_frames(&o("bn.zarr")));
    assert_eq!(all_frames(&o("t.zarr")), all_frames(&o("tv2.zarr")));
    assert_eq!(all_frames(&o("t.zarr")), all_frames(&o("tc.zarr")));
    let run = RunReader::open(&o("b.zarr")).unwrap();
    assert_eq!(run.frames, 2);
    assert!(run.complete(1).unwrap().iter().all(|c| *c));
    assert_eq!(run.bayer, recon::image::BayerPattern::Gbrg);
    let said = &run.attributes.import.as_ref().unwrap().timestamps;
    assert!(said.starts_with("absent"), "{said}");
    assert_eq!(run.instrument().unwrap().frame, (512, 384));

    // Calibration registers the views nearly as the script's true poses do (measured: 11.5 px
    // for the nominal grid, 0.33 px calibrated; the rest is mostly the near-degenerate trade
    // of a common axial offset against radial distortion, which a flat target barely tells
    // apart).
    let cal = ok_json(&[
        "calibrate",
        s(&o("t.zarr")),
        "--out",
        s(&o("c.json")),
        "--json",
    ]);
    let cal: recon::calibration::Calibration = serde_json::from_value(cal).unwrap();
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r("truth.json")).unwrap()).unwrap();
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    let ins = RunReader::open(&o("t.zarr")).unwrap().instrument().unwrap();
    let camera = |p: &serde_json::Value, params: recon::CameraParams| {
        recon::Camera::new(ins, f(p, "row") as usize, f(p, "col") as usize, params)
    };
    let poses = truth["poses"].as_array().unwrap();
    let true_cams: Vec<recon::Camera> = poses
        .iter()
        .map(|p| {
            camera(
                p,
                recon::CameraParams {
                    dx: f(p, "dx"),
                    dy: f(p, "dy"),
                    dz: f(p, "dz"),
                    roll: f(p, "roll"),
                    ..Default::default()
                },
            )
        })
        .collect();
    let nominal: Vec<recon::Camera> = poses
        .iter()
        .map(|p| camera(p, Default::default()))
        .collect();
    let before = recon::evaluate::registration_rms(&nominal, &true_cams);
    let after = recon::evaluate::registration_rms(&cal.cameras(), &true_cams);
    assert!(
        before > 5.0 && after < 0.5,
        "registration {before} px -> {after} px"
    );

    // Direct heights, then the blocks found without ground truth.
    ok_json(&[
        "reconstruct",
        s(&o("b.zarr")),
        "--calibration",
        s(&o("c.json")),
        "--out",
        s(&o("r.zarr")),
        "--method",
        "direct",
        "--json",
    ]);
    let e = ok_json(&[
        "evaluate",
        s(&o("r.zarr")),
        "--gauge-heights",
        "1.4,1.0,1.2,1.1",
        "--png",
        s(&o("png")),
        "--json",
    ]);
    eprintln!("{e}");
    let rows = e["gauge_blocks"].as_array().unwrap();
    let nominal: Vec<f64> = rows.iter().map(|b| f(b, "nominal_mm")).collect();
    assert_eq!(nominal, vec![0.0, 1.0, 1.1, 1.2, 1.4]);
    // Each block's interior (4 mm blocks eroded by 1 mm: about 52 x 52 px at 38.4 um).
    for b in &rows[1..] {
        let px = b["pixels"].as_u64().unwrap();
        assert!((1800..3200).contains(&px), "{b}");
    }
    // Measured 12.2 / 41.0 um (19.8 / 77.1 before the tolerances, the refined matcher and the
    // holes-filled footprints); with the nominal geometry instead of the calibration no block
    // is found at all, and a wrong Bayer pattern fails the colour check below.
    assert!(f(&e, "mean_accuracy_um") < 45.0, "{e}");
    assert!(f(&e, "mean_precision_um") < 120.0, "{e}");
    let png = o("png").join("segmentation-0000.png");
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let info = decoder.read_info().unwrap().info().clone();
    assert!(info.width > 1000 && info.height > 600, "{info:?}");

    // The script's sample is warm (R > G > B): the GBRG pattern was honoured.
    let recon = host::reconstruction::store::ReconStore::open(&o("r.zarr")).unwrap();
    let composite = recon.composite(0).unwrap();
    let mut sum = [0f64; 3];
    for px in composite.chunks_exact(3) {
        for c in 0..3 {
            sum[c] += f64::from(px[c]);
        }
    }
    assert!(sum[0] > 1.15 * sum[1] && sum[1] > 1.15 * sum[2], "{sum:?}");
}

#[test]
fn bad_recordings_and_instrument_files_get_one_line_errors() {
    let Some((dir, rec)) = recording() else {
        return;
    };
    let r = |name: &str| rec.join(name);
    let o = |name: &str| dir.path().join(name);
    let ins = r("instrument.toml");
    let text = std::fs::read_to_string(&ins).unwrap();
    let write = |name: &str, from: &str, to: &str| {
        let p = o(name);
        assert!(text.contains(from), "{from}");
        std::fs::write(&p, text.replace(from, to)).unwrap();
        p
    };
    let out = o("x.zarr");
    let import = |src: &Path, ins: &Path, extra: &[&str], says: &[&str]| {
        let mut args = vec!["import", s(src), "--instrument", s(ins), "--out", s(&out)];
        args.extend_from_slice(extra);
        fails(&args, says);
        assert!(!out.exists(), "a failed import left {out:?} behind");
    };
    let nc = r("target.nc");
    import(
        &nc,
        &write("cols.toml", "cols = 3", "cols = 2"),
        &[],
        &["grid is 2 x 3", "2 x 2"],
    );
    import(
        &nc,
        &write("bin.toml", "binning = 4", "binning = 2"),
        &[],
        &["the recording's binning is 4", "the instrument file's 2"],
    );
    // A file that does not say its binning is checked by its frames' size.
    import(
        &r("target_classic.nc"),
        &write("bin2.toml", "binning = 4", "binning = 2"),
        &[],
        &["frames are 512 x 384", "1024 x 768"],
    );
    import(
        &nc,
        &ins,
        &["--variable", "nope"],
        &["no variable \"nope\"", "mcam_data"],
    );
    import(&nc, &ins, &["--variable", "as_float"], &["not uint8"]);
    import(&nc, &ins, &["--variable", "four_d"], &["not 5-D"]);
    import(
        &nc,
        &ins,
        &["--frames", "1..3"],
        &["frames 1..3", "1 frame"],
    );
    import(
        &nc,
        &ins,
        &["--frames", "2..1"],
        &["--frames 2..1 is empty"],
    );
    import(&nc, &ins, &["--frames", "x..2"], &["`x`"]);
    import(&o("missing.nc"), &ins, &[], &["missing.nc", "xarray"]);
    // The recording's own attributes (bayer_pattern, binning, crop) win over a contradicting
    // instrument file, and both values are named.
    import(
        &nc,
        &write("rggb.toml", "bayer = \"GBRG\"", "bayer = \"RGGB\""),
        &[],
        &["bayer_pattern is GBRG", "RGGB"],
    );
    import(
        &nc,
        &write("crop.toml", "x = 1080,", "x = 1082,"),
        &[],
        &[
            "the recording's crop is [1080, 792, 2048, 1536]",
            "x = 1082",
        ],
    );
    import(&nc, &o("missing.toml"), &[], &["missing.toml"]);
    import(
        &nc,
        &write("bayer.toml", "GBRG", "GBGR"),
        &[],
        &["sensor.bayer"],
    );
    // A truncated file: the header survives, the pixels do not.
    let bytes = std::fs::read(&nc).unwrap();
    let cut = o("cut.nc");
    std::fs::write(&cut, &bytes[..bytes.len() / 20]).unwrap();
    import(&cut, &ins, &[], &["cut.nc", "frame 0"]);
    // Cut in its second frame: the first is kept, and the error says where.
    let bytes = std::fs::read(r("blocks.nc")).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() * 4 / 5]).unwrap();
    fails(
        &["import", s(&cut), "--instrument", s(&ins), "--out", s(&out)],
        &["frame 1", "the 1 frame(s) before it are in"],
    );
    let partial = RunReader::open(&out).unwrap();
    assert_eq!(partial.frames, 1);
    let said = partial.attributes.import.as_ref().unwrap();
    assert!(!said.complete, "{said:?}");
    assert_eq!(said.frames, [0, 1], "{said:?}");
    assert!(
        said.error.as_deref().unwrap().contains("frame 1"),
        "{said:?}"
    );
    std::fs::remove_dir_all(&out).unwrap();
    // Errors found while copying leave no empty store behind either.
    import(&cut, &ins, &["--frames", "1..2"], &["frame 1"]);
    // An output that holds something is never overwritten.
    std::fs::create_dir_all(o("full.zarr")).unwrap();
    std::fs::write(o("full.zarr").join("keep"), b"x").unwrap();
    fails(
        &[
            "import",
            s(&nc),
            "--instrument",
            s(&ins),
            "--out",
            s(&o("full.zarr")),
        ],
        &["already exists (use --force to replace it)"],
    );
    assert!(o("full.zarr").join("keep").exists());
    // Evaluation without truth: heights that are not numbers, a store that is not there.
    let out = mcam(&["evaluate", s(&o("none.zarr")), "--gauge-heights", "1,x"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--gauge-heights"));
    fails(
        &["evaluate", s(&o("none.zarr")), "--gauge-heights", "1,1.2"],
        &["none.zarr"],
    );
}
