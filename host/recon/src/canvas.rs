//! The composite grid: object-plane millimetres to composite pixels, splatting with bilinear
//! weights onto the 4 nearest pixels (accumulating weights, as the reference implementation
//! does), and normalizing.

use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::image::Gray;

/// A composite grid on the focal plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Canvas {
    /// Object `x` of the left edge, mm.
    pub x0: f64,
    /// Object `y` of the top edge, mm.
    pub y0: f64,
    /// Pixel size, mm.
    pub pixel_mm: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl Canvas {
    /// The grid covering every camera's field of view on the focal plane, at the object-side
    /// pixel size of the readout.
    pub fn covering(cameras: &[Camera]) -> Self {
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for c in cameras {
            let (w, h) = c.instrument.frame;
            for (u, v) in [
                (0.0, 0.0),
                (f64::from(w), 0.0),
                (0.0, f64::from(h)),
                (f64::from(w), f64::from(h)),
            ] {
                let p = c.to_plane(u, v);
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        let pixel_mm = cameras
            .first()
            .map_or(0.0384, |c| c.instrument.object_pixel_mm());
        Self {
            x0: lo[0],
            y0: lo[1],
            pixel_mm,
            width: ((hi[0] - lo[0]) / pixel_mm).ceil().max(1.0) as usize,
            height: ((hi[1] - lo[1]) / pixel_mm).ceil().max(1.0) as usize,
        }
    }

    /// Canvas coordinates (pixel centres at `+0.5`) of object point `(x, y)`.
    pub fn to_canvas(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.x0) / self.pixel_mm, (y - self.y0) / self.pixel_mm)
    }

    /// Object point at the centre of canvas pixel `(i, j)`.
    pub fn center(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.x0 + (i as f64 + 0.5) * self.pixel_mm,
            self.y0 + (j as f64 + 0.5) * self.pixel_mm,
        )
    }

    /// A canvas-sized image of zeros.
    pub fn image(&self) -> Gray {
        Gray::new(self.width, self.height)
    }
}

/// Weighted sums being splatted onto a canvas.
#[derive(Debug, Clone)]
pub struct Accumulator {
    /// The grid.
    pub canvas: Canvas,
    sum: Vec<f32>,
    weight: Vec<f32>,
}

impl Accumulator {
    /// An empty accumulator.
    pub fn new(canvas: Canvas) -> Self {
        let n = canvas.width * canvas.height;
        Self {
            canvas,
            sum: vec![0.0; n],
            weight: vec![0.0; n],
        }
    }

    /// Add `value` at canvas coordinates `(cx, cy)` to the 4 nearest pixels.
    pub fn splat(&mut self, cx: f64, cy: f64, value: f32) {
        self.splat_weighted(cx, cy, value, 1.0);
    }

    /// Add `value` with confidence `weight` at `(cx, cy)` to the 4 nearest pixels.
    pub fn splat_weighted(&mut self, cx: f64, cy: f64, value: f32, weight: f32) {
        let (x, y) = (cx - 0.5, cy - 0.5);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let (w, h) = (self.canvas.width as isize, self.canvas.height as isize);
        for (dx, dy, wt) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ] {
            let (i, j) = (x0 as isize + dx, y0 as isize + dy);
            let wt = wt * weight;
            if i >= 0 && j >= 0 && i < w && j < h && wt > 0.0 {
                let k = j as usize * self.canvas.width + i as usize;
                self.sum[k] += wt * value;
                self.weight[k] += wt;
            }
        }
    }

    /// The weighted sums and the weights, per pixel (to combine with other accumulators).
    pub fn into_parts(self) -> (Vec<f32>, Vec<f32>) {
        (self.sum, self.weight)
    }

    /// The averaged image and the accumulated weight per pixel (0 where nothing landed).
    pub fn finish(self) -> (Gray, Gray) {
        let mut img = self.canvas.image();
        let mut wt = self.canvas.image();
        for k in 0..self.sum.len() {
            let w = self.weight[k];
            wt.data[k] = w;
            if w > 1e-6 {
                img.data[k] = self.sum[k] / w;
            }
        }
        (img, wt)
    }
}
