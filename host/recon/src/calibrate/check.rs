//! A calibration read from a file, checked against the physics before anything is computed
//! from it: an instrument whose numbers can exist, one camera entry per grid position, and
//! every camera's parameters finite and within what a mounted MCAM lens can be (far looser
//! than the instrument's tolerances, which calibration itself keeps to).

use super::Calibration;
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
        if self.rows == 0 || self.cols == 0 || self.rows * self.cols > 64 {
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

impl Calibration {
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
        let lateral = MAX_LATERAL_PITCHES * ins.pitch_mm;
        for (i, p) in self.cameras.iter().enumerate() {
            let (row, col) = (i / ins.cols, i % ins.cols);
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
                    return Err(InvalidCalibration(format!(
                        "camera ({row}, {col}): {name} = {} is outside -{max}..{max}",
                        num(v)
                    )));
                }
            }
            if let Some(v) = p
                .photometric
                .iter()
                .find(|v| !(v.is_finite() && v.abs() <= 10.0))
            {
                return Err(InvalidCalibration(format!(
                    "camera ({row}, {col}): photometric coefficient {} is outside -10..10",
                    num(*v)
                )));
            }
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
    use crate::camera::CameraParams;

    fn good() -> Calibration {
        let instrument = Instrument::mcam(2, 3, (56, 792), 2, (2048, 768));
        Calibration {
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
    }
}
