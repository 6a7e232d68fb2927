//! A calibration read from a file, checked against the physics before anything is computed
//! from it: an instrument whose numbers can exist, one camera entry per grid position, and
//! every camera's parameters finite and within what a mounted MCAM lens can be (far looser
//! than the instrument's tolerances, which calibration itself keeps to).

use super::Calibration;
use crate::camera::{Camera, CameraParams};
use crate::instrument::Instrument;

/// What is wrong with a calibration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidCalibration(pub String);

/// Lens offset across the axis, as a share of the camera pitch, that no mounting reaches.
const MAX_LATERAL_PITCHES: f64 = 0.5;
/// Largest axial lens offset, mm.
const MAX_AXIAL_MM: f64 = 10.0;
/// Largest rotation about the axis, radians (about 29 degrees).
const MAX_ROLL_RAD: f64 = 0.5;
/// Largest tilt of the axis, radians (about 11 degrees).
const MAX_TILT_RAD: f64 = 0.2;
/// Largest relative image-distance error.
const MAX_SCALE: f64 = 0.1;
/// Largest composite side, pixels, the nominal grid may cover (a 9 x 6 MCAM at 1x is about
/// 8,500 x 13,000): anything the reconstruction sizes from a calibration stays allocatable.
pub const MAX_COMPOSITE_SIDE: f64 = 1_048_576.0;

/// A number as a person reads it: plain, or in exponent form when very large or small.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-3..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

impl Instrument {
    /// Check that this instrument's numbers can exist: a grid of at most 64 cameras, positive
    /// finite optics, a readout that fits its array.
    pub fn validate(&self) -> Result<(), InvalidCalibration> {
        let bad = |m: String| Err(InvalidCalibration(m));
        if self.rows == 0
            || self.cols == 0
            || self.rows.checked_mul(self.cols).is_none_or(|n| n > 64)
        {
            return bad(format!("a {}x{} camera grid", self.rows, self.cols));
        }
        for (name, v) in [
            ("pitch_mm", self.pitch_mm),
            ("focal_mm", self.focal_mm),
            ("magnification", self.magnification),
            ("pixel_pitch_mm", self.pixel_pitch_mm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!(
                    "{name} = {} is not a positive length or ratio",
                    num(v)
                ));
            }
        }
        if !(1..=16).contains(&self.downsample) {
            return bad(format!("downsample {} is not 1 to 16", self.downsample));
        }
        // The nominal composite, in object pixels: the grid's extent plus one field of view.
        let px = self.object_pixel_mm();
        for (axis, cameras, frame) in [
            ("x", self.cols, self.frame.0),
            ("y", self.rows, self.frame.1),
        ] {
            let side = (cameras as f64 - 1.0) * self.pitch_mm / px + f64::from(frame);
            if !(side.is_finite() && side <= MAX_COMPOSITE_SIDE) {
                return bad(format!(
                    "a composite {} pixels along {axis} (pitch {} mm, object pixel {} mm): \
                     more than {MAX_COMPOSITE_SIDE} is no MCAM",
                    num(side),
                    num(self.pitch_mm),
                    num(px)
                ));
            }
        }
        let (fw, fh) = self.frame;
        let reach = |origin: u32, size: u32| {
            u64::from(origin) + u64::from(size) * u64::from(self.downsample)
        };
        if fw == 0
            || fh == 0
            || reach(self.crop_origin.0, fw) > u64::from(self.array.0)
            || reach(self.crop_origin.1, fh) > u64::from(self.array.1)
        {
            return bad(format!(
                "a {fw}x{fh} frame at {}x from {:?} does not fit the {}x{} array",
                self.downsample, self.crop_origin, self.array.0, self.array.1
            ));
        }
        let t = &self.tolerances;
        for (name, v) in [
            ("lens_xy_mm", t.lens_xy_mm),
            ("lens_z_mm", t.lens_z_mm),
            ("tilt_deg", t.tilt_deg),
            ("rotation_deg", t.rotation_deg),
            ("image_distance_pct", t.image_distance_pct),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!(
                    "tolerance {name} = {} is not a bound of 0 or more",
                    num(v)
                ));
            }
        }
        Ok(())
    }
}

/// Check one camera's parameters: finite, and within what a lens mounted at `pitch_mm` can
/// be (the error names the parameter and its range).
pub fn check_camera(p: &CameraParams, pitch_mm: f64) -> Result<(), String> {
    let lateral = MAX_LATERAL_PITCHES * pitch_mm;
    let limits = [
        ("dx", p.dx, lateral),
        ("dy", p.dy, lateral),
        ("dz", p.dz, MAX_AXIAL_MM),
        ("roll", p.roll, MAX_ROLL_RAD),
        ("pitch", p.pitch, MAX_TILT_RAD),
        ("yaw", p.yaw, MAX_TILT_RAD),
        ("k1", p.k1, 10.0),
        ("k2", p.k2, 100.0),
        ("p1", p.p1, 0.1),
        ("p2", p.p2, 0.1),
        ("scale", p.scale, MAX_SCALE),
    ];
    for (name, v, max) in limits {
        if !(v.is_finite() && v.abs() <= max) {
            return Err(format!(
                "{name} = {} is outside -{}..{}",
                num(v),
                num(max),
                num(max)
            ));
        }
    }
    if let Some(v) = p
        .photometric
        .iter()
        .find(|v| !(v.is_finite() && v.abs() <= 10.0))
    {
        return Err(format!(
            "photometric coefficient {} is outside -10..10",
            num(*v)
        ));
    }
    Ok(())
}

/// Largest round-trip error, output pixels, of a lens model that maps its frame one to one.
const MAX_ROUND_TRIP_PX: f64 = 0.05;

/// Check that `camera`'s lens model maps its frame one to one: points across the frame, taken
/// to the focal plane and projected back, land where they started. Distortion coefficients
/// each within range can still fold the image over far off the axis (found by fuzzing: a
/// frame cropped far from the centre of a tall array with `k1 = -1`), where undistortion
/// diverges and the composite would be sized from infinities.
pub fn check_mapping(camera: &Camera) -> Result<(), String> {
    let (w, h) = camera.instrument.frame;
    for i in 0..=4 {
        for j in 0..=4 {
            let (u, v) = (
                f64::from(w) * f64::from(i) / 4.0,
                f64::from(h) * f64::from(j) / 4.0,
            );
            let p = camera.to_plane(u, v);
            let (u2, v2) = camera.project(p[0], p[1], 0.0);
            let off = (u2 - u).hypot(v2 - v);
            if !(off.is_finite() && off <= MAX_ROUND_TRIP_PX) {
                return Err(format!(
                    "its lens model does not map the frame one to one: pixel ({u}, {v}) comes \
                     back at ({}, {}) (k1 = {}, k2 = {}, p1 = {}, p2 = {})",
                    num(u2),
                    num(v2),
                    num(camera.params.k1),
                    num(camera.params.k2),
                    num(camera.params.p1),
                    num(camera.params.p2)
                ));
            }
        }
    }
    Ok(())
}

impl Calibration {
    /// Read a calibration file's text (`calib.json`) and [`validate`](Self::validate) it:
    /// what `mcam reconstruct` and `mcam calibrate --photometric-only` do with `--calibration`.
    pub fn parse(text: &str) -> Result<Self, InvalidCalibration> {
        let cal: Self =
            serde_path_to_error::deserialize(&mut serde_json::Deserializer::from_str(text))
                .map_err(|e| {
                    InvalidCalibration(format!("not a calibration: {}: {}", e.path(), e.inner()))
                })?;
        if cal.format != super::FORMAT {
            return Err(InvalidCalibration(format!(
                "format: `{}` is not a calibration format this mcam reads ({})",
                cal.format,
                super::FORMAT
            )));
        }
        cal.validate()?;
        Ok(cal)
    }

    /// Check a calibration (typically read from a file) before use: its instrument, one entry
    /// per camera of its grid, every parameter finite and physically possible, and losses that
    /// are numbers. The error names the camera and the parameter.
    pub fn validate(&self) -> Result<(), InvalidCalibration> {
        let ins = &self.instrument;
        ins.validate()?;
        let n = ins.rows * ins.cols;
        if self.cameras.len() != n {
            return Err(InvalidCalibration(format!(
                "{} camera entries for a {}x{} grid (need {n})",
                self.cameras.len(),
                ins.rows,
                ins.cols
            )));
        }
        for (i, p) in self.cameras.iter().enumerate() {
            let (row, col) = (i / ins.cols, i % ins.cols);
            check_camera(p, ins.pitch_mm)
                .and_then(|()| check_mapping(&Camera::new(*ins, row, col, *p)))
                .map_err(|e| InvalidCalibration(format!("camera ({row}, {col}): {e}")))?;
        }
        if let Some(h) = self
            .raised_mm
            .iter()
            .find(|h| !(h.is_finite() && h.abs() <= 50.0))
        {
            return Err(InvalidCalibration(format!(
                "raised height {} mm is outside -50..50",
                num(*h)
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> Calibration {
        let instrument = Instrument::mcam(2, 3, (56, 792), 2, (2048, 768));
        Calibration {
            format: super::super::FORMAT.into(),
            instrument,
            cameras: vec![CameraParams::default(); 6],
            loss_before: 0.1,
            loss_after: 0.01,
            photometric_pass: None,
            raised_mm: Vec::new(),
            report: None,
        }
    }

    #[test]
    fn impossible_calibrations_are_refused_naming_what_is_wrong() {
        assert_eq!(good().validate(), Ok(()));
        let mut c = good();
        c.cameras.truncate(2);
        assert!(
            c.validate()
                .unwrap_err()
                .0
                .contains("2 camera entries for a 2x3 grid")
        );
        let mut c = good();
        c.cameras.resize(12, CameraParams::default());
        assert!(c.validate().unwrap_err().0.contains("12 camera entries"));
        let mut c = good();
        c.cameras[4].dx = 1e308;
        let e = c.validate().unwrap_err().0;
        assert!(e.contains("camera (1, 1): dx = 1e308"), "{e}");
        let mut c = good();
        c.cameras[0].roll = f64::NAN;
        assert!(c.validate().unwrap_err().0.contains("roll = NaN"));
        let mut c = good();
        c.instrument.pitch_mm = 0.0;
        assert!(c.validate().unwrap_err().0.contains("pitch_mm = 0"));
        let mut c = good();
        c.instrument.frame = (5000, 384);
        assert!(c.validate().unwrap_err().0.contains("does not fit"));
        // Found by thinking like the fuzzer: sizes that overflow or that no memory holds.
        let mut c = good();
        c.instrument.pitch_mm = 1e300;
        let e = c.validate().unwrap_err().0;
        assert!(e.contains("along x") && e.contains("no MCAM"), "{e}");
        let mut c = good();
        c.instrument.pixel_pitch_mm = 1e-300;
        assert!(c.validate().unwrap_err().0.contains("no MCAM"));
        let mut c = good();
        (c.instrument.rows, c.instrument.cols) = (usize::MAX, 2);
        assert!(c.validate().unwrap_err().0.contains("camera grid"));
        // Found by fuzzing: coefficients each in range whose model folds the frame over.
        let mut c = good();
        c.instrument.array.1 = 31_120;
        c.cameras[2].k1 = -1.02;
        let e = c.validate().unwrap_err().0;
        assert!(
            e.contains("camera (0, 2): its lens model does not map"),
            "{e}"
        );
        // And the text a file holds, through serde.
        let text = serde_json::to_string(&good()).unwrap();
        assert_eq!(Calibration::parse(&text), Ok(good()));
        let e = Calibration::parse(&text.replace("\"cameras\"", "\"camera\"")).unwrap_err();
        assert!(
            e.0.starts_with("not a calibration: ") && e.0.contains("cameras"),
            "{e}"
        );
    }
}
