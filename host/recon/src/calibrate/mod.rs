//! Calibration from snapshots of a flat textured target: every camera's 6-DoF pose, radial
//! distortion (k1, k2, and decentering p1, p2), image scale (the lens's focus) and 6-term photometric polynomial, by
//! minimizing the stitching loss.
//!
//! The loss is the paper's: backproject every camera into one composite (averaging where views
//! overlap), reproject into each camera, mean squared difference to the measured pixels. It is
//! minimized by alternating steps: with the composite of the *other* cameras held fixed (so a
//! camera cannot register to itself), each camera takes a damped Gauss-Newton (Levenberg-
//! Marquardt) step on its 17 parameters, with the analytic chain rule through bilinear sampling
//! (composite gradient x d(object point)/d(parameter)); then the composite is rebuilt. Coarse to
//! fine: the first levels blur the images and start from an exhaustive search of each camera's
//! lateral offset against its neighbours, so offsets of many pixels are found; later levels use
//! the sharp images. The stitching loss cannot see a motion of the whole array (the composite
//! moves with it), so the mean pose over cameras is held at nominal.
//!
//! The instrument's mechanical tolerances ([`crate::instrument::Tolerances`]) are the priors
//! and bounds of the pose and scale (module `prior`): one flat snapshot leaves a tilt nearly
//! interchangeable with a lateral offset, and the lens height with the image scale, and the
//! tolerances settle those directions. A target raised to a known height ([`RaisedTarget`])
//! measures them. [`report`] says, per camera and parameter, which it was.
//!
//! One file, long: the Levenberg-Marquardt fit, its coarse-to-fine levels and its offset search share their state; the machinery the photometric pass shares is in `crate::fit`, the file format in `crate::calibration`.

// Index loops read as the algebra they implement.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, CameraParams};
use crate::canvas::Canvas;
use crate::image::{Gray, box_mean};
use crate::instrument::Instrument;

mod prior;
pub mod residual;

pub use crate::calibration::report::{CalibrationReport, CameraReport, ParameterReport, Source};
pub use crate::calibration::{Calibration, FORMAT, check, report};
use crate::fit::*;
use prior::Prior;

/// How to calibrate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrateConfig {
    /// Blur radii of the levels, coarse to fine (camera pixels; 0 = sharp).
    pub levels: [usize; 3],
    /// Outer iterations per level.
    pub iterations: usize,
    /// Pixel stride of the samples per camera.
    pub stride: usize,
    /// Search radius of the initial offset search, composite pixels.
    pub search_px: i32,
}

impl Default for CalibrateConfig {
    fn default() -> Self {
        Self {
            levels: [3, 1, 0],
            iterations: 20,
            stride: 2,
            search_px: 40,
        }
    }
}

/// Finite-difference steps of the geometric parameters.
const STEP: [f64; GEOMETRIC] = [
    1e-3, 1e-3, 1e-2, 1e-5, 1e-5, 1e-5, 1e-3, 1e-3, 1e-5, 1e-5, 1e-5,
];

/// [`splat`] of a target at height `h` mm.
fn splat_at(cam: &Camera, img: &Gray, canvas: &Canvas, h: f64) -> (Vec<f32>, Vec<f32>) {
    crate::stitch::splat_camera_at(cam, img, canvas, h)
}

/// A snapshot of the flat target raised to a known height (on a stage) above the focal plane.
///
/// On the focal plane a camera tilted by a small angle and one shifted sideways by that angle
/// times the working distance image the target almost alike, so a single flat snapshot leaves
/// where each lens is (which sets the height scale between neighbours) to the priors. At a
/// height `h` the same error moves the camera's footprint by `h / z` of the shift against its
/// neighbours', which the stitching loss sees.
#[derive(Debug, Clone)]
pub struct RaisedTarget {
    /// Grey images by camera, as the focal-plane snapshot's.
    pub images: Vec<Gray>,
    /// The target's height above the focal plane, mm.
    pub height_mm: f64,
}

/// One snapshot at one level of the calibration: its images and height.
struct Snapshot<'a> {
    images: &'a [Gray],
    h: f64,
}

/// The normal equations of camera `cam` against the composite of the others, over the
/// snapshots `views` (image, the others' composite, height): `J^T J`, `J^T r`, the sum of
/// squared stitching residuals and their count (the flatness rows included in the first two).
fn normal_equations(
    cam: &Camera,
    views: &[(&Gray, &(Gray, Gray), f64)],
    canvas: &Canvas,
    stride: usize,
) -> NormalEquations {
    let mut jtj = [[0f64; PARAMS]; PARAMS];
    let mut jtr = [0f64; PARAMS];
    let mut sse = 0.0;
    let mut count = 0u64;
    let shifted: Vec<Camera> = (0..GEOMETRIC)
        .map(|k| {
            let mut p = cam.params;
            let v = get(&p, k) + STEP[k];
            set(&mut p, k, v);
            Camera::new(cam.instrument, cam.row, cam.col, p)
        })
        .collect();
    let inv_px = 1.0 / canvas.pixel_mm;
    for &(img, others, height) in views {
        let (w, h) = (img.width, img.height);
        for y in (4..h.saturating_sub(4)).step_by(stride) {
            for x in (4..w.saturating_sub(4)).step_by(stride) {
                let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
                let ideal = cam.ideal(u, v);
                let p = cam.toward_lens(cam.plane_of_ideal(ideal), height);
                let (cx, cy) = canvas.to_canvas(p[0], p[1]);
                let Some((c, grad)) = sample_with_weight(&others.0, &others.1, cx, cy) else {
                    continue;
                };
                let g = cam.gain(u, v);
                let r = g * c - f64::from(img.data[y * w + x]);
                let mut j = [0f64; PARAMS];
                for k in 0..GEOMETRIC {
                    // A pose step keeps the ray's direction in the camera (the same
                    // undistortion, bit for bit); only the lens's own steps redo it.
                    let q = if k < POSE {
                        shifted[k].toward_lens(shifted[k].plane_of_ideal(ideal), height)
                    } else {
                        shifted[k].unproject(u, v, height)
                    };
                    let d = [
                        (q[0] - p[0]) * inv_px / STEP[k],
                        (q[1] - p[1]) * inv_px / STEP[k],
                    ];
                    j[k] = g * (grad[0] * d[0] + grad[1] * d[1]);
                }
                let (fw, fh) = (w as f64, h as f64);
                let s = 2.0 * u / fw - 1.0;
                let t = 2.0 * v / fh - 1.0;
                let basis = [1.0, s, t, s * s, s * t, t * t];
                for k in 0..6 {
                    j[GEOMETRIC + k] = c * basis[k];
                }
                for a in 0..PARAMS {
                    jtr[a] += j[a] * r;
                    for b in a..PARAMS {
                        jtj[a][b] += j[a] * j[b];
                    }
                }
                sse += r * r;
                count += 1;
            }
        }
        // Flatness rows: d/dp of (I / (g m) - 1) = -I / (g^2 m) x basis, m held.
        let (mean, _) = corrected_mean(cam, img, stride);
        for y in (4..h.saturating_sub(4)).step_by(stride) {
            for x in (4..w.saturating_sub(4)).step_by(stride) {
                let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
                let g = cam.gain(u, v);
                if g <= 0.2 {
                    continue;
                }
                let i = f64::from(img.data[y * w + x]);
                let r = i / (g * mean) - 1.0;
                let d = -i / (g * g * mean);
                let (s, t) = (2.0 * u / w as f64 - 1.0, 2.0 * v / h as f64 - 1.0);
                let basis = [1.0, s, t, s * s, s * t, t * t];
                for a in 0..6 {
                    jtr[GEOMETRIC + a] += FLATNESS * d * basis[a] * r;
                    for b in a..6 {
                        jtj[GEOMETRIC + a][GEOMETRIC + b] += FLATNESS * d * d * basis[a] * basis[b];
                    }
                }
            }
        }
    }
    for a in 0..PARAMS {
        for b in 0..a {
            jtj[a][b] = jtj[b][a];
        }
    }
    NormalEquations {
        jtj,
        jtr,
        sse,
        count,
    }
}

/// What [`normal_equations`] sums.
pub(crate) struct NormalEquations {
    pub(crate) jtj: [[f64; PARAMS]; PARAMS],
    jtr: [f64; PARAMS],
    pub(crate) sse: f64,
    pub(crate) count: u64,
}

impl NormalEquations {
    /// The residual variance per sample (the noise the priors are weighed against).
    pub(crate) fn noise(&self) -> f64 {
        (self.sse / self.count.max(1) as f64).max(1e-6)
    }
}

/// One damped Gauss-Newton step of camera `c` (`cam`) against the composite of the others,
/// over the snapshots `views` (image, the others' composite, height), under the priors and
/// within the bounds of `prior`.
fn step(
    cam: &Camera,
    c: usize,
    views: &[(&Gray, &(Gray, Gray), f64)],
    canvas: &Canvas,
    stride: usize,
    lambda: f64,
    prior: &Prior,
) -> CameraParams {
    let eq = normal_equations(cam, views, canvas, stride);
    let noise = eq.noise();
    let NormalEquations {
        mut jtj, mut jtr, ..
    } = eq;
    // Gaussian priors about the nominal parameters, weighted by the residual variance (a
    // MAP step).
    for k in 0..PARAMS {
        let w = noise / (prior.sigma[k] * prior.sigma[k]);
        jtj[k][k] += w;
        jtr[k] += w * prior.offset(c, &cam.params, k);
    }
    let mut a = jtj;
    for k in 0..PARAMS {
        a[k][k] += lambda * jtj[k][k].max(1e-12);
    }
    let mut b = jtr.map(|v| -v);
    let mut params = cam.params;
    if solve(&mut a, &mut b) {
        for k in 0..PARAMS {
            if b[k].is_finite() {
                let v = get(&params, k) + b[k];
                set(&mut params, k, v);
            }
        }
    }
    prior.clamp(c, &mut params);
    params
}

/// Hold the mean lateral offset, roll and tilts over cameras at nominal: a motion of the whole
/// array in the plane (or a common tilt, which looks like one) moves the composite with it, so
/// the loss cannot see it. A common axial offset it does see (as a change of disparity).
fn fix_gauge(params: &mut [CameraParams], prior: &Prior) {
    let n = params.len().max(1) as f64;
    for k in [0, 1, 3, 4, 5] {
        let mean = (0..params.len())
            .map(|c| prior.offset(c, &params[c], k))
            .sum::<f64>()
            / n;
        for p in params.iter_mut() {
            set(p, k, get(p, k) - mean);
        }
    }
    // Photometric: the mean gain and a linear brightness ramp over the composite (which shows
    // as the same linear terms in every camera) are invisible.
    for k in 0..3 {
        let mean = params.iter().map(|p| p.photometric[k]).sum::<f64>() / n;
        for p in params.iter_mut() {
            p.photometric[k] -= mean;
        }
    }
    for (c, p) in params.iter_mut().enumerate() {
        prior.clamp(c, p);
    }
}

/// Exhaustive search of each camera's lateral offset against the composite of the others,
/// at the coarsest level: the offset with the smallest mean squared difference.
fn search_offsets(
    instrument: &Instrument,
    prior: &Prior,
    params: &mut [CameraParams],
    images: &[Gray],
    canvas: &Canvas,
    radius: i32,
) {
    let cams = |params: &[CameraParams]| cameras_of(instrument, params);
    // Centre-out: the cameras nearest the middle anchor the others.
    let mut order: Vec<usize> = (0..params.len()).collect();
    let mid = [
        (instrument.rows as f64 - 1.0) / 2.0,
        (instrument.cols as f64 - 1.0) / 2.0,
    ];
    order.sort_by(|&a, &b| {
        let d = |i: usize| {
            let (r, c) = ((i / instrument.cols) as f64, (i % instrument.cols) as f64);
            (r - mid[0]).powi(2) + (c - mid[1]).powi(2)
        };
        d(a).total_cmp(&d(b))
    });
    let parts = Parts::new(
        cams(params)
            .iter()
            .zip(images)
            .map(|(c, i)| splat(c, i, canvas))
            .collect(),
        canvas,
    );
    for &c in order.iter().skip(1) {
        let cameras = cams(params);
        let others = parts.leave_one_out(c, canvas);
        let cam = cameras[c];
        let img = &images[c];
        let px = canvas.pixel_mm;
        let score = |ox: i32, oy: i32| -> f64 {
            let (mut s, mut n) = (0f64, 0u32);
            for y in (4..img.height.saturating_sub(4)).step_by(4) {
                for x in (4..img.width.saturating_sub(4)).step_by(4) {
                    let p = cam.unproject(x as f64 + 0.5, y as f64 + 0.5, 0.0);
                    let (cx, cy) =
                        canvas.to_canvas(p[0] + f64::from(ox) * px, p[1] + f64::from(oy) * px);
                    if let (Some(w), Some(v)) = (others.1.sample(cx, cy), others.0.sample(cx, cy))
                        && w > 0.5
                    {
                        let d = f64::from(v - img.data[y * img.width + x]);
                        s += d * d;
                        n += 1;
                    }
                }
            }
            if n < 200 { f64::MAX } else { s / f64::from(n) }
        };
        let pick = |cands: Vec<(i32, i32)>| {
            cands
                .par_iter()
                .map(|&(ox, oy)| (score(ox, oy), ox, oy))
                .reduce(|| (f64::MAX, 0, 0), |a, b| if b.0 < a.0 { b } else { a })
        };
        // Every second offset over the whole radius, then every offset around the best.
        let coarse = pick(
            (-radius..=radius)
                .step_by(2)
                .flat_map(|dy| (-radius..=radius).step_by(2).map(move |dx| (dx, dy)))
                .collect(),
        );
        let best = pick(
            (-2..=2)
                .flat_map(|dy| (-2..=2).map(move |dx| (coarse.1 + dx, coarse.2 + dy)))
                .collect(),
        );
        if best.0 < f64::MAX {
            // The footprint moves by the offset found: a lateral offset of the lens or a tilt,
            // as the priors share it.
            let shift = [f64::from(best.1) * px, f64::from(best.2) * px];
            prior.shift_footprint(&cam, &mut params[c], shift);
        }
    }
}

/// Bin a grey image `k x k`.
fn bin(img: &Gray, k: usize) -> Gray {
    let (w, h) = (img.width / k, img.height / k);
    let mut out = Gray::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let mut s = 0f32;
            for dy in 0..k {
                for dx in 0..k {
                    s += img.data[(y * k + dy) * img.width + x * k + dx];
                }
            }
            out.data[y * w + x] = s / (k * k) as f32;
        }
    }
    out
}

/// Calibrate from one snapshot (`images` by camera; all must be present).
///
/// Finer readouts (1x, 2x) are first calibrated on images binned to the 4x pixel (the
/// parameters do not depend on the readout), where the offset search covers the same
/// millimetres at a sixteenth of the cost; then refined at their own resolution.
pub fn calibrate(
    instrument: &Instrument,
    images: &[Gray],
    config: &CalibrateConfig,
) -> Calibration {
    let nominal = vec![CameraParams::default(); images.len()];
    calibrate_from(instrument, images, config, &nominal)
}

/// [`calibrate`], starting from `initial` (per camera; e.g. an instrument file's nominal
/// offsets) instead of the nominal grid. The loss before is still the nominal grid's.
pub fn calibrate_from(
    instrument: &Instrument,
    images: &[Gray],
    config: &CalibrateConfig,
    initial: &[CameraParams],
) -> Calibration {
    calibrate_with(instrument, images, &[], config, initial)
}

/// [`calibrate_from`] with further snapshots of the target `raised` to known heights: every
/// snapshot's stitching loss counts, with one set of camera parameters. The losses reported
/// are the focal-plane snapshot's.
pub fn calibrate_with(
    instrument: &Instrument,
    images: &[Gray],
    raised: &[RaisedTarget],
    config: &CalibrateConfig,
    initial: &[CameraParams],
) -> Calibration {
    calibrate_observed(instrument, images, raised, config, initial, &mut |_, _| {})
}

/// How far a calibration is: `progress(done, total)` after each outer iteration of every
/// level, and once more when the parameters' determination (their uncertainties) is done.
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize);

/// Counts the outer iterations of a calibration for its [`Progress`].
struct Ticker<'a> {
    done: usize,
    total: usize,
    progress: Progress<'a>,
}

impl Ticker<'_> {
    fn tick(&mut self) {
        self.done = (self.done + 1).min(self.total);
        (self.progress)(self.done, self.total);
    }
}

/// [`calibrate_with`], saying how far it is through `progress`.
pub fn calibrate_observed(
    instrument: &Instrument,
    images: &[Gray],
    raised: &[RaisedTarget],
    config: &CalibrateConfig,
    initial: &[CameraParams],
    progress: Progress<'_>,
) -> Calibration {
    let initial: Vec<CameraParams> = (0..images.len())
        .map(|i| initial.get(i).copied().unwrap_or_default())
        .collect();
    let nominal = vec![CameraParams::default(); images.len()];
    let prior = Prior::new(instrument, initial.clone());
    let k = (4 / instrument.downsample.max(1)).max(1) as usize;
    let fits = raised
        .iter()
        .map(|r| &r.images[..])
        .chain([images])
        .flatten()
        .all(|i| i.width % k == 0 && i.height % k == 0 && i.width / k > 16 && i.height / k > 16);
    let views: Vec<Snapshot> = [Snapshot { images, h: 0.0 }]
        .into_iter()
        .chain(raised.iter().map(|r| Snapshot {
            images: &r.images,
            h: r.height_mm,
        }))
        .collect();
    let fine = CalibrateConfig {
        levels: [1, 0, 0],
        iterations: (config.iterations / 3).max(2),
        stride: config.stride * k,
        ..*config
    };
    let one_pass = k == 1 || !fits;
    let mut ticker = Ticker {
        done: 0,
        total: config.levels.len() * config.iterations
            + if one_pass {
                0
            } else {
                fine.levels.len() * fine.iterations
            }
            + 1,
        progress,
    };
    (ticker.progress)(0, ticker.total);
    if one_pass {
        let from_nominal = initial.iter().all(|p| *p == CameraParams::default());
        let mut r = refine(
            instrument,
            &views,
            config,
            &prior,
            initial,
            true,
            &mut ticker,
        );
        if !from_nominal {
            r.loss_before = stitching_loss_of(instrument, images, &nominal);
        }
        r.report = Some(determination(
            instrument,
            &views,
            config.stride,
            &prior,
            &r.cameras,
        ));
        ticker.tick();
        return r;
    }
    let coarse_ins = Instrument {
        downsample: instrument.downsample * k as u32,
        frame: (instrument.frame.0 / k as u32, instrument.frame.1 / k as u32),
        ..*instrument
    };
    let binned = |imgs: &[Gray]| -> Vec<Gray> { imgs.par_iter().map(|i| bin(i, k)).collect() };
    let coarse: Vec<(Vec<Gray>, f64)> = [(binned(images), 0.0)]
        .into_iter()
        .chain(raised.iter().map(|r| (binned(&r.images), r.height_mm)))
        .collect();
    let coarse_views: Vec<Snapshot> = coarse
        .iter()
        .map(|(i, h)| Snapshot { images: i, h: *h })
        .collect();
    let first = refine(
        &coarse_ins,
        &coarse_views,
        config,
        &prior,
        initial,
        true,
        &mut ticker,
    );
    let mut r = refine(
        instrument,
        &views,
        &fine,
        &prior,
        first.cameras,
        false,
        &mut ticker,
    );
    r.loss_before = stitching_loss_of(instrument, images, &nominal);
    r.report = Some(determination(
        instrument,
        &views,
        fine.stride,
        &prior,
        &r.cameras,
    ));
    ticker.tick();
    r
}

/// Names, display units and scales (from the parameters' own units) of the geometric
/// parameters, in [`get`]'s order.
const REPORTED: [(&str, &str, f64); GEOMETRIC] = [
    ("dx", "mm", 1.0),
    ("dy", "mm", 1.0),
    ("dz", "mm", 1.0),
    ("roll", "deg", 180.0 / std::f64::consts::PI),
    ("pitch", "deg", 180.0 / std::f64::consts::PI),
    ("yaw", "deg", 180.0 / std::f64::consts::PI),
    ("k1", "", 1.0),
    ("k2", "", 1.0),
    ("scale", "%", 100.0),
    ("p1", "", 1.0),
    ("p2", "", 1.0),
];

/// The calibration report at the parameters found: every camera's normal equations against
/// the others over the sharp snapshots, with the priors, inverted ([`report`]).
fn determination(
    instrument: &Instrument,
    snapshots: &[Snapshot],
    stride: usize,
    prior: &Prior,
    params: &[CameraParams],
) -> CalibrationReport {
    let cameras = cameras_of(instrument, params);
    let canvas = Canvas::covering(&cameras);
    let parts: Vec<Parts> = snapshots
        .iter()
        .map(|s| {
            Parts::new(
                cameras
                    .par_iter()
                    .zip(s.images.par_iter())
                    .map(|(c, i)| splat_at(c, i, &canvas, s.h))
                    .collect(),
                &canvas,
            )
        })
        .collect();
    let tilt = instrument.tolerances.bounds()[4];
    let pp_tolerance =
        instrument.image_distance() * (1.0 + instrument.tolerances.bounds()[6]) * tilt.tan()
            / instrument.pixel_pitch_mm;
    let reports: Vec<CameraReport> = (0..cameras.len())
        .into_par_iter()
        .map(|c| {
            let cam = &cameras[c];
            let others: Vec<(Gray, Gray)> =
                parts.iter().map(|p| p.leave_one_out(c, &canvas)).collect();
            let views: Vec<(&Gray, &(Gray, Gray), f64)> = snapshots
                .iter()
                .zip(&others)
                .map(|(s, o)| (&s.images[c], o, s.h))
                .collect();
            let eq = normal_equations(cam, &views, &canvas, stride);
            let noise = eq.noise();
            let mut info = eq.jtj;
            for a in 0..PARAMS {
                for b in 0..PARAMS {
                    info[a][b] /= noise;
                }
                info[a][a] += 1.0 / (prior.sigma[a] * prior.sigma[a]);
            }
            let covariance_diag: Vec<f64> = (0..GEOMETRIC)
                .map(|k| {
                    let mut a = info;
                    let mut e = [0f64; PARAMS];
                    e[k] = 1.0;
                    if solve(&mut a, &mut e) {
                        e[k].max(0.0)
                    } else {
                        prior.sigma[k] * prior.sigma[k]
                    }
                })
                .collect();
            let parameters = REPORTED
                .iter()
                .enumerate()
                .map(|(k, &(name, unit, scale))| {
                    let var_prior = prior.sigma[k] * prior.sigma[k];
                    let share = (1.0 - covariance_diag[k] / var_prior).clamp(0.0, 1.0);
                    ParameterReport {
                        name: name.into(),
                        unit: unit.into(),
                        value: get(&cam.params, k) * scale,
                        nominal: get(&prior.mean[c], k) * scale,
                        std: covariance_diag[k].sqrt() * scale,
                        tolerance: prior.bound[k].is_finite().then(|| prior.bound[k] * scale),
                        data_share: share,
                        source: Source::of_share(share),
                        at_bound: prior.at_bound(c, &cam.params, k),
                    }
                })
                .collect();
            let lens = cam.lens();
            let (u, v) = cam.project(lens[0], lens[1], 0.0);
            let (px, py) = instrument.array_coords(u, v);
            let (ax, ay) = instrument.array;
            CameraReport {
                row: cam.row,
                col: cam.col,
                parameters,
                principal_point_px: [px - f64::from(ax) / 2.0, py - f64::from(ay) / 2.0],
                principal_point_tolerance_px: pp_tolerance,
                residual_rms: (eq.sse / eq.count.max(1) as f64).sqrt(),
            }
        })
        .collect();
    CalibrationReport::with_warnings(snapshots.iter().map(|s| s.h).collect(), reports)
}

/// The stitching loss of one focal-plane snapshot through cameras with `params`.
pub fn stitching_loss_of(instrument: &Instrument, images: &[Gray], params: &[CameraParams]) -> f64 {
    let cameras = cameras_of(instrument, params);
    let canvas = Canvas::covering(&cameras);
    let opt: Vec<Option<Gray>> = images.iter().cloned().map(Some).collect();
    let (c, _) = crate::stitch::composite(&opt, &cameras, &canvas, None);
    crate::stitch::stitching_loss(&opt, &cameras, &canvas, &c, None)
}

/// The calibration proper at one resolution, from `start`, over `snapshots` (the first on the
/// focal plane: the offset search and the losses reported use it).
fn refine(
    instrument: &Instrument,
    snapshots: &[Snapshot],
    config: &CalibrateConfig,
    prior: &Prior,
    start: Vec<CameraParams>,
    search: bool,
    ticker: &mut Ticker<'_>,
) -> Calibration {
    let images = snapshots[0].images;
    let n = images.len();
    let mut params = start;
    let cams = |params: &[CameraParams]| cameras_of(instrument, params);
    let canvas = Canvas::covering(&cams(&params));
    let loss_of = |params: &[CameraParams], imgs: &[Gray]| -> f64 {
        let cameras = cams(params);
        let opt: Vec<Option<Gray>> = imgs.iter().cloned().map(Some).collect();
        let (c, _) = crate::stitch::composite(&opt, &cameras, &canvas, None);
        crate::stitch::stitching_loss(&opt, &cameras, &canvas, &c, None)
    };
    let loss_before = loss_of(&params, images);
    for (li, &blur) in config.levels.iter().enumerate() {
        let levels: Vec<(Vec<Gray>, f64)> = snapshots
            .iter()
            .map(|s| {
                let imgs = s
                    .images
                    .par_iter()
                    .map(|i| {
                        if blur == 0 {
                            i.clone()
                        } else {
                            box_mean(&box_mean(i, blur), blur)
                        }
                    })
                    .collect();
                (imgs, s.h)
            })
            .collect();
        if li == 0 && search {
            search_offsets(
                instrument,
                prior,
                &mut params,
                &levels[0].0,
                &canvas,
                config.search_px,
            );
        }
        let mut lambda = vec![1e-2; n];
        for _ in 0..config.iterations {
            // Gauss-Seidel: each camera steps against the others as they are now, and its new
            // splat is what the next camera sees (simultaneous steps overshoot: both sides of an
            // overlap would move to meet each other).
            let mut parts: Vec<Parts> = levels
                .iter()
                .map(|(level, h)| {
                    Parts::new(
                        cams(&params)
                            .par_iter()
                            .zip(level.par_iter())
                            .map(|(c, i)| splat_at(c, i, &canvas, *h))
                            .collect(),
                        &canvas,
                    )
                })
                .collect();
            let mut sse = 0.0;
            for c in 0..n {
                let cameras = cams(&params);
                let others: Vec<(Gray, Gray)> =
                    parts.iter().map(|p| p.leave_one_out(c, &canvas)).collect();
                let views: Vec<(&Gray, &(Gray, Gray), f64)> = levels
                    .iter()
                    .zip(&others)
                    .map(|((level, h), o)| (&level[c], o, *h))
                    .collect();
                let before = residual(&cameras[c], &views, &canvas, config.stride);
                let p = step(
                    &cameras[c],
                    c,
                    &views,
                    &canvas,
                    config.stride,
                    lambda[c],
                    prior,
                );
                let moved = Camera::new(*instrument, c / instrument.cols, c % instrument.cols, p);
                let after = residual(&moved, &views, &canvas, config.stride);
                // Levenberg-Marquardt: keep a step only if it helps; otherwise damp harder.
                if after <= before {
                    sse += after;
                    params[c] = p;
                    for (part, (level, h)) in parts.iter_mut().zip(&levels) {
                        part.replace(c, splat_at(&moved, &level[c], &canvas, *h));
                    }
                    lambda[c] = (lambda[c] * 0.5).max(1e-4);
                } else {
                    sse += before;
                    lambda[c] = (lambda[c] * 4.0).min(1e4);
                }
            }
            fix_gauge(&mut params, prior);
            tracing::debug!(target: "recon::calibrate", "level {li} blur {blur}: mean residual {sse:.6}");
            ticker.tick();
        }
    }
    let loss_after = loss_of(&params, images);
    Calibration {
        format: FORMAT.into(),
        instrument: *instrument,
        cameras: params,
        loss_before,
        loss_after,
        photometric_pass: None,
        raised_mm: snapshots[1..].iter().map(|s| s.h).collect(),
        report: None,
    }
}
