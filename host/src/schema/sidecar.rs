//! The sidecar of a link recording (`REC.mcamraw.json` beside `acquire --record-raw`'s
//! `REC.mcamraw`): what `mcam replay` needs to decode the recording into a store without being
//! told, and the plan the recording was made in.
//!
//! Versions: `mcam-rawlink/1`. Sidecars written before the format was named have no `format`
//! and the same fields; they are read as `mcam-rawlink/1`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::acquisition::PlanRecord;
use super::{SchemaError, parse};

/// The format this code writes.
pub const FORMAT: &str = "mcam-rawlink/1";

/// The sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    /// `mcam-rawlink/1`; absent in sidecars written before it was named.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// Camera grid, rows x columns.
    pub grid: (usize, usize),
    /// Cameras that streamed (bit per camera, row-major).
    pub present: u64,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// The mode the recording was made in.
    pub plan: PlanRecord,
}

/// Where the sidecar of recording `raw` goes (`RAW.json`).
pub fn path_of(raw: &Path) -> PathBuf {
    let mut s = raw.as_os_str().to_owned();
    s.push(".json");
    PathBuf::from(s)
}

impl Sidecar {
    /// The sidecar of a recording of `grid` cameras (`present` of them streaming) in `plan`.
    pub fn new(
        grid: (usize, usize),
        present: u64,
        plan: &crate::plan::Plan,
    ) -> Result<Self, serde_json::Error> {
        Ok(Self {
            format: Some(FORMAT.into()),
            grid,
            present,
            width: plan.width,
            height: plan.height,
            plan: PlanRecord::of(plan)?,
        })
    }

    /// Read the sidecar at `path` and check it against what the instrument can produce,
    /// before anything is allocated from it.
    pub fn read(path: &Path) -> Result<Self, SchemaError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SchemaError::new(path, "(file)", e.to_string()))?;
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| SchemaError::new(path, "(file)", format!("not JSON: {e}")))?;
        let s: Self = parse(value, path, "sidecar")?;
        s.check(path)?;
        Ok(s)
    }

    fn check(&self, path: &Path) -> Result<(), SchemaError> {
        let bad =
            |field: &str, m: String| Err(SchemaError::new(path, format!("sidecar.{field}"), m));
        if let Some(f) = &self.format
            && f != FORMAT
        {
            return bad(
                "format",
                format!("`{f}` is not a sidecar format this mcam reads ({FORMAT})"),
            );
        }
        let (rows, cols) = self.grid;
        if !datasheet::grid::fits(self.grid) {
            return bad(
                "grid",
                format!("a {rows}x{cols} grid does not fit the 9x6 MCAM"),
            );
        }
        let n = rows * cols;
        if self.present == 0 || self.present >> n != 0 {
            return bad(
                "present",
                format!(
                    "present cameras {:#x} are not a non-empty subset of the {n} cameras",
                    self.present
                ),
            );
        }
        let (max_w, max_h) = (
            u32::from(datasheet::sensor::PIXEL_ARRAY_WIDTH),
            u32::from(datasheet::sensor::PIXEL_ARRAY_HEIGHT),
        );
        if !(1..=max_w).contains(&self.width) || !(1..=max_h).contains(&self.height) {
            return bad(
                "width",
                format!(
                    "frames of {}x{} are not 1x1 to the sensor's {max_w}x{max_h}",
                    self.width, self.height
                ),
            );
        }
        Ok(())
    }
}
