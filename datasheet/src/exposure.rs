//! Exposure and frame timing in the sensor's units: a line is `line_length_pck` pixel clocks,
//! a frame `frame_length_lines` lines, and the exposure (`coarse_integration_time`) a whole
//! number of lines between [`sensor::COARSE_INTEGRATION_TIME_MIN`] and the frame less
//! [`sensor::COARSE_INTEGRATION_TIME_MAX_MARGIN`].

use crate::sensor;

/// Seconds one line of `line_length_pck` pixel clocks takes.
pub fn line_time_s(line_length_pck: u16) -> f64 {
    f64::from(line_length_pck) / sensor::PIXEL_RATE_HZ as f64
}

/// Frames per second of a frame of `frame_length_lines` lines of `line_length_pck` clocks.
pub fn frame_rate_hz(line_length_pck: u16, frame_length_lines: u16) -> f64 {
    sensor::PIXEL_RATE_HZ as f64 / (f64::from(line_length_pck) * f64::from(frame_length_lines))
}

/// The longest exposure a frame of `frame_length_lines` allows, lines.
pub fn max_lines(frame_length_lines: u16) -> u16 {
    frame_length_lines.saturating_sub(sensor::COARSE_INTEGRATION_TIME_MAX_MARGIN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_full_frame_at_the_shortest_line() {
        // 3120 rows + 8 blanking lines at 10 us a line: 31.3 ms, 31.97 fps.
        let fll = sensor::PIXEL_ARRAY_HEIGHT + sensor::MIN_FRAME_BLANKING_LINES;
        assert!((line_time_s(sensor::MIN_LINE_LENGTH_PCK) - 10e-6).abs() < 1e-15);
        assert!((frame_rate_hz(sensor::MIN_LINE_LENGTH_PCK, fll) - 1e5 / 3128.0).abs() < 1e-9);
        assert_eq!(max_lines(fll), 3118);
        assert_eq!(max_lines(5), 0);
    }
}
