//! What a plan means on the object: the size of a frame pixel there, and the composite the
//! grid's overlapping fields make (cameras 13.5 mm apart, the datasheet's nominal optics).

use datasheet::optics::{CAMERA_PITCH_MM, object_pixel_mm};

/// A plan's object-side geometry.
pub(super) struct Geometry {
    /// A frame pixel on the object, mm.
    pub object_pixel_mm: f64,
    /// The composite, pixels.
    pub composite_width: u32,
    /// The composite, pixels.
    pub composite_height: u32,
}

/// The geometry of `grid` cameras reading `width x height` frames at `downsample`.
pub(super) fn geometry(grid: (usize, usize), downsample: u32, width: u32, height: u32) -> Geometry {
    let pixel = object_pixel_mm(downsample);
    let span = |n: usize| (n.saturating_sub(1)) as f64 * CAMERA_PITCH_MM / pixel;
    Geometry {
        object_pixel_mm: pixel,
        composite_width: (span(grid.1) + f64::from(width)).round() as u32,
        composite_height: (span(grid.0) + f64::from(height)).round() as u32,
    }
}
