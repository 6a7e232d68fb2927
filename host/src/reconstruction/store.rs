//! `RECON.zarr`, written and read under the project's write protocol ([`crate::store::output`]).
//!
//! It holds `height` (frame, y, x; float32 mm, NaN where no height was found: fewer than two
//! cameras see the point, or, with `direct`, no height was distinct enough), `confidence`
//! (frame, y, x; float32 0..1: how distinct the chosen height was for `direct`, how well the
//! cameras' own heights agree for `cnn`), `composite` (the RGB composite, backprojected, 0 where
//! the height is NaN), `views` (y, x; uint8: cameras seeing each point), all in composite
//! coordinates, and `done` (frame; bool): set for a frame only after all its chunks are
//! written, so a reader counts a frame only where it is set (the arrays have every frame from
//! the start; the others read as NaN and zeros), so that several processes can each write
//! their own frames of one store ([`ReconWriter::join`], [`super::part`]).
//!
//! Two layouts ([`Layout`]): the default `mcam-recon/2` keeps the height (with the confidence)
//! and the composite (uint8, frame, channel, y, x) as OME-Zarr images with their pyramids,
//! sharded a frame to a shard and compressed ([`super::ome`]), with the coordinates (`t` in
//! seconds, `y` and `x` in mm) beside them; `mcam-recon/1` has every array at the root, the
//! composite float32 (frame, y, x, channel) 0..1, one chunk per frame, uncompressed.
//! Attributes under `recon`: the canvas (origin and pixel size in mm), the calibration, the
//! method and its settings, the source run, and `finished` with `frames_done` when the writer
//! ended. The root metadata also carries every node's metadata (zarr-python's consolidated
//! metadata), rewritten whenever the root is.

use std::path::Path;
use std::sync::Arc;

use recon::canvas::Canvas;
use recon::image::Gray;
use serde_json::{Map, Value, json};

use crate::schema::reconstruction::Attributes;
use zarrs::array::codec::ZstdCodec;
use zarrs::array::{Array, ArrayBuilder, ArrayMetadataOptions, ArraySubset, data_type};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

use super::ome::{self, Image, Layout};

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

/// Where each array of a layout is.
struct Paths {
    height: &'static str,
    confidence: &'static str,
    composite: &'static str,
}

fn paths(layout: Layout) -> Paths {
    match layout {
        Layout::Ome => Paths {
            height: "/height/height",
            confidence: "/height/confidence",
            composite: "/composite/composite",
        },
        Layout::Plain => Paths {
            height: "/height",
            confidence: "/confidence",
            composite: "/composite",
        },
    }
}

/// The arrays of a store.
struct Arrays {
    layout: Layout,
    height: Array<FilesystemStore>,
    confidence: Array<FilesystemStore>,
    composite: Array<FilesystemStore>,
    views: Array<FilesystemStore>,
    done: Array<FilesystemStore>,
    /// The height's halved levels (1, 2, ...; none in the plain layout).
    height_levels: Vec<Array<FilesystemStore>>,
    /// The composite's halved levels.
    composite_levels: Vec<Array<FilesystemStore>>,
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Metadata as `mcam` writes it: without the `_zarrs` attribute every array would otherwise
/// carry (it names the library, and breaks a plain `to_netcdf` of the store in xarray).
fn metadata_options() -> ArrayMetadataOptions {
    ArrayMetadataOptions::default().with_include_zarrs_metadata(false)
}

fn attrs(pairs: &[(&str, &str)]) -> Map<String, Value> {
    pairs
        .iter()
        .map(|(k, v)| ((*k).to_string(), json!(v)))
        .collect()
}

/// Frame times, seconds from the first (NaN where a frame has none).
fn time_coordinate(times: &[f64], frames: u64) -> Vec<f64> {
    (0..frames as usize)
        .map(|f| times.get(f).copied().unwrap_or(f64::NAN))
        .collect()
}

/// Write the coordinate arrays `t`, `y` and `x` (pixel centres) into `group`.
fn coordinates(
    store: &Arc<FilesystemStore>,
    group: &str,
    canvas: &Canvas,
    t: &[f64],
) -> Result<(), BoxError> {
    let axis = |n: usize, origin: f64| -> Vec<f64> {
        (0..n)
            .map(|i| origin + (i as f64 + 0.5) * canvas.pixel_mm)
            .collect()
    };
    let arrays: [(&str, Vec<f64>, Map<String, Value>); 3] = [
        (
            "t",
            t.to_vec(),
            attrs(&[
                ("units", "s"),
                ("long_name", "snapshot start, from the first snapshot's"),
            ]),
        ),
        (
            "y",
            axis(canvas.height, canvas.y0),
            attrs(&[("units", "mm"), ("long_name", "object y (pixel centre)")]),
        ),
        (
            "x",
            axis(canvas.width, canvas.x0),
            attrs(&[("units", "mm"), ("long_name", "object x (pixel centre)")]),
        ),
    ];
    for (name, values, attributes) in arrays {
        let n = values.len() as u64;
        let a = ArrayBuilder::new(vec![n], vec![n.max(1)], data_type::float64(), f64::NAN)
            .dimension_names(Some([name]))
            .attributes(attributes)
            .build(store.clone(), &format!("{group}/{name}"))?;
        a.store_metadata_opt(&metadata_options())?;
        if n > 0 {
            a.store_chunk(&[0], values)?;
        }
    }
    Ok(())
}

/// `data` (`planes` planes of `width x height`) padded with `fill` to `planes` planes of
/// `pw x ph` (a whole shard); as it is where it already fills one.
fn pad<T: Copy>(
    data: &[T],
    planes: usize,
    (width, height): (usize, usize),
    (pw, ph): (usize, usize),
    fill: T,
) -> std::borrow::Cow<'_, [T]> {
    if (pw, ph) == (width, height) {
        return std::borrow::Cow::Borrowed(data);
    }
    let mut out = vec![fill; planes * pw * ph];
    for p in 0..planes {
        for y in 0..height {
            let src = &data[(p * height + y) * width..][..width];
            out[(p * ph + y) * pw..][..width].copy_from_slice(src);
        }
    }
    std::borrow::Cow::Owned(out)
}

/// One OME image array: `frames` frames (of `channels` planes, where given) of
/// `width x height`, a frame to a shard in zstd-compressed subchunks.
#[allow(clippy::too_many_arguments)]
fn image_array(
    store: &Arc<FilesystemStore>,
    path: &str,
    frames: u64,
    channels: Option<u64>,
    (width, height): (usize, usize),
    float: bool,
    attributes: Map<String, Value>,
) -> Result<Array<FilesystemStore>, BoxError> {
    let ((sw, cw), (sh, ch)) = (ome::shard_side(width), ome::shard_side(height));
    let (mut shape, mut shard, mut sub, mut dims) =
        (vec![frames], vec![1], vec![1], vec!["t".to_string()]);
    if let Some(c) = channels {
        shape.push(c);
        shard.push(c);
        sub.push(c);
        dims.push("c".into());
    }
    shape.extend([height as u64, width as u64]);
    shard.extend([sh, sw]);
    sub.extend([ch, cw]);
    dims.extend(["y".into(), "x".into()]);
    let mut b = if float {
        ArrayBuilder::new(shape, shard, data_type::float32(), f32::NAN)
    } else {
        ArrayBuilder::new(shape, shard, data_type::uint8(), 0u8)
    };
    let a = b
        .subchunk_shape(sub)
        .bytes_to_bytes_codecs(vec![Arc::new(ZstdCodec::new(3, false))])
        .dimension_names(Some(dims))
        .attributes(attributes)
        .build(store.clone(), path)?;
    a.store_metadata_opt(&metadata_options())?;
    Ok(a)
}

/// A group with `attributes` at `path`.
fn group(
    store: &Arc<FilesystemStore>,
    path: &str,
    attributes: Map<String, Value>,
) -> Result<(), BoxError> {
    GroupBuilder::new()
        .attributes(attributes)
        .build(store.clone(), path)?
        .store_metadata()?;
    Ok(())
}

/// Create the arrays of a store of `frames` frames on `canvas` in `layout` (the root group is
/// the caller's).
fn create_arrays(
    store: &Arc<FilesystemStore>,
    layout: Layout,
    canvas: &Canvas,
    frames: u64,
    times: &[f64],
) -> Result<Arrays, BoxError> {
    let (w, h) = (canvas.width, canvas.height);
    let p = paths(layout);
    let views = ArrayBuilder::new(
        vec![h as u64, w as u64],
        vec![h as u64, w as u64],
        data_type::uint8(),
        0u8,
    )
    .dimension_names(Some(["y", "x"]))
    .attributes(attrs(&[("long_name", "cameras seeing the point")]))
    .build(store.clone(), "/views")?;
    let done = ArrayBuilder::new(
        vec![frames],
        vec![1],
        data_type::bool(),
        zarrs::array::FillValueMetadata::Bool(false),
    )
    .dimension_names(Some([if layout == Layout::Ome { "t" } else { "frame" }]))
    .attributes(attrs(&[("long_name", "frame written whole")]))
    .build(store.clone(), "/done")?;
    for a in [&views, &done] {
        a.store_metadata_opt(&metadata_options())?;
    }
    let height_attrs = attrs(&[
        ("units", "mm"),
        ("long_name", "height above the focal plane (NaN: not found)"),
    ]);
    let confidence_attrs = attrs(&[("units", "1"), ("long_name", "confidence of the height")]);
    let composite_attrs = attrs(&[("long_name", "RGB composite (0-255)")]);
    let (height, confidence, composite, height_levels, composite_levels) = match layout {
        Layout::Plain => {
            let plane = |name: &str, fill: f32, attributes| {
                ArrayBuilder::new(
                    vec![frames, h as u64, w as u64],
                    vec![1, h as u64, w as u64],
                    data_type::float32(),
                    fill,
                )
                .dimension_names(Some(["frame", "y", "x"]))
                .attributes(attributes)
                .build(store.clone(), name)
            };
            let height = plane(p.height, f32::NAN, height_attrs)?;
            let confidence = plane(p.confidence, 0.0, confidence_attrs)?;
            let composite = ArrayBuilder::new(
                vec![frames, h as u64, w as u64, 3],
                vec![1, h as u64, w as u64, 3],
                data_type::float32(),
                0f32,
            )
            .dimension_names(Some(["frame", "y", "x", "channel"]))
            .attributes(composite_attrs)
            .build(store.clone(), p.composite)?;
            for a in [&height, &confidence, &composite] {
                a.store_metadata_opt(&metadata_options())?;
            }
            (height, confidence, composite, Vec::new(), Vec::new())
        }
        Layout::Ome => {
            let t = time_coordinate(times, frames);
            let dt = ome::frame_interval_s(&t);
            let levels = ome::levels(w, h);
            for image in [Image::Height, Image::Composite] {
                let name = image.name();
                group(
                    store,
                    &format!("/{name}"),
                    ome::image_attributes(image, canvas, levels, dt)?,
                )?;
                group(store, &format!("/{name}/levels"), Map::new())?;
                coordinates(store, &format!("/{name}"), canvas, &t)?;
            }
            coordinates(store, "", canvas, &t)?;
            let height = image_array(
                store,
                p.height,
                frames,
                None,
                (w, h),
                true,
                height_attrs.clone(),
            )?;
            let confidence = image_array(
                store,
                p.confidence,
                frames,
                None,
                (w, h),
                true,
                confidence_attrs,
            )?;
            let composite = image_array(
                store,
                p.composite,
                frames,
                Some(3),
                (w, h),
                false,
                composite_attrs.clone(),
            )?;
            let mut height_levels = Vec::new();
            let mut composite_levels = Vec::new();
            for k in 1..levels {
                let size = ome::level_size(w, h, k);
                height_levels.push(image_array(
                    store,
                    &format!("/height/{}", Image::Height.level_path(k)),
                    frames,
                    None,
                    size,
                    true,
                    height_attrs.clone(),
                )?);
                composite_levels.push(image_array(
                    store,
                    &format!("/composite/{}", Image::Composite.level_path(k)),
                    frames,
                    Some(3),
                    size,
                    false,
                    composite_attrs.clone(),
                )?);
            }
            (
                height,
                confidence,
                composite,
                height_levels,
                composite_levels,
            )
        }
    };
    Ok(Arrays {
        layout,
        height,
        confidence,
        composite,
        views,
        done,
        height_levels,
        composite_levels,
    })
}

/// Open the arrays of the store at `path`, laid out as `layout`.
fn open_arrays(
    store: &Arc<FilesystemStore>,
    layout: Layout,
    canvas: &Canvas,
) -> Result<Arrays, BoxError> {
    let p = paths(layout);
    let open = |name: &str| Array::open(store.clone(), name);
    let mut arrays = Arrays {
        layout,
        height: open(p.height)?,
        confidence: open(p.confidence)?,
        composite: open(p.composite)?,
        views: open("/views")?,
        done: open("/done")?,
        height_levels: Vec::new(),
        composite_levels: Vec::new(),
    };
    if layout == Layout::Ome {
        for k in 1..ome::levels(canvas.width, canvas.height) {
            arrays
                .height_levels
                .push(open(&format!("/height/{}", Image::Height.level_path(k)))?);
            arrays.composite_levels.push(open(&format!(
                "/composite/{}",
                Image::Composite.level_path(k)
            ))?);
        }
    }
    Ok(arrays)
}

/// The root `zarr.json` of a store: its attributes, and (zarr-python's consolidated metadata)
/// the metadata of every node below it, read back from their files.
fn root_metadata(path: &Path, attributes: &Attributes) -> Result<Vec<u8>, ReconError> {
    let mut nodes = Map::new();
    let mut stack = vec![path.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let entries = std::fs::read_dir(&dir).map_err(|e| file_err(&dir, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| file_err(&dir, e))?;
            let p = entry.path();
            // Only the nodes: chunk folders (`c`) and lock files hold no metadata.
            if !p.is_dir() || p.file_name().is_some_and(|n| n == "c") {
                continue;
            }
            let md = p.join("zarr.json");
            if md.is_file() {
                let text = std::fs::read(&md).map_err(|e| file_err(&md, e))?;
                let value: Value = serde_json::from_slice(&text).map_err(|e| file_err(&md, e))?;
                if let Ok(rel) = p.strip_prefix(path) {
                    let key = rel
                        .components()
                        .map(|c| c.as_os_str().to_string_lossy().into_owned())
                        .collect::<Vec<_>>()
                        .join("/");
                    nodes.insert(key, value);
                }
                stack.push(p);
            }
        }
    }
    let md = json!({
        "zarr_format": 3,
        "node_type": "group",
        "attributes": {"recon": attributes.to_map()},
        "consolidated_metadata": {
            "kind": "inline",
            "must_understand": false,
            "metadata": nodes,
        },
    });
    serde_json::to_vec_pretty(&md).map_err(|e| file_err(path, e))
}

/// A `RECON.zarr` being written: the whole of it, or some of its frames.
pub struct ReconWriter {
    claim: Held,
    attributes: Attributes,
    canvas: Canvas,
    arrays: Arrays,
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
    /// the claimed store, laid out as `layout`, the frames' start times `times` (seconds from
    /// the first; NaN where unknown) as its time coordinate (the format, `finished` and
    /// `frames_done` are the writer's).
    pub fn create(
        claim: StoreClaim,
        mut attributes: Attributes,
        frames: u64,
        layout: Layout,
        times: &[f64],
    ) -> Result<Self, ReconError> {
        let canvas = attributes.canvas;
        let path = claim.path().to_path_buf();
        let err = |e: BoxError| ReconError::Store(StoreError::zarr(&path, e));
        let store = Arc::new(FilesystemStore::new(&path).map_err(|e| err(e.into()))?);
        attributes.format = Some(layout.format().into());
        attributes.finished = false;
        attributes.frames_done = 0;
        let mut root = Map::new();
        root.insert("recon".into(), Value::Object(attributes.to_map()));
        group(&store, "/", root).map_err(err)?;
        let arrays = create_arrays(&store, layout, &canvas, frames, times).map_err(err)?;
        let mut writer = Self {
            claim: Held::Whole(claim),
            attributes,
            canvas,
            arrays,
            frames_done: 0,
        };
        writer.publish(false, 0)?;
        Ok(writer)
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
        let layout = layout_of(path, &attributes)?;
        let lock = PartClaim::new(path, part)
            .map_err(|e| ReconError::Store(StoreError::invalid(path, e.reason())))?;
        let err = |e: BoxError| ReconError::Store(StoreError::zarr(path, e));
        let store = Arc::new(FilesystemStore::new(path).map_err(|e| err(e.into()))?);
        let canvas = attributes.canvas;
        let arrays = open_arrays(&store, layout, &canvas).map_err(err)?;
        let frames = arrays.done.shape().first().copied().unwrap_or(0);
        if arrays.height.shape() != [frames, canvas.height as u64, canvas.width as u64] {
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
            canvas,
            arrays,
            frames_done: 0,
        };
        Ok((writer, attributes))
    }

    /// The frames the store has room for.
    pub fn frames(&self) -> u64 {
        self.arrays.done.shape().first().copied().unwrap_or(0)
    }

    /// The frames marked done, ascending.
    pub fn marked_done(&self) -> Result<Vec<u64>, ReconError> {
        Ok(marked(&self.arrays.done))
    }

    /// Clear frame `f`'s done mark (before writing it again).
    pub fn unmark(&self, f: u64) -> Result<(), ReconError> {
        self.arrays
            .done
            .store_chunk(&[f], &[false])
            .map_err(|e| super::unusable(format!("clearing frame {f}'s done mark"), e))
    }

    /// Write frame `f`'s height, confidence and RGB composite planes (0..1), then mark it
    /// done.
    pub fn frame(
        &mut self,
        f: u64,
        height: &Gray,
        confidence: &Gray,
        rgb: &[Gray],
    ) -> Result<(), ReconError> {
        let e = |e: zarrs::array::ArrayError| super::unusable(format!("writing frame {f}"), e);
        let a = &self.arrays;
        let (w, h) = (self.canvas.width, self.canvas.height);
        let n = w * h;
        match a.layout {
            Layout::Plain => {
                a.height.store_chunk(&[f, 0, 0], &height.data).map_err(e)?;
                a.confidence
                    .store_chunk(&[f, 0, 0], &confidence.data)
                    .map_err(e)?;
                let mut interleaved = vec![0f32; n * 3];
                for (c, plane) in rgb.iter().enumerate().take(3) {
                    for (k, v) in plane.data.iter().enumerate().take(n) {
                        interleaved[k * 3 + c] = *v;
                    }
                }
                a.composite
                    .store_chunk(&[f, 0, 0, 0], &interleaved)
                    .map_err(e)?;
            }
            Layout::Ome => {
                let shard = |(w, h): (usize, usize)| {
                    (ome::shard_side(w).0 as usize, ome::shard_side(h).0 as usize)
                };
                let mut planes = vec![0u8; n * 3];
                for (c, plane) in rgb.iter().enumerate().take(3) {
                    for (o, v) in planes[c * n..(c + 1) * n].iter_mut().zip(&plane.data) {
                        *o = ome::to_u8(*v);
                    }
                }
                let store = |array: &Array<FilesystemStore>, data: &[f32], size: (usize, usize)| {
                    array.store_chunk(&[f, 0, 0], &pad(data, 1, size, shard(size), f32::NAN)[..])
                };
                store(&a.height, &height.data, (w, h)).map_err(e)?;
                let conf = pad(&confidence.data, 1, (w, h), shard((w, h)), 0.0);
                a.confidence.store_chunk(&[f, 0, 0], &conf[..]).map_err(e)?;
                a.composite
                    .store_chunk(
                        &[f, 0, 0, 0],
                        &pad(&planes, 3, (w, h), shard((w, h)), 0u8)[..],
                    )
                    .map_err(e)?;
                let (mut hl, mut cl, mut size) = (height.data.clone(), planes, (w, h));
                for (ha, ca) in a.height_levels.iter().zip(&a.composite_levels) {
                    let (next, w2, h2) = ome::halve_f32(&hl, size.0, size.1);
                    let (next_c, _, _) = ome::halve_u8(&cl, 3, size.0, size.1);
                    size = (w2, h2);
                    store(ha, &next, size).map_err(e)?;
                    ca.store_chunk(&[f, 0, 0, 0], &pad(&next_c, 3, size, shard(size), 0u8)[..])
                        .map_err(e)?;
                    (hl, cl) = (next, next_c);
                }
            }
        }
        // Last: the frame counts only from here on.
        a.done.store_chunk(&[f], &[true]).map_err(e)?;
        self.frames_done += 1;
        Ok(())
    }

    /// Write the cameras seeing each point.
    pub fn views(&self, views: &[u8]) -> Result<(), ReconError> {
        self.arrays
            .views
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
        let bytes = root_metadata(&path, &self.attributes)?;
        crate::store::output::publish(&path.join("zarr.json"), &bytes, Overwrite::Replace)
            .map_err(|e| file_err(&path, e))
    }
}

/// The layout `attributes` (of the store at `path`) name.
fn layout_of(path: &Path, attributes: &Attributes) -> Result<Layout, ReconError> {
    Layout::of(attributes.format.as_deref()).ok_or_else(|| {
        ReconError::Input(format!(
            "{}: `{}` is not a reconstruction format this mcam reads",
            path.display(),
            attributes.format.as_deref().unwrap_or_default()
        ))
    })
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
    arrays: Arrays,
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
        let layout = layout_of(path, &attributes)?;
        let canvas = attributes.canvas;
        let store = Arc::new(FilesystemStore::new(path).map_err(|e| file_err(path, e))?);
        let arrays = open_arrays(&store, layout, &canvas).map_err(|e| {
            ReconError::Input(format!(
                "{} is missing an array of its layout ({}; written by an older mcam, or \
                 interrupted while being created): reconstruct it again ({e})",
                path.display(),
                layout.format()
            ))
        })?;
        let views: Vec<u8> = arrays
            .views
            .retrieve_chunk(&[0, 0])
            .map_err(|e| file_err(path, e))?;
        let shape = arrays.height.shape().to_vec();
        if views.len() != canvas.width * canvas.height
            || shape.len() != 3
            || shape[1..] != [canvas.height as u64, canvas.width as u64]
            || arrays.done.shape() != [shape[0]]
        {
            return Err(ReconError::Input(format!(
                "{}: its height, views and done arrays do not match its canvas",
                path.display()
            )));
        }
        let marked = marked(&arrays.done);
        Ok(Self {
            canvas,
            attributes,
            arrays,
            views,
            done: marked,
            frames: shape[0],
        })
    }

    /// The store's layout.
    pub fn layout(&self) -> Layout {
        self.arrays.layout
    }

    /// The frames not marked done.
    pub fn not_done(&self) -> Vec<u64> {
        (0..self.frames)
            .filter(|f| self.done.binary_search(f).is_err())
            .collect()
    }

    /// Frame `f`'s composite, RGB interleaved (y, x, channel), 0..1.
    pub fn composite(&self, f: u64) -> Result<Vec<f32>, ReconError> {
        let e =
            |e: zarrs::array::ArrayError| super::unusable(format!("the composite of frame {f}"), e);
        match self.arrays.layout {
            Layout::Plain => self
                .arrays
                .composite
                .retrieve_chunk(&[f, 0, 0, 0])
                .map_err(e),
            Layout::Ome => {
                let (w, h) = (self.canvas.width as u64, self.canvas.height as u64);
                let planes: Vec<u8> = self
                    .arrays
                    .composite
                    .retrieve_array_subset(&ArraySubset::new_with_ranges(&[
                        f..f + 1,
                        0..3,
                        0..h,
                        0..w,
                    ]))
                    .map_err(e)?;
                let n = (w * h) as usize;
                let mut out = vec![0f32; n * 3];
                for c in 0..3 {
                    for (k, v) in planes[c * n..(c + 1) * n].iter().enumerate() {
                        out[k * 3 + c] = f32::from(*v) / 255.0;
                    }
                }
                Ok(out)
            }
        }
    }

    /// Frame `f`'s height map, on the canvas.
    pub fn height(&self, f: u64) -> Result<Gray, ReconError> {
        let e =
            |e: zarrs::array::ArrayError| super::unusable(format!("the height of frame {f}"), e);
        let (w, h) = (self.canvas.width as u64, self.canvas.height as u64);
        let data: Vec<f32> = match self.arrays.layout {
            Layout::Plain => self.arrays.height.retrieve_chunk(&[f, 0, 0]).map_err(e)?,
            Layout::Ome => self
                .arrays
                .height
                .retrieve_array_subset(&ArraySubset::new_with_ranges(&[f..f + 1, 0..h, 0..w]))
                .map_err(e)?,
        };
        Ok(Gray {
            width: self.canvas.width,
            height: self.canvas.height,
            data,
        })
    }
}
