//! The values of the sensor's read-only limit registers and its pixel array: the datasheet's
//! ([`datasheet::sensor`]), re-exported beside the addresses that read them.

pub use datasheet::sensor::{
    COARSE_INTEGRATION_TIME_MAX_MARGIN, COARSE_INTEGRATION_TIME_MIN, MAX_FRAME_LENGTH_LINES,
    MAX_LINE_LENGTH_PCK, MIN_FRAME_BLANKING_LINES, MIN_FRAME_LENGTH_LINES, MIN_LINE_BLANKING_PCK,
    MIN_LINE_LENGTH_PCK, PIXEL_ARRAY_HEIGHT, PIXEL_ARRAY_WIDTH, STREAM_ON_DELAY_PCK,
};
