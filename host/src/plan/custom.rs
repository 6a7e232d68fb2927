//! A mode as scripts write it, a preset's name and what changes (Rhai maps, the Python
//! package's keywords): `mode`, `crop` (`"WxH"` or `"X,Y,WxH"`), `downsample`, `fps` (a number
//! or `"max"`), `exposure_ms` (a number or `"auto"`), `overlap`, `gain`.

use serde::Deserialize;

use super::{Crop, Exposure, ModeRequest, PlanError, Rate};

/// A number, or one of a few words (`"max"`, `"auto"`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum NumberOr {
    /// A number.
    Number(f64),
    /// A word.
    Word(String),
}

/// A mode as a script writes it; every field left out keeps the preset's (or the custom
/// mode's default: the 4096 x 1536 crop at 1x, as fast as possible, automatic exposure).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeOptions {
    /// The preset to start from (`15fps`, `60fps`, `230fps`, `full`).
    #[serde(default)]
    pub mode: Option<String>,
    /// The crop, `"WxH"` (centred) or `"X,Y,WxH"`.
    #[serde(default)]
    pub crop: Option<String>,
    /// The sensors' binning, 1, 2 or 4.
    #[serde(default)]
    pub downsample: Option<i64>,
    /// Frames per second, or `"max"`.
    #[serde(default)]
    pub fps: Option<NumberOr>,
    /// Exposure in milliseconds, or `"auto"` (the longest the overlap allows).
    #[serde(default)]
    pub exposure_ms: Option<NumberOr>,
    /// The rolling shutters' required overlap, 0 to 1.
    #[serde(default)]
    pub overlap: Option<f64>,
    /// Analogue gain.
    #[serde(default)]
    pub gain: Option<f64>,
}

/// Why a script's mode is not a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModeOptionsError {
    /// The preset is unknown.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// A field's value (the message names it).
    #[error("{0}")]
    Invalid(String),
}

impl ModeOptions {
    /// The request these options make (checked further when planned).
    pub fn request(&self) -> Result<ModeRequest, ModeOptionsError> {
        let mut r = match &self.mode {
            Some(name) => {
                ModeRequest::preset(name).ok_or_else(|| PlanError::UnknownMode(name.clone()))?
            }
            None => ModeRequest::default(),
        };
        if let Some(crop) = &self.crop {
            r.crop =
                Crop::parse(crop).map_err(|e| ModeOptionsError::Invalid(format!("crop: {e}")))?;
            r.line_length_pck = None;
        }
        if let Some(d) = self.downsample {
            r.downsample = u32::try_from(d).unwrap_or(0);
            r.line_length_pck = None;
        }
        match &self.fps {
            None => {}
            Some(NumberOr::Number(v)) => r.rate = Rate::Fps(*v),
            Some(NumberOr::Word(w)) if w == "max" => r.rate = Rate::Max,
            Some(NumberOr::Word(w)) => {
                return Err(ModeOptionsError::Invalid(format!(
                    "fps must be a number or \"max\", got \"{w}\""
                )));
            }
        }
        match &self.exposure_ms {
            None => {}
            Some(NumberOr::Number(v)) => r.exposure = Exposure::Seconds(v * 1e-3),
            Some(NumberOr::Word(w)) if w == "auto" => r.exposure = Exposure::Auto,
            Some(NumberOr::Word(w)) => {
                return Err(ModeOptionsError::Invalid(format!(
                    "exposure_ms must be a number or \"auto\", got \"{w}\""
                )));
            }
        }
        if let Some(o) = self.overlap {
            r.overlap = o;
        }
        if let Some(g) = self.gain {
            r.gain = g;
        }
        if self.mode.is_some() && *self != Self::preset_only(self.mode.clone()) {
            r.name = format!("{}+custom", r.name);
        }
        Ok(r)
    }

    fn preset_only(mode: Option<String>) -> Self {
        Self {
            mode,
            ..Self::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{ModeOptions, NumberOr};
    use crate::plan::{Exposure, Rate};

    #[test]
    fn a_preset_and_its_changes() {
        let plain = ModeOptions {
            mode: Some("60fps".into()),
            ..ModeOptions::default()
        };
        let r = plain.request().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.name, "60fps");
        assert_eq!(r.rate, Rate::Fps(60.0));
        let changed = ModeOptions {
            fps: Some(NumberOr::Word("max".into())),
            exposure_ms: Some(NumberOr::Number(2.0)),
            ..plain
        };
        let r = changed.request().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.name, "60fps+custom");
        assert_eq!(r.rate, Rate::Max);
        assert_eq!(r.exposure, Exposure::Seconds(0.002));
        let bad = ModeOptions {
            fps: Some(NumberOr::Word("fast".into())),
            ..ModeOptions::default()
        };
        assert!(bad.request().is_err_and(|e| e.to_string().contains("fps")));
        let unknown = ModeOptions {
            mode: Some("99fps".into()),
            ..ModeOptions::default()
        };
        assert!(
            unknown
                .request()
                .is_err_and(|e| e.to_string().contains("99fps"))
        );
    }
}
