//! The OME-Zarr side of `RECON.zarr` (format `mcam-recon/2`, NGFF 0.5): what napari's
//! `ome-zarr` reader needs to show the height map and the composite at their physical scale,
//! and what xarray needs to open them with coordinates and units.
//!
//! Layout of an `mcam-recon/2` store (the plain `mcam-recon/1` layout is in [`super::store`]):
//! - `height/`: an OME-Zarr image (`ome.multiscales`, axes `t, y, x` in seconds and
//!   millimetres) whose level 0 is `height/height` (float32 mm, NaN where no height was found)
//!   and whose halved levels are `height/levels/1`, `height/levels/2`, ... (each the mean of the
//!   2 x 2 pixels below it that have a height); beside it `height/confidence` and the
//!   coordinates `height/t`, `height/y`, `height/x` (so that `xr.open_zarr(store,
//!   group="height")` is a Dataset of the two maps on their coordinates: the levels sit in a
//!   subgroup, which xarray does not read).
//! - `composite/`: the same for the composite, axes `t, c, y, x`, uint8 RGB (`omero` channels
//!   red, green, blue), level 0 `composite/composite`: 0..1 as 0..255, values over 1 (highlights
//!   brighter than the flat field) saturating at 255, as an 8-bit image does; the plain layout
//!   keeps them.
//! - The root: `done`, `views` and the coordinates, and the `recon` attributes.
//!
//! Every image array is sharded one frame to a shard (a frame is written whole, so processes
//! writing different frames never touch one file), in subchunks of at most 1024 x 1024 pixels
//! compressed with zstd.

use ome_zarr_metadata::Validate;
use ome_zarr_metadata::v0_5::{
    Axis, AxisType, AxisUnit, AxisUnitSpace, AxisUnitTime, Channel, Color, CoordinateTransform,
    MultiscaleImage, MultiscaleImageDataset, MultiscaleImageMetadata, OmeFields,
    OmeZarrGroupAttributes, Omero, Window,
};
use recon::canvas::Canvas;
use serde_json::{Map, Value, json};

pub use crate::schema::reconstruction::{FORMAT as FORMAT_PLAIN, FORMAT_OME};

/// The longest side of a subchunk, pixels (4 MiB of heights, 3 MiB of composite).
pub const SUBCHUNK: u64 = 1024;

/// The longest side of the smallest pyramid level, pixels.
pub const SMALLEST_LEVEL: usize = 1024;

/// How a reconstruction store is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Layout {
    /// OME-Zarr images for the height and the composite (`mcam-recon/2`).
    #[default]
    Ome,
    /// Every array at the root, the composite float32 channel-last (`mcam-recon/1`).
    Plain,
}

impl Layout {
    /// The format string the store's attributes carry.
    pub fn format(self) -> &'static str {
        match self {
            Self::Ome => FORMAT_OME,
            Self::Plain => FORMAT_PLAIN,
        }
    }

    /// The layout of a store whose attributes say `format` (none: written before formats were
    /// named, plain).
    pub fn of(format: Option<&str>) -> Option<Self> {
        match format {
            None | Some(FORMAT_PLAIN) => Some(Self::Plain),
            Some(FORMAT_OME) => Some(Self::Ome),
            Some(_) => None,
        }
    }
}

/// The pyramid's levels for a canvas of `width x height`: level 0 and each half of the one
/// before while the longer side is over [`SMALLEST_LEVEL`] (at most 8).
pub fn levels(width: usize, height: usize) -> usize {
    let mut n = 1;
    let (mut w, mut h) = (width, height);
    while w.max(h) > SMALLEST_LEVEL && n < 8 {
        (w, h) = (w.div_ceil(2), h.div_ceil(2));
        n += 1;
    }
    n
}

/// The size of level `k` of a `width x height` canvas.
pub fn level_size(width: usize, height: usize, k: usize) -> (usize, usize) {
    let f = 1usize << k;
    (width.div_ceil(f), height.div_ceil(f))
}

/// The shard and subchunk shape along one side of `n` pixels: the subchunk at most
/// [`SUBCHUNK`], the shard the side rounded up to whole subchunks.
pub fn shard_side(n: usize) -> (u64, u64) {
    let sub = (n as u64).clamp(1, SUBCHUNK);
    ((n as u64).div_ceil(sub) * sub, sub)
}

/// Half of a `width x height` plane: each pixel the mean of the up to 2 x 2 pixels below it
/// that are not NaN (NaN where none is).
pub fn halve_f32(data: &[f32], width: usize, height: usize) -> (Vec<f32>, usize, usize) {
    let (w2, h2) = (width.div_ceil(2), height.div_ceil(2));
    let mut out = vec![f32::NAN; w2 * h2];
    for (y2, row) in out.chunks_exact_mut(w2.max(1)).enumerate() {
        for (x2, o) in row.iter_mut().enumerate() {
            let (mut sum, mut n) = (0f64, 0u32);
            for y in 2 * y2..(2 * y2 + 2).min(height) {
                for x in 2 * x2..(2 * x2 + 2).min(width) {
                    let v = data[y * width + x];
                    if v.is_finite() {
                        sum += f64::from(v);
                        n += 1;
                    }
                }
            }
            if n > 0 {
                *o = (sum / f64::from(n)) as f32;
            }
        }
    }
    (out, w2, h2)
}

/// Half of `planes` planes of `width x height` bytes, one after another: each pixel the
/// rounded mean of the up to 2 x 2 pixels below it.
pub fn halve_u8(
    data: &[u8],
    planes: usize,
    width: usize,
    height: usize,
) -> (Vec<u8>, usize, usize) {
    let (w2, h2) = (width.div_ceil(2), height.div_ceil(2));
    let mut out = vec![0u8; planes * w2 * h2];
    for p in 0..planes {
        let src = &data[p * width * height..(p + 1) * width * height];
        let dst = &mut out[p * w2 * h2..(p + 1) * w2 * h2];
        for (y2, row) in dst.chunks_exact_mut(w2.max(1)).enumerate() {
            for (x2, o) in row.iter_mut().enumerate() {
                let (mut sum, mut n) = (0u32, 0u32);
                for y in 2 * y2..(2 * y2 + 2).min(height) {
                    for x in 2 * x2..(2 * x2 + 2).min(width) {
                        sum += u32::from(src[y * width + x]);
                        n += 1;
                    }
                }
                *o = ((sum + n / 2) / n.max(1)) as u8;
            }
        }
    }
    (out, w2, h2)
}

/// Composite values 0..1 as bytes (0..255, rounded, clamped).
pub fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// What an image is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Image {
    /// The height map: axes `t, y, x`, float32 mm.
    Height,
    /// The composite: axes `t, c, y, x`, uint8 RGB.
    Composite,
}

impl Image {
    /// The image group's name, and its level-0 array's within it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Height => "height",
            Self::Composite => "composite",
        }
    }

    /// The axes' names, in array order.
    pub fn axes(self) -> &'static [&'static str] {
        match self {
            Self::Height => &["t", "y", "x"],
            Self::Composite => &["t", "c", "y", "x"],
        }
    }

    /// The path of level `k` within the image group.
    pub fn level_path(self, k: usize) -> String {
        if k == 0 {
            self.name().to_string()
        } else {
            format!("levels/{k}")
        }
    }
}

/// The `ome` attributes of `image` on `canvas` with `levels` levels, frames `dt_s` seconds
/// apart, checked against the NGFF 0.5 schema's rules (`ome_zarr_metadata`).
pub fn image_attributes(
    image: Image,
    canvas: &Canvas,
    levels: usize,
    dt_s: f64,
) -> Result<Map<String, Value>, String> {
    let axis = |name: &str, r#type: AxisType, unit: Option<AxisUnit>| Axis {
        name: name.into(),
        r#type: Some(r#type),
        unit,
    };
    let mut axes = vec![axis(
        "t",
        AxisType::Time,
        Some(AxisUnit::Time(AxisUnitTime::Second)),
    )];
    if image == Image::Composite {
        axes.push(axis("c", AxisType::Channel, None));
    }
    for name in ["y", "x"] {
        axes.push(axis(
            name,
            AxisType::Space,
            Some(AxisUnit::Space(AxisUnitSpace::Millimeter)),
        ));
    }
    let datasets = (0..levels)
        .map(|k| {
            let p = canvas.pixel_mm * (1u64 << k) as f64;
            let mut scale = vec![dt_s as f32];
            let mut translation = vec![0f32];
            if image == Image::Composite {
                scale.push(1.0);
                translation.push(0.0);
            }
            scale.extend([p as f32, p as f32]);
            translation.extend([(canvas.y0 + 0.5 * p) as f32, (canvas.x0 + 0.5 * p) as f32]);
            MultiscaleImageDataset {
                path: image.level_path(k),
                coordinate_transformations: vec![
                    CoordinateTransform::Scale(scale.into()),
                    CoordinateTransform::Translation(translation.into()),
                ],
            }
        })
        .collect();
    let mut method = Map::new();
    method.insert(
        "description".into(),
        json!(match image {
            Image::Height =>
                "each level the mean of the 2 x 2 pixels below it that have a height (NaN where none has)",
            Image::Composite => "each level the rounded mean of the 2 x 2 pixels below it",
        }),
    );
    let multiscale = MultiscaleImage {
        name: Some(image.name().into()),
        axes,
        datasets,
        coordinate_transformations: None,
        r#type: Some("mean".into()),
        metadata: Some(MultiscaleImageMetadata(method)),
    };
    let omero = (image == Image::Composite).then(|| Omero {
        channels: [
            ("red", 255, 0, 0),
            ("green", 0, 255, 0),
            ("blue", 0, 0, 255),
        ]
        .into_iter()
        .map(|(label, r, g, b)| {
            let mut other = Map::new();
            other.insert("label".into(), json!(label));
            other.insert("active".into(), json!(true));
            Channel {
                color: Color { r, g, b },
                window: Window {
                    min: 0.0,
                    max: 255.0,
                    start: 0.0,
                    end: 255.0,
                },
                other,
            }
        })
        .collect(),
        other: Map::new(),
    });
    let attributes = OmeZarrGroupAttributes {
        ome: OmeFields {
            multiscales: Some(vec![multiscale]),
            omero,
            ..OmeFields::default()
        },
    };
    attributes
        .validate()
        .map_err(|e| format!("the {} image's OME-Zarr metadata: {e}", image.name()))?;
    match serde_json::to_value(&attributes) {
        Ok(Value::Object(m)) => Ok(m),
        Ok(_) | Err(_) => Err(format!(
            "the {} image's OME-Zarr metadata did not serialize",
            image.name()
        )),
    }
}

/// The frame interval for the time axis's scale: the median of the intervals between frames
/// with a time, else 1 s.
pub fn frame_interval_s(times: &[f64]) -> f64 {
    let mut d: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    if d.is_empty() {
        return 1.0;
    }
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn canvas() -> Canvas {
        Canvas {
            x0: -10.0,
            y0: -4.0,
            pixel_mm: 0.02,
            width: 3000,
            height: 1100,
        }
    }

    #[test]
    fn levels_halve_down_to_the_smallest() {
        assert_eq!(levels(1000, 400), 1);
        assert_eq!(levels(1025, 400), 2);
        assert_eq!(levels(3000, 1100), 3);
        assert_eq!(level_size(3000, 1101, 2), (750, 276));
        assert_eq!(levels(11217, 12845), 5);
        assert_eq!(shard_side(736), (736, 736));
        assert_eq!(shard_side(1728), (2048, 1024));
    }

    #[test]
    fn halving_skips_missing_heights_and_keeps_odd_edges() {
        let nan = f32::NAN;
        #[rustfmt::skip]
        let data = [
            1.0, 3.0, 5.0,
            nan, 2.0, nan,
            4.0, 4.0, 7.0,
        ];
        let (out, w, h) = halve_f32(&data, 3, 3);
        assert_eq!((w, h), (2, 2));
        assert_eq!(out[0], 2.0);
        assert_eq!(out[1], 5.0);
        assert_eq!(out[2], 4.0);
        assert_eq!(out[3], 7.0);
        let (out, _, _) = halve_f32(&[nan; 4], 2, 2);
        assert!(out[0].is_nan());
        let (out, w, h) = halve_u8(&[0, 255, 10, 11, 1, 2, 3, 4], 2, 2, 2);
        assert_eq!((w, h), (1, 1));
        assert_eq!(out, vec![69, 3]);
    }

    #[test]
    fn the_image_metadata_is_ngff_0_5_at_the_physical_scale() {
        let m = image_attributes(Image::Composite, &canvas(), 3, 1.0 / 60.0).unwrap();
        let ome = &m["ome"];
        assert_eq!(ome["version"], "0.5");
        let ms = &ome["multiscales"][0];
        let names: Vec<&str> = ms["axes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a["name"].as_str().unwrap())
            .collect();
        assert_eq!(names, ["t", "c", "y", "x"]);
        assert_eq!(ms["axes"][0]["unit"], "second");
        assert_eq!(ms["axes"][3]["unit"], "millimeter");
        let ds = ms["datasets"].as_array().unwrap();
        assert_eq!(ds.len(), 3);
        assert_eq!(ds[0]["path"], "composite");
        assert_eq!(ds[2]["path"], "levels/2");
        let scale = ds[2]["coordinateTransformations"][0]["scale"]
            .as_array()
            .unwrap();
        assert!((scale[3].as_f64().unwrap() - 0.08).abs() < 1e-6);
        let shift = ds[0]["coordinateTransformations"][1]["translation"]
            .as_array()
            .unwrap();
        // The centre of the first pixel.
        assert!((shift[3].as_f64().unwrap() + 9.99).abs() < 1e-5);
        assert!((shift[2].as_f64().unwrap() + 3.99).abs() < 1e-5);
        assert_eq!(ome["omero"]["channels"][0]["color"], "FF0000");
        let h = image_attributes(Image::Height, &canvas(), 1, 0.5).unwrap();
        assert_eq!(
            h["ome"]["multiscales"][0]["axes"].as_array().unwrap().len(),
            3
        );
        assert!(h["ome"].get("omero").is_none());
    }

    #[test]
    fn the_frame_interval_is_the_median_step() {
        assert_eq!(frame_interval_s(&[0.0, 0.5, 1.0, 1.6]), 0.5);
        assert_eq!(frame_interval_s(&[0.0]), 1.0);
        assert_eq!(frame_interval_s(&[f64::NAN, f64::NAN]), 1.0);
    }
}
