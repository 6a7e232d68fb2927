//! Reading an acquisition store back: its grid, frame size, plan, nominal geometry, ground
//! truth, and camera frames, for calibration, reconstruction and evaluation. Stores that
//! `mcam import` wrote carry their instrument description instead of a plan: attributes
//! `instrument` (the nominal [`recon::Instrument`]), `bayer_pattern`, `initial_cameras` (the
//! instrument file's offsets) and `import` (source, frames, and that timestamps are absent).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use zarrs::array::Array;
use zarrs::filesystem::FilesystemStore;

use crate::schema::acquisition::Attributes;
use crate::store::StoreError;

/// The organisms' ground truth of a store.
#[derive(Debug, Clone, PartialEq)]
pub struct OrganismRecord {
    /// Each organism's kind (`zebrafish`, `fly`, `ant`).
    pub kinds: Vec<String>,
    /// Per snapshot, each organism.
    pub snapshots: Vec<Vec<super::truth::OrganismTruth>>,
}

/// An acquisition store opened for reading.
pub struct RunReader {
    path: PathBuf,
    raw: Array<FilesystemStore>,
    complete: Array<FilesystemStore>,
    starts: Array<FilesystemStore>,
    /// The `mcam` attributes.
    pub attributes: Attributes,
    /// Snapshots.
    pub frames: u64,
    /// Camera grid.
    pub grid: (usize, usize),
    /// Frame width.
    pub width: usize,
    /// Frame height.
    pub height: usize,
    /// The sensors' colour filter layout (RGGB unless the store names another).
    pub bayer: recon::image::BayerPattern,
}

impl std::fmt::Debug for RunReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunReader")
            .field("path", &self.path)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl RunReader {
    /// Open `path`.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let err = |m: String| StoreError::invalid(path, m);
        let attributes = Attributes::read(path)?;
        let store = Arc::new(FilesystemStore::new(path).map_err(|e| StoreError::zarr(path, e))?);
        let raw = Array::open(store.clone(), "/raw").map_err(|e| StoreError::zarr(path, e))?;
        let complete =
            Array::open(store.clone(), "/complete").map_err(|e| StoreError::zarr(path, e))?;
        let starts =
            Array::open(store, "/timestamp_cycles").map_err(|e| StoreError::zarr(path, e))?;
        let shape = raw.shape().to_vec();
        let [raw_frames, rows, cols, h, w] = shape[..] else {
            return Err(err(format!(
                "raw has shape {shape:?}, not (frame, image_y, image_x, y, x)"
            )));
        };
        // The bookkeeping must be of the same grid; it may be a snapshot longer than `raw`
        // (written first), never shorter: the reader trims to the shortest and says so.
        let mut frames = raw_frames;
        for (name, a) in [("complete", &complete), ("timestamp_cycles", &starts)] {
            match a.shape() {
                [n, r, c] if [*r, *c] == [rows, cols] => frames = frames.min(*n),
                other => {
                    return Err(err(format!(
                        "{name} has shape {other:?}, raw is a {rows}x{cols} grid"
                    )));
                }
            }
        }
        if frames < raw_frames {
            tracing::warn!(
                path = %path.display(),
                raw = raw_frames,
                frames,
                "the bookkeeping arrays are shorter than raw: reading the first {frames} snapshots"
            );
        }
        let bayer = attributes.bayer();
        Ok(Self {
            bayer,
            path: path.to_path_buf(),
            raw,
            complete,
            starts,
            attributes,
            frames,
            grid: (rows as usize, cols as usize),
            width: w as usize,
            height: h as usize,
        })
    }

    /// The raw Bayer pixels of camera `(gy, gx)` in snapshot `f`.
    pub fn frame(&self, f: u64, gy: usize, gx: usize) -> Result<Vec<u8>, StoreError> {
        self.raw
            .retrieve_chunk(&[f, gy as u64, gx as u64, 0, 0])
            .map_err(|e| {
                StoreError::zarr(&self.path, format!("frame {f} camera ({gy}, {gx}): {e}"))
            })
    }

    /// Which cameras of snapshot `f` arrived complete, row-major over the grid.
    pub fn complete(&self, f: u64) -> Result<Vec<bool>, StoreError> {
        self.complete
            .retrieve_chunk(&[f, 0, 0])
            .map_err(|e| StoreError::zarr(&self.path, format!("complete of frame {f}: {e}")))
    }

    /// The sensor-clock cycles at which each camera's frame `f` started.
    pub fn start_cycles(&self, f: u64) -> Result<Vec<u64>, StoreError> {
        self.starts
            .retrieve_chunk(&[f, 0, 0])
            .map_err(|e| StoreError::zarr(&self.path, format!("timestamps of frame {f}: {e}")))
    }

    /// When snapshot `f` started, seconds on the store's timestamp clock (the earliest camera
    /// with a timestamp); `None` for a store without timestamps (an import).
    pub fn start_s(&self, f: u64) -> Result<Option<f64>, StoreError> {
        let hz = self.attributes.timestamp_hz;
        let first = self.start_cycles(f)?.into_iter().filter(|&c| c > 0).min();
        Ok(first.filter(|_| hz > 0.0).map(|c| c as f64 / hz))
    }

    /// The organisms' ground truth (simulated stores: the `organisms` array, [`super::truth`]):
    /// their kinds and, per snapshot, each one's truth. `None` for a store without it.
    pub fn organisms(&self) -> Result<Option<OrganismRecord>, StoreError> {
        let store = Arc::new(
            FilesystemStore::new(&self.path).map_err(|e| StoreError::zarr(&self.path, e))?,
        );
        let Ok(a) = Array::open(store, "/organisms") else {
            return Ok(None);
        };
        let err = |m: String| StoreError::invalid(&self.path, m);
        let [frames, n, fields] = a.shape()[..] else {
            return Err(err(format!("organisms has shape {:?}", a.shape())));
        };
        if fields as usize != super::truth::FIELDS.len()
            && fields as usize != super::truth::LEGACY_FIELDS
        {
            return Err(err(format!(
                "organisms has {fields} fields, this mcam knows {} (or {} of older stores)",
                super::truth::FIELDS.len(),
                super::truth::LEGACY_FIELDS
            )));
        }
        let kinds: Vec<String> = a
            .attributes()
            .get("kinds")
            .and_then(serde_json::Value::as_array)
            .map(|k| {
                k.iter()
                    .map(|v| v.as_str().unwrap_or("unknown").to_string())
                    .collect()
            })
            .unwrap_or_else(|| vec!["unknown".into(); n as usize]);
        let mut snapshots = Vec::with_capacity(frames as usize);
        for f in 0..frames.min(self.frames) {
            let data: Vec<f64> = a.retrieve_chunk(&[f, 0, 0]).map_err(|e| {
                StoreError::zarr(&self.path, format!("organisms of frame {f}: {e}"))
            })?;
            let rows = data
                .chunks(fields as usize)
                .map(super::truth::OrganismTruth::from_row)
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| err(format!("organisms of frame {f} are not whole rows")))?;
            snapshots.push(rows);
        }
        Ok(Some(OrganismRecord { kinds, snapshots }))
    }

    /// The nominal instrument of this store: optics from its geometry, readout from its plan
    /// (an import's: the instrument it was imported with).
    pub fn instrument(&self) -> Result<recon::Instrument, StoreError> {
        let err = |m: &str| StoreError::invalid(&self.path, m);
        let a = &self.attributes;
        if let Some(ins) = a.instrument {
            if (ins.rows, ins.cols) != self.grid
                || (ins.frame.0 as usize, ins.frame.1 as usize) != (self.width, self.height)
            {
                return Err(err("the instrument attribute does not match the raw array"));
            }
            return Ok(ins);
        }
        let plan = a.plan.as_ref().ok_or_else(|| {
            err("mcam.plan: missing (a store needs the plan it was acquired in, or an instrument)")
        })?;
        let mut ins = recon::Instrument::mcam(
            self.grid.0,
            self.grid.1,
            (plan.crop.x, plan.crop.y),
            plan.downsample,
            (self.width as u32, self.height as u32),
        );
        let g = a.geometry_or_nominal();
        ins.pitch_mm = g.pitch_mm;
        ins.focal_mm = g.focal_mm;
        ins.magnification = g.magnification;
        ins.pixel_pitch_mm = g.pixel_pitch_mm;
        Ok(ins)
    }

    /// `convert` of every camera's raw frame of snapshot `f` (`None` for cameras that did not
    /// arrive whole).
    fn per_camera<T>(
        &self,
        f: u64,
        convert: impl Fn(&[u8], usize, usize) -> T,
    ) -> Result<Vec<Option<T>>, StoreError> {
        let complete = self.complete(f)?;
        let (rows, cols) = self.grid;
        let mut out = Vec::with_capacity(rows * cols);
        for c in 0..rows * cols {
            if !complete.get(c).copied().unwrap_or(false) {
                out.push(None);
                continue;
            }
            let raw = self.frame(f, c / cols, c % cols)?;
            out.push(Some(convert(&raw, self.width, self.height)));
        }
        Ok(out)
    }

    /// Grey images of snapshot `f` by camera (`None` for cameras that did not arrive whole).
    pub fn gray(&self, f: u64) -> Result<Vec<Option<recon::image::Gray>>, StoreError> {
        self.per_camera(f, recon::image::bayer_to_gray)
    }

    /// Colour planes (R, G, B) of snapshot `f` by camera (`None` for incomplete cameras).
    pub fn rgb(&self, f: u64) -> Result<Vec<Option<[recon::image::Gray; 3]>>, StoreError> {
        let pattern = self.bayer;
        self.per_camera(f, move |raw, w, h| {
            recon::image::bayer_to_rgb_with(raw, w, h, pattern)
        })
    }

    /// Where calibration starts for each camera (`row * cols + col`): the instrument file's
    /// nominal offsets for imported stores, else the nominal grid (all zero).
    pub fn initial_cameras(&self) -> Result<Vec<recon::camera::CameraParams>, StoreError> {
        let n = self.grid.0 * self.grid.1;
        let Some(params) = &self.attributes.initial_cameras else {
            return Ok(vec![recon::camera::CameraParams::default(); n]);
        };
        if params.len() != n {
            return Err(StoreError::invalid(
                &self.path,
                format!(
                    "mcam.initial_cameras: {} cameras, the grid {n}",
                    params.len()
                ),
            ));
        }
        Ok(params.clone())
    }

    /// The simulated scene, if the store has ground truth.
    pub fn truth_scene(&self) -> Option<&serde_json::Value> {
        self.attributes.ground_truth.as_ref().map(|t| &t.scene)
    }
}
