//! The nominal instrument a reconstruction starts from: grid, pitch, lens, sensor and readout.
//! Only nominal values: calibration finds each camera's actual pose and distortion.

use serde::{Deserialize, Serialize};

/// Nominal geometry and readout of an MCAM.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Instrument {
    /// Camera grid rows (along object `y`, the sensors' short axis).
    pub rows: usize,
    /// Camera grid columns (along object `x`, the sensors' long axis).
    pub cols: usize,
    /// Camera pitch, mm.
    pub pitch_mm: f64,
    /// Effective focal length, mm.
    pub focal_mm: f64,
    /// Linear magnification (image / object).
    pub magnification: f64,
    /// Sensor pixel pitch, mm.
    pub pixel_pitch_mm: f64,
    /// Full pixel array, columns x rows.
    pub array: (u32, u32),
    /// First array column and row read (the crop's origin).
    pub crop_origin: (u32, u32),
    /// Downsampling (binning) of the readout, 1 to 16 (the presets use 1, 2 and 4): an
    /// output pixel spans this many array pixels a side.
    pub downsample: u32,
    /// Output frame size, columns x rows.
    pub frame: (u32, u32),
    /// Mechanical tolerances of each camera's mounting: calibration stays within them.
    #[serde(default)]
    pub tolerances: Tolerances,
}

/// How far a camera may sit from its nominal mounting: the instrument's mechanical
/// tolerances, each a bound (plus or minus). Calibration is regularized toward the nominal pose
/// with a Gaussian prior of half the bound as its standard deviation, and no parameter leaves
/// its bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tolerances {
    /// Lens position across the optical axis (x and y), mm.
    pub lens_xy_mm: f64,
    /// Lens position along the optical axis, mm.
    pub lens_z_mm: f64,
    /// Tilt of the optical axis (about x and about y), degrees.
    pub tilt_deg: f64,
    /// Rotation about the optical axis, degrees.
    pub rotation_deg: f64,
    /// Lens-to-sensor distance (the lens's focus), percent of nominal. It sets the image
    /// scale: a flat target cannot tell it from the lens height, a raised one can.
    pub image_distance_pct: f64,
}

impl Default for Tolerances {
    /// The MCAM's ([`datasheet::tolerances`]): +-0.2 mm, +-0.3 mm, +-0.15 deg, +-0.3 deg,
    /// and +-0.3 % of focus.
    fn default() -> Self {
        use datasheet::tolerances as t;
        Self {
            lens_xy_mm: t::LENS_XY_MM,
            lens_z_mm: t::LENS_Z_MM,
            tilt_deg: t::TILT_DEG,
            rotation_deg: t::ROTATION_DEG,
            image_distance_pct: t::IMAGE_DISTANCE_PCT,
        }
    }
}

impl Tolerances {
    /// The bounds of the pose parameters in [`crate::camera::CameraParams`] order and units:
    /// dx, dy, dz (mm), roll, pitch, yaw (radians), then the image scale (fraction).
    pub fn bounds(&self) -> [f64; 7] {
        [
            self.lens_xy_mm,
            self.lens_xy_mm,
            self.lens_z_mm,
            self.rotation_deg.to_radians(),
            self.tilt_deg.to_radians(),
            self.tilt_deg.to_radians(),
            self.image_distance_pct / 100.0,
        ]
    }

    /// A value that is not a positive finite number, named by its key.
    pub fn invalid(&self) -> Option<(&'static str, f64)> {
        [
            ("lens_xy_mm", self.lens_xy_mm),
            ("lens_z_mm", self.lens_z_mm),
            ("tilt_deg", self.tilt_deg),
            ("rotation_deg", self.rotation_deg),
            ("image_distance_pct", self.image_distance_pct),
        ]
        .into_iter()
        .find(|(_, v)| !(v.is_finite() && *v > 0.0))
    }
}

impl Instrument {
    /// Object distance (lens to focal plane), mm: `f (1 + 1/M)`.
    pub fn object_distance(&self) -> f64 {
        self.focal_mm * (1.0 + 1.0 / self.magnification)
    }

    /// Image distance (lens to sensor), mm: `f (1 + M)`.
    pub fn image_distance(&self) -> f64 {
        self.focal_mm * (1.0 + self.magnification)
    }

    /// Object-side size of one output pixel, mm.
    pub fn object_pixel_mm(&self) -> f64 {
        f64::from(self.downsample) * self.pixel_pitch_mm / self.magnification
    }

    /// Nominal optical axis of camera `(row, col)` on the focal plane, mm (grid centred on 0).
    pub fn nominal_center(&self, row: usize, col: usize) -> [f64; 2] {
        [
            (col as f64 - (self.cols as f64 - 1.0) / 2.0) * self.pitch_mm,
            (row as f64 - (self.rows as f64 - 1.0) / 2.0) * self.pitch_mm,
        ]
    }

    /// Array pixel coordinates of output-frame coordinates `(u, v)` (pixel centres at `+0.5`).
    pub fn array_coords(&self, u: f64, v: f64) -> (f64, f64) {
        let d = f64::from(self.downsample);
        (
            f64::from(self.crop_origin.0) + u * d,
            f64::from(self.crop_origin.1) + v * d,
        )
    }

    /// Output-frame coordinates of array pixel coordinates.
    pub fn frame_coords(&self, px: f64, py: f64) -> (f64, f64) {
        let d = f64::from(self.downsample);
        (
            (px - f64::from(self.crop_origin.0)) / d,
            (py - f64::from(self.crop_origin.1)) / d,
        )
    }

    /// The MCAM's nominal optics (f = 26.23 mm, M = 1.1/9.6, 1.1 um pixels, 13.5 mm pitch,
    /// 4208 x 3120 array) with the given grid and readout.
    pub fn mcam(
        rows: usize,
        cols: usize,
        crop_origin: (u32, u32),
        downsample: u32,
        frame: (u32, u32),
    ) -> Self {
        Self {
            rows,
            cols,
            pitch_mm: datasheet::optics::CAMERA_PITCH_MM,
            focal_mm: datasheet::optics::FOCAL_MM,
            magnification: datasheet::optics::MAGNIFICATION,
            pixel_pitch_mm: datasheet::sensor::PIXEL_PITCH_MM,
            array: (
                u32::from(datasheet::sensor::PIXEL_ARRAY_WIDTH),
                u32::from(datasheet::sensor::PIXEL_ARRAY_HEIGHT),
            ),
            crop_origin,
            downsample,
            frame,
            tolerances: Tolerances::default(),
        }
    }
}
