//! The instrument's mechanical tolerances as the calibration's priors and bounds.
//!
//! Each camera's pose and image scale start at, and are pulled toward, its nominal mounting
//! (the instrument file's offsets, or the grid): a Gaussian prior whose standard deviation is
//! half the tolerance, and a hard bound at the tolerance itself, so that directions the data
//! hardly see (a tilt against a lateral offset, the lens height against the image scale on a
//! flat target) stay where the mechanics put them instead of wandering to whatever fits the
//! noise. Distortion and photometry have loose priors: the data decide them.

use crate::camera::{Camera, CameraParams};
use crate::instrument::Instrument;

use crate::fit::{GEOMETRIC, PARAMS, get, set};

/// Prior standard deviations of k1, k2 and of the decentering p1, p2 (loose: the overlaps see
/// distortion well, and the tolerances say nothing about it).
const DISTORTION_SIGMA: [f64; 4] = [1.0, 0.05, 0.02, 0.02];
/// Prior standard deviation of the photometric terms (loose: only for cameras whose overlap
/// does not see a direction).
const PHOTOMETRIC_SIGMA: f64 = 1.0;

/// Priors and bounds of every camera's parameters.
#[derive(Debug, Clone)]
pub(crate) struct Prior {
    /// Nominal parameters per camera (the prior's mean and the bounds' centre).
    pub(crate) mean: Vec<CameraParams>,
    /// Standard deviation per parameter.
    pub(crate) sigma: [f64; PARAMS],
    /// Bound per parameter (plus or minus about the mean; infinite where there is none).
    pub(crate) bound: [f64; PARAMS],
}

impl Prior {
    /// The priors of `instrument`'s tolerances about the nominal parameters `mean`.
    pub(crate) fn new(instrument: &Instrument, mean: Vec<CameraParams>) -> Self {
        let b = instrument.tolerances.bounds();
        let mut sigma = [PHOTOMETRIC_SIGMA; PARAMS];
        let mut bound = [f64::INFINITY; PARAMS];
        for k in 0..6 {
            sigma[k] = b[k] / 2.0;
            bound[k] = b[k];
        }
        sigma[6] = DISTORTION_SIGMA[0];
        sigma[7] = DISTORTION_SIGMA[1];
        sigma[9] = DISTORTION_SIGMA[2];
        sigma[10] = DISTORTION_SIGMA[3];
        sigma[8] = b[6] / 2.0;
        bound[8] = b[6];
        Self { mean, sigma, bound }
    }

    /// Camera `c`'s parameter `k` relative to its nominal value.
    pub(crate) fn offset(&self, c: usize, p: &CameraParams, k: usize) -> f64 {
        get(p, k) - get(&self.mean[c], k)
    }

    /// Keep camera `c`'s parameters within their bounds.
    pub(crate) fn clamp(&self, c: usize, p: &mut CameraParams) {
        for k in 0..GEOMETRIC {
            if self.bound[k].is_finite() {
                let m = get(&self.mean[c], k);
                let v = get(p, k).clamp(m - self.bound[k], m + self.bound[k]);
                set(p, k, v);
            }
        }
    }

    /// Whether camera `c`'s parameter `k` sits at its bound (within 2 % of it).
    pub(crate) fn at_bound(&self, c: usize, p: &CameraParams, k: usize) -> bool {
        self.bound[k].is_finite() && self.offset(c, p, k).abs() >= 0.98 * self.bound[k]
    }

    /// Move camera `c`'s footprint on the focal plane by `shift` (mm), as the offset search
    /// found it, sharing the move between the lens's lateral offset and its tilt in
    /// proportion to their prior variances (the flat target sees only their sum); each part
    /// within its bound.
    pub(crate) fn shift_footprint(&self, cam: &Camera, p: &mut CameraParams, shift: [f64; 2]) {
        let c = cam.row * cam.instrument.cols + cam.col;
        let (w, h) = cam.instrument.frame;
        let centre = (f64::from(w) / 2.0, f64::from(h) / 2.0);
        let at = |q: &CameraParams| {
            Camera::new(cam.instrument, cam.row, cam.col, *q).to_plane(centre.0, centre.1)
        };
        let base = at(&cam.params);
        // How far the footprint moves per radian of pitch (about y) and of yaw (about x).
        let eps = 1e-5;
        let per = |k: usize| {
            let mut q = cam.params;
            let v = get(&q, k) + eps;
            set(&mut q, k, v);
            let m = at(&q);
            [(m[0] - base[0]) / eps, (m[1] - base[1]) / eps]
        };
        let (per_pitch, per_yaw) = (per(4), per(5));
        for (axis, lateral, tilt, per_tilt) in [(0, 0, 4, per_pitch[0]), (1, 1, 5, per_yaw[1])] {
            let (sl, st) = (self.sigma[lateral], self.sigma[tilt] * per_tilt.abs());
            let share = sl * sl / (sl * sl + st * st).max(1e-30);
            set(p, lateral, get(p, lateral) + shift[axis] * share);
            if per_tilt.abs() > 1e-9 {
                set(
                    p,
                    tilt,
                    get(p, tilt) + shift[axis] * (1.0 - share) / per_tilt,
                );
            }
        }
        self.clamp(c, p);
    }
}
