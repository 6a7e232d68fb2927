//! The frame timing a sensor latches at each frame start, with the sensor's limits enforced.
//!
//! All in pixel-clock cycles: a line is `line_length_pck` cycles, a frame is
//! `frame_length_lines` lines, a row integrates for `coarse x line_length_pck + fine` cycles and
//! its integration ends when its readout line begins.
//!
//! **Limits clamp, never refuse** (as IMX-class sensors do): a line shorter than the readout
//! needs (`line_pixels + min_line_blanking_pck`, and at least `min_line_length_pck`) is
//! lengthened; a frame shorter than its readout lines plus `min_frame_blanking_lines` is
//! lengthened; the coarse integration time is held within `[min, frame_length_lines - margin]`.
//! The register keeps the value written; [`FrameTiming::clamps`] says what was used instead.

use ccs::{limits, reg};

use crate::readout::{Clamp, Readout, clamped};
use crate::regs::RegisterFile;

/// The settings of one frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameTiming {
    /// Readout geometry.
    pub readout: Readout,
    /// Cycles per line.
    pub line_length_pck: u32,
    /// Lines per frame.
    pub frame_length_lines: u32,
    /// Integration, lines.
    pub coarse: u32,
    /// Integration, extra cycles.
    pub fine: u32,
    /// Analogue gain code.
    pub analogue_gain: u32,
    /// Digital gains (GreenR, Red, Blue, GreenB), 8.8 fixed point.
    pub digital_gain: [u32; 4],
    /// Test pattern mode.
    pub test_pattern: u32,
    /// Bits per pixel on the link (8 or 10).
    pub link_bits: u8,
    /// Image orientation bits (mirror, flip).
    pub orientation: u8,
    /// What was clamped to make the frame possible.
    pub clamps: Vec<Clamp>,
}

impl FrameTiming {
    /// The timing the registers ask for, within the limits.
    pub fn from_registers(r: &RegisterFile) -> Self {
        let mut clamps = Vec::new();
        let readout = Readout::from_registers(r, &mut clamps);
        let mut clamp = |register, written, used| clamped(&mut clamps, register, written, used);
        let min_llp = u32::from(limits::MIN_LINE_LENGTH_PCK)
            .max(u32::from(readout.line_pixels) + u32::from(limits::MIN_LINE_BLANKING_PCK));
        let llp_w = r.get(reg::LINE_LENGTH_PCK);
        let line_length_pck = clamp(
            "line_length_pck",
            llp_w,
            llp_w.clamp(min_llp, u32::from(limits::MAX_LINE_LENGTH_PCK)),
        );
        let min_fll = u32::from(limits::MIN_FRAME_LENGTH_LINES)
            .max(u32::from(readout.lines) + u32::from(limits::MIN_FRAME_BLANKING_LINES));
        let fll_w = r.get(reg::FRAME_LENGTH_LINES);
        let frame_length_lines = clamp(
            "frame_length_lines",
            fll_w,
            fll_w.clamp(min_fll, u32::from(limits::MAX_FRAME_LENGTH_LINES)),
        );
        let max_coarse = frame_length_lines - u32::from(limits::COARSE_INTEGRATION_TIME_MAX_MARGIN);
        let coarse_w = r.get(reg::COARSE_INTEGRATION_TIME);
        let coarse = clamp(
            "coarse_integration_time",
            coarse_w,
            coarse_w.clamp(u32::from(limits::COARSE_INTEGRATION_TIME_MIN), max_coarse),
        );
        let fine_w = r.get(reg::FINE_INTEGRATION_TIME);
        let fine = clamp(
            "fine_integration_time",
            fine_w,
            fine_w.min(line_length_pck - 1),
        );
        let link_bits = match r.get(reg::CSI_DATA_FORMAT) & 0xFF {
            8 => 8,
            _ => 10,
        };
        Self {
            readout,
            line_length_pck,
            frame_length_lines,
            coarse,
            fine,
            analogue_gain: r.get(reg::ANALOGUE_GAIN_CODE_GLOBAL),
            digital_gain: [
                r.get(reg::DIGITAL_GAIN_GREENR),
                r.get(reg::DIGITAL_GAIN_RED),
                r.get(reg::DIGITAL_GAIN_BLUE),
                r.get(reg::DIGITAL_GAIN_GREENB),
            ],
            test_pattern: r.get(reg::TEST_PATTERN_MODE),
            link_bits,
            orientation: r.get(reg::IMAGE_ORIENTATION) as u8,
            clamps,
        }
    }

    /// Cycles per frame.
    pub fn frame_cycles(&self) -> u64 {
        u64::from(self.line_length_pck) * u64::from(self.frame_length_lines)
    }

    /// Integration cycles.
    pub fn exposure_cycles(&self) -> u64 {
        u64::from(self.coarse) * u64::from(self.line_length_pck) + u64::from(self.fine)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn regs(writes: &[(ccs::Register, u32)]) -> RegisterFile {
        let mut r = RegisterFile::new();
        for &(reg, v) in writes {
            r.set(reg, v);
        }
        r
    }

    /// The MCAM 1x crop: 4096 x 1536 from the array centre, 20 us lines.
    fn mcam_1x() -> Vec<(ccs::Register, u32)> {
        vec![
            (reg::X_ADDR_START, 56),
            (reg::X_ADDR_END, 56 + 4095),
            (reg::Y_ADDR_START, 792),
            (reg::Y_ADDR_END, 792 + 1535),
            (reg::X_OUTPUT_SIZE, 4096),
            (reg::Y_OUTPUT_SIZE, 1536),
            (reg::DIGITAL_CROP_IMAGE_WIDTH, 4096),
            (reg::DIGITAL_CROP_IMAGE_HEIGHT, 1536),
            (reg::LINE_LENGTH_PCK, 4608),
            (reg::FRAME_LENGTH_LINES, 3333),
            (reg::COARSE_INTEGRATION_TIME, 1000),
        ]
    }

    #[test]
    fn mcam_1x_timing_by_hand() {
        let t = FrameTiming::from_registers(&regs(&mcam_1x()));
        assert!(t.clamps.is_empty(), "{:?}", t.clamps);
        assert_eq!(
            (t.readout.width, t.readout.height, t.readout.lines),
            (4096, 1536, 1536)
        );
        // 4608 cycles x 3333 lines = 15,358,464 cycles = 66.66 ms at 230.4 MHz (15.0 fps).
        assert_eq!(t.frame_cycles(), 15_358_464);
        // 1000 lines x 4608 = 4,608,000 cycles = 20.000 ms.
        assert_eq!(t.exposure_cycles(), 4_608_000);
    }

    #[test]
    fn short_line_and_frame_are_lengthened() {
        let mut w = mcam_1x();
        w.push((reg::LINE_LENGTH_PCK, 3000)); // < 4096 pixels + 160 blanking
        w.push((reg::FRAME_LENGTH_LINES, 1000)); // < 1536 lines + 8
        w.push((reg::COARSE_INTEGRATION_TIME, 5000));
        let t = FrameTiming::from_registers(&regs(&w));
        assert_eq!(t.line_length_pck, 4256);
        assert_eq!(t.frame_length_lines, 1544);
        assert_eq!(t.coarse, 1544 - 10);
        let names: Vec<_> = t.clamps.iter().map(|c| c.register).collect();
        assert_eq!(
            names,
            [
                "line_length_pck",
                "frame_length_lines",
                "coarse_integration_time"
            ]
        );
    }

    #[test]
    fn binning_halves_lines_and_pixels_but_not_the_line_floor() {
        let mut w = mcam_1x();
        w.extend([
            (reg::BINNING_MODE, 1),
            (reg::BINNING_TYPE, u32::from(ccs::binning::X2)),
            (reg::X_OUTPUT_SIZE, 2048),
            (reg::Y_OUTPUT_SIZE, 768),
            (reg::DIGITAL_CROP_IMAGE_WIDTH, 2048),
            (reg::DIGITAL_CROP_IMAGE_HEIGHT, 768),
            (reg::LINE_LENGTH_PCK, 2304),
            (reg::FRAME_LENGTH_LINES, 1666),
        ]);
        let t = FrameTiming::from_registers(&regs(&w));
        assert!(t.clamps.is_empty(), "{:?}", t.clamps);
        assert_eq!((t.readout.line_pixels, t.readout.lines), (2048, 768));
        assert_eq!(t.readout.array_row(1), 792 + 2);
        // 4x: binning 2x2 and skipping 2 (odd increment 3): 1024 pixels a line, 384 lines, and
        // the line still takes the 2304-cycle (10 us) floor.
        let mut w4 = w.clone();
        w4.extend([
            (reg::X_ODD_INC, 3),
            (reg::Y_ODD_INC, 3),
            (reg::X_OUTPUT_SIZE, 1024),
            (reg::Y_OUTPUT_SIZE, 384),
            (reg::DIGITAL_CROP_IMAGE_WIDTH, 1024),
            (reg::DIGITAL_CROP_IMAGE_HEIGHT, 384),
            (reg::LINE_LENGTH_PCK, 1000),
            (reg::FRAME_LENGTH_LINES, 435),
        ]);
        let t = FrameTiming::from_registers(&regs(&w4));
        assert_eq!(
            (t.readout.line_pixels, t.readout.lines, t.readout.width),
            (1024, 384, 1024)
        );
        assert_eq!(t.line_length_pck, 2304);
        assert_eq!(t.readout.array_row(1), 792 + 4);
        assert_eq!(t.readout.array_col(3), 56 + 12);
    }

    #[test]
    fn vertical_scaler_makes_a_row_from_two_lines() {
        let mut w = mcam_1x();
        w.extend([
            (reg::SCALING_MODE, 2),
            (reg::SCALE_M, 32),
            (reg::X_OUTPUT_SIZE, 2048),
            (reg::Y_OUTPUT_SIZE, 768),
        ]);
        let t = FrameTiming::from_registers(&regs(&w));
        assert_eq!(
            (t.readout.width, t.readout.height, t.readout.lines),
            (2048, 768, 1536)
        );
        assert_eq!(t.readout.line_of_row(0), 1);
        assert_eq!(t.readout.line_of_row(767), 1535);
    }
}
