//! The direct height method (the baseline the CNN must match): for each frame, the height map
//! that best registers the overlapping views, found by sweeping candidate heights over the
//! composite grid. At each candidate height every composite pixel is projected into the cameras
//! that see it (the orthorectification of Eq. 2, run forward), the views are compared after a
//! normalized high-pass (which removes gain, vignetting and illumination differences), and the
//! disagreement (variance across views) is aggregated over a window: that window is the
//! smoothness prior. The best height per pixel is refined to sub-step precision by a parabola
//! through its neighbours' costs.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::canvas::Canvas;
use crate::image::{Gray, box_mean, normalized_high_pass};

/// How to search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DirectConfig {
    /// Lowest height tried, mm.
    pub h_min: f64,
    /// Highest height tried, mm.
    pub h_max: f64,
    /// Step between candidate heights, mm.
    pub step: f64,
    /// Aggregation window radius, composite pixels (the smoothness prior).
    pub window: usize,
    /// Normalization window radius, camera pixels.
    pub high_pass: usize,
}

impl Default for DirectConfig {
    /// -0.4 to 2.0 mm in 50 um steps, 7 x 7 aggregation, 9 x 9 normalization.
    fn default() -> Self {
        Self {
            h_min: -0.4,
            h_max: 2.0,
            step: 0.05,
            window: 3,
            high_pass: 4,
        }
    }
}

impl DirectConfig {
    /// The defaults for a readout binned `downsample` x: the windows cover the same
    /// millimetres as the 4x defaults (finer readouts resolve the texture over more pixels, and
    /// a window of a few fine pixels holds too little of it to register).
    pub fn for_readout(downsample: u32) -> Self {
        let scale = (4 / downsample.clamp(1, 4)) as usize;
        let d = Self::default();
        Self {
            window: d.window * scale,
            high_pass: d.high_pass * scale,
            ..d
        }
    }
}

/// A height map on the composite grid.
#[derive(Debug, Clone)]
pub struct HeightMap {
    /// The grid.
    pub canvas: Canvas,
    /// Heights, mm (0 where fewer than two cameras see the point).
    pub height: Gray,
    /// Cameras seeing each point (at the focal plane).
    pub views: Vec<u8>,
    /// Aggregated cost at the chosen height (lower is better registered).
    pub cost: Gray,
}

const INVALID: f32 = 4.0;

/// Sweep heights for one frame's images (by camera; `None` for missing cameras).
pub fn reconstruct(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    config: &DirectConfig,
) -> HeightMap {
    let normalized: Vec<Option<Gray>> = images
        .par_iter()
        .map(|i| {
            i.as_ref()
                .map(|g| normalized_high_pass(g, config.high_pass))
        })
        .collect();
    let levels = ((config.h_max - config.h_min) / config.step)
        .round()
        .max(0.0) as usize
        + 1;
    let n = canvas.width * canvas.height;
    let mut best = vec![f32::MAX; n];
    let mut best_k = vec![0usize; n];
    let mut prev_at_best = vec![INVALID; n];
    let mut next_at_best = vec![INVALID; n];
    let mut previous = vec![INVALID; n];
    let mut views = vec![0u8; n];
    for k in 0..levels {
        let h = config.h_min + k as f64 * config.step;
        let raw = level_cost(
            &normalized,
            cameras,
            canvas,
            h,
            if k == 0 { Some(&mut views) } else { None },
        );
        let agg = box_mean(&raw, config.window);
        for i in 0..n {
            let c = agg.data[i];
            if k == best_k[i] + 1 {
                next_at_best[i] = c;
            }
            if c < best[i] {
                best[i] = c;
                best_k[i] = k;
                prev_at_best[i] = if k == 0 { INVALID } else { previous[i] };
                next_at_best[i] = INVALID;
            }
            previous[i] = c;
        }
    }
    let mut height = canvas.image();
    let mut cost = canvas.image();
    for i in 0..n {
        cost.data[i] = best[i];
        if views[i] < 2 {
            continue;
        }
        let (a, b, c) = (prev_at_best[i], best[i], next_at_best[i]);
        let denom = a - 2.0 * b + c;
        let offset = if best_k[i] > 0 && best_k[i] + 1 < levels && denom > 1e-9 {
            (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        height.data[i] =
            (config.h_min + (best_k[i] as f64 + f64::from(offset)) * config.step) as f32;
    }
    HeightMap {
        canvas: *canvas,
        height,
        views,
        cost,
    }
}

/// Disagreement of the views of every composite pixel at height `h`.
fn level_cost(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    h: f64,
    views: Option<&mut Vec<u8>>,
) -> Gray {
    let mut out = canvas.image();
    let mut counts = vec![0u8; canvas.width * canvas.height];
    // Each camera only covers part of the composite: its footprint at this height, padded.
    let rects: Vec<Option<[usize; 4]>> = cameras
        .iter()
        .zip(images)
        .map(|(cam, img)| img.as_ref().map(|_| footprint(cam, canvas, h)))
        .collect();
    out.data
        .par_chunks_mut(canvas.width)
        .zip(counts.par_chunks_mut(canvas.width))
        .enumerate()
        .for_each(|(j, (row, count))| {
            for (i, slot) in row.iter_mut().enumerate() {
                let (x, y) = canvas.center(i, j);
                let (mut s, mut s2, mut m) = (0f32, 0f32, 0u8);
                for ((cam, img), rect) in cameras.iter().zip(images).zip(&rects) {
                    let (Some(img), Some([i0, i1, j0, j1])) = (img, rect) else {
                        continue;
                    };
                    if i < *i0 || i >= *i1 || j < *j0 || j >= *j1 {
                        continue;
                    }
                    let (u, v) = cam.project(x, y, h);
                    if let Some(val) = img.sample(u, v) {
                        s += val;
                        s2 += val * val;
                        m += 1;
                    }
                }
                count[i] = m;
                *slot = if m >= 2 {
                    let mean = s / f32::from(m);
                    (s2 / f32::from(m) - mean * mean).max(0.0)
                } else {
                    INVALID
                };
            }
        });
    if let Some(v) = views {
        *v = counts;
    }
    out
}

/// Canvas rectangle `[i0, i1, j0, j1]` holding what `cam` sees at height `h`, padded by 4 px.
fn footprint(cam: &Camera, canvas: &Canvas, h: f64) -> [usize; 4] {
    let (w, ht) = cam.instrument.frame;
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for (u, v) in [
        (0.0, 0.0),
        (f64::from(w), 0.0),
        (0.0, f64::from(ht)),
        (f64::from(w), f64::from(ht)),
    ] {
        let p = cam.unproject(u, v, h);
        let (cx, cy) = canvas.to_canvas(p[0], p[1]);
        lo = [lo[0].min(cx), lo[1].min(cy)];
        hi = [hi[0].max(cx), hi[1].max(cy)];
    }
    let clamp = |v: f64, n: usize| v.max(0.0).min(n as f64) as usize;
    [
        clamp(lo[0] - 4.0, canvas.width),
        clamp(hi[0] + 4.0, canvas.width),
        clamp(lo[1] - 4.0, canvas.height),
        clamp(hi[1] + 4.0, canvas.height),
    ]
}
