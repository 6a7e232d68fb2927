//! The sensor's fixed properties and timing limits (the values of the read-only limit
//! registers, and the pixel array). IMX214-like: 4208 x 3120 active pixels, 1.12 um pitch.

/// Active pixel columns.
pub const PIXEL_ARRAY_WIDTH: u16 = 4208;
/// Active pixel rows.
pub const PIXEL_ARRAY_HEIGHT: u16 = 3120;
/// Shortest coarse integration time, lines.
pub const COARSE_INTEGRATION_TIME_MIN: u16 = 1;
/// Coarse integration time must be at most frame_length_lines minus this.
pub const COARSE_INTEGRATION_TIME_MAX_MARGIN: u16 = 10;
/// Shortest frame, lines.
pub const MIN_FRAME_LENGTH_LINES: u16 = 32;
/// Longest frame, lines.
pub const MAX_FRAME_LENGTH_LINES: u16 = 0xFFFF;
/// Shortest line, pixel clocks: the analogue readout of one row takes at least this long,
/// whatever binning or skipping leaves to output (10 us at 230.4 Mpix/s).
pub const MIN_LINE_LENGTH_PCK: u16 = 2304;
/// Longest line, pixel clocks.
pub const MAX_LINE_LENGTH_PCK: u16 = 0xFFF0;
/// Least horizontal blanking after the pixels a line reads out, pixel clocks.
pub const MIN_LINE_BLANKING_PCK: u16 = 160;
/// Least vertical blanking after the rows a frame reads out, lines.
pub const MIN_FRAME_BLANKING_LINES: u16 = 8;
/// Pixel clocks from the ACK of the `mode_select = 1` data byte to the first frame's start.
pub const STREAM_ON_DELAY_PCK: u64 = 2304;
