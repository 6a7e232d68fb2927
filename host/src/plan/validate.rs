//! The request's own ranges, checked before any timing is computed: the downsampling, the
//! crop against the pixel array and the Bayer phase, the grid, the link, the start skew, the
//! misalignment, the gain and the packet size.

use datasheet::gain;

use super::{ModeRequest, PlanError, range};
use ccs::limits;

/// Check `req`'s fields against their ranges.
pub(super) fn request(req: &ModeRequest) -> Result<(), PlanError> {
    let array_w = u32::from(limits::PIXEL_ARRAY_WIDTH);
    let array_h = u32::from(limits::PIXEL_ARRAY_HEIGHT);
    let ds = req.downsample;
    if ![1, 2, 4].contains(&ds) {
        return Err(range("downsample", ds, "1, 2 or 4"));
    }
    let c = req.crop;
    if c.width == 0 || c.height == 0 {
        return Err(range(
            "crop",
            format!("{}x{}", c.width, c.height),
            "a non-empty window",
        ));
    }
    let (x_end, y_end) = (
        u64::from(c.x) + u64::from(c.width),
        u64::from(c.y) + u64::from(c.height),
    );
    if x_end > u64::from(array_w) || y_end > u64::from(array_h) {
        return Err(PlanError::CropOutside {
            x: c.x,
            y: c.y,
            width: c.width,
            height: c.height,
            array_w,
            array_h,
            x_end,
            y_end,
        });
    }
    if !c.x.is_multiple_of(2) || !c.y.is_multiple_of(2) {
        return Err(range(
            "crop start",
            format!("({}, {})", c.x, c.y),
            "even column and row (the Bayer phase)",
        ));
    }
    let step = 2 * ds;
    if !c.width.is_multiple_of(step) || !c.height.is_multiple_of(step) {
        return Err(range(
            "crop size",
            format!("{}x{}", c.width, c.height),
            &format!("multiples of {step} at {ds}x downsampling"),
        ));
    }
    if !(0.0..1.0).contains(&req.overlap) {
        return Err(range("overlap", req.overlap, "0 <= overlap < 1"));
    }
    let (rows, cols) = req.grid;
    if !datasheet::grid::fits(req.grid) {
        return Err(range(
            "cameras",
            format!("{rows}x{cols}"),
            "1x1 to 9x6 (the MCAM grid)",
        ));
    }
    if !(req.link_bytes_per_s.is_finite() && req.link_bytes_per_s > 0.0) {
        return Err(range(
            "link capacity",
            req.link_bytes_per_s,
            "a positive byte rate",
        ));
    }
    if !(req.start_skew_s.is_finite() && (0.0..=0.001).contains(&req.start_skew_s)) {
        return Err(range("start skew", req.start_skew_s, "0 to 1 ms"));
    }
    if let Some(m) = req.misalignment_rows
        && !(m.is_finite() && (0.0..=1_000.0).contains(&m))
    {
        return Err(range("misalignment rows", m, "0 to 1000"));
    }
    if gain::code_for(req.gain).is_none() {
        return Err(range("gain", req.gain, "1 to 16"));
    }
    if !(1..=1024).contains(&req.rows_per_packet) {
        return Err(range("rows per packet", req.rows_per_packet, "1 to 1024"));
    }
    Ok(())
}
