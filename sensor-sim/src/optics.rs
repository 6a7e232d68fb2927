//! The MCAM array's geometry and optics: 9 x 6 cameras at 13.5 mm pitch, finite-conjugate
//! lenses (f = 26.23 mm, M ~ 0.115, so one 1.1 um sensor pixel sees 9.6 um of the object), with
//! seeded per-camera pose errors, lens distortion, sensor tilt and lighting that stay fixed for a
//! given seed, as a physical instrument's do.
//!
//! Coordinates: object space in millimetres, origin at the array's centre on the focal plane,
//! `x` along the sensors' long axis (the 6-camera direction), `y` along their short axis (the
//! 9-camera direction), heights `h` above the focal plane toward the cameras. Array pixel
//! coordinates `(px, py)` run over the full 4208 x 3120 array, column and row, and increase with
//! object `x` and `y` (the readout is mounted so that images are upright).
//!
//! Projection is a thin-lens pinhole: object distance `u = f (1 + 1/M)`, image distance
//! `v = f (1 + M)`. A point at height `h` is imaged with magnification `v / (u - h)`, so two
//! cameras `p` apart see it displaced by the paper's parallax `dx = h p M / (f (M + 1) - h M)`
//! (object-plane units) without that formula being coded anywhere.
//!
//! # Two camera models
//!
//! Each [`Camera`] carries two layers of imperfection:
//!
//! - the **ideal model** (what the reconstruction's camera model mirrors exactly): the pose
//!   ([`Pose`]: lateral, axial, roll, pitch, yaw) and radial distortion `k1`, `k2`.
//!   [`Camera::object_to_pixel`] and [`Camera::pixel_to_object`] are this model, and only it
//!   (they are [`Camera::object_to_pixel_with`] with [`Effects::NONE`]);
//! - **what a real lens adds** ([`LensErrors`], seeded in [`Array::new`] from the array seed;
//!   magnitudes at the [`ArrayConfig`] defaults, as the largest shift of the four array corners
//!   of the median camera of the default array, `tests/realism.rs`):
//!   - decentering (tangential, Brown-Conrady) distortion `p1`, `p2`, sigma 0.002: 1.8 array
//!     pixels (up to 4 over the 54 cameras);
//!   - a sixth-order radial term `k3` (`x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6)` on normalized
//!     coordinates, where `r` reaches only 0.099 at the corners), sigma 400: 0.7 array pixels
//!     (up to 2.6);
//!   - a sensor tilted against the lens about its two axes, sigma 0.2 deg each (typically
//!     0.1-0.3 deg): 0.9 array pixels (up to 2.6). The image point is where the ray through the
//!     lens centre meets the tilted sensor plane: a keystone that a pose rotation reproduces
//!     only together with a shift of the principal point, which a lateral offset imitates at
//!     one height, not at two. The tilt also tilts the plane in focus, by 0.9 mm of height
//!     across the sensor's width for the median camera ([`Camera::focus_height_with`]), small
//!     against the 9.4 mm depth of field.
//!
//!   [`Camera::object_to_pixel_with`] and [`Camera::pixel_to_object_with`] apply the ones an
//!   [`Effects`] selects: the exact true projection the renderer uses
//!   ([`Effects::ALL`] unless a scene's `[optics]` section switches some off). The order is
//!   pose, then distortion (`k1`, `k2`, `k3`, `p1`, `p2` on the normalized point, exactly
//!   OpenCV's five-coefficient model with `fx = fy = v / pitch` and the principal point at
//!   the array's centre, `(2104, 1560)` here where pixel centres are at `+0.5`, so
//!   `(2103.5, 1559.5)` in OpenCV's convention), then the tilted sensor (not OpenCV's `tauX`/`tauY`
//!   parametrisation: give a peer the true geometry as remap tables built from these).
//!
//!   What the reconstruction's model leaves of each when it fits one camera at heights 0 and
//!   1.5 mm over the 1x crop (`host/recon/tests/realism.rs`): decentering 0.29 px RMS, `k3`
//!   (2 sigma) 0.005 px (a `r^7` term is nearly `r`, `r^3`, `r^5`), sensor tilt 0.17 px.
//!
//! Defocus: [`blur_sigma_mm`] grows the in-focus PSF as `sqrt(1 + (h / z_R)^2)` with
//! `2 z_R` the paper's 9.4 mm depth of field (the blur is `sqrt 2` larger at +-4.7 mm); a
//! scene's `[optics] defocus = false` keeps every height at the in-focus PSF.
//!
//! The per-camera lighting (the LED panel's direction and unevenness at each camera's field)
//! is in [`crate::lighting`].
//!
//! One file, long: a camera's projection, its inverse and its error layers must stay exact inverses of each other, and are tested together.

use ccs::limits::{PIXEL_ARRAY_HEIGHT, PIXEL_ARRAY_WIDTH};

pub use crate::lighting::CameraLight;

pub use datasheet::optics::{
    CAMERA_PITCH_MM, DEPTH_OF_FIELD_MM, FOCAL_MM, MAGNIFICATION, PSF_SIGMA_MM,
};
pub use datasheet::sensor::PIXEL_PITCH_MM;

/// Object distance, lens to focal plane, mm (the datasheet's conjugate).
pub fn object_distance() -> f64 {
    datasheet::optics::object_distance_mm()
}

/// Image distance, lens to sensor, mm (the datasheet's conjugate).
pub fn image_distance() -> f64 {
    datasheet::optics::image_distance_mm()
}

/// Object-space blur (standard deviation, mm) of a point at height `h`: the lens PSF growing
/// as `sqrt(1 + (h / z_R)^2)` away from focus (the paper's depth-of-field fit).
pub fn blur_sigma_mm(h: f64) -> f64 {
    let z_r = DEPTH_OF_FIELD_MM / 2.0;
    PSF_SIGMA_MM * (1.0 + (h / z_r).powi(2)).sqrt()
}

/// Spacing of the exactly undistorted anchors of [`Camera::pixel_rays_with`], array pixels.
pub const RAY_ANCHOR_PX: f64 = 64.0;

/// How a camera deviates from its nominal mounting.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Pose {
    /// Lateral offset, mm.
    pub dx: f64,
    /// Lateral offset, mm.
    pub dy: f64,
    /// Axial offset (toward the object is negative), mm.
    pub dz: f64,
    /// Rotation about the optical axis, radians.
    pub roll: f64,
    /// Tilt about the y axis, radians.
    pub pitch: f64,
    /// Tilt about the x axis, radians.
    pub yaw: f64,
}

/// One camera of the array.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Grid row (0 at the top, along y).
    pub row: usize,
    /// Grid column (along x).
    pub col: usize,
    /// Nominal optical axis position, mm.
    pub center: [f64; 2],
    /// Mounting error.
    pub pose: Pose,
    /// Radial distortion coefficients on normalized image coordinates.
    pub k1: f64,
    /// Fourth-order radial distortion.
    pub k2: f64,
    /// Relative sensitivity (photo-response), about 1.
    pub gain: f64,
    /// The epi-illumination at this camera's field (direction, unevenness): on-axis and even
    /// unless set (by [`Array::new`] or [`Camera::with_light`]).
    pub light: CameraLight,
    /// World-from-camera rotation, row-major.
    rot: [[f64; 3]; 3],
    /// What the real lens adds to the ideal model (none unless set).
    lens: LensErrors,
    /// The tilted sensor plane's axes in the camera frame (from `lens.sensor_tilt`).
    tilt: SensorPlane,
}

/// What a real lens and sensor mounting add to the ideal model (pose, `k1`, `k2`), which the
/// reconstruction's camera model does not represent. All zero is the ideal camera.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LensErrors {
    /// Decentering distortion (Brown-Conrady, OpenCV's `p1`): `dx = 2 p1 x y`,
    /// `dy = p1 (r^2 + 2 y^2)` on normalized coordinates.
    pub p1: f64,
    /// Decentering distortion (OpenCV's `p2`): `dx = p2 (r^2 + 2 x^2)`, `dy = 2 p2 x y`.
    pub p2: f64,
    /// Sixth-order radial distortion (OpenCV's `k3`): the radial factor gains `k3 r^6`.
    pub k3: f64,
    /// Tilt of the sensor plane against the lens, radians: about the sensor's x axis (rows
    /// tilt toward or away from the lens along y) and about its y axis.
    pub sensor_tilt: [f64; 2],
}

/// Which of a camera's [`LensErrors`] a projection applies (the ideal model, pose and
/// `k1`/`k2`, always applies).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Effects {
    /// Decentering distortion `p1`, `p2`.
    pub tangential: bool,
    /// The sixth-order radial term `k3`.
    pub radial_k3: bool,
    /// The sensor's tilt against the lens (keystone and a tilted plane of focus).
    pub sensor_tilt: bool,
}

impl Effects {
    /// The ideal model only: what the reconstruction's camera model mirrors.
    pub const NONE: Self = Self {
        tangential: false,
        radial_k3: false,
        sensor_tilt: false,
    };
    /// Everything the camera has: the true projection.
    pub const ALL: Self = Self {
        tangential: true,
        radial_k3: true,
        sensor_tilt: true,
    };
}

impl Default for Effects {
    /// Everything on, as the instrument is.
    fn default() -> Self {
        Self::ALL
    }
}

/// The tilted sensor plane: its in-plane axes and normal in the camera frame (image side,
/// upright: the untilted sensor is the plane `z = v`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SensorPlane {
    e1: [f64; 3],
    e2: [f64; 3],
    n: [f64; 3],
}

impl SensorPlane {
    /// `Ry(b) Rx(a)` applied to the sensor's axes.
    fn new([a, b]: [f64; 2]) -> Self {
        let (sa, ca) = a.sin_cos();
        let (sb, cb) = b.sin_cos();
        // Columns of Ry(b) Rx(a).
        Self {
            e1: [cb, 0.0, -sb],
            e2: [sb * sa, ca, cb * sa],
            n: [sb * ca, -sa, cb * ca],
        }
    }
}

/// Seeded random numbers for the array (splitmix64: stable across versions and platforms).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.0)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

impl rand::RngCore for Rng {
    fn next_u32(&mut self) -> u32 {
        (Rng::next_u64(self) >> 32) as u32
    }
    fn next_u64(&mut self) -> u64 {
        Rng::next_u64(self)
    }
    fn fill_bytes(&mut self, dst: &mut [u8]) {
        rand::rand_core::impls::fill_bytes_via_next(self, dst);
    }
}

/// The splitmix64 finalizer: a good 64-bit hash.
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Camera {
    /// A camera at a nominal position with a pose error and radial distortion: the ideal model,
    /// with no [`LensErrors`] and even on-axis light (add them with [`Camera::with_lens`] and
    /// [`Camera::with_light`]).
    pub fn new(
        row: usize,
        col: usize,
        center: [f64; 2],
        pose: Pose,
        k1: f64,
        k2: f64,
        gain: f64,
    ) -> Self {
        let (sr, cr) = pose.roll.sin_cos();
        let (sp, cp) = pose.pitch.sin_cos();
        let (sy, cy) = pose.yaw.sin_cos();
        // R = Rz(roll) * Ry(pitch) * Rx(yaw).
        let rot = [
            [cr * cp, cr * sp * sy - sr * cy, cr * sp * cy + sr * sy],
            [sr * cp, sr * sp * sy + cr * cy, sr * sp * cy - cr * sy],
            [-sp, cp * sy, cp * cy],
        ];
        Self {
            row,
            col,
            center,
            pose,
            k1,
            k2,
            gain,
            light: CameraLight::default(),
            rot,
            lens: LensErrors::default(),
            tilt: SensorPlane::new([0.0, 0.0]),
        }
    }

    /// This camera with a real lens's errors (decentering, `k3`, sensor tilt).
    pub fn with_lens(mut self, lens: LensErrors) -> Self {
        self.lens = lens;
        self.tilt = SensorPlane::new(lens.sensor_tilt);
        self
    }

    /// This camera lit by `light`.
    pub fn with_light(mut self, light: CameraLight) -> Self {
        self.light = light;
        self
    }

    /// The lens's errors beyond the ideal model.
    pub fn lens(&self) -> &LensErrors {
        &self.lens
    }

    /// The lens centre in object space.
    pub fn lens_position(&self) -> [f64; 3] {
        [
            self.center[0] + self.pose.dx,
            self.center[1] + self.pose.dy,
            object_distance() + self.pose.dz,
        ]
    }

    fn distort_factor(&self, r2: f64) -> f64 {
        1.0 + self.k1 * r2 + self.k2 * r2 * r2
    }

    /// The normalized image point `(x_d, y_d)` the lens bends the ideal point `(x, y)` to.
    fn distort(&self, x: f64, y: f64, fx: &Effects) -> (f64, f64) {
        let r2 = x * x + y * y;
        let mut f = self.distort_factor(r2);
        if fx.radial_k3 {
            f += self.lens.k3 * r2 * r2 * r2;
        }
        if fx.tangential {
            let (p1, p2) = (self.lens.p1, self.lens.p2);
            (
                x * f + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                y * f + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
            )
        } else {
            (x * f, y * f)
        }
    }

    /// The ideal normalized point that the lens bends to `(xd, yd)`. The ideal model (radial
    /// `k1`, `k2` only) by fixed-point iteration; with decentering or `k3`, by Newton's method
    /// from `(xd, yd)`: the lens bends points by at most a few 1e-4 of the normalized radius
    /// (0.099 at the corners), and the error squares each step, so two steps leave under 1e-9
    /// array pixels (five fixed-point iterations left 7.5e-7 and cost more).
    fn undistort(&self, xd: f64, yd: f64, fx: &Effects) -> (f64, f64) {
        let (mut xn, mut yn) = (xd, yd);
        if !fx.tangential && !fx.radial_k3 {
            for _ in 0..4 {
                let inv = 1.0 / self.distort_factor(xn * xn + yn * yn);
                xn = xd * inv;
                yn = yd * inv;
            }
            return (xn, yn);
        }
        for _ in 0..2 {
            (xn, yn) = self.newton_step((xn, yn), (xd, yd), fx);
        }
        (xn, yn)
    }

    /// One Newton step from `(xn, yn)` toward the ideal point that the lens bends to `target`.
    fn newton_step(&self, (xn, yn): (f64, f64), target: (f64, f64), fx: &Effects) -> (f64, f64) {
        let ((x, y), [[a, b], [c, d]]) = self.distort_with_jacobian(xn, yn, fx);
        let (ex, ey) = (target.0 - x, target.1 - y);
        let inv_det = 1.0 / (a * d - b * c);
        (
            xn + (d * ex - b * ey) * inv_det,
            yn + (a * ey - c * ex) * inv_det,
        )
    }

    /// [`Camera::distort`] and its Jacobian `[[dx'/dx, dx'/dy], [dy'/dx, dy'/dy]]`.
    fn distort_with_jacobian(&self, x: f64, y: f64, fx: &Effects) -> ((f64, f64), [[f64; 2]; 2]) {
        let r2 = x * x + y * y;
        let k3 = if fx.radial_k3 { self.lens.k3 } else { 0.0 };
        let f = self.distort_factor(r2) + k3 * r2 * r2 * r2;
        // d f / d r^2.
        let df = self.k1 + 2.0 * self.k2 * r2 + 3.0 * k3 * r2 * r2;
        let (p1, p2) = if fx.tangential {
            (self.lens.p1, self.lens.p2)
        } else {
            (0.0, 0.0)
        };
        let point = (
            x * f + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * f + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        );
        let cross = 2.0 * x * y * df + 2.0 * p1 * x + 2.0 * p2 * y;
        let jacobian = [
            [f + 2.0 * x * x * df + 2.0 * p1 * y + 6.0 * p2 * x, cross],
            [cross, f + 2.0 * y * y * df + 6.0 * p1 * y + 2.0 * p2 * x],
        ];
        (point, jacobian)
    }

    /// Sensor-plane coordinates (mm from the sensor's centre, along its rows and columns) of the
    /// ray through the lens centre with normalized direction `(xd, yd)`.
    fn ray_to_sensor(&self, xd: f64, yd: f64, fx: &Effects) -> (f64, f64) {
        let v = image_distance();
        if !fx.sensor_tilt {
            return (xd * v, yd * v);
        }
        let SensorPlane { e1, e2, n } = self.tilt;
        // The ray s (xd, yd, 1) meets the plane n . (X - (0, 0, v)) = 0.
        let s = v * n[2] / (n[0] * xd + n[1] * yd + n[2]);
        let d = [s * xd, s * yd, s - v];
        (
            e1[0] * d[0] + e1[1] * d[1] + e1[2] * d[2],
            e2[0] * d[0] + e2[1] * d[1] + e2[2] * d[2],
        )
    }

    /// The normalized direction of the ray from sensor point `(sx, sy)` through the lens centre.
    fn sensor_to_ray(&self, sx: f64, sy: f64, fx: &Effects) -> (f64, f64) {
        let v = image_distance();
        if !fx.sensor_tilt {
            return (sx / v, sy / v);
        }
        let SensorPlane { e1, e2, .. } = self.tilt;
        let p = [
            sx * e1[0] + sy * e2[0],
            sx * e1[1] + sy * e2[1],
            v + sx * e1[2] + sy * e2[2],
        ];
        (p[0] / p[2], p[1] / p[2])
    }

    /// Sensor-plane coordinates (mm) of array pixel coordinates.
    fn pixel_to_sensor(px: f64, py: f64) -> (f64, f64) {
        (
            (px - f64::from(PIXEL_ARRAY_WIDTH) / 2.0) * PIXEL_PITCH_MM,
            (py - f64::from(PIXEL_ARRAY_HEIGHT) / 2.0) * PIXEL_PITCH_MM,
        )
    }

    /// The object point on the surface `height(x, y)` that array pixel `(px, py)` (its centre at
    /// `+0.5`) sees, in the ideal model (pose, `k1`, `k2`: what the reconstruction mirrors):
    /// returns `(x, y, h)`. [`Camera::pixel_to_object_with`] is the true projection.
    pub fn pixel_to_object(&self, px: f64, py: f64, height: &impl Fn(f64, f64) -> f64) -> [f64; 3] {
        self.pixel_to_object_with(px, py, height, &Effects::NONE)
    }

    /// The object point on the surface `height(x, y)` that array pixel `(px, py)` (its centre at
    /// `+0.5`) sees, with the lens errors `fx` selects: returns `(x, y, h)`. With
    /// [`Effects::ALL`] this is the exact true projection the renderer uses; the inverse of
    /// [`Camera::object_to_pixel_with`] with the same `fx`.
    pub fn pixel_to_object_with(
        &self,
        px: f64,
        py: f64,
        height: &impl Fn(f64, f64) -> f64,
        fx: &Effects,
    ) -> [f64; 3] {
        self.ray_to_surface(self.pixel_ray_with(px, py, fx), height)
    }

    /// The direction (object space, from the lens centre) of the ray that array pixel
    /// `(px, py)` sees, with the lens errors `fx` selects; [`Camera::ray_to_surface`] follows
    /// it to the scene.
    pub fn pixel_ray_with(&self, px: f64, py: f64, fx: &Effects) -> [f64; 3] {
        let (xd, yd) = self.pixel_to_distorted(px, py, fx);
        // Undistort: the ideal normalized point that the lens maps to (xd, yd).
        let (xn, yn) = self.undistort(xd, yd, fx);
        self.direction(xn, yn)
    }

    /// [`Camera::pixel_ray_with`] of the array pixels `(px, py)` for each `px` of `xs` (one
    /// row) into `out`. With decentering or `k3`, faster and as exact (1.1e-9 array pixels
    /// at the worst corner, against 8e-10): the lens is undistorted exactly at anchors every
    /// [`RAY_ANCHOR_PX`] array columns (fixed columns, so a pixel's ray does not depend on the
    /// crop), and each pixel takes one Newton step from between its anchors' points.
    pub fn pixel_rays_with(&self, xs: &[f64], py: f64, fx: &Effects, out: &mut Vec<[f64; 3]>) {
        out.clear();
        if !fx.tangential && !fx.radial_k3 {
            out.extend(xs.iter().map(|&px| self.pixel_ray_with(px, py, fx)));
            return;
        }
        let anchor = |a: f64| {
            let (xd, yd) = self.pixel_to_distorted(a * RAY_ANCHOR_PX, py, fx);
            self.undistort(xd, yd, fx)
        };
        // The anchors around the last pixel: its index, its point and the next one's.
        let mut last: Option<(f64, [(f64, f64); 2])> = None;
        for &px in xs {
            let a = (px / RAY_ANCHOR_PX).floor();
            let [lo, hi] = match last {
                Some((i, pair)) if i == a => pair,
                Some((i, [_, hi])) if i + 1.0 == a => [hi, anchor(a + 1.0)],
                _ => [anchor(a), anchor(a + 1.0)],
            };
            last = Some((a, [lo, hi]));
            let t = px / RAY_ANCHOR_PX - a;
            let guess = (lo.0 + t * (hi.0 - lo.0), lo.1 + t * (hi.1 - lo.1));
            let (xd, yd) = self.pixel_to_distorted(px, py, fx);
            let (xn, yn) = self.newton_step(guess, (xd, yd), fx);
            out.push(self.direction(xn, yn));
        }
    }

    /// The normalized direction `(xd, yd)` the lens sends toward array pixel `(px, py)`.
    fn pixel_to_distorted(&self, px: f64, py: f64, fx: &Effects) -> (f64, f64) {
        let v = image_distance();
        if fx.sensor_tilt {
            let (sx, sy) = Self::pixel_to_sensor(px, py);
            self.sensor_to_ray(sx, sy, fx)
        } else {
            (
                (px - f64::from(PIXEL_ARRAY_WIDTH) / 2.0) * PIXEL_PITCH_MM / v,
                (py - f64::from(PIXEL_ARRAY_HEIGHT) / 2.0) * PIXEL_PITCH_MM / v,
            )
        }
    }

    /// The object-space direction of the ideal normalized point `(xn, yn)`.
    fn direction(&self, xn: f64, yn: f64) -> [f64; 3] {
        let r = &self.rot;
        [
            r[0][0] * xn + r[0][1] * yn - r[0][2],
            r[1][0] * xn + r[1][1] * yn - r[1][2],
            r[2][0] * xn + r[2][1] * yn - r[2][2],
        ]
    }

    /// Where the ray from the lens centre along `d` ([`Camera::pixel_ray_with`]) meets the
    /// surface `height(x, y)`: returns `(x, y, h)`.
    pub fn ray_to_surface(&self, d: [f64; 3], height: &impl Fn(f64, f64) -> f64) -> [f64; 3] {
        let c = self.lens_position();
        let mut h = 0.0;
        let mut p = [0.0; 3];
        for _ in 0..4 {
            let t = (c[2] - h) / -d[2];
            p = [c[0] + t * d[0], c[1] + t * d[1], h];
            let nh = height(p[0], p[1]);
            if (nh - h).abs() < 1e-6 {
                break;
            }
            h = nh;
        }
        p[2] = h;
        p
    }

    /// Where the object point `(x, y, h)` is imaged, in array pixel coordinates, in the ideal
    /// model (pose, `k1`, `k2`: what the reconstruction mirrors).
    /// [`Camera::object_to_pixel_with`] is the true projection.
    pub fn object_to_pixel(&self, p: [f64; 3]) -> [f64; 2] {
        self.object_to_pixel_with(p, &Effects::NONE)
    }

    /// Where the object point `(x, y, h)` is imaged, in array pixel coordinates, with the lens
    /// errors `fx` selects. With [`Effects::ALL`] this is the exact true projection the
    /// renderer uses.
    pub fn object_to_pixel_with(&self, p: [f64; 3], fx: &Effects) -> [f64; 2] {
        let c = self.lens_position();
        let w = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let r = &self.rot;
        // Camera frame = R^T w.
        let q = [
            r[0][0] * w[0] + r[1][0] * w[1] + r[2][0] * w[2],
            r[0][1] * w[0] + r[1][1] * w[1] + r[2][1] * w[2],
            r[0][2] * w[0] + r[1][2] * w[1] + r[2][2] * w[2],
        ];
        let (xn, yn) = (q[0] / -q[2], q[1] / -q[2]);
        let (xd, yd) = self.distort(xn, yn, fx);
        let (sx, sy) = self.ray_to_sensor(xd, yd, fx);
        [
            sx / PIXEL_PITCH_MM + f64::from(PIXEL_ARRAY_WIDTH) / 2.0,
            sy / PIXEL_PITCH_MM + f64::from(PIXEL_ARRAY_HEIGHT) / 2.0,
        ]
    }

    /// The height above the focal plane (mm) that is in focus at array pixel `(px, py)`: 0
    /// unless the sensor is tilted (and `fx` applies the tilt), when the sensor point's distance
    /// from the lens differs by `dv` and the lens equation moves focus by about `dv / M^2`.
    pub fn focus_height_with(&self, px: f64, py: f64, fx: &Effects) -> f64 {
        if !fx.sensor_tilt {
            return 0.0;
        }
        let (sx, sy) = Self::pixel_to_sensor(px, py);
        let vz = image_distance() + sx * self.tilt.e1[2] + sy * self.tilt.e2[2];
        object_distance() - 1.0 / (1.0 / FOCAL_MM - 1.0 / vz)
    }

    /// Relative illumination at array pixel `(px, py)`: cos^4-like vignetting of the lens.
    pub fn vignetting(&self, px: f64, py: f64) -> f64 {
        let v = image_distance();
        let x = (px - f64::from(PIXEL_ARRAY_WIDTH) / 2.0) * PIXEL_PITCH_MM / v;
        let y = (py - f64::from(PIXEL_ARRAY_HEIGHT) / 2.0) * PIXEL_PITCH_MM / v;
        // Chief-ray angle of a few degrees at the corners; a stronger natural falloff than
        // cos^4 alone, as small lenses show (about 25 % at the corners).
        let r2 = (x * x + y * y) / 0.0064;
        1.0 / (1.0 + 0.15 * r2).powi(2)
    }
}

/// How to lay out and perturb an array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArrayConfig {
    /// Camera rows (9 on the MCAM).
    pub rows: usize,
    /// Camera columns (6 on the MCAM).
    pub cols: usize,
    /// Seed of the pose errors: the same seed is the same instrument.
    pub seed: u64,
    /// Standard deviation of lateral mounting errors, mm.
    pub lateral_sigma_mm: f64,
    /// Standard deviation of axial mounting errors, mm.
    pub axial_sigma_mm: f64,
    /// Standard deviation of the rotation about the optical axis, radians.
    pub roll_sigma: f64,
    /// Standard deviation of the tilts, radians.
    pub tilt_sigma: f64,
    /// Standard deviation of the radial distortion k1.
    pub k1_sigma: f64,
    /// Standard deviation of the decentering distortion `p1`, `p2` (0.002: the median camera's
    /// worst array corner moves 1.8 pixels).
    pub tangential_sigma: f64,
    /// Standard deviation of the sixth-order radial term `k3` (400: the median camera's worst
    /// corner moves 0.7 array pixels; normalized radii reach only 0.099).
    pub k3_sigma: f64,
    /// Standard deviation of the sensor's tilt against the lens about each axis, radians
    /// (0.0035, 0.2 deg: the median camera's worst corner moves 0.9 array pixels).
    pub sensor_tilt_sigma: f64,
    /// Range of the epi-illumination's angle off the optical axis at each camera's field,
    /// degrees (uniform, a random azimuth; 3..15 deg).
    pub light_off_axis_deg: [f64; 2],
    /// Range of each camera's illumination unevenness: the depth of its hotspot's falloff
    /// (uniform; 0.06..0.16, which is 5-15 % across a 1x field).
    pub unevenness: [f64; 2],
    /// If set, horizontally adjacent cameras are offset by exactly this many sensor rows
    /// vertically, alternating up and down (the paper's worst case is 100 at 1x).
    pub worst_case_misalignment_rows: Option<f64>,
    /// Mounting errors are cut at this many standard deviations (2: within the tolerances;
    /// infinite: plain normal draws, as before the tolerances).
    pub cut_sigmas: f64,
}

impl Default for ArrayConfig {
    /// Mounting errors within the MCAM's mechanical tolerances (lens +-0.2 mm across the axis,
    /// +-0.3 mm along it, tilt +-0.15 deg, rotation +-0.3 deg): each drawn with a standard
    /// deviation of 0.4 x its tolerance and cut at 2 standard deviations (0.8 x the tolerance).
    fn default() -> Self {
        Self {
            rows: 9,
            cols: 6,
            seed: 1,
            lateral_sigma_mm: 0.08,
            axial_sigma_mm: 0.12,
            roll_sigma: 0.12f64.to_radians(),
            tilt_sigma: 0.06f64.to_radians(),
            k1_sigma: 0.3,
            tangential_sigma: 0.002,
            k3_sigma: 400.0,
            sensor_tilt_sigma: 0.2f64.to_radians(),
            light_off_axis_deg: [3.0, 15.0],
            unevenness: [0.06, 0.16],
            worst_case_misalignment_rows: None,
            cut_sigmas: 2.0,
        }
    }
}

/// A standard normal draw cut at +-`cut` (mounting errors are bounded by the tolerances).
fn truncated(rng: &mut Rng, cut: f64) -> f64 {
    rng.normal().clamp(-cut, cut)
}

/// The array: its cameras, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Configuration it was built from.
    pub config: ArrayConfig,
    /// Cameras, `row * cols + col`.
    pub cameras: Vec<Camera>,
}

impl Array {
    /// Build the array; the same config (seed) always gives the same cameras. The lens errors
    /// and lighting come from a second stream of the seed, so the poses, `k1`, `k2` and gains
    /// are those of the ideal model's array of the same seed.
    pub fn new(config: ArrayConfig) -> Self {
        let mut rng = Rng::new(config.seed);
        let mut real = Rng::new(mix(config.seed ^ 0x5EA1_1E25_0F1C_5000));
        let mut cameras = Vec::with_capacity(config.rows * config.cols);
        for row in 0..config.rows {
            for col in 0..config.cols {
                let center = [
                    (col as f64 - (config.cols as f64 - 1.0) / 2.0) * CAMERA_PITCH_MM,
                    (row as f64 - (config.rows as f64 - 1.0) / 2.0) * CAMERA_PITCH_MM,
                ];
                let mut pose = Pose {
                    dx: truncated(&mut rng, config.cut_sigmas) * config.lateral_sigma_mm,
                    dy: truncated(&mut rng, config.cut_sigmas) * config.lateral_sigma_mm,
                    dz: truncated(&mut rng, config.cut_sigmas) * config.axial_sigma_mm,
                    roll: truncated(&mut rng, config.cut_sigmas) * config.roll_sigma,
                    pitch: truncated(&mut rng, config.cut_sigmas) * config.tilt_sigma,
                    yaw: truncated(&mut rng, config.cut_sigmas) * config.tilt_sigma,
                };
                let k1 = rng.normal() * config.k1_sigma;
                let k2 = rng.normal() * config.k1_sigma * 0.1;
                let gain = 1.0 + rng.normal() * 0.03;
                if let Some(rows) = config.worst_case_misalignment_rows {
                    // Object-space offset of half the misalignment, up or down by column.
                    let half = rows / 2.0 * PIXEL_PITCH_MM / MAGNIFICATION;
                    pose = Pose {
                        dy: if col % 2 == 0 { half } else { -half },
                        roll: 0.0,
                        pitch: 0.0,
                        yaw: 0.0,
                        ..pose
                    };
                }
                let lens = LensErrors {
                    p1: real.normal() * config.tangential_sigma,
                    p2: real.normal() * config.tangential_sigma,
                    k3: real.normal() * config.k3_sigma,
                    sensor_tilt: [
                        real.normal() * config.sensor_tilt_sigma,
                        real.normal() * config.sensor_tilt_sigma,
                    ],
                };
                let light =
                    CameraLight::seeded(&mut real, config.light_off_axis_deg, config.unevenness);
                cameras.push(
                    Camera::new(row, col, center, pose, k1, k2, gain)
                        .with_lens(lens)
                        .with_light(light),
                );
            }
        }
        Self { config, cameras }
    }

    /// The camera at grid `(row, col)`.
    pub fn camera(&self, row: usize, col: usize) -> Option<&Camera> {
        (row < self.config.rows && col < self.config.cols)
            .then(|| &self.cameras[row * self.config.cols + col])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ideal(row: usize, col: usize, center: [f64; 2]) -> Camera {
        Camera::new(row, col, center, Pose::default(), 0.0, 0.0, 1.0)
    }

    #[test]
    fn lens_equation_and_pixel_footprint() {
        let u = object_distance();
        let v = image_distance();
        assert!((1.0 / u + 1.0 / v - 1.0 / FOCAL_MM).abs() < 1e-12);
        assert!((v / u - MAGNIFICATION).abs() < 1e-12);
        let cam = ideal(0, 0, [0.0, 0.0]);
        let flat = |_: f64, _: f64| 0.0;
        let a = cam.pixel_to_object(2104.0, 1560.0, &flat);
        let b = cam.pixel_to_object(2105.0, 1560.0, &flat);
        assert!(
            (b[0] - a[0] - 0.0096).abs() < 1e-9,
            "9.6 um per pixel: {}",
            b[0] - a[0]
        );
    }

    #[test]
    fn parallax_matches_the_papers_formula() {
        // Two cameras one pitch apart see a point at height h displaced by
        // dx = h p M / (f (M + 1) - h M) (object-plane units, Supplementary S5).
        let left = ideal(0, 0, [-CAMERA_PITCH_MM / 2.0, 0.0]);
        let right = ideal(0, 1, [CAMERA_PITCH_MM / 2.0, 0.0]);
        for h in [0.1, 1.0, 1.4, 2.3] {
            let shift = |p: [f64; 3]| right.object_to_pixel(p)[0] - left.object_to_pixel(p)[0];
            let parallax_px = shift([0.3, 0.2, h]) - shift([0.3, 0.2, 0.0]);
            let dx_mm = parallax_px.abs() * PIXEL_PITCH_MM / MAGNIFICATION;
            let m = MAGNIFICATION;
            let paper = h * CAMERA_PITCH_MM * m / (FOCAL_MM * (m + 1.0) - h * m);
            assert!(
                (dx_mm - paper).abs() < 1e-9 * paper.max(1.0),
                "h {h}: {dx_mm} vs {paper}"
            );
        }
    }

    #[test]
    fn orthorectification_recovers_height_as_the_papers_eq_2() {
        // h = f |r_rectify| / |r_obj - r_vanish| (1 + 1/M): r_obj where a raised point is imaged,
        // r_rectify its displacement from where the same (x, y) on the floor is imaged, r_vanish
        // the image of the point below the lens.
        let cam = ideal(0, 0, [0.0, 0.0]);
        let vanish = cam.object_to_pixel([0.0, 0.0, 0.0]);
        for (x, y, h) in [(5.0, 2.0, 1.0), (-12.0, 4.0, 1.4), (3.0, -6.0, 0.2)] {
            let obj = cam.object_to_pixel([x, y, h]);
            let flat = cam.object_to_pixel([x, y, 0.0]);
            let norm =
                |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            let h_eq2 =
                FOCAL_MM * norm(obj, flat) / norm(obj, vanish) * (1.0 + 1.0 / MAGNIFICATION);
            assert!((h_eq2 - h).abs() < 1e-9, "{h_eq2} vs {h}");
        }
    }

    #[test]
    fn horizontal_neighbours_overlap_two_thirds_at_1x() {
        // The 4096-column crop sees 39.3 mm along x; cameras are 13.5 mm apart: 66 % overlap.
        let cam = ideal(0, 0, [0.0, 0.0]);
        let flat = |_: f64, _: f64| 0.0;
        let left = cam.pixel_to_object(56.0, 1560.0, &flat)[0];
        let right = cam.pixel_to_object(56.0 + 4096.0, 1560.0, &flat)[0];
        let overlap = 1.0 - CAMERA_PITCH_MM / (right - left);
        assert!((overlap - 0.657).abs() < 0.005, "{overlap}");
        // Vertically the 1536-row crop sees 14.7 mm: neighbours barely overlap.
        let top = cam.pixel_to_object(2104.0, 792.0, &flat)[1];
        let bottom = cam.pixel_to_object(2104.0, 792.0 + 1536.0, &flat)[1];
        assert!((bottom - top) > CAMERA_PITCH_MM && (bottom - top) < CAMERA_PITCH_MM * 1.1);
    }

    #[test]
    fn projection_round_trips_with_pose_and_distortion() {
        let array = Array::new(ArrayConfig {
            rows: 2,
            cols: 3,
            ..ArrayConfig::default()
        });
        let step = |x: f64, _: f64| if x > 0.0 { 1.2 } else { 0.0 };
        for cam in &array.cameras {
            for (px, py) in [(100.0, 200.0), (2104.0, 1560.0), (4000.0, 3000.0)] {
                let p = cam.pixel_to_object(px, py, &step);
                let back = cam.object_to_pixel(p);
                assert!(
                    (back[0] - px).abs() < 1e-6 && (back[1] - py).abs() < 1e-6,
                    "{back:?} vs {px},{py}"
                );
            }
        }
    }

    #[test]
    fn the_true_projection_round_trips_to_rounding_at_every_corner() {
        // The realistic lens (decentering, k3, tilted sensor) inverted by Newton's method: back
        // through the forward model to 1e-8 array pixels at the corners (two steps leave 8e-10;
        // one leaves 7.5e-3, the fixed-point iteration it replaced 7.5e-7).
        let array = Array::new(ArrayConfig::default());
        let flat = |_: f64, _: f64| 0.0;
        let mut worst: f64 = 0.0;
        for cam in &array.cameras {
            for px in [0.5, 1000.0, 2104.0, 3500.0, 4207.5] {
                for py in [0.5, 1560.0, 3119.5] {
                    let p = cam.pixel_to_object_with(px, py, &flat, &Effects::ALL);
                    let back = cam.object_to_pixel_with(p, &Effects::ALL);
                    worst = worst.max((back[0] - px).abs()).max((back[1] - py).abs());
                }
            }
        }
        assert!(worst < 1e-8, "{worst} px");
        // And a row's rays from anchors, at every fourth pixel of whole rows (a pixel's ray
        // back to within 1e-8 of it; the guess between anchors alone is off by 1e-2).
        let mut worst: f64 = 0.0;
        let xs: Vec<f64> = (0..1052).map(|i| f64::from(i) * 4.0 + 2.0).collect();
        let mut rays = Vec::new();
        for cam in &array.cameras {
            for py in [2.0, 1562.0, 3118.0] {
                cam.pixel_rays_with(&xs, py, &Effects::ALL, &mut rays);
                for (&px, &d) in xs.iter().zip(&rays) {
                    let back =
                        cam.object_to_pixel_with(cam.ray_to_surface(d, &flat), &Effects::ALL);
                    worst = worst.max((back[0] - px).abs()).max((back[1] - py).abs());
                }
            }
        }
        assert!(worst < 1e-8, "rows: {worst} px");
    }

    #[test]
    fn same_seed_same_instrument() {
        let a = Array::new(ArrayConfig::default());
        assert_eq!(a, Array::new(ArrayConfig::default()));
        assert_ne!(
            a,
            Array::new(ArrayConfig {
                seed: 2,
                ..ArrayConfig::default()
            })
        );
        assert_eq!(a.cameras.len(), 54);
    }

    #[test]
    fn worst_case_misalignment_is_100_rows_between_neighbours() {
        let array = Array::new(ArrayConfig {
            worst_case_misalignment_rows: Some(100.0),
            ..ArrayConfig::default()
        });
        let (a, b) = (array.camera(4, 2).unwrap(), array.camera(4, 3).unwrap());
        // A point in the overlap of the two fields of view.
        let p = [(a.center[0] + b.center[0]) / 2.0, a.center[1], 0.0];
        let rows = b.object_to_pixel(p)[1] - a.object_to_pixel(p)[1];
        assert!((rows.abs() - 100.0).abs() < 0.5, "{rows}");
    }

    #[test]
    fn blur_grows_by_sqrt2_at_the_edge_of_the_depth_of_field() {
        assert!((blur_sigma_mm(4.7) / blur_sigma_mm(0.0) - 2f64.sqrt()).abs() < 1e-12);
    }
}
