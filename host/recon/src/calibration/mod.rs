//! A calibration, as `mcam calibrate` writes it to `calib.json` and `mcam reconstruct` reads it:
//! the instrument, every camera's parameters, the stitching loss before and after, and what
//! the snapshots determined ([`report`]). [`check`] validates one read from a file against the
//! physics. The fit that produces it is [`crate::calibrate`] (geometric) and
//! [`crate::photometric`] (the photometric-only pass).

pub mod check;
pub mod report;

use serde::{Deserialize, Serialize};

use crate::camera::{Camera, CameraParams};
use crate::instrument::Instrument;
use report::CalibrationReport;

/// The format a calibration file (`calib.json`) is written in.
pub const FORMAT: &str = "mcam-calibration/1";

fn format_v1() -> String {
    FORMAT.into()
}

/// The result, and what a calibration file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// [`FORMAT`]; files written before it was named have none and are read as it.
    #[serde(default = "format_v1")]
    pub format: String,
    /// The instrument calibrated.
    pub instrument: Instrument,
    /// Per camera, `row * cols + col`.
    pub cameras: Vec<CameraParams>,
    /// Stitching loss (MSE, grey levels 0..1) before and after.
    pub loss_before: f64,
    /// After.
    pub loss_after: f64,
    /// The photometric-only pass that refitted the photometry on a video's background, if one
    /// did ([`crate::photometric`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub photometric_pass: Option<PhotometricReport>,
    /// Heights (mm) of the raised target snapshots used beside the focal-plane one.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub raised_mm: Vec<f64>,
    /// What the snapshots determined and what the tolerances did ([`report`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<CalibrationReport>,
}

impl Calibration {
    /// The calibrated cameras.
    pub fn cameras(&self) -> Vec<Camera> {
        let cols = self.instrument.cols;
        self.cameras
            .iter()
            .enumerate()
            .map(|(i, p)| Camera::new(self.instrument, i / cols, i % cols, *p))
            .collect()
    }

    /// This calibration for `readout`, another binning of the same sensor region of the same
    /// instrument (a calibration at 4x serves the 2x and 1x readouts of the presets that read
    /// the same crop): every parameter is physical (pose in mm and radians, distortion and
    /// focus on normalized image coordinates, photometry on normalized frame coordinates), so
    /// only the readout changes. `None` where the instruments or the sensor regions differ.
    pub fn for_readout(&self, readout: &Instrument) -> Option<Calibration> {
        let a = &self.instrument;
        let region = |i: &Instrument| {
            (
                i.crop_origin,
                i.frame.0 * i.downsample,
                i.frame.1 * i.downsample,
            )
        };
        let same_instrument = (a.rows, a.cols, a.array)
            == (readout.rows, readout.cols, readout.array)
            && [a.pitch_mm, a.focal_mm, a.magnification, a.pixel_pitch_mm]
                == [
                    readout.pitch_mm,
                    readout.focal_mm,
                    readout.magnification,
                    readout.pixel_pitch_mm,
                ];
        (same_instrument && region(a) == region(readout) && readout.downsample > 0).then(|| {
            Calibration {
                instrument: Instrument {
                    downsample: readout.downsample,
                    frame: readout.frame,
                    ..*a
                },
                ..self.clone()
            }
        })
    }
}

/// What the pass did (stored in the calibration it returns).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhotometricReport {
    /// Video frames in the maximum projection.
    pub frames: usize,
    /// Stitching loss (MSE, grey 0..1) of the backgrounds with the input photometry.
    pub loss_before: f64,
    /// With the refitted photometry.
    pub loss_after: f64,
    /// Non-uniformity of the stitched background with the input photometry: the coefficient of
    /// variation (percent) of its low-pass (see [`crate::photometric::nonuniformity`]).
    pub nonuniformity_before_pct: f64,
    /// With the refitted photometry.
    pub nonuniformity_after_pct: f64,
}
