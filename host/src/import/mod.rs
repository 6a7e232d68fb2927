//! `mcam import`: recordings made by other software, turned into acquisition stores that
//! calibration and reconstruction read exactly like those `mcam acquire` writes.
//!
//! Sources hold raw Bayer `uint8` frames shaped `(frame, image_y, image_x, y, x)`, the layout of
//! the MCAM netCDF files the paper's reference code reads (variable `mcam_data`):
//! - a netCDF-4 (HDF5) or classic netCDF file, read by the pure-Rust `netcdf-reader` (no C
//!   library to install);
//! - a Zarr v2 or v3 array, any chunking and the usual codecs (gzip, zstd, blosc): either the
//!   array itself or a group holding it under the variable's name (what `xarray`'s `to_zarr`
//!   writes).
//!
//! The geometry comes from an instrument description (see [`crate::import::instrument_file`]); the
//! frames' grid and size must match it. Every camera is marked complete; the recording has no
//! sensor timestamps, and the store's attributes say so. Frames are copied one snapshot at a
//! time, so a recording larger than memory imports.

pub mod instrument_file;

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::{Map, Value, json};
use zarrs::array::data_type::UInt8DataType;
use zarrs::array::{Array, ArraySubset};
use zarrs::filesystem::FilesystemStore;

use crate::import::instrument_file::InstrumentDescription;
use crate::schema::acquisition::{Attributes, Geometry, ImportRecord};
use crate::store::{StoreConfig, ZarrSink};

/// The variable name the reference code's files use.
pub const DEFAULT_VARIABLE: &str = "mcam_data";

/// Why an import failed.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The source is unreadable or not what an MCAM recording is.
    #[error("{path}: {message}")]
    Source {
        /// The source.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The source does not match the instrument description.
    #[error("{path} does not match the instrument file: {message}")]
    Mismatch {
        /// The source.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// The store could not be created.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// The store could not be finished.
    #[error(transparent)]
    Sink(#[from] crate::acquire::SinkError),
}

/// What to import.
#[derive(Debug, Clone)]
pub struct ImportConfig {
    /// The recording: a netCDF file or a Zarr directory.
    pub source: PathBuf,
    /// The variable holding the frames.
    pub variable: String,
    /// The frames to take (default: all).
    pub frames: Option<Range<u64>>,
    /// The instrument that recorded it.
    pub instrument: InstrumentDescription,
    /// The store to write (must not exist, or be empty).
    pub out: PathBuf,
    /// Whether an existing store at `out` is replaced.
    pub overwrite: crate::store::output::Overwrite,
}

/// What an import did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ImportReport {
    /// The source.
    pub source: PathBuf,
    /// Its format (`netcdf4`, `netcdf-classic`, `zarr`).
    pub format: String,
    /// Its shape, `(frame, image_y, image_x, y, x)`.
    pub shape: Vec<u64>,
    /// Source frames copied.
    pub frames: Range<u64>,
    /// The store written.
    pub out: PathBuf,
    /// Bytes of pixels copied.
    pub bytes: u64,
}

/// A readable recording.
enum Source {
    /// The file, the variable, and whether it is classic netCDF's signed byte (`_Unsigned`).
    NetCdf(Box<netcdf_reader::NcFile>, String, bool),
    Zarr(Box<Array<FilesystemStore>>),
}

/// Largest snapshot (every camera's frame) imported, bytes.
const MAX_SNAPSHOT_BYTES: u64 = 1 << 34;

impl Source {
    /// Open the recording: the source, its array's shape, its format's name, and the
    /// attributes the array (and, in netCDF, the file) carries.
    fn open(path: &Path, variable: &str) -> Result<Opened, ImportError> {
        let err = |m: String| ImportError::Source {
            path: path.to_path_buf(),
            message: m,
        };
        if path.is_dir() {
            let store = Arc::new(FilesystemStore::new(path).map_err(|e| err(e.to_string()))?);
            let is_array = path.join(".zarray").is_file()
                || std::fs::read_to_string(path.join("zarr.json"))
                    .ok()
                    .and_then(|t| serde_json::from_str::<Value>(&t).ok())
                    .is_some_and(|v| v.get("node_type") == Some(&json!("array")));
            let is_group = path.join(".zgroup").is_file() || path.join("zarr.json").is_file();
            if !is_array && !is_group {
                return Err(err(
                    "a directory, but not a Zarr array or group (no zarr.json, .zarray or .zgroup)"
                        .into(),
                ));
            }
            let node = if is_array {
                "/".to_string()
            } else {
                format!("/{variable}")
            };
            let array = Array::open(store, &node).map_err(|e| {
                err(if is_array {
                    format!("not a readable Zarr array: {e}")
                } else {
                    format!(
                        "no readable Zarr array {variable:?} in it ({e}); name it with --variable"
                    )
                })
            })?;
            if !array.data_type().is::<UInt8DataType>() {
                return Err(err(format!(
                    "{node} holds {:?}, not uint8 raw Bayer pixels",
                    array.data_type()
                )));
            }
            let shape = array.shape().to_vec();
            let attrs = array.attributes().clone();
            return Ok((Self::Zarr(Box::new(array)), shape, "zarr".into(), attrs));
        }
        let file = netcdf_reader::NcFile::open(path).map_err(|e| {
            err(format!(
                "not a readable netCDF file or Zarr directory ({e}); a file other software \
                 cannot read either can be converted with xarray: \
                 python -c \"import xarray; xarray.open_dataset('IN.nc').to_zarr('OUT.zarr')\""
            ))
        })?;
        let format = match file.format() {
            netcdf_reader::NcFormat::Nc4 | netcdf_reader::NcFormat::Nc4Classic => "netcdf4",
            _ => "netcdf-classic",
        };
        let var = file.variable(variable).map_err(|_| {
            let names: Vec<String> = file
                .variables()
                .map(|vs| vs.iter().map(|v| v.name().to_string()).collect())
                .unwrap_or_default();
            err(format!(
                "no variable {variable:?} (it has {}); name it with --variable",
                if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                }
            ))
        })?;
        // Classic netCDF has no unsigned byte: uint8 is NC_BYTE with `_Unsigned = "true"`.
        let signed_storage = *var.dtype() == netcdf_reader::NcType::Byte
            && var.attributes().iter().any(|a| {
                a.name == "_Unsigned"
                    && a.value
                        .as_string()
                        .is_some_and(|v| v.trim().eq_ignore_ascii_case("true"))
            });
        if *var.dtype() != netcdf_reader::NcType::UByte && !signed_storage {
            return Err(err(format!(
                "variable {variable:?} holds {:?}, not uint8 raw Bayer pixels",
                var.dtype()
            )));
        }
        let shape = var.shape();
        // The variable's own attributes, then the file's where the variable says nothing.
        let mut attrs = Map::new();
        let globals = file
            .global_attributes()
            .map(<[_]>::to_vec)
            .unwrap_or_default();
        for a in var.attributes().iter().chain(&globals) {
            let value = match a.value.as_string() {
                Some(s) => json!(s),
                None => match a.value.as_f64_vec() {
                    Some(v) if v.len() == 1 => json!(v[0]),
                    Some(v) => json!(v),
                    None => continue,
                },
            };
            attrs.entry(a.name.clone()).or_insert(value);
        }
        Ok((
            Self::NetCdf(Box::new(file), variable.to_string(), signed_storage),
            shape,
            format.into(),
            attrs,
        ))
    }

    /// Every camera's frame of snapshot `f`, row-major: `grid.0 * grid.1` frames of `h * w`
    /// bytes, one contiguous block.
    fn snapshot(&self, f: u64, shape: &[u64]) -> Result<Vec<u8>, String> {
        match self {
            Self::Zarr(a) => {
                let ranges: Vec<Range<u64>> = std::iter::once(f..f + 1)
                    .chain(shape[1..].iter().map(|&n| 0..n))
                    .collect();
                a.retrieve_array_subset::<Vec<u8>>(&ArraySubset::new_with_ranges(&ranges))
                    .map_err(|e| e.to_string())
            }
            Self::NetCdf(file, name, signed_storage) => {
                use netcdf_reader::{NcSliceInfo, NcSliceInfoElem};
                let mut sel = NcSliceInfo::all(shape.len());
                sel.selections[0] = NcSliceInfoElem::Slice {
                    start: f,
                    end: f + 1,
                    step: 1,
                };
                // Classic files store uint8 as NC_BYTE (i8); the bytes are the same.
                if *signed_storage {
                    Ok(file
                        .read_variable_slice::<i8>(name, &sel)
                        .map_err(|e| e.to_string())?
                        .into_raw_vec_and_offset()
                        .0
                        .into_iter()
                        .map(|v| v as u8)
                        .collect())
                } else {
                    Ok(file
                        .read_variable_slice::<u8>(name, &sel)
                        .map_err(|e| e.to_string())?
                        .into_raw_vec_and_offset()
                        .0)
                }
            }
        }
    }
}

/// What [`Source::open`] gives.
type Opened = (Source, Vec<u64>, String, Map<String, Value>);

/// Where the recording describes itself (`bayer_pattern`, `binning`, `crop` as `[x, y, width,
/// height]` or `crop_origin` as `[x, y]`, on the array or the file), the instrument file must
/// agree: the recording's own word wins, and a contradiction names both values.
fn check_recorded(
    recorded: &Map<String, Value>,
    description: &crate::import::instrument_file::InstrumentDescription,
) -> Result<(), String> {
    let ins = &description.instrument;
    if let Some(b) = recorded.get("bayer_pattern") {
        let name = b.as_str().unwrap_or_default().trim().to_ascii_uppercase();
        match recon::image::BayerPattern::from_name(&name) {
            Some(p) if p == description.bayer => {}
            Some(_) => {
                return Err(format!(
                    "the recording's bayer_pattern is {name}, the instrument file's (moved by \
                     its crop origin) {}",
                    description.bayer.name()
                ));
            }
            None => {
                return Err(format!(
                    "the recording's bayer_pattern {b} is not a pattern"
                ));
            }
        }
    }
    if let Some(b) = recorded.get("binning")
        && b.as_f64() != Some(f64::from(ins.downsample))
    {
        return Err(format!(
            "the recording's binning is {}, the instrument file's {}",
            plain(b),
            ins.downsample
        ));
    }
    let numbers =
        |v: &Value| -> Option<Vec<f64>> { v.as_array()?.iter().map(Value::as_f64).collect() };
    let origin = recorded
        .get("crop")
        .or_else(|| recorded.get("crop_origin"))
        .map(|v| (v, numbers(v)));
    if let Some((v, n)) = origin {
        let (x, y) = ins.crop_origin;
        let expect = [f64::from(x), f64::from(y)];
        let size = [
            f64::from(ins.frame.0 * ins.downsample),
            f64::from(ins.frame.1 * ins.downsample),
        ];
        let agrees = match n.as_deref() {
            Some([a, b]) => [*a, *b] == expect,
            Some([a, b, w, h]) => [*a, *b] == expect && [*w, *h] == size,
            _ => {
                return Err(format!(
                    "the recording's crop {v} is not [x, y, width, height]"
                ));
            }
        };
        if !agrees {
            return Err(format!(
                "the recording's crop is {}, the instrument file's x = {x}, y = {y}, width = \
                 {}, height = {}",
                plain(v),
                size[0],
                size[1]
            ));
        }
    }
    Ok(())
}

/// An attribute as a person writes it: whole numbers without a fraction, lists in brackets.
fn plain(v: &Value) -> String {
    match v {
        Value::Number(n) => match n.as_f64() {
            Some(f) if f.fract() == 0.0 && f.abs() < 1e15 => format!("{f:.0}"),
            _ => n.to_string(),
        },
        Value::Array(a) => format!("[{}]", a.iter().map(plain).collect::<Vec<_>>().join(", ")),
        other => other.to_string(),
    }
}

/// Import the recording `config` names.
pub fn import(config: &ImportConfig) -> Result<ImportReport, ImportError> {
    import_observed(config, &mut |_, _| {})
}

/// [`import`], saying how far it is: `progress(done, total)` snapshots written.
pub fn import_observed(
    config: &ImportConfig,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<ImportReport, ImportError> {
    let _span = tracing::info_span!("import", source = %config.source.display()).entered();
    let path = &config.source;
    let (source, shape, format, recorded) = Source::open(path, &config.variable)?;
    let mismatch = |m: String| ImportError::Mismatch {
        path: path.clone(),
        message: m,
    };
    check_recorded(&recorded, &config.instrument).map_err(mismatch)?;
    let [frames, rows, cols, h, w] = shape[..] else {
        return Err(ImportError::Source {
            path: path.clone(),
            message: format!(
                "{} has shape {shape:?}: not 5-D (frame, image_y, image_x, y, x)",
                config.variable
            ),
        });
    };
    let ins = &config.instrument.instrument;
    if (rows, cols) != (ins.rows as u64, ins.cols as u64) {
        return Err(mismatch(format!(
            "its camera grid is {rows} x {cols} (image_y x image_x), the instrument's {} x {}",
            ins.rows, ins.cols
        )));
    }
    if (w, h) != (u64::from(ins.frame.0), u64::from(ins.frame.1)) {
        return Err(mismatch(format!(
            "its frames are {w} x {h} (x by y), the instrument's crop and binning give {} x {}",
            ins.frame.0, ins.frame.1
        )));
    }
    if frames == 0 {
        return Err(ImportError::Source {
            path: path.clone(),
            message: format!("{} holds no frames", config.variable),
        });
    }
    let cameras = ins.rows * ins.cols;
    let size = w * h;
    let snapshot_bytes = size.saturating_mul(cameras as u64);
    if snapshot_bytes > MAX_SNAPSHOT_BYTES {
        return Err(ImportError::Source {
            path: path.clone(),
            message: format!(
                "a snapshot of {snapshot_bytes} bytes is more than this importer holds ({MAX_SNAPSHOT_BYTES})"
            ),
        });
    }
    let size = size as usize;
    let range = config.frames.clone().unwrap_or(0..frames);
    if range.start >= range.end || range.end > frames {
        return Err(ImportError::Source {
            path: path.clone(),
            message: format!(
                "frames {}..{} are not in its {frames} frame(s)",
                range.start, range.end
            ),
        });
    }
    let attrs = Attributes {
        instrument: Some(*ins),
        bayer_pattern: Some(config.instrument.bayer.name().to_string()),
        initial_cameras: Some(config.instrument.initial.clone()),
        geometry: Some(Geometry {
            pitch_mm: ins.pitch_mm,
            focal_mm: ins.focal_mm,
            magnification: ins.magnification,
            pixel_pitch_mm: ins.pixel_pitch_mm,
            nominal: true,
            cameras: None,
        }),
        import: Some(ImportRecord {
            source: path.display().to_string(),
            format: format.clone(),
            variable: Some(config.variable.clone()),
            source_shape: shape.clone(),
            frames: [range.start, range.end],
            instrument_name: config.instrument.name.clone(),
            timestamps: "absent: the source records none; timestamp arrays hold 0".into(),
            complete: true,
            error: None,
        }),
        ..Attributes::new()
    };
    let mut sink = ZarrSink::create(StoreConfig {
        path: config.out.clone(),
        grid: (ins.rows, ins.cols),
        width: ins.frame.0,
        height: ins.frame.1,
        attributes: attrs,
        overwrite: config.overwrite,
        compression: crate::store::Compression::None,
    })?;
    let mut bytes = 0u64;
    let total = range.end - range.start;
    progress(0, total);
    for f in range.clone() {
        let step = source
            .snapshot(f, &shape)
            .and_then(|block| {
                if block.len() == cameras * size {
                    Ok(block)
                } else {
                    Err(format!(
                        "read {} bytes, not {}",
                        block.len(),
                        cameras * size
                    ))
                }
            })
            .and_then(|block| {
                let per_camera: Vec<&[u8]> = block.chunks_exact(size).collect();
                sink.write_imported(f, &per_camera)
                    .map_err(|e| e.to_string())?;
                Ok(block.len() as u64)
            });
        match step {
            Ok(n) => {
                bytes += n;
                progress(f + 1 - range.start, total);
            }
            Err(e) => return Err(abandon(sink, config, &range, f, &e)),
        }
    }
    sink.finish_with(|_| ())?;
    Ok(ImportReport {
        source: path.clone(),
        format,
        shape,
        frames: range,
        out: config.out.clone(),
        bytes,
    })
}

/// End a failed import at source frame `f`: with nothing copied, remove the store; else mark it
/// finished with the frames it holds and the error, and say so.
fn abandon(
    mut sink: ZarrSink,
    config: &ImportConfig,
    range: &Range<u64>,
    f: u64,
    e: &str,
) -> ImportError {
    let kept = sink.written();
    let path = config.source.clone();
    if kept == 0 {
        drop(sink);
        let _ = std::fs::remove_dir_all(&config.out);
        return ImportError::Source {
            path,
            message: format!("frame {f}: {e}"),
        };
    }
    let marked = sink
        .finish_with(|a| {
            if let Some(import) = &mut a.import {
                import.frames = [range.start, range.start + kept];
                import.complete = false;
                import.error = Some(format!("frame {f}: {e}"));
            }
        })
        .is_ok();
    ImportError::Source {
        path,
        message: format!(
            "frame {f}: {e} (the {kept} frame(s) before it are in {}{})",
            config.out.display(),
            if marked { ", marked incomplete" } else { "" }
        ),
    }
}
