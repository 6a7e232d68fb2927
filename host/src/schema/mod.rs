//! The records `mcam` keeps in its stores and files, typed: one serde struct per format, each
//! with its format and version, read whole and checked, so that a missing or malformed field
//! is an error naming the file and the field (`RUN.zarr/zarr.json: mcam.plan.crop.x: invalid
//! type: string "a", expected u32`), never a silent default. Nothing outside this module reads
//! a store's metadata by key.
//!
//! | record | type | format |
//! |---|---|---|
//! | an acquisition store's root attributes (`RUN.zarr/zarr.json`, `attributes.mcam`) | [`acquisition::Attributes`] | `mcam-raw/2` (`mcam-raw/1` read) |
//! | a reconstruction store's root attributes (`RECON.zarr/zarr.json`, `attributes.recon`) | [`reconstruction::Attributes`] | `mcam-recon/1` |
//! | a link recording's sidecar (`REC.mcamraw.json`) | [`sidecar::Sidecar`] | `mcam-rawlink/1` |
//! | a store's writer lock (`.mcam-writer.json`) | [`writer::WriterLock`] | `pid`, `command` |
//! | a calibration (`calib.json`) | `recon::calibration::Calibration` | `mcam-calibration/1` |
//! | an instrument file (TOML) | [`crate::import::instrument_file`] | `mcam-instrument/1` (optional) |
//!
//! The README's data section describes each for users.

pub mod acquisition;
pub mod reconstruction;
pub mod sidecar;
pub mod writer;

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// Why a record could not be read: the file, the field (a dotted path from the record's
/// root) and what was wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {field}: {message}", path.display())]
pub struct SchemaError {
    /// The file (or store) read.
    pub path: PathBuf,
    /// The field, e.g. `mcam.plan.crop.x`.
    pub field: String,
    /// What was wrong.
    pub message: String,
}

impl SchemaError {
    /// An error about `field` of the record in `path`.
    pub fn new(path: &Path, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            field: field.into(),
            message: message.into(),
        }
    }
}

/// The `key` attributes of the Zarr group at `store` (`zarr.json`'s `attributes.<key>`), and
/// the file they came from; `what` says what the store would have been.
pub fn read_group_attributes(
    store: &Path,
    key: &str,
    what: &str,
) -> Result<(serde_json::Value, PathBuf), SchemaError> {
    let file = store.join("zarr.json");
    let text = std::fs::read_to_string(&file)
        .map_err(|e| SchemaError::new(&file, "(file)", e.to_string()))?;
    let mut root: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| SchemaError::new(&file, "(file)", e.to_string()))?;
    match root.get_mut("attributes").and_then(|a| a.get_mut(key)) {
        Some(v) => Ok((v.take(), file)),
        None => Err(SchemaError::new(
            &file,
            format!("attributes.{key}"),
            format!("missing: not {what} mcam wrote"),
        )),
    }
}

/// Deserialize `value`, the record found at `root` (a dotted path) in `path`, as `T`; a
/// failure names the field it failed at.
pub fn parse<T: DeserializeOwned>(
    value: serde_json::Value,
    path: &Path,
    root: &str,
) -> Result<T, SchemaError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let inner = e.path().to_string();
        let field = match inner.as_str() {
            "." | "" => root.to_string(),
            _ => format!("{root}.{inner}"),
        };
        SchemaError::new(path, field, e.into_inner().to_string())
    })
}
