//! `RECON.zarr`, written and read under the project's write protocol ([`crate::store::output`]).
//!
//! It holds `height` (frame, y, x; float32 mm, NaN where no height was found: fewer than two
//! cameras see the point, or, with `direct`, no height was distinct enough), `confidence`
//! (frame, y, x; float32 0..1: how distinct the chosen height was for `direct`, how well the
//! cameras' own heights agree for `cnn`), `composite` (frame, y, x, channel; float32 RGB, 0..1,
//! backprojected with 0 where the height is NaN), `views` (y, x; uint8: cameras seeing each
//! point), all in composite coordinates, and `done` (frame; bool): set for a frame only after
//! all its chunks are written, so a reader counts a frame only where it is set (the arrays have
//! every frame from the start; the others read as NaN and zeros), so that several processes
//! can each write their own frames of one store ([`ReconWriter::join`], [`super::part`]).
//! Attributes under `recon`: the
//! canvas (origin and pixel size in mm), the calibration, the method and its settings, the
//! source run, and `finished` with `frames_done` when the writer ended.

use std::path::Path;
use std::sync::Arc;

use recon::canvas::Canvas;
use recon::image::Gray;
use serde_json::{Map, Value, json};

use crate::schema::reconstruction::{Attributes, FORMAT};
use zarrs::array::{Array, ArrayBuilder, data_type};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

use crate::reconstruction::ReconError;
use crate::store::StoreError;
use crate::store::output::{Overwrite, PartClaim, StoreClaim};

use super::file_err;

/// What a writer holds of its store.
enum Held {
    /// The whole store, which it created.
    Whole(StoreClaim),
    /// Some frames of a store made before ([`ReconWriter::join`]); the lock is held while
    /// the writer lives.
    Part {
        /// The part's lock.
        _lock: PartClaim,
        /// The store.
        path: std::path::PathBuf,
    },
}

impl Held {
    fn path(&self) -> &Path {
        match self {
            Self::Whole(c) => c.path(),
            Self::Part { path, .. } => path,
        }
    }
}

/// A `RECON.zarr` being written: the whole of it, or some of its frames.
pub struct ReconWriter {
    claim: Held,
    attributes: Attributes,
    height: Array<FilesystemStore>,
    confidence: Array<FilesystemStore>,
    composite: Array<FilesystemStore>,
    views: Array<FilesystemStore>,
    done: Array<FilesystemStore>,
    frames_done: u64,
}

impl std::fmt::Debug for ReconWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReconWriter")
            .field("path", &self.claim.path().display())
            .field("frames_done", &self.frames_done)
            .finish_non_exhaustive()
    }
}

/// Claim `path` for a reconstruction, before any work ([`StoreClaim`]).
pub fn claim(path: &Path, overwrite: Overwrite) -> Result<StoreClaim, ReconError> {
    StoreClaim::new(path, overwrite)
        .map_err(|e| ReconError::Store(StoreError::invalid(path, e.reason())))
}

impl ReconWriter {
    /// Write the metadata of a reconstruction of `frames` frames on `attributes.canvas` into
    /// the claimed store (the format, `finished` and `frames_done` are the writer's).
    pub fn create(
        claim: StoreClaim,
        mut attributes: Attributes,
        frames: u64,
    ) -> Result<Self, ReconError> {
        let canvas = attributes.canvas;
        let path = claim.path().to_path_buf();
        let err = |e: Box<dyn std::error::Error + Send + Sync>| {
            ReconError::Store(StoreError::zarr(&path, e))
        };
        let store = Arc::new(FilesystemStore::new(&path).map_err(|e| err(e.into()))?);
        attributes.format = Some(FORMAT.into());
        attributes.finished = false;
        attributes.frames_done = 0;
        let mut root = Map::new();
        root.insert("recon".into(), Value::Object(attributes.to_map()));
        GroupBuilder::new()
            .attributes(root)
            .build(store.clone(), "/")
            .and_then(|g| g.store_metadata().map_err(Into::into))
            .map_err(|e| err(e.into()))?;
        let (w, h) = (canvas.width as u64, canvas.height as u64);
        let plane = |name: &str, fill: f32| {
            ArrayBuilder::new(
                vec![frames, h, w],
                vec![1, h, w],
                data_type::float32(),
                fill,
            )
            .dimension_names(Some(["frame", "y", "x"]))
            .build(store.clone(), name)
        };
        let height = plane("/height", f32::NAN).map_err(|e| err(e.into()))?;
        let confidence = plane("/confidence", 0.0).map_err(|e| err(e.into()))?;
        let composite = ArrayBuilder::new(
            vec![frames, h, w, 3],
            vec![1, h, w, 3],
            data_type::float32(),
            0f32,
        )
        .dimension_names(Some(["frame", "y", "x", "channel"]))
        .build(store.clone(), "/composite")
        .map_err(|e| err(e.into()))?;
        let views = ArrayBuilder::new(vec![h, w], vec![h, w], data_type::uint8(), 0u8)
            .dimension_names(Some(["y", "x"]))
            .build(store.clone(), "/views")
            .map_err(|e| err(e.into()))?;
        let done = ArrayBuilder::new(
            vec![frames],
            vec![1],
            data_type::bool(),
            zarrs::array::FillValueMetadata::Bool(false),
        )
        .dimension_names(Some(["frame"]))
        .build(store, "/done")
        .map_err(|e| err(e.into()))?;
        for a in [&height, &confidence, &composite, &views, &done] {
            a.store_metadata().map_err(|e| err(e.into()))?;
        }
        Ok(Self {
            claim: Held::Whole(claim),
            attributes,
            height,
            confidence,
            composite,
            views,
            done,
            frames_done: 0,
        })
    }

    /// Join the reconstruction at `path`, made before with room for every frame, to write
    /// some of its frames (part `part`, a file-name-safe tag, locked while this writer
    /// lives); returns the writer and the store's attributes (the caller checks that it would
    /// write the same work, [`super::part::same_work`]).
    pub fn join(path: &Path, part: &str) -> Result<(Self, Attributes), ReconError> {
        if !path.join("zarr.json").is_file() {
            return Err(ReconError::Input(format!(
                "{} is not a reconstruction yet: create it first with `mcam reconstruct ... \
                 --prepare` (mcam slurm does)",
                path.display()
            )));
        }
        let attributes = Attributes::read(path)?;
        let lock = PartClaim::new(path, part)
            .map_err(|e| ReconError::Store(StoreError::invalid(path, e.reason())))?;
        let err = |e: Box<dyn std::error::Error + Send + Sync>| {
            ReconError::Store(StoreError::zarr(path, e))
        };
        let store = Arc::new(FilesystemStore::new(path).map_err(|e| err(e.into()))?);
        let open = |name: &str| Array::open(store.clone(), name).map_err(|e| err(e.into()));
        let (height, confidence, composite, views, done) = (
            open("/height")?,
            open("/confidence")?,
            open("/composite")?,
            open("/views")?,
            open("/done")?,
        );
        let canvas = attributes.canvas;
        let frames = done.shape().first().copied().unwrap_or(0);
        if height.shape() != [frames, canvas.height as u64, canvas.width as u64] {
            return Err(ReconError::Input(format!(
                "{}: its height and done arrays do not match its canvas",
                path.display()
            )));
        }
        let writer = Self {
            claim: Held::Part {
                _lock: lock,
                path: path.to_path_buf(),
            },
            attributes: attributes.clone(),
            height,
            confidence,
            composite,
            views,
            done,
            frames_done: 0,
        };
        Ok((writer, attributes))
    }

    /// The frames the store has room for.
    pub fn frames(&self) -> u64 {
        self.done.shape().first().copied().unwrap_or(0)
    }

    /// The frames marked done, ascending.
    pub fn marked_done(&self) -> Result<Vec<u64>, ReconError> {
        Ok(marked(&self.done))
    }

    /// Clear frame `f`'s done mark (before writing it again).
    pub fn unmark(&self, f: u64) -> Result<(), ReconError> {
        self.done
            .store_chunk(&[f], &[false])
            .map_err(|e| super::unusable(format!("clearing frame {f}'s done mark"), e))
    }

    /// Write frame `f`'s height, confidence and RGB composite planes, then mark it done.
    pub fn frame(
        &mut self,
        f: u64,
        height: &Gray,
        confidence: &Gray,
        rgb: &[Gray],
    ) -> Result<(), ReconError> {
        let e = |e: zarrs::array::ArrayError| super::unusable(format!("writing frame {f}"), e);
        self.height
            .store_chunk(&[f, 0, 0], &height.data)
            .map_err(e)?;
        self.confidence
            .store_chunk(&[f, 0, 0], &confidence.data)
            .map_err(e)?;
        let n = height.data.len();
        let mut interleaved = vec![0f32; n * 3];
        for (c, plane) in rgb.iter().enumerate().take(3) {
            for (k, v) in plane.data.iter().enumerate().take(n) {
                interleaved[k * 3 + c] = *v;
            }
        }
        self.composite
            .store_chunk(&[f, 0, 0, 0], &interleaved)
            .map_err(e)?;
        // Last: the frame counts only from here on.
        self.done.store_chunk(&[f], &[true]).map_err(e)?;
        self.frames_done += 1;
        Ok(())
    }

    /// Write the cameras seeing each point.
    pub fn views(&self, views: &[u8]) -> Result<(), ReconError> {
        self.views
            .store_chunk(&[0, 0], views)
            .map_err(|e| super::unusable("writing the views", e))
    }

    /// Release the store, marking it finished with its count of frames done (the root
    /// metadata replaced whole) where every frame is marked done: the writer of the whole
    /// store always writes its account; a part's writer only where its frames were the last
    /// (so that parts finishing together never undo each other). Returns the frames written
    /// by this writer and whether the store is finished.
    pub fn finish(mut self) -> Result<(u64, bool), ReconError> {
        let marked = self.marked_done()?.len() as u64;
        let finished = marked == self.frames();
        if !finished && matches!(self.claim, Held::Part { .. }) {
            return Ok((self.frames_done, false));
        }
        self.publish(finished, marked)?;
        Ok((self.frames_done, finished))
    }

    /// Mark the store not finished (before frames of a finished store are written again, so
    /// that a crash in between never leaves a store that says it is finished with frames
    /// missing).
    pub fn reopen(&mut self) -> Result<(), ReconError> {
        if self.attributes.finished {
            let marked = self.marked_done()?.len() as u64;
            self.publish(false, marked)?;
        }
        Ok(())
    }

    /// Replace the root metadata whole, with `finished` and `frames_done` as given.
    fn publish(&mut self, finished: bool, frames_done: u64) -> Result<(), ReconError> {
        let path = self.claim.path().to_path_buf();
        self.attributes.finished = finished;
        self.attributes.frames_done = frames_done;
        let md = json!({
            "zarr_format": 3,
            "node_type": "group",
            "attributes": {"recon": self.attributes.to_map()},
        });
        let bytes = serde_json::to_vec_pretty(&md).map_err(|e| file_err(&path, e))?;
        crate::store::output::publish(&path.join("zarr.json"), &bytes, Overwrite::Replace)
            .map_err(|e| file_err(&path, e))
    }
}

/// The frames `done` marks, ascending. A mark that cannot be read counts as not done: another
/// part may be writing it this moment (chunks are rewritten in place), and a frame not done is
/// only done again.
fn marked(done: &Array<FilesystemStore>) -> Vec<u64> {
    let frames = done.shape().first().copied().unwrap_or(0);
    let mut out = Vec::new();
    for f in 0..frames {
        let mark: Result<Vec<bool>, _> = done.retrieve_chunk(&[f]);
        if mark.is_ok_and(|m| m.first() == Some(&true)) {
            out.push(f);
        }
    }
    out
}

/// A `RECON.zarr` opened for reading: its canvas, `recon` attributes, `height` array, `views`
/// (cameras per composite point), checked against each other, and the frames marked done.
pub struct ReconStore {
    /// The composite's canvas.
    pub canvas: Canvas,
    /// The `recon` attributes.
    pub attributes: Attributes,
    height: Array<FilesystemStore>,
    composite: Array<FilesystemStore>,
    /// Cameras seeing each point.
    pub views: Vec<u8>,
    /// The frames marked done, ascending.
    pub done: Vec<u64>,
    /// The frames the arrays have room for.
    pub frames: u64,
}

impl std::fmt::Debug for ReconStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReconStore")
            .field("frames", &self.frames)
            .field("done", &self.done.len())
            .finish_non_exhaustive()
    }
}

impl ReconStore {
    /// Open the reconstruction at `path`.
    pub fn open(path: &Path) -> Result<Self, ReconError> {
        let attributes = Attributes::read(path)?;
        let canvas = attributes.canvas;
        let store = Arc::new(FilesystemStore::new(path).map_err(|e| file_err(path, e))?);
        let height = Array::open(store.clone(), "/height").map_err(|e| file_err(path, e))?;
        let composite = Array::open(store.clone(), "/composite").map_err(|e| file_err(path, e))?;
        let views = Array::open(store.clone(), "/views").map_err(|e| file_err(path, e))?;
        let views: Vec<u8> = views
            .retrieve_chunk(&[0, 0])
            .map_err(|e| file_err(path, e))?;
        let done = Array::open(store, "/done").map_err(|_| {
            ReconError::Input(format!(
                "{} has no per-frame done marker (written by an older mcam, or interrupted \
                 while being created): reconstruct it again",
                path.display()
            ))
        })?;
        let shape = height.shape().to_vec();
        if views.len() != canvas.width * canvas.height
            || shape.len() != 3
            || shape[1..] != [canvas.height as u64, canvas.width as u64]
            || done.shape() != [shape[0]]
        {
            return Err(ReconError::Input(format!(
                "{}: its height, views and done arrays do not match its canvas",
                path.display()
            )));
        }
        let marked = marked(&done);
        Ok(Self {
            canvas,
            attributes,
            height,
            composite,
            views,
            done: marked,
            frames: shape[0],
        })
    }

    /// The frames not marked done.
    pub fn not_done(&self) -> Vec<u64> {
        (0..self.frames)
            .filter(|f| self.done.binary_search(f).is_err())
            .collect()
    }

    /// Frame `f`'s composite, RGB interleaved (y, x, channel), 0..1.
    pub fn composite(&self, f: u64) -> Result<Vec<f32>, ReconError> {
        self.composite
            .retrieve_chunk(&[f, 0, 0, 0])
            .map_err(|e| super::unusable(format!("the composite of frame {f}"), e))
    }

    /// Frame `f`'s height map, on the canvas.
    pub fn height(&self, f: u64) -> Result<Gray, ReconError> {
        let data: Vec<f32> = self
            .height
            .retrieve_chunk(&[f, 0, 0])
            .map_err(|e| super::unusable(format!("the height of frame {f}"), e))?;
        Ok(Gray {
            width: self.canvas.width,
            height: self.canvas.height,
            data,
        })
    }
}
