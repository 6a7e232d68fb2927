//! `RECON.zarr` as other tools read it: the default OME-Zarr layout opened by napari's reader
//! (`ome-zarr`) and by xarray (`tests/python/read_recon.py`), against the same reconstruction
//! in the plain layout; what the compression saves; no `_zarrs` attributes anywhere.

use std::path::Path;
use std::process::Command;

use host::reconstruction::store::ReconStore;

use crate::common::{self, mcam_json as ok_json};
use crate::reconstruct::Shared;

/// Bytes under `dir`.
fn size_on_disk(dir: &Path) -> u64 {
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let m = e.metadata().unwrap();
        n += if m.is_dir() {
            size_on_disk(&e.path())
        } else {
            m.len()
        };
    }
    n
}

/// Every `zarr.json` under `dir`.
fn metadata_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            metadata_files(&p, out);
        } else if p.file_name().is_some_and(|n| n == "zarr.json") {
            out.push(p);
        }
    }
}

fn reconstruct(out: &Path, format: &str, extra: &[&str]) -> serde_json::Value {
    let shared = Shared::get();
    let (run, cal) = (shared.path("run.zarr"), shared.calibration());
    let mut args = vec![
        "reconstruct",
        &run,
        "--calibration",
        &cal,
        "--method",
        "direct",
        "--format",
        format,
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    ok_json(&args)
}

#[test]
fn the_ome_layout_opens_in_napari_and_xarray_and_holds_what_the_plain_one_does() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("formats-ome");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (ome, plain) = (dir.join("ome.zarr"), dir.join("plain.zarr"));
    let png = dir.join("png");
    let png_s = png.to_str().unwrap();
    let r = reconstruct(
        &ome,
        "ome",
        &["--png", png_s, "--cmap", "viridis", "--clim", "-0.5,1.5"],
    );
    assert_eq!(r["previews"].as_array().unwrap().len(), 4, "{r}");
    assert!(png.join("height-0001.png").is_file());
    reconstruct(&plain, "plain", &[]);
    for (clim, why) in [("2,1", "LO must be below HI"), ("1", "is not LO,HI")] {
        let bad = common::mcam(&[
            "reconstruct",
            "x.zarr",
            "--calibration",
            "c.json",
            "--out",
            "y.zarr",
            "--png",
            png_s,
            "--clim",
            clim,
        ]);
        assert_eq!(bad.status.code(), Some(1));
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(err.contains(why), "{err}");
    }
    assert_eq!(common::recon_attrs(&ome)["format"], "mcam-recon/2");
    assert_eq!(common::recon_attrs(&plain)["format"], "mcam-recon/1");

    // The same heights, bit for bit, and the composite within its 8-bit rounding (values over
    // 1, highlights brighter than the flat field, saturate at 255).
    let (a, b) = (
        ReconStore::open(&ome).unwrap(),
        ReconStore::open(&plain).unwrap(),
    );
    assert_eq!(a.frames, b.frames);
    assert_eq!(a.views, b.views);
    let canvas = a.canvas;
    let mut pixels = Vec::new();
    let mut composite = Vec::new();
    for f in 0..a.frames {
        let (ha, hb) = (a.height(f).unwrap(), b.height(f).unwrap());
        for (x, y) in ha.data.iter().zip(&hb.data) {
            assert!(x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()));
        }
        let (ca, cb) = (a.composite(f).unwrap(), b.composite(f).unwrap());
        for (x, y) in ca.iter().zip(&cb) {
            assert!(
                (x - y.clamp(0.0, 1.0)).abs() <= 0.5 / 255.0 + 1e-6,
                "{x} {y}"
            );
        }
        // A few pixels for the Python side: seen, unseen, corners.
        let w = canvas.width;
        let seen = ha.data.iter().position(|v| v.is_finite()).unwrap();
        let unseen = a.views.iter().position(|&v| v == 0).unwrap();
        for k in [seen, unseen, 0, ha.data.len() - 1, ha.data.len() / 2] {
            let v = ha.data[k];
            pixels.push(serde_json::json!([
                f,
                k / w,
                k % w,
                v.is_finite().then_some(v)
            ]));
            for c in 0..3 {
                let plain = cb[k * 3 + c];
                let byte = (plain.clamp(0.0, 1.0) * 255.0).round() as u8;
                composite.push(serde_json::json!([f, c, k / w, k % w, byte]));
            }
        }
    }

    // The frames' times, from the run's own timestamps.
    let run =
        host::store::reader::RunReader::open(Path::new(&Shared::get().path("run.zarr"))).unwrap();
    let t0 = run.start_s(0).unwrap().unwrap();
    let times: Vec<f64> = (0..run.frames)
        .map(|f| run.start_s(f).unwrap().unwrap() - t0)
        .collect();
    assert!(times.len() == 2 && times[1] > 0.0, "{times:?}");

    // Pyramid levels: halved while the longer side is over 1024 pixels.
    let mut levels = 1;
    let (mut w, mut h) = (canvas.width, canvas.height);
    while w.max(h) > 1024 {
        (w, h) = (w.div_ceil(2), h.div_ceil(2));
        levels += 1;
    }

    // Compression: the same frames in less room.
    let (ome_bytes, plain_bytes) = (size_on_disk(&ome), size_on_disk(&plain));
    eprintln!("ome {ome_bytes} bytes, plain {plain_bytes} bytes");
    assert!(
        ome_bytes * 10 < plain_bytes * 6,
        "ome {ome_bytes}, plain {plain_bytes}"
    );

    // No library attribute in any node's metadata, of either store or of the run.
    let mut files = Vec::new();
    for d in [&ome, &plain, Path::new(&Shared::get().path("run.zarr"))] {
        metadata_files(d, &mut files);
    }
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        assert!(!text.contains("_zarrs"), "{}", f.display());
    }

    if !common::python_has("numpy, zarr, xarray, ome_zarr") {
        return;
    }
    let expect = serde_json::json!({
        "canvas": {"x0": canvas.x0, "y0": canvas.y0, "pixel_mm": canvas.pixel_mm,
                   "width": canvas.width, "height": canvas.height},
        "frames": a.frames,
        "levels": levels,
        "times": times,
        "pixels": pixels,
        "composite": composite,
    });
    let expect_path = dir.join("expect.json");
    std::fs::write(&expect_path, serde_json::to_string(&expect).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_recon.py");
    let check = || {
        Command::new("python3")
            .arg(&script)
            .arg(&ome)
            .arg(&expect_path)
            .output()
            .unwrap()
    };
    let out = check();
    assert!(
        out.status.success(),
        "read_recon.py: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );

    // The check can fail: times the store does not hold are refused.
    let mut wrong = expect.clone();
    wrong["times"][1] = serde_json::json!(times[1] + 1.0);
    std::fs::write(&expect_path, serde_json::to_string(&wrong).unwrap()).unwrap();
    let out = check();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("t ["));
}

#[test]
fn export_writes_the_reference_layout_that_xarray_reads_back() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("formats-export");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let run = Shared::get().path("run.zarr");
    let nc = dir.join("run.nc");
    let nc_s = nc.to_str().unwrap();
    let v = ok_json(&["export", &run, "--netcdf", nc_s, "--json"]);
    assert_eq!(v["frames"], 2, "{v}");
    assert_eq!(v["out"], nc_s);
    assert!(nc.is_file());
    assert!(!dir.join("run.nc.partial").exists());
    // An existing file is kept unless --force; a store that is not one is named.
    let again = common::mcam(&["export", &run, "--netcdf", nc_s]);
    assert_eq!(again.status.code(), Some(1));
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(err.contains("exists (give --force"), "{err}");
    let forced = ok_json(&["export", &run, "--netcdf", nc_s, "--json", "--force"]);
    assert_eq!(forced["bytes"], v["bytes"]);
    let missing = dir.join("nothing.zarr");
    let bad = common::mcam(&[
        "export",
        missing.to_str().unwrap(),
        "--netcdf",
        nc_s,
        "--force",
    ]);
    assert_eq!(bad.status.code(), Some(1));
    assert_eq!(
        String::from_utf8_lossy(&bad.stderr)
            .trim_end()
            .lines()
            .count(),
        1
    );
    assert!(
        nc.is_file(),
        "a failed export keeps the file it would have replaced"
    );

    if !common::python_has("numpy, zarr, xarray, netCDF4, dask") {
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_export.py");
    let check = |file: &Path| {
        Command::new("python3")
            .arg(&script)
            .arg(file)
            .arg(&run)
            .output()
            .unwrap()
    };
    let out = check(&nc);
    assert!(
        out.status.success(),
        "read_export.py: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // The check can fail: a byte changed in the last frame's data is found.
    let mut bytes = std::fs::read(&nc).unwrap();
    let n = bytes.len();
    bytes[n - 20_000] ^= 0x55;
    let damaged = dir.join("damaged.nc");
    std::fs::write(&damaged, bytes).unwrap();
    let out = check(&damaged);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("differs"));
}
