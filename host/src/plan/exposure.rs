//! The exposure, by the rolling-shutter calculation: the skew between corresponding rows of
//! neighbouring cameras (misalignment rows x line time + start skew) must leave the required
//! overlap of their exposure windows, so exposure >= skew / (1 - overlap), in whole lines, and
//! at most the frame less the sensor's margin (a `Rate::Max` frame lengthens for it).

use super::timing::Timing;
use super::{Exposure, Limit, MISALIGNMENT_ROWS_1X, ModeRequest, PlanError, Rate, range};
use ccs::limits;

/// The exposure chosen.
pub(super) struct ExposurePlan {
    /// Exposure, lines.
    pub lines: u32,
    /// Worst-case misalignment of corresponding rows, output rows.
    pub misalignment: f64,
    /// Skew between corresponding rows, seconds.
    pub skew: f64,
    /// The shortest exposure meeting the overlap, seconds.
    pub required: f64,
}

/// The exposure of `req` in timing `t`, lengthening `t`'s frame where the request allows.
pub(super) fn exposure(req: &ModeRequest, t: &mut Timing) -> Result<ExposurePlan, PlanError> {
    let ds = req.downsample;
    let line_time = t.line_time;
    let max_fll = t.max_fll;
    let mut fll = t.fll;
    let mut limited_by = t.limited_by;
    let misalignment = req
        .misalignment_rows
        .unwrap_or(MISALIGNMENT_ROWS_1X / f64::from(ds));
    let skew = misalignment * line_time + req.start_skew_s;
    let required = skew / (1.0 - req.overlap);
    let lines_of = |s: f64| (s / line_time - 1e-9).ceil().max(1.0) as u32;
    let auto_lines = lines_of(required);
    let exposure_lines = match req.exposure {
        Exposure::Auto => auto_lines,
        Exposure::Seconds(s) | Exposure::Preferred(s) => {
            if !(s.is_finite() && s > 0.0) {
                return Err(range("exposure", s, "a positive number of seconds"));
            }
            // Longer than the longest frame can hold: refused before any integer conversion
            // (a float-to-int cast would saturate, and adding the margin would wrap).
            let margin = u32::from(limits::COARSE_INTEGRATION_TIME_MAX_MARGIN);
            let longest = max_fll - margin;
            let asked_lines = (s / line_time).round();
            if asked_lines > f64::from(longest) {
                return Err(PlanError::ExposureTooLong {
                    lines: asked_lines,
                    exposure_ms: s * 1e3,
                    frame_lines: max_fll,
                    margin,
                    max_lines: longest,
                    max_ms: f64::from(longest) * line_time * 1e3,
                });
            }
            let lines = (asked_lines as u32).max(1);
            let given = f64::from(lines) * line_time;
            if given + 1e-15 >= required {
                lines
            } else if matches!(req.exposure, Exposure::Preferred(_)) {
                auto_lines
            } else {
                return Err(PlanError::OverlapMissed {
                    exposure_ms: given * 1e3,
                    overlap_pct: 100.0 * (1.0 - skew / given).max(0.0),
                    required_pct: 100.0 * req.overlap,
                    skew_us: skew * 1e6,
                    needed_ms: f64::from(auto_lines) * line_time * 1e3,
                });
            }
        }
    };
    let margin = u32::from(limits::COARSE_INTEGRATION_TIME_MAX_MARGIN);
    let needed = exposure_lines.saturating_add(margin);
    if needed > fll {
        let lengthen = matches!(req.rate, Rate::Max)
            && !matches!(req.exposure, Exposure::Seconds(_))
            && needed <= max_fll;
        if lengthen {
            fll = needed;
            limited_by = Limit::Exposure;
        } else {
            let max_lines = fll.saturating_sub(margin);
            return Err(PlanError::ExposureTooLong {
                lines: f64::from(exposure_lines),
                exposure_ms: f64::from(exposure_lines) * line_time * 1e3,
                frame_lines: fll,
                margin,
                max_lines,
                max_ms: f64::from(max_lines) * line_time * 1e3,
            });
        }
    }
    t.fll = fll;
    t.limited_by = limited_by;
    Ok(ExposurePlan {
        lines: exposure_lines,
        misalignment,
        skew,
        required,
    })
}
