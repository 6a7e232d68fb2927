//! The direct height method (the baseline the CNN must match): for each frame, the height map
//! that best registers the overlapping views, found by sweeping candidate heights over the
//! composite grid. At each candidate height every composite pixel is projected into the cameras
//! that see it (the orthorectification of Eq. 2, run forward), the views are compared after a
//! normalized high-pass (which removes gain, vignetting and illumination differences), and the
//! disagreement (variance across views) is aggregated over a window: that window is the
//! smoothness prior. The best height per pixel is refined to sub-step precision by a parabola
//! through its neighbours' costs, then by Gauss-Newton steps on the same windowed cost (the
//! Lucas-Kanade step, with the views' derivatives along the parallax: how each view's sample
//! moves with the height), which removes the parabola's pull toward the candidate heights.
//!
//! Each pixel's confidence is how distinct its best height is: `1 - best / runner_up`, with
//! the runner-up the lowest cost more than two steps away from the best (1 for a single sharp
//! minimum, 0 for a tie between two heights, as on texture-poor or repetitive patches or where
//! the views disagree at every height). Pixels fewer than two cameras see, pixels whose
//! confidence is below [`DirectConfig::min_confidence`], and pixels whose best height borders
//! one the views cannot be compared at (a camera's frame ends there: the true height may lie
//! beyond), get no height: NaN, never a filled value. A window's
//! cost is the mean over its pixels that two cameras see at that height.
//!
//! One file, long: the direct method's sweep, refinement and registration of heights share its cost functions.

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
    /// Pixels whose confidence (`1 - best / runner-up cost`) is below this get no height.
    #[serde(default = "default_min_confidence")]
    pub min_confidence: f32,
    /// Gauss-Newton (Lucas-Kanade) refinements of the height after the sweep (0: the
    /// parabola's only).
    #[serde(default = "default_refinements")]
    pub refinements: usize,
}

fn default_refinements() -> usize {
    3
}

fn default_min_confidence() -> f32 {
    0.05
}

impl Default for DirectConfig {
    /// -0.4 to 2.0 mm in 0.1 mm steps, 13 x 13 aggregation, 9 x 9 normalization (at 4x),
    /// three Lucas-Kanade refinements.
    ///
    /// A 0.1 mm step moves neighbouring views 0.14 px against each other at 4x (0.28 px at 2x):
    /// finer than the texture resolves, so the refinements, not the sweep, set the precision.
    /// On the realistic simulator's gauge blocks (2x3, one flat snapshot) 0.05 mm steps with
    /// two refinements gave 9.2 / 26.2 um (accuracy / precision) at 4x and 3.3 / 9.3 um at 2x;
    /// 0.1 mm with three gave 8.7 / 25.4 and 3.3 / 9.4 um in 0.57x and 0.74x the time.
    fn default() -> Self {
        Self {
            h_min: -0.4,
            h_max: 2.0,
            step: 0.1,
            window: 6,
            high_pass: 4,
            min_confidence: default_min_confidence(),
            refinements: default_refinements(),
        }
    }
}

impl DirectConfig {
    /// The defaults for a readout binned `downsample` x: the windows cover the same
    /// millimetres as the 4x defaults (finer readouts resolve the texture over more pixels, and
    /// a window of a few fine pixels holds too little of it to register). The 13 x 13 window
    /// at 4x (0.5 mm) is the precision's: 7 x 7 gave 44.9 um on the realistic simulator's
    /// gauge blocks, 9 x 9 35.3 um, 13 x 13 26.2 um, at the same accuracy (9.2 um).
    pub fn for_readout(downsample: u32) -> Self {
        Self::for_readout_with_window(downsample, Self::default().window)
    }

    /// [`DirectConfig::for_readout`] with an aggregation window of `window_4x` at 4x (scaled
    /// as the defaults are).
    pub fn for_readout_with_window(downsample: u32, window_4x: usize) -> Self {
        let scale = (4 / downsample.clamp(1, 4)) as usize;
        let d = Self::default();
        Self {
            window: window_4x * scale,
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
    /// Heights, mm (NaN where fewer than two cameras see the point, or where no height is
    /// distinct enough to trust).
    pub height: Gray,
    /// Cameras seeing each point (at the lowest height searched).
    pub views: Vec<u8>,
    /// Aggregated cost at the chosen height (lower is better registered; NaN where no height
    /// could be compared).
    pub cost: Gray,
    /// How distinct the chosen height is, 0..1 (0 where fewer than two cameras see it).
    pub confidence: Gray,
}

impl HeightMap {
    /// The heights with every invalid point at `fill` (for backprojecting the composite, which
    /// needs some height everywhere).
    pub fn filled(&self, fill: f32) -> Gray {
        let mut g = self.height.clone();
        for v in &mut g.data {
            if !v.is_finite() {
                *v = fill;
            }
        }
        g
    }
}

/// A pixel's cost at a height fewer than two cameras see it at.
const INVALID: f32 = 4.0;

/// A windowed cost that cannot be had: the pixel itself, or most of its window, is
/// [`INVALID`] at that height.
const UNSEEN: f32 = f32::INFINITY;

/// The least share of a window whose costs are valid for its mean to count.
const MIN_VALID_SHARE: f32 = 0.5;

/// The window mean (radius `r`) of the valid costs of `raw`, where the centre is valid and at
/// least [`MIN_VALID_SHARE`] of the window is; [`UNSEEN`] elsewhere. Near the edge of a
/// camera's frame, where its footprint moves with the height, a plain mean would count the
/// [`INVALID`] placeholder as a bad match at exactly the heights the frame ends at, and push
/// raised points there toward the floor.
fn valid_mean(raw: &Gray, r: usize) -> Gray {
    if !raw.data.contains(&INVALID) {
        return box_mean(raw, r);
    }
    let mut valid = Gray::new(raw.width, raw.height);
    let mut masked = Gray::new(raw.width, raw.height);
    for ((v, m), c) in valid.data.iter_mut().zip(&mut masked.data).zip(&raw.data) {
        if *c != INVALID {
            *v = 1.0;
            *m = *c;
        }
    }
    let share = box_mean(&valid, r);
    let mut out = box_mean(&masked, r);
    for ((o, f), c) in out.data.iter_mut().zip(&share.data).zip(&raw.data) {
        *o = if *c != INVALID && *f >= MIN_VALID_SHARE {
            *o / *f
        } else {
            UNSEEN
        };
    }
    out
}

/// Sweep heights for one frame's images (by camera; `None` for missing cameras).
pub fn reconstruct(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    config: &DirectConfig,
) -> HeightMap {
    reconstruct_in_bands(images, cameras, canvas, config, BAND_PIXELS)
}

/// [`reconstruct`] in bands of at most `band_pixels` pixels ([`in_bands`]).
fn reconstruct_in_bands(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    config: &DirectConfig,
    band_pixels: usize,
) -> HeightMap {
    let normalized = normalize(images, config);
    in_bands(canvas, config, band_pixels, &|band, _| {
        sweep(
            &normalized,
            cameras,
            band,
            config,
            None,
            (config.h_min, config.h_max),
        )
    })
}

/// Canvases larger than this many pixels are searched in bands of rows (a 9 x 6 array at 1x
/// is 146 MP: its search state alone, about 48 bytes a pixel, would be 7 GB).
pub const BAND_PIXELS: usize = 16 << 20;

/// `search` over `canvas`, or, where it is larger than `band_pixels`, over bands of its
/// rows, each with a margin above and below as deep as a height's dependence on its
/// neighbours reaches (the aggregation window once for the sweep and once per refinement),
/// so that a band's own rows get what the whole canvas would give them (to rounding: the
/// band's pixel centres are computed from its own edge). `search` takes the band's canvas and
/// its first row on `canvas`.
fn in_bands(
    canvas: &Canvas,
    config: &DirectConfig,
    band_pixels: usize,
    search: &(dyn Fn(&Canvas, usize) -> HeightMap + Sync),
) -> HeightMap {
    let (w, h) = (canvas.width, canvas.height);
    if w * h <= band_pixels || w == 0 {
        return search(canvas, 0);
    }
    let margin = (config.refinements + 1) * config.window + 8;
    let core = (band_pixels / w)
        .saturating_sub(2 * margin)
        .max(margin)
        .max(1);
    let mut out = HeightMap {
        canvas: *canvas,
        height: canvas.image(),
        views: vec![0; w * h],
        cost: canvas.image(),
        confidence: canvas.image(),
    };
    let mut c0 = 0;
    while c0 < h {
        let c1 = (c0 + core).min(h);
        let (e0, e1) = (c0.saturating_sub(margin), (c1 + margin).min(h));
        let band = Canvas {
            y0: canvas.y0 + e0 as f64 * canvas.pixel_mm,
            height: e1 - e0,
            ..*canvas
        };
        let hm = search(&band, e0);
        let (from, to) = ((c0 - e0) * w..(c1 - e0) * w, c0 * w..c1 * w);
        out.height.data[to.clone()].copy_from_slice(&hm.height.data[from.clone()]);
        out.cost.data[to.clone()].copy_from_slice(&hm.cost.data[from.clone()]);
        out.confidence.data[to.clone()].copy_from_slice(&hm.confidence.data[from.clone()]);
        out.views[to].copy_from_slice(&hm.views[from]);
        c0 = c1;
    }
    out
}

/// Rows `j0..j0 + band.height` of `g` (a whole-canvas image) as the band's image.
fn rows_of(g: &Gray, band: &Canvas, j0: usize) -> Gray {
    let w = g.width;
    Gray {
        width: w,
        height: band.height,
        data: g.data[j0 * w..(j0 + band.height) * w].to_vec(),
    }
}

/// Refine `initial` (heights on `canvas` from another method, the CNN's; NaN where it has
/// none) by the same registration of the views: a sweep of offsets within `reach` mm of it in
/// `config.step`s, the parabola, the confidence and the Lucas-Kanade steps, as
/// [`reconstruct`] does over the whole range. The sweep is about `initial`'s median over the
/// aggregation window (the window shares one offset, so a surface noisy from pixel to pixel
/// would keep its noise; the median also drops isolated outliers and keeps edges). Where
/// `initial` is wrong by more than `reach` over a whole window, it stays wrong (or loses
/// its confidence); the rest is registered to sub-pixel precision.
pub fn refine_heights(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    config: &DirectConfig,
    initial: &Gray,
    reach: f64,
) -> HeightMap {
    let normalized = normalize(images, config);
    let base = window_median(initial, config.window);
    in_bands(canvas, config, BAND_PIXELS, &|band, j0| {
        let rows;
        let base = if band.height == canvas.height {
            &base
        } else {
            rows = rows_of(&base, band, j0);
            &rows
        };
        sweep(
            &normalized,
            cameras,
            band,
            config,
            Some(base),
            (-reach.abs(), reach.abs()),
        )
    })
}

/// The median of `g`'s finite values over a `(2r+1)^2` window, read on a grid of at most
/// 9 x 9 of its pixels (0 where none is finite).
fn window_median(g: &Gray, r: usize) -> Gray {
    let (w, h) = (g.width, g.height);
    let stride = (r / 4).max(1);
    let mut out = Gray::new(w, h);
    out.data
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let mut values = Vec::with_capacity(81);
            for (x, slot) in row.iter_mut().enumerate() {
                values.clear();
                let mut dy = -(r as isize);
                while dy <= r as isize {
                    let yy = y as isize + dy;
                    let mut dx = -(r as isize);
                    while dx <= r as isize {
                        let xx = x as isize + dx;
                        if yy >= 0 && xx >= 0 && (yy as usize) < h && (xx as usize) < w {
                            let v = g.data[yy as usize * w + xx as usize];
                            if v.is_finite() {
                                values.push(v);
                            }
                        }
                        dx += stride as isize;
                    }
                    dy += stride as isize;
                }
                *slot = if values.is_empty() {
                    0.0
                } else {
                    let mid = values.len() / 2;
                    *values.select_nth_unstable_by(mid, f32::total_cmp).1
                };
            }
        });
    out
}

/// Every camera's grey image after the normalized high-pass the views are compared by.
fn normalize(images: &[Option<Gray>], config: &DirectConfig) -> Vec<Option<Gray>> {
    images
        .par_iter()
        .map(|i| {
            i.as_ref()
                .map(|g| normalized_high_pass(g, config.high_pass))
        })
        .collect()
}

/// The sweep over heights `base + offset` (`base` 0 where `None`) for the offsets `range.0`
/// to `range.1` in `config.step`s, then the confidence, the parabola and the refinements.
fn sweep(
    normalized: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    config: &DirectConfig,
    base: Option<&Gray>,
    range: (f64, f64),
) -> HeightMap {
    let levels = ((range.1 - range.0) / config.step).round().max(0.0) as usize + 1;
    let n = canvas.width * canvas.height;
    let mut tracks = vec![Track::default(); n];
    let mut views = vec![0u8; n];
    for k in 0..levels {
        let offset = range.0 + k as f64 * config.step;
        let raw = level_cost(
            normalized,
            cameras,
            canvas,
            base,
            offset,
            if k == 0 { Some(&mut views) } else { None },
        );
        let agg = valid_mean(&raw, config.window);
        tracks
            .par_chunks_mut(4096)
            .zip(agg.data.par_chunks(4096))
            .for_each(|(t, c)| {
                for (t, c) in t.iter_mut().zip(c) {
                    t.push(k, *c);
                }
            });
    }
    let mut height = canvas.image();
    let mut cost = canvas.image();
    let mut confidence = canvas.image();
    for (i, t) in tracks.iter().enumerate() {
        cost.data[i] = if t.best == f32::MAX { f32::NAN } else { t.best };
        height.data[i] = f32::NAN;
        if views[i] < 2 || t.best == f32::MAX {
            continue;
        }
        // A best height next to one the views cannot be compared at (a camera's frame ends
        // there) is not a minimum but the edge of what can be measured: the true height may
        // lie beyond it (a raised body at the rim of the overlap reads as the floor).
        if (t.best_k > 0 && t.prev_at_best == UNSEEN)
            || (t.best_k + 1 < levels && t.next_at_best == UNSEEN)
        {
            continue;
        }
        let runner_up = t.before_best.min(t.after_best);
        let conf = if runner_up == f32::MAX {
            // No other height was tried (a range of five levels or fewer).
            1.0
        } else if runner_up <= 1e-12 {
            // Every height registers perfectly: nothing to register (a blank patch).
            0.0
        } else {
            (1.0 - t.best / runner_up).clamp(0.0, 1.0)
        };
        confidence.data[i] = conf;
        if conf < config.min_confidence {
            continue;
        }
        let (a, b, c) = (t.prev_at_best, t.best, t.next_at_best);
        let denom = a - 2.0 * b + c;
        let parabola = if t.best_k > 0 && t.best_k + 1 < levels && denom > 1e-9 {
            (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let start = base.map_or(0.0, |b| f64::from(b.data[i]));
        height.data[i] =
            (start + range.0 + (t.best_k as f64 + f64::from(parabola)) * config.step) as f32;
    }
    for _ in 0..config.refinements {
        refine(normalized, cameras, canvas, config, &mut height);
    }
    HeightMap {
        canvas: *canvas,
        height,
        views,
        cost,
        confidence,
    }
}

/// One pixel's search so far, level by level: the best cost and its neighbours' (for the
/// parabola), and what the runner-up needs. The runner-up is the lowest cost more than two
/// levels from the best. Levels arrive in order, so it is the lower of the prefix minimum up to
/// three levels below the best (kept when the best was found) and the minimum since three
/// levels above it.
#[derive(Debug, Clone, Copy)]
struct Track {
    best: f32,
    best_k: usize,
    prev_at_best: f32,
    next_at_best: f32,
    /// The previous level's cost.
    previous: f32,
    /// The costs of the last three levels, newest first.
    lagged: [f32; 3],
    /// The minimum over levels up to three below the current one.
    prefix: f32,
    before_best: f32,
    after_best: f32,
}

impl Default for Track {
    fn default() -> Self {
        Self {
            best: f32::MAX,
            best_k: 0,
            prev_at_best: INVALID,
            next_at_best: INVALID,
            previous: INVALID,
            lagged: [INVALID; 3],
            prefix: f32::MAX,
            before_best: f32::MAX,
            after_best: f32::MAX,
        }
    }
}

impl Track {
    /// Take level `k`'s cost `c`.
    fn push(&mut self, k: usize, c: f32) {
        // prefix: the minimum over levels up to k - 3 (lagged[2] holds level k - 3).
        if k >= 3 {
            self.prefix = self.prefix.min(self.lagged[2]);
        }
        if k == self.best_k + 1 {
            self.next_at_best = c;
        }
        if c < self.best {
            self.best = c;
            self.best_k = k;
            self.prev_at_best = if k == 0 { INVALID } else { self.previous };
            self.next_at_best = INVALID;
            self.before_best = self.prefix;
            self.after_best = f32::MAX;
        } else if k >= self.best_k + 3 {
            self.after_best = self.after_best.min(c);
        }
        self.previous = c;
        self.lagged = [c, self.lagged[0], self.lagged[1]];
    }
}

/// One Gauss-Newton step of every pixel's height on the windowed cost: per pixel `n` the
/// views' residuals from their mean `r_v` and their derivatives with the height `g_v` (less
/// their mean), each at that pixel's own height `h_n`. Linearized to the window centre's
/// height (`r(h) = r(h_n) + g (h - h_n)`) and summed over the window as the sweep's cost is,
/// they give `h = (sum(g g h_n) - sum(g r)) / sum(g g)`, at most half a candidate step away.
fn refine(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    config: &DirectConfig,
    height: &mut Gray,
) {
    let mut gr = canvas.image();
    let mut gg = canvas.image();
    let mut ggh = canvas.image();
    let delta = config.step / 4.0;
    // Each camera's footprint over the heights the map holds (padded), as the sweep's.
    let (lo, hi) = height
        .data
        .iter()
        .filter(|h| h.is_finite())
        .fold((f64::MAX, f64::MIN), |(lo, hi), h| {
            (lo.min(f64::from(*h)), hi.max(f64::from(*h)))
        });
    let rects: Vec<Option<[usize; 4]>> = cameras
        .iter()
        .zip(images)
        .map(|(cam, img)| {
            img.as_ref().filter(|_| lo <= hi).map(|_| {
                let [a0, a1, b0, b1] = footprint(cam, canvas, lo);
                let [c0, c1, d0, d1] = footprint(cam, canvas, hi + delta);
                [a0.min(c0), a1.max(c1), b0.min(d0), b1.max(d1)]
            })
        })
        .collect();
    gr.data
        .par_chunks_mut(canvas.width)
        .zip(gg.data.par_chunks_mut(canvas.width))
        .zip(ggh.data.par_chunks_mut(canvas.width))
        .enumerate()
        .for_each(|(j, ((gr_row, gg_row), ggh_row))| {
            let here = on_row(cameras, images, &rects, j);
            let mut values = Vec::with_capacity(cameras.len());
            for i in 0..canvas.width {
                let h = f64::from(height.data[j * canvas.width + i]);
                if !h.is_finite() {
                    continue;
                }
                let (x, y) = canvas.center(i, j);
                values.clear();
                for &(cam, img, i0, i1) in &here {
                    if i < i0 || i >= i1 {
                        continue;
                    }
                    // Where the sample moves with the height (exact geometry), times the
                    // image's gradient there (central differences over a pixel).
                    let (u, v) = cam.project(x, y, h);
                    let (u1, v1) = cam.project(x, y, h + delta);
                    let (du, dv) = ((u1 - u) / delta, (v1 - v) / delta);
                    let s = |a: f64, b: f64| img.sample(a, b);
                    if let (Some(mid), Some(l), Some(r), Some(t), Some(b)) = (
                        s(u, v),
                        s(u - 0.5, v),
                        s(u + 0.5, v),
                        s(u, v - 0.5),
                        s(u, v + 0.5),
                    ) {
                        let g = (r - l) * du as f32 + (b - t) * dv as f32;
                        values.push((mid, g));
                    }
                }
                if values.len() < 2 {
                    continue;
                }
                let m = values.len() as f32;
                let mean = values.iter().map(|v| v.0).sum::<f32>() / m;
                let mean_g = values.iter().map(|v| v.1).sum::<f32>() / m;
                let (mut a, mut b) = (0f32, 0f32);
                for (v, g) in &values {
                    let (r, dg) = (v - mean, g - mean_g);
                    a += dg * r;
                    b += dg * dg;
                }
                gr_row[i] = a / m;
                gg_row[i] = b / m;
                ggh_row[i] = b / m * h as f32;
            }
        });
    let (gr, gg, ggh) = (
        box_mean(&gr, config.window),
        box_mean(&gg, config.window),
        box_mean(&ggh, config.window),
    );
    let limit = (config.step / 2.0) as f32;
    for (k, h) in height.data.iter_mut().enumerate() {
        if h.is_finite() && gg.data[k] > 1e-9 {
            let new = (ggh.data[k] - gr.data[k]) / gg.data[k];
            *h = new.clamp(*h - limit, *h + limit);
        }
    }
}

/// Disagreement of the views of every composite pixel at height `base + offset` (`base` 0
/// where `None`).
fn level_cost(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    base: Option<&Gray>,
    offset: f64,
    views: Option<&mut Vec<u8>>,
) -> Gray {
    let mut out = canvas.image();
    let mut counts = vec![0u8; canvas.width * canvas.height];
    // Each camera only covers part of the composite: its footprint at these heights, padded.
    let (lo, hi) = base.map_or((0.0, 0.0), |b| {
        b.data.iter().fold((f64::MAX, f64::MIN), |(lo, hi), h| {
            (lo.min(f64::from(*h)), hi.max(f64::from(*h)))
        })
    });
    let rects: Vec<Option<[usize; 4]>> = cameras
        .iter()
        .zip(images)
        .map(|(cam, img)| {
            img.as_ref().map(|_| {
                let [a0, a1, b0, b1] = footprint(cam, canvas, lo + offset);
                let [c0, c1, d0, d1] = footprint(cam, canvas, hi + offset);
                [a0.min(c0), a1.max(c1), b0.min(d0), b1.max(d1)]
            })
        })
        .collect();
    out.data
        .par_chunks_mut(canvas.width)
        .zip(counts.par_chunks_mut(canvas.width))
        .enumerate()
        .for_each(|(j, (row, count))| {
            // The cameras whose footprint holds this row, in order (of 54, a few).
            let here = on_row(cameras, images, &rects, j);
            for (i, slot) in row.iter_mut().enumerate() {
                let (x, y) = canvas.center(i, j);
                let h = base.map_or(0.0, |b| f64::from(b.data[j * canvas.width + i])) + offset;
                let (mut s, mut s2, mut m) = (0f32, 0f32, 0u8);
                for &(cam, img, i0, i1) in &here {
                    if i < i0 || i >= i1 {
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

/// The cameras (with their images and first and last columns) whose footprint `rects` hold
/// canvas row `j`, in order.
fn on_row<'a>(
    cameras: &'a [Camera],
    images: &'a [Option<Gray>],
    rects: &[Option<[usize; 4]>],
    j: usize,
) -> Vec<(&'a Camera, &'a Gray, usize, usize)> {
    cameras
        .iter()
        .zip(images)
        .zip(rects)
        .filter_map(|((cam, img), rect)| match (img, rect) {
            (Some(img), Some([i0, i1, j0, j1])) if (*j0..*j1).contains(&j) => {
                Some((cam, img, *i0, *i1))
            }
            _ => None,
        })
        .collect()
}

/// Canvas rectangle `[i0, i1, j0, j1]` holding what `cam` sees at height `h`, padded by 4 px:
/// the bounds of its frame's edge, unprojected at eight points a side (a distorted edge bulges
/// between the corners).
fn footprint(cam: &Camera, canvas: &Canvas, h: f64) -> [usize; 4] {
    let (w, ht) = cam.instrument.frame;
    let (w, ht) = (f64::from(w), f64::from(ht));
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    let edge = (0..=8).flat_map(|k| {
        let t = f64::from(k) / 8.0;
        [(t * w, 0.0), (t * w, ht), (0.0, t * ht), (w, t * ht)]
    });
    for (u, v) in edge {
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::camera::CameraParams;
    use crate::instrument::Instrument;

    /// Smooth random texture: a sum of sines, about 0.1 mm features.
    fn texture(x: f64, y: f64) -> f32 {
        let mut v = 0.0;
        for (k, (fx, fy, ph)) in [
            (31.0, 17.0, 0.3),
            (-23.0, 29.0, 1.1),
            (41.0, -13.0, 2.0),
            (7.0, 47.0, 0.7),
            (53.0, 37.0, 1.9),
        ]
        .iter()
        .enumerate()
        {
            v += (fx * x + fy * y + ph).sin() / (1.0 + k as f64 * 0.3);
        }
        (0.5 + 0.12 * v) as f32
    }

    /// Three ideal cameras in a row at 4x looking at a plane at `h`, textured where `textured`
    /// says and uniform elsewhere.
    fn scene(h: f64, textured: &dyn Fn(f64, f64) -> bool) -> (Vec<Option<Gray>>, Vec<Camera>) {
        let ins = Instrument::mcam(1, 3, (56, 792), 4, (1024, 384));
        let cams: Vec<Camera> = (0..3)
            .map(|c| Camera::new(ins, 0, c, CameraParams::default()))
            .collect();
        let images = cams
            .iter()
            .map(|cam| {
                let mut g = Gray::new(1024, 384);
                for v in 0..384 {
                    for u in 0..1024 {
                        let p = cam.unproject(u as f64 + 0.5, v as f64 + 0.5, h);
                        g.data[v * 1024 + u] = if textured(p[0], p[1]) {
                            texture(p[0], p[1])
                        } else {
                            0.5
                        };
                    }
                }
                Some(g)
            })
            .collect();
        (images, cams)
    }

    /// Heights (mm) in the middle of the composite, where all three cameras overlap.
    fn middle(hm: &HeightMap, keep: &dyn Fn(f64, f64) -> bool) -> Vec<f64> {
        let c = &hm.canvas;
        let mut out = Vec::new();
        for j in (c.height / 4..3 * c.height / 4).step_by(3) {
            for i in (0..c.width).step_by(3) {
                let (x, y) = c.center(i, j);
                if x.abs() < 4.0 && keep(x, y) && hm.views[j * c.width + i] >= 3 {
                    out.push(f64::from(hm.height.data[j * c.width + i]));
                }
            }
        }
        out
    }

    #[test]
    fn heights_between_the_candidate_steps_are_found() {
        // 1.0237 mm lies between the 1.00 and 1.05 mm candidates: without the sub-step
        // refinement every pixel would read one of those, 23.7 or 26.3 um off.
        let h = 1.0237;
        let (images, cams) = scene(h, &|_, _| true);
        let canvas = Canvas::covering(&cams);
        let hm = reconstruct(&images, &cams, &canvas, &DirectConfig::default());
        let mut v = middle(&hm, &|_, _| true);
        assert!(v.len() > 1000, "{}", v.len());
        assert!(v.iter().all(|x| x.is_finite()));
        v.sort_by(f64::total_cmp);
        let median = v[v.len() / 2];
        let within = v.iter().filter(|x| (*x - h).abs() < 0.008).count();
        assert!((median - h).abs() < 0.005, "median {median}");
        assert!(
            within * 10 > v.len() * 9,
            "{within} of {} within 8 um",
            v.len()
        );
    }

    #[test]
    fn a_rough_surface_from_elsewhere_is_registered_to_the_views() {
        // The CNN's heights stand in: 0.17 mm too high, and a band 1.5 mm off (an outlier
        // beyond the reach, which must not be pulled to the surface by the refinement).
        let h = 0.6123;
        let (images, cams) = scene(h, &|_, _| true);
        let canvas = Canvas::covering(&cams);
        let mut initial = canvas.image();
        for j in 0..canvas.height {
            for i in 0..canvas.width {
                let (x, _) = canvas.center(i, j);
                initial.data[j * canvas.width + i] = if (1.0..2.0).contains(&x) {
                    h + 1.5
                } else {
                    h + 0.17
                } as f32;
            }
        }
        let config = DirectConfig::default();
        let hm = refine_heights(&images, &cams, &canvas, &config, &initial, 0.3);
        let off_band = |x: f64, _: f64| !(0.5..2.5).contains(&x);
        let v = middle(&hm, &off_band);
        assert!(v.len() > 1000, "{}", v.len());
        // The full sweep's answer is where the refinement must arrive from 170 um away, pixel
        // by pixel (both sit 5.6 um low here: bilinear resampling's sub-pixel bias, 0.008 px
        // of parallax).
        let full = middle(&reconstruct(&images, &cams, &canvas, &config), &off_band);
        let agree = v
            .iter()
            .zip(&full)
            .filter(|(a, b)| (*a - *b).abs() < 0.002)
            .count();
        assert!(
            agree * 10 > v.len() * 9,
            "{agree} of {} within 2 um",
            v.len()
        );
        let mut sorted = v.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        assert!((median - h).abs() < 0.008, "median {median}");
        // The outlier band stays where the reach leaves it (at least 1.0 mm off) or has no
        // height; it is never reported at the surface.
        let band = middle(&hm, &|x, _| (1.2..1.8).contains(&x));
        assert!(!band.is_empty());
        assert!(
            band.iter().all(|x| !x.is_finite() || (x - h).abs() > 1.0),
            "{:?}",
            band.iter().take(5).collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_canvas_searched_in_bands_gets_the_whole_canvas_heights() {
        // Bands of about 60 rows with their margins (the 1x3 scene's canvas is 300 or so):
        // every band's own rows as the whole canvas's search gives them, to rounding, with
        // the same points seen and trusted.
        let (images, cams) = scene(0.7, &|x, _| x < 2.0);
        let canvas = Canvas::covering(&cams);
        let config = DirectConfig::default();
        let whole = reconstruct(&images, &cams, &canvas, &config);
        let margin = (config.refinements + 1) * config.window + 8;
        let banded = reconstruct_in_bands(
            &images,
            &cams,
            &canvas,
            &config,
            canvas.width * (60 + 2 * margin),
        );
        assert!(canvas.height > 200, "{}", canvas.height);
        assert_eq!(whole.views, banded.views);
        let (mut both, mut one) = (0usize, 0usize);
        for (a, b) in whole.height.data.iter().zip(&banded.height.data) {
            match (a.is_finite(), b.is_finite()) {
                (true, true) => {
                    both += 1;
                    assert!((a - b).abs() < 1e-4, "{a} vs {b}");
                }
                (false, false) => {}
                _ => one += 1,
            }
        }
        assert!(both > 10_000, "{both}");
        assert!(one * 10_000 < both, "{one} of {both} valid in one only");
        for (a, b) in whole.confidence.data.iter().zip(&banded.confidence.data) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
    }

    #[test]
    fn a_raised_surface_at_the_rim_of_an_overlap_is_not_read_as_lower() {
        // A plane 1.6 mm up: each camera's footprint there is smaller than on the focal
        // plane, so at the rims of the overlaps the higher candidate heights project outside
        // a frame. The heights found up to the rims are the plane's (or none): a window that
        // counted the unseen heights as bad matches pulled the rims down.
        let h = 1.6;
        let (images, cams) = scene(h, &|_, _| true);
        let canvas = Canvas::covering(&cams);
        let hm = reconstruct(&images, &cams, &canvas, &DirectConfig::default());
        let (mut found, mut wrong) = (0usize, Vec::new());
        for (k, v) in hm.height.data.iter().enumerate() {
            if v.is_finite() {
                found += 1;
                if (f64::from(*v) - h).abs() > 0.05 {
                    wrong.push((k % canvas.width, k / canvas.width, *v));
                }
            }
        }
        assert!(found > 20_000, "{found}");
        // Left wrong: points at the canvas's rims whose true height no two cameras see, where
        // the best of the heights that can be compared is a guess (1.6 % of the heights here;
        // 6.7 % with the plain window mean).
        assert!(
            wrong.len() * 100 < 3 * found,
            "{} of {found} heights more than 50 um off, e.g. {:?}",
            wrong.len(),
            &wrong[..wrong.len().min(5)]
        );
    }

    #[test]
    fn points_no_view_can_decide_get_no_height() {
        // Left half textured, right half a uniform grey: every height registers it equally.
        let (images, cams) = scene(0.6, &|x, _| x < 0.0);
        let canvas = Canvas::covering(&cams);
        let hm = reconstruct(&images, &cams, &canvas, &DirectConfig::default());
        let textured = middle(&hm, &|x, _| x < -1.0);
        let uniform = middle(&hm, &|x, _| x > 1.0);
        let valid = |v: &[f64]| v.iter().filter(|h| h.is_finite()).count() as f64 / v.len() as f64;
        assert!(valid(&textured) > 0.95, "{}", valid(&textured));
        assert!(valid(&uniform) < 0.05, "{}", valid(&uniform));
        // Unseen points have no height either, and no confidence.
        let k = hm.views.iter().position(|v| *v < 2).unwrap();
        assert!(hm.height.data[k].is_nan() && hm.confidence.data[k] == 0.0);
        // The composite's backprojection still gets a height everywhere.
        assert!(hm.filled(0.0).data.iter().all(|h| h.is_finite()));
    }
}
