//! The analogue gain code (`analogue_gain_code_global`, IMX214 style): gain = 512 / (512 - code)
//! for codes 0 to 480, so 1x at 0 and 16x at 480.

/// The largest code the sensor honours; larger codes give the same gain.
pub const MAX_CODE: u32 = 480;
/// The gain of [`MAX_CODE`].
pub const MAX_GAIN: f64 = 16.0;

/// The gain a code gives (codes above [`MAX_CODE`] saturate there).
pub fn of_code(code: u32) -> f64 {
    let code = if code > MAX_CODE { MAX_CODE } else { code };
    512.0 / (512.0 - code as f64)
}

/// The code whose gain is nearest `gain`, for a gain of 1 to [`MAX_GAIN`]; `None` outside
/// that range (or for a NaN).
pub fn code_for(gain: f64) -> Option<u32> {
    if !(1.0..=MAX_GAIN).contains(&gain) {
        return None;
    }
    // 0 <= 512 - 512 / gain <= 480; rounding half up (core has no `round`).
    Some((512.0 - 512.0 / gain + 0.5) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_and_gains_round_trip() {
        assert_eq!(of_code(0), 1.0);
        assert_eq!(of_code(256), 2.0);
        assert_eq!(of_code(480), 16.0);
        assert_eq!(of_code(511), 16.0);
        assert_eq!(code_for(1.0), Some(0));
        assert_eq!(code_for(2.0), Some(256));
        assert_eq!(code_for(16.0), Some(480));
        assert_eq!(code_for(0.5), None);
        assert_eq!(code_for(f64::NAN), None);
        for code in 0..=MAX_CODE {
            assert_eq!(code_for(of_code(code)), Some(code));
        }
    }
}
