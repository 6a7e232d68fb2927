//! `mcam export`: an acquisition store as a netCDF file in the layout of the MCAM files the
//! paper's reference code reads (`xr.open_dataset(f, chunks={'frame_number': 1})["mcam_data"]`).
//!
//! The file holds `mcam_data` (frame_number, image_y, image_x, y, x): the raw Bayer bytes,
//! stored as netCDF classic's signed byte with `_Unsigned = "true"`, which xarray and netCDF4
//! read back as uint8; per snapshot and camera `complete` (0/1) and `timestamp_s` (the frame
//! start on the instrument's clock, seconds; NaN where none); and the store's `mcam`
//! attributes flattened into global attributes named by their dotted paths (`plan.mode`),
//! numbers as doubles, lists and empty values as JSON text.
//!
//! It is written with the pure-Rust `netcdf3` crate in the 64-bit offset format (CDF-2: a
//! record, one snapshot of every camera, may be up to 4 GiB; a full-resolution 54-camera
//! snapshot is 690 MB), a snapshot at a time, so a store larger than memory exports. The file
//! appears under its name only when it is whole: it is written beside it and renamed at the
//! end, and removed if anything fails.

use std::path::{Path, PathBuf};

use netcdf3::{DataSet, FileWriter, Version};
use serde::Serialize;
use serde_json::Value;

use crate::store::StoreError;
use crate::store::reader::RunReader;

/// The variable name of the frames (the reference code's).
pub const VARIABLE: &str = "mcam_data";

/// The largest record netCDF's 64-bit offset format holds, bytes.
const MAX_RECORD: usize = (1 << 32) - 4;

/// What an export wrote.
#[derive(Debug, Clone, Serialize)]
pub struct ExportReport {
    /// The file written.
    pub out: PathBuf,
    /// Snapshots written.
    pub frames: u64,
    /// Camera grid (rows, columns).
    pub grid: (usize, usize),
    /// Frame size (width, height).
    pub size: (usize, usize),
    /// Global attributes written.
    pub attributes: usize,
    /// Bytes of the file.
    pub bytes: u64,
}

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The store could not be read.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The output exists (and `--force` was not given).
    #[error("{} exists (give --force to replace it)", .0.display())]
    Exists(PathBuf),
    /// A snapshot is larger than a netCDF record can be.
    #[error(
        "a snapshot is {0} bytes, over the 4 GiB a netCDF (64-bit offset) record holds: export \
         a binned readout"
    )]
    TooLarge(usize),
    /// The netCDF file could not be defined or written.
    #[error("{}: {message}", path.display())]
    NetCdf {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

fn nc_err(path: &Path, e: impl std::fmt::Debug) -> ExportError {
    ExportError::NetCdf {
        path: path.to_path_buf(),
        message: format!("{e:?}"),
    }
}

/// A netCDF name for the dotted path `name`: characters netCDF does not allow become `_`.
fn nc_name(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "_.@+-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if !s.starts_with(|c: char| c.is_ascii_alphanumeric() || c == '_') {
        s.insert(0, '_');
    }
    s.truncate(netcdf3::NC_MAX_NAME_SIZE);
    s
}

/// A global attribute's value.
#[derive(Debug, Clone, PartialEq)]
enum Attr {
    Number(f64),
    Text(String),
}

/// `value` flattened under `prefix`: objects by dotted paths, numbers as numbers, booleans as
/// 0/1, strings as text, anything else (lists, null) as its JSON.
fn flatten(prefix: &str, value: &Value, out: &mut Vec<(String, Attr)>) {
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match value {
        Value::Object(m) => {
            for (k, v) in m {
                flatten(&key(k), v, out);
            }
        }
        Value::Number(n) => out.push((prefix.into(), Attr::Number(n.as_f64().unwrap_or(f64::NAN)))),
        Value::Bool(b) => out.push((prefix.into(), Attr::Number(f64::from(u8::from(*b))))),
        Value::String(s) => out.push((prefix.into(), Attr::Text(s.clone()))),
        other => out.push((prefix.into(), Attr::Text(other.to_string()))),
    }
}

/// Export the acquisition at `run` to the netCDF file `out` (replacing it where `force`),
/// telling `progress` of every snapshot written (done, total).
pub fn netcdf(
    run: &Path,
    out: &Path,
    force: bool,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<ExportReport, ExportError> {
    if out.exists() && !force {
        return Err(ExportError::Exists(out.to_path_buf()));
    }
    let reader = RunReader::open(run)?;
    let (rows, cols) = reader.grid;
    let (w, h) = (reader.width, reader.height);
    let record = rows * cols * w * h;
    if record > MAX_RECORD {
        return Err(ExportError::TooLarge(record));
    }
    let mut attrs = Vec::new();
    let mcam = serde_json::to_value(&reader.attributes).unwrap_or(Value::Null);
    flatten("", &mcam, &mut attrs);
    attrs.push(("source".into(), Attr::Text(run.display().to_string())));

    let mut ds = DataSet::new();
    let e = |e| nc_err(out, e);
    ds.set_unlimited_dim("frame_number", reader.frames as usize)
        .map_err(e)?;
    for (name, n) in [("image_y", rows), ("image_x", cols), ("y", h), ("x", w)] {
        ds.add_fixed_dim(name, n).map_err(e)?;
    }
    ds.add_var_i8(VARIABLE, &["frame_number", "image_y", "image_x", "y", "x"])
        .map_err(e)?;
    ds.add_var_attr_string(VARIABLE, "_Unsigned", "true")
        .map_err(e)?;
    ds.add_var_attr_string(VARIABLE, "long_name", "raw Bayer frames, 8 bits")
        .map_err(e)?;
    ds.add_var_attr_string(VARIABLE, "bayer_pattern", format!("{:?}", reader.bayer))
        .map_err(e)?;
    let per_camera = ["frame_number", "image_y", "image_x"];
    ds.add_var_i8("complete", &per_camera).map_err(e)?;
    ds.add_var_attr_string("complete", "long_name", "camera frame arrived whole (1)")
        .map_err(e)?;
    ds.add_var_f64("timestamp_s", &per_camera).map_err(e)?;
    ds.add_var_attr_string("timestamp_s", "units", "s")
        .map_err(e)?;
    ds.add_var_attr_string(
        "timestamp_s",
        "long_name",
        "frame start on the instrument's clock (NaN: none)",
    )
    .map_err(e)?;
    let mut seen = std::collections::BTreeSet::new();
    for (name, value) in &attrs {
        let name = nc_name(name);
        if !seen.insert(name.clone()) {
            continue;
        }
        match value {
            Attr::Number(v) => ds.add_global_attr_f64(&name, vec![*v]),
            Attr::Text(s) => ds.add_global_attr_string(&name, s),
        }
        .map_err(e)?;
    }

    let partial = out.with_extension("nc.partial");
    let result = write(&reader, &ds, &partial, progress);
    if let Err(err) = result {
        let _ = std::fs::remove_file(&partial);
        return Err(err);
    }
    std::fs::rename(&partial, out).map_err(|e| nc_err(out, e))?;
    let bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    Ok(ExportReport {
        out: out.to_path_buf(),
        frames: reader.frames,
        grid: reader.grid,
        size: (w, h),
        attributes: seen.len(),
        bytes,
    })
}

/// Write the snapshots of `reader` into a new file `path` defined by `ds`.
fn write(
    reader: &RunReader,
    ds: &DataSet,
    path: &Path,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<(), ExportError> {
    // Buffered: the crate writes a value at a time (a system call per byte unbuffered).
    let out = std::fs::File::create(path).map_err(|x| nc_err(path, x))?;
    let buffered = std::io::BufWriter::with_capacity(8 << 20, out);
    let mut file = FileWriter::open_seek_write(&path.display().to_string(), Box::new(buffered))
        .map_err(|x| nc_err(path, x))?;
    file.set_def(ds, Version::Offset64Bit, 0)
        .map_err(|x| nc_err(path, x))?;
    let (rows, cols) = reader.grid;
    let hz = reader.attributes.timestamp_hz;
    let mut record: Vec<i8> = Vec::with_capacity(rows * cols * reader.width * reader.height);
    for f in 0..reader.frames {
        record.clear();
        for gy in 0..rows {
            for gx in 0..cols {
                record.extend(reader.frame(f, gy, gx)?.into_iter().map(|b| b as i8));
            }
        }
        file.write_record_i8(VARIABLE, f as usize, &record)
            .map_err(|x| nc_err(path, x))?;
        let complete: Vec<i8> = reader.complete(f)?.into_iter().map(i8::from).collect();
        file.write_record_i8("complete", f as usize, &complete)
            .map_err(|x| nc_err(path, x))?;
        let starts: Vec<f64> = reader
            .start_cycles(f)?
            .into_iter()
            .map(|c| {
                if c > 0 && hz > 0.0 {
                    c as f64 / hz
                } else {
                    f64::NAN
                }
            })
            .collect();
        file.write_record_f64("timestamp_s", f as usize, &starts)
            .map_err(|x| nc_err(path, x))?;
        progress(f + 1, reader.frames);
    }
    // Closing drops the buffer, whose last flush cannot report an error: the file's length
    // and a sync say whether everything reached the disk.
    file.close().map_err(|x| nc_err(path, x))?;
    let written = std::fs::File::open(path).map_err(|x| nc_err(path, x))?;
    written.sync_all().map_err(|x| nc_err(path, x))?;
    let len = written.metadata().map_err(|x| nc_err(path, x))?.len();
    let frames_bytes = reader.frames * (rows * cols * reader.width * reader.height) as u64;
    if len < frames_bytes {
        return Err(ExportError::NetCdf {
            path: path.to_path_buf(),
            message: format!("only {len} bytes reached the disk of at least {frames_bytes}"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attributes_flatten_by_dotted_paths() {
        let v = serde_json::json!({"plan": {"mode": "60fps", "fps": 60, "crop": [1, 2]},
                                   "finished": true, "note": null});
        let mut out = Vec::new();
        flatten("", &v, &mut out);
        out.sort_by(|a, b| a.0.cmp(&b.0));
        assert_eq!(
            out,
            vec![
                ("finished".to_string(), Attr::Number(1.0)),
                ("note".to_string(), Attr::Text("null".into())),
                ("plan.crop".to_string(), Attr::Text("[1,2]".into())),
                ("plan.fps".to_string(), Attr::Number(60.0)),
                ("plan.mode".to_string(), Attr::Text("60fps".into())),
            ]
        );
        assert_eq!(nc_name("a b/c"), "a_b_c");
        assert_eq!(nc_name(".x"), "_.x");
    }
}
