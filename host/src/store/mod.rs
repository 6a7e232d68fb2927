//! Zarr v3 storage of acquisitions (through `zarrs`), laid out like the MCAM netCDF files the
//! reference reconstruction reads:
//!
//! | array | shape | dtype | chunk |
//! |---|---|---|---|
//! | `raw` | (frame, image_y, image_x, y, x) | uint8 (Bayer; uncompressed, or zstd with [`Compression::Zstd`]) | one camera frame |
//! | `complete` | (frame, image_y, image_x) | bool | one snapshot |
//! | `rows_received` | (frame, image_y, image_x) | uint32 | one snapshot |
//! | `timestamp_cycles` | (frame, image_y, image_x) | uint64 (the FPGA's counter at frame start, 230.4 MHz, one clock for all sensors) | one snapshot |
//! | `end_cycles` | (frame, image_y, image_x) | uint64 (the FPGA's counter at frame end) | one snapshot |
//! | `host_time_ns` | (frame, image_y, image_x) | uint64 (since the acquisition began) | one snapshot |
//! | `exposure_s` | (frame, image_y, image_x) | float64 (integration time the sensor used; NaN: unknown) | one snapshot |
//! | `analogue_gain` | (frame, image_y, image_x) | float64 (analogue gain the sensor used; NaN: unknown) | one snapshot |
//! | `frame_id` | (frame,) | uint64 (sensor frame counter) | one snapshot |
//! | `organisms` | (frame, organism, field) | float64 (simulator only: the organisms' ground truth, [`truth`]) | one snapshot |
//!
//! The root group's attributes (`mcam`) hold the clock of the timestamps (`timestamp_hz`), the
//! mode plan, the instrument's identity, its
//! geometry and, in simulation, the ground truth (scene and seed); the account of the
//! acquisition is added when it ends.
//!
//! Metadata is written first with zero frames. Each snapshot writes its pixel chunks, then
//! its per-snapshot chunks (`complete` last among them), and only then grows the arrays'
//! `frame` dimension, `raw` last: a store interrupted at any point opens with `raw` holding
//! exactly the snapshots that were written whole (`raw.shape[0]` is the count to trust; a crash
//! between the metadata writes can leave the bookkeeping arrays one snapshot longer, never
//! shorter). Missing rows and missing cameras read as 0 with `complete` false.

pub mod output;
pub mod reader;
pub mod truth;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::{Map, Value, json};

use crate::schema::acquisition::{Attributes, FORMAT, Geometry, PlanRecord};
use zarrs::array::{Array, ArrayBuilder, ArrayMetadataOptions, data_type};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::{Group, GroupBuilder, GroupMetadataOptions};

use crate::acquire::{AcquireStats, FrameSettings, SinkError, Snapshot, SnapshotSink};
use crate::store::output::{Overwrite, StoreClaim};

/// Array metadata as `mcam` writes it: without the `_zarrs` attribute the library would add
/// to every array (it names the library, and breaks a plain `to_netcdf` in xarray).
fn metadata_options() -> ArrayMetadataOptions {
    ArrayMetadataOptions::default().with_include_zarrs_metadata(false)
}

/// Why a store could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// Its record (the root attributes) is missing a field or has a malformed one.
    #[error(transparent)]
    Schema(#[from] crate::schema::SchemaError),
    /// Zarr, or the file system under it, failed on it.
    #[error("zarr store {}", path.display())]
    Zarr {
        /// The store.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// What it holds is not what it should be.
    #[error("zarr store {}: {message}", path.display())]
    Invalid {
        /// The store.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl From<StoreError> for SinkError {
    fn from(e: StoreError) -> Self {
        Self(Box::new(e))
    }
}

impl StoreError {
    /// Zarr (or the file system) failed on the store at `path`.
    pub fn zarr(path: &Path, source: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        Self::Zarr {
            path: path.to_path_buf(),
            source: source.into(),
        }
    }

    /// The store at `path` holds something it should not.
    pub fn invalid(path: &Path, message: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// What the store is for.
#[derive(Debug, Clone)]
pub struct StoreConfig {
    /// Directory of the store (claimed by [`StoreClaim`]: created, or found empty, and locked).
    pub path: PathBuf,
    /// Camera grid, rows x columns.
    pub grid: (usize, usize),
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, rows.
    pub height: u32,
    /// Attributes of the root group under `mcam` (plan, identity, geometry, truth); the sink
    /// sets the format and its own bookkeeping fields.
    pub attributes: Attributes,
    /// Whether an existing store at `path` is replaced (`--force`) or refused.
    pub overwrite: Overwrite,
    /// How the raw frames are compressed.
    pub compression: Compression,
}

/// How a store's raw frames are written (`mcam acquire --compress`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "codec")]
pub enum Compression {
    /// As they came (the fastest to write and to read).
    #[default]
    None,
    /// zstd at `level` (1 to 22; 1 is fast, higher levels smaller and slower).
    Zstd {
        /// The zstd level.
        level: i32,
    },
}

impl Compression {
    /// `none`, `zstd` (level 1) or `zstd:LEVEL`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Self::None),
            "zstd" => Ok(Self::Zstd { level: 1 }),
            _ => match s.strip_prefix("zstd:").map(str::parse::<i32>) {
                Some(Ok(level)) if (1..=22).contains(&level) => Ok(Self::Zstd { level }),
                Some(_) => Err(format!("`{s}`: the zstd level must be 1 to 22")),
                None => Err(format!(
                    "`{s}` is not a compression: none, zstd or zstd:LEVEL"
                )),
            },
        }
    }
}

impl StoreConfig {
    /// The store for an acquisition at `path` from `mcam` in `plan`: its grid, frame size and
    /// [`acquisition_attributes`].
    pub fn for_acquisition(
        path: PathBuf,
        mcam: &crate::device::Mcam,
        identity: &crate::device::Identity,
        plan: &crate::plan::Plan,
    ) -> Self {
        Self {
            path,
            grid: mcam.grid(),
            width: plan.width,
            height: plan.height,
            attributes: acquisition_attributes(mcam, identity, plan),
            overwrite: Overwrite::Refuse,
            compression: Compression::None,
        }
    }
}

/// One snapshot's per-camera bookkeeping, row-major over the grid.
struct Bookkeeping {
    complete: Vec<bool>,
    rows_received: Vec<u32>,
    start: Vec<u64>,
    end: Vec<u64>,
    host: Vec<u64>,
    exposure_s: Vec<f64>,
    analogue_gain: Vec<f64>,
    frame_id: u64,
}

/// A Zarr store being written, as a snapshot sink.
pub struct ZarrSink {
    path: PathBuf,
    grid: (usize, usize),
    width: u32,
    height: u32,
    group: Group<FilesystemStore>,
    raw: Array<FilesystemStore>,
    per_snapshot: Vec<Array<FilesystemStore>>,
    frame_id: Array<FilesystemStore>,
    /// The organisms' ground truth, made with the first snapshot that has one.
    organisms: Option<Array<FilesystemStore>>,
    written: u64,
    attributes: Attributes,
    buf: Vec<u8>,
    /// The store's claim: its writer's lock, held while the sink lives.
    _claim: StoreClaim,
}

impl std::fmt::Debug for ZarrSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZarrSink")
            .field("path", &self.path)
            .field("written", &self.written)
            .finish_non_exhaustive()
    }
}

const PER_SNAPSHOT: &[&str] = &[
    "rows_received",
    "timestamp_cycles",
    "end_cycles",
    "host_time_ns",
    "complete",
    "exposure_s",
    "analogue_gain",
];

impl ZarrSink {
    /// Create the store and write its metadata (zero frames so far).
    pub fn create(config: StoreConfig) -> Result<Self, StoreError> {
        let path = config.path.clone();
        if config.width == 0 || config.height == 0 || config.grid.0 == 0 || config.grid.1 == 0 {
            return Err(StoreError::invalid(&path, "empty frame size or grid"));
        }
        // Claimed exclusively (a second writer fails here, naming this one), before any write.
        let claim = StoreClaim::new(&path, config.overwrite)
            .map_err(|e| StoreError::invalid(&path, e.reason()))?;
        let store = Arc::new(FilesystemStore::new(&path).map_err(|e| StoreError::zarr(&path, e))?);
        let mut attributes = config.attributes.clone();
        attributes.format = FORMAT.into();
        // The clock of `timestamp_cycles` and `end_cycles`: the FPGA's counter.
        attributes.timestamp_hz = crate::plan::PIXEL_RATE_HZ;
        attributes.frames_written = 0;
        attributes.finished = false;
        let mut attrs = Map::new();
        attrs.insert("mcam".into(), Value::Object(attributes.to_map()));
        let group = GroupBuilder::new()
            .attributes(attrs)
            .build(store.clone(), "/")
            .map_err(|e| StoreError::zarr(&path, e))?;
        group
            .store_metadata()
            .map_err(|e| StoreError::zarr(&path, e))?;
        let (r, c) = (config.grid.0 as u64, config.grid.1 as u64);
        let (w, h) = (u64::from(config.width), u64::from(config.height));
        // The sensor's colour filter layout: the simulator's RGGB unless the attributes name one.
        let bayer = config
            .attributes
            .bayer_pattern
            .clone()
            .unwrap_or_else(|| "RGGB".into());
        let mut raw = ArrayBuilder::new(
            vec![0, r, c, h, w],
            vec![1, r.min(1), c.min(1), h, w],
            data_type::uint8(),
            0u8,
        );
        if let Compression::Zstd { level } = config.compression {
            raw.bytes_to_bytes_codecs(vec![Arc::new(zarrs::array::codec::ZstdCodec::new(
                level, false,
            ))]);
        }
        let raw = raw
        .dimension_names(Some(["frame", "image_y", "image_x", "y", "x"]))
        .attributes(
            json!({"description": format!("raw Bayer frames, {bayer}, 8 bits"), "pixel_format": "RAW8", "bayer_pattern": bayer})
                .as_object()
                .cloned()
                .unwrap_or_default(),
        )
        .build(store.clone(), "/raw")
        .map_err(|e| StoreError::zarr(&path, e))?;
        raw.store_metadata_opt(&metadata_options())
            .map_err(|e| StoreError::zarr(&path, e))?;
        let mut per_snapshot = Vec::new();
        for name in PER_SNAPSHOT {
            let b = match *name {
                "complete" => ArrayBuilder::new(
                    vec![0, r, c],
                    vec![1, r, c],
                    data_type::bool(),
                    zarrs::array::FillValueMetadata::Bool(false),
                ),
                "rows_received" => {
                    ArrayBuilder::new(vec![0, r, c], vec![1, r, c], data_type::uint32(), 0u32)
                }
                // What each sensor used for the frame; NaN where it is not known.
                "exposure_s" | "analogue_gain" => {
                    ArrayBuilder::new(vec![0, r, c], vec![1, r, c], data_type::float64(), f64::NAN)
                }
                _ => ArrayBuilder::new(vec![0, r, c], vec![1, r, c], data_type::uint64(), 0u64),
            }
            .dimension_names(Some(["frame", "image_y", "image_x"]))
            .build(store.clone(), &format!("/{name}"))
            .map_err(|e| StoreError::zarr(&path, e))?;
            b.store_metadata_opt(&metadata_options())
                .map_err(|e| StoreError::zarr(&path, e))?;
            per_snapshot.push(b);
        }
        let frame_id = ArrayBuilder::new(vec![0], vec![1], data_type::uint64(), 0u64)
            .dimension_names(Some(["frame"]))
            .build(store.clone(), "/frame_id")
            .map_err(|e| StoreError::zarr(&path, e))?;
        frame_id
            .store_metadata_opt(&metadata_options())
            .map_err(|e| StoreError::zarr(&path, e))?;
        Ok(Self {
            path: config.path,
            grid: config.grid,
            width: config.width,
            height: config.height,
            group,
            raw,
            per_snapshot,
            frame_id,
            organisms: None,
            written: 0,
            attributes,
            buf: Vec::new(),
            _claim: claim,
        })
    }

    /// Snapshots written whole.
    pub fn written(&self) -> u64 {
        self.written
    }

    fn err(&self, m: impl std::fmt::Display) -> SinkError {
        StoreError::invalid(&self.path, m.to_string()).into()
    }

    fn zarr_err(&self, e: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> SinkError {
        StoreError::zarr(&self.path, e).into()
    }

    fn grow(&mut self, frames: u64) -> Result<(), SinkError> {
        let (r, c) = (self.grid.0 as u64, self.grid.1 as u64);
        let (w, h) = (u64::from(self.width), u64::from(self.height));
        let mut fail = None;
        for a in self.per_snapshot.iter_mut() {
            if let Err(e) = a.set_shape(vec![frames, r, c]).map(|_| ()) {
                fail = Some(e);
            }
        }
        if let Some(e) = fail {
            return Err(self.zarr_err(e));
        }
        let path = self.path.clone();
        self.raw
            .set_shape(vec![frames, r, c, h, w])
            .map_err(|e| StoreError::zarr(&path, e))?;
        self.frame_id
            .set_shape(vec![frames])
            .map_err(|e| StoreError::zarr(&path, e))?;
        if let Some(a) = self.organisms.as_mut() {
            let mut shape = a.shape().to_vec();
            shape[0] = frames;
            a.set_shape(shape).map_err(|e| StoreError::zarr(&path, e))?;
            let md = a.metadata_opt(&metadata_options());
            let node = a.path().as_str().to_string();
            self.replace_metadata(&node, &md)?;
        }
        // `raw` grows last: its frame dimension is the count of snapshots written whole (after
        // a crash between these writes, the bookkeeping arrays may show one more).
        for a in self
            .per_snapshot
            .iter()
            .chain(std::iter::once(&self.frame_id))
            .chain(std::iter::once(&self.raw))
        {
            let md = a.metadata_opt(&metadata_options());
            self.replace_metadata(a.path().as_str(), &md)?;
        }
        Ok(())
    }

    /// Write a node's `zarr.json` by write-then-rename, so that a crash leaves the old or the
    /// new metadata, never a torn file (the filesystem store truncates and writes in place).
    fn replace_metadata(&self, node: &str, md: &impl serde::Serialize) -> Result<(), SinkError> {
        let dir = self.path.join(node.trim_start_matches('/'));
        let json = serde_json::to_vec_pretty(md).map_err(|e| self.zarr_err(e))?;
        let tmp = dir.join("zarr.json.tmp");
        std::fs::write(&tmp, json)
            .and_then(|()| std::fs::rename(&tmp, dir.join("zarr.json")))
            .map_err(|e| self.err(format!("{}: {e}", dir.display())))
    }

    /// Write snapshot `index`'s per-snapshot chunks (`complete` last), then grow the arrays.
    fn write_bookkeeping(&mut self, index: u64, b: &Bookkeeping) -> Result<(), SinkError> {
        let at = [index, 0, 0];
        let e = |e: zarrs::array::ArrayError| StoreError::zarr(&self.path, e);
        self.per_snapshot[0]
            .store_chunk(&at, &b.rows_received)
            .map_err(e)?;
        self.per_snapshot[1].store_chunk(&at, &b.start).map_err(e)?;
        self.per_snapshot[2].store_chunk(&at, &b.end).map_err(e)?;
        self.per_snapshot[3].store_chunk(&at, &b.host).map_err(e)?;
        self.per_snapshot[5]
            .store_chunk(&at, &b.exposure_s)
            .map_err(e)?;
        self.per_snapshot[6]
            .store_chunk(&at, &b.analogue_gain)
            .map_err(e)?;
        self.per_snapshot[4]
            .store_chunk(&at, &b.complete)
            .map_err(e)?;
        self.frame_id
            .store_chunk(&[index], &[b.frame_id])
            .map_err(e)?;
        self.grow(index + 1)?;
        self.written = index + 1;
        Ok(())
    }

    /// Append one snapshot of a recording made elsewhere (`mcam import`): every camera's raw
    /// frame, row-major over the grid, each `width x height` bytes; all marked complete, with
    /// no timestamps (zeros; the store's attributes say they are absent). `frame_id` is the
    /// source's frame number.
    pub fn write_imported(&mut self, frame_id: u64, frames: &[&[u8]]) -> Result<(), SinkError> {
        let (rows, cols) = self.grid;
        let n = rows * cols;
        let size = self.width as usize * self.height as usize;
        if frames.len() != n {
            return Err(self.err(format!("{} camera frames for a grid of {n}", frames.len())));
        }
        let index = self.written;
        for (c, f) in frames.iter().enumerate() {
            if f.len() != size {
                return Err(self.err(format!("camera {c} has {} bytes, not {size}", f.len())));
            }
            let (gy, gx) = ((c / cols) as u64, (c % cols) as u64);
            self.raw
                .store_chunk(&[index, gy, gx, 0, 0], *f)
                .map_err(|e| self.zarr_err(e))?;
        }
        let book = Bookkeeping {
            complete: vec![true; n],
            rows_received: vec![self.height; n],
            start: vec![0; n],
            end: vec![0; n],
            host: vec![0; n],
            exposure_s: vec![f64::NAN; n],
            analogue_gain: vec![f64::NAN; n],
            frame_id,
        };
        self.write_bookkeeping(index, &book)
    }

    /// Write snapshot `index`'s organism ground truth (the array made on first use).
    fn write_truth(&mut self, index: u64, truth: &[truth::OrganismTruth]) -> Result<(), SinkError> {
        let n = truth.len() as u64;
        let fields = truth::FIELDS.len() as u64;
        if self.organisms.is_none() {
            let kinds: Vec<Value> = self
                .attributes
                .ground_truth
                .as_ref()
                .and_then(|g| g.scene.get("organisms"))
                .and_then(Value::as_array)
                .map(|os| os.iter().map(|o| o["kind"].clone()).collect())
                .unwrap_or_default();
            let store = Arc::new(FilesystemStore::new(&self.path).map_err(|e| self.zarr_err(e))?);
            let a = ArrayBuilder::new(
                vec![index + 1, n, fields],
                vec![1, n.max(1), fields],
                data_type::float64(),
                f64::NAN,
            )
            .dimension_names(Some(["frame", "organism", "field"]))
            .attributes(
                json!({
                    "description": "the organisms' ground truth (the simulator's): each as the camera that saw it best saw it",
                    "fields": truth::FIELDS,
                    "kinds": kinds,
                })
                .as_object()
                .cloned()
                .unwrap_or_default(),
            )
            .build(store, "/organisms")
            .map_err(|e| self.zarr_err(e))?;
            a.store_metadata_opt(&metadata_options())
                .map_err(|e| self.zarr_err(e))?;
            self.organisms = Some(a);
        }
        let path = self.path.clone();
        let Some(a) = self.organisms.as_mut() else {
            return Ok(());
        };
        if a.shape().get(1) != Some(&n) {
            let held = a.shape().get(1).copied().unwrap_or(0);
            return Err(StoreError::invalid(
                &path,
                format!("snapshot {index} has the truth of {n} organisms, the store {held}"),
            )
            .into());
        }
        // Room for this snapshot (the metadata follows in `grow`).
        a.set_shape(vec![index + 1, n, fields])
            .map_err(|e| StoreError::zarr(&path, e))?;
        let data: Vec<f64> = truth.iter().flat_map(|t| t.to_row()).collect();
        a.store_chunk(&[index, 0, 0], &data)
            .map_err(|e| StoreError::zarr(&path, e))?;
        Ok(())
    }

    /// The `mcam` attributes as written so far.
    pub fn attributes(&self) -> &Attributes {
        &self.attributes
    }

    /// Change the `mcam` attributes and mark the store finished (`mcam import`'s end).
    pub fn finish_with(&mut self, update: impl FnOnce(&mut Attributes)) -> Result<(), SinkError> {
        update(&mut self.attributes);
        self.attributes.frames_written = self.written;
        self.attributes.finished = true;
        self.store_attributes()
    }

    /// Write the `mcam` attributes into the root metadata, once.
    fn store_attributes(&mut self) -> Result<(), SinkError> {
        let map = self.attributes.to_map();
        self.group
            .attributes_mut()
            .insert("mcam".into(), Value::Object(map));
        let md = self.group.metadata_opt(&GroupMetadataOptions::default());
        self.replace_metadata("/", &md)
    }
}

impl SnapshotSink for ZarrSink {
    fn write(&mut self, index: u64, s: &Snapshot) -> Result<(), SinkError> {
        if index != self.written {
            return Err(self.err(format!(
                "snapshot {index} arrived when {} were written",
                self.written
            )));
        }
        let (rows, cols) = self.grid;
        let n = rows * cols;
        let (w, h) = (self.width as usize, self.height as usize);
        let mut complete = vec![false; n];
        let mut rows_received = vec![0u32; n];
        let mut start = vec![0u64; n];
        let mut end = vec![0u64; n];
        let mut host = vec![0u64; n];
        for (c, f) in s.frames.iter().enumerate().take(n) {
            let Some(f) = f else { continue };
            let (gy, gx) = ((c / cols) as u64, (c % cols) as u64);
            self.buf.clear();
            self.buf.resize(w * h, 0);
            // A frame of another size than the store's is the stream contradicting the plan
            // (or `replay --size`): an error, not a frame silently left out.
            if usize::from(f.width) != w || usize::from(f.height) != h {
                return Err(self.err(format!(
                    "camera {c} of snapshot {index} sends {}x{} frames; the store holds {w}x{h}",
                    f.width, f.height
                )));
            }
            if f.copy_into(&mut self.buf) {
                self.raw
                    .store_chunk(&[index, gy, gx, 0, 0], &self.buf)
                    .map_err(|e| self.zarr_err(e))?;
            }
            complete[c] = f.is_complete();
            rows_received[c] = f.rows_received();
            start[c] = f.start_cycle.unwrap_or(0);
            end[c] = f.end_cycle.unwrap_or(0);
            host[c] = f.host_time_ns;
        }
        let used = |f: fn(&FrameSettings) -> f64| -> Vec<f64> {
            (0..n)
                .map(|c| {
                    s.settings
                        .get(c)
                        .copied()
                        .flatten()
                        .map_or(f64::NAN, |k| f(&k))
                })
                .collect()
        };
        if !s.truth.is_empty() {
            self.write_truth(index, &s.truth)?;
        }
        let book = Bookkeeping {
            complete,
            rows_received,
            start,
            end,
            host,
            exposure_s: used(|k| k.exposure_s),
            analogue_gain: used(|k| k.analogue_gain),
            frame_id: u64::from(s.frame_id),
        };
        self.write_bookkeeping(index, &book)
    }

    fn finish(&mut self, stats: &AcquireStats) -> Result<(), SinkError> {
        // The timestamps' clock as the stream stated it (the MCAM's until it does).
        let clock = if stats.timestamp_hz > 0.0 {
            stats.timestamp_hz
        } else {
            crate::plan::PIXEL_RATE_HZ
        };
        self.attributes.timestamp_hz = clock;
        self.attributes.acquisition = serde_json::to_value(stats).ok();
        self.attributes.frames_written = self.written;
        self.attributes.finished = true;
        self.store_attributes()
    }
}

/// The root attributes of an acquisition from `mcam` in `plan`: the plan, the identity, the
/// geometry and, in simulation, the ground truth.
pub fn acquisition_attributes(
    mcam: &crate::device::Mcam,
    identity: &crate::device::Identity,
    plan: &crate::plan::Plan,
) -> Attributes {
    // The MCAM's nominal geometry, from its datasheet, unless the backend knows the actual
    // one (the simulator: its cameras' poses and distortion).
    let provenance = mcam.provenance();
    let mut geometry = Geometry::nominal();
    if let Some(cameras) = &provenance.cameras {
        geometry.nominal = false;
        geometry.cameras = Some(cameras.clone());
    }
    Attributes {
        uri: Some(mcam.uri().to_string()),
        identity: Some(identity.clone()),
        plan: PlanRecord::of(plan).ok(),
        // How the sensors were started together (free-run or trigger).
        sync: Some(plan.sync.name().to_string()),
        pixel_rate_hz: Some(crate::plan::PIXEL_RATE_HZ),
        geometry: Some(geometry),
        bayer_pattern: Some(plan.bayer_pattern().name().to_string()),
        ground_truth: provenance.ground_truth.clone(),
        ..Attributes::new()
    }
}
