//! A reconstruction store's root attributes: `RECON.zarr/zarr.json`'s `attributes.recon`, as
//! `mcam reconstruct` writes them.
//!
//! The canvas the arrays are on, the calibration they were made with, the source run, the
//! method and its settings, and whether the writer finished with how many frames it marked
//! done. Versions: `mcam-recon/1` (every array at the root) and `mcam-recon/2` (the height
//! and the composite as OME-Zarr images, [`crate::reconstruction::ome`]); the attributes are the
//! same. Stores written before the format was named have no `format` and the first layout;
//! they are read as `mcam-recon/1`.

use std::path::Path;

use recon::calibration::Calibration;
use recon::canvas::Canvas;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::{SchemaError, parse};

/// The plain layout's format.
pub const FORMAT: &str = "mcam-recon/1";
/// The OME-Zarr layout's format (the default).
pub const FORMAT_OME: &str = "mcam-recon/2";

/// The root attributes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attributes {
    /// `mcam-recon/1` or `mcam-recon/2`; absent in stores written before it was named.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// The acquisition store reconstructed.
    pub source: String,
    /// `direct` or `cnn`.
    pub method: String,
    /// The direct method's settings, as written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direct: Option<Value>,
    /// The CNN's model, network, training and refinement, as written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cnn: Option<Value>,
    /// The composite's canvas (origin and pixel size, mm).
    pub canvas: Canvas,
    /// The calibration the heights were reconstructed with.
    pub calibration: Calibration,
    /// Whether the writer finished.
    pub finished: bool,
    /// Frames marked done when it finished (0 until then).
    pub frames_done: u64,
}

impl Attributes {
    /// Read the attributes of the reconstruction at `store` and check them.
    pub fn read(store: &Path) -> Result<Self, SchemaError> {
        let (recon, file) = super::read_group_attributes(store, "recon", "a reconstruction")?;
        let a: Self = parse(recon, &file, "recon")?;
        if let Some(f) = &a.format
            && f != FORMAT
            && f != FORMAT_OME
        {
            return Err(SchemaError::new(
                &file,
                "recon.format",
                format!(
                    "`{f}` is not a reconstruction format this mcam reads ({FORMAT}, {FORMAT_OME})"
                ),
            ));
        }
        if a.method != "direct" && a.method != "cnn" {
            return Err(SchemaError::new(
                &file,
                "recon.method",
                format!("`{}` is not direct or cnn", a.method),
            ));
        }
        a.calibration
            .validate()
            .map_err(|e| SchemaError::new(&file, "recon.calibration", e.to_string()))?;
        Ok(a)
    }

    /// The attributes as the store's JSON object.
    pub fn to_map(&self) -> Map<String, Value> {
        match serde_json::to_value(self) {
            Ok(Value::Object(m)) => m,
            _ => Map::new(),
        }
    }
}
