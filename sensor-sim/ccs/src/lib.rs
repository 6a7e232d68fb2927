//! The register map of the MCAM's image sensors: MIPI CCS (SMIA++) standard addresses, as an
//! IMX214-like sensor implements them. This is the register map, not the simulator: the simulated
//! sensor (`sensor-sim`) and the firmware's sensor driver (`firmware-shim`) both use these
//! definitions, and nothing else defines an address. The values the sensor's limit registers
//! hold are the `datasheet` crate's, re-exported as [`limits`]. `no_std`.
//!
//! Addresses are 16-bit CCI register indices. Multi-byte registers are big-endian: the byte at
//! `addr` is the most significant. Writing a single byte of a 16-bit register (as real drivers
//! do for the low byte) changes only that byte.

#![no_std]

pub mod limits;

/// Whether the host may write a register.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Access {
    /// Read-only (identification, status, limits).
    ReadOnly,
    /// Read-write.
    ReadWrite,
}

/// One register: its address, width in bytes, name (as the CCS specification spells it) and
/// access.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Register {
    /// CCI register index of the most significant byte.
    pub addr: u16,
    /// Width in bytes (1, 2 or 4).
    pub width: u8,
    /// CCS name.
    pub name: &'static str,
    /// Access.
    pub access: Access,
}

impl Register {
    const fn rw(addr: u16, width: u8, name: &'static str) -> Self {
        Self {
            addr,
            width,
            name,
            access: Access::ReadWrite,
        }
    }
    const fn ro(addr: u16, width: u8, name: &'static str) -> Self {
        Self {
            addr,
            width,
            name,
            access: Access::ReadOnly,
        }
    }

    /// The byte addresses the register spans.
    pub const fn span(&self) -> core::ops::Range<u16> {
        self.addr..self.addr + self.width as u16
    }

    /// The big-endian bytes of `value` for this register's width (its low `width` bytes).
    pub fn to_bytes(&self, value: u32) -> ([u8; 4], usize) {
        let all = value.to_be_bytes();
        let w = self.width as usize;
        let mut out = [0u8; 4];
        out[..w].copy_from_slice(&all[4 - w..]);
        (out, w)
    }

    /// The value of big-endian `bytes` (exactly `width` of them).
    pub fn from_bytes(&self, bytes: &[u8]) -> u32 {
        bytes
            .iter()
            .take(self.width as usize)
            .fold(0u32, |acc, &b| (acc << 8) | u32::from(b))
    }
}

/// Registers at or above this address are vendor-specific: accepted and stored, no meaning.
pub const VENDOR_BASE: u16 = 0x3000;

/// The model id this sensor reports (IMX214-like).
pub const MODEL_ID_VALUE: u16 = 0x0214;

/// Default 7-bit I2C (CCI) address.
pub const DEFAULT_I2C_ADDRESS: u8 = 0x10;

/// Parallel pixel paths of the readout: pixel rate = vt_pix_clk x this.
pub const PIXEL_PATHS: u32 = 4;

/// `mode_select` values.
pub mod mode {
    /// Software standby.
    pub const STANDBY: u8 = 0x00;
    /// Streaming.
    pub const STREAMING: u8 = 0x01;
}

/// `csi_data_format` values (upper byte: bits per pixel at the ADC, lower: on the link).
pub mod data_format {
    /// 10-bit pixels, sent as 10 bits (RAW10).
    pub const RAW10: u16 = 0x0A0A;
    /// 10-bit pixels, compressed or truncated to 8 bits on the link (RAW8).
    pub const RAW10_TO_8: u16 = 0x0A08;
    /// 8-bit pixels (RAW8).
    pub const RAW8: u16 = 0x0808;
}

/// `binning_type` values: upper nibble horizontal factor, lower nibble vertical.
pub mod binning {
    /// No binning.
    pub const NONE: u8 = 0x11;
    /// 2 x 2.
    pub const X2: u8 = 0x22;
    /// 4 x 4.
    pub const X4: u8 = 0x44;
}

/// `test_pattern_mode` values.
pub mod test_pattern {
    /// Normal image.
    pub const NONE: u16 = 0;
    /// Solid colour.
    pub const SOLID: u16 = 1;
    /// 100 % colour bars.
    pub const COLOUR_BARS: u16 = 2;
    /// Walking ones / PN9 in CCS; here a pseudo-random pattern.
    pub const PN9: u16 = 4;
}

/// The standard registers, by name.
pub mod reg {
    use super::Register;

    /// CCS model id (0x0000).
    pub const MODEL_ID: Register = Register::ro(0x0000, 2, "model_id");
    /// Revision.
    pub const REVISION_NUMBER: Register = Register::ro(0x0002, 1, "revision_number_major");
    /// Frames output since streaming started (wraps at 255; 0xFF means not streaming).
    pub const FRAME_COUNT: Register = Register::ro(0x0005, 1, "frame_count");
    /// Sensor model id (IMX214: 0x0214), what drivers check.
    pub const SENSOR_MODEL_ID: Register = Register::ro(0x0016, 2, "sensor_model_id");
    /// 0 standby, 1 streaming.
    pub const MODE_SELECT: Register = Register::rw(0x0100, 1, "mode_select");
    /// Bit 0 horizontal mirror, bit 1 vertical flip.
    pub const IMAGE_ORIENTATION: Register = Register::rw(0x0101, 1, "image_orientation");
    /// Write 1: reset every register to its default, enter standby.
    pub const SOFTWARE_RESET: Register = Register::rw(0x0103, 1, "software_reset");
    /// 1: hold parameter writes; 0: apply them together at the next frame boundary.
    pub const GROUPED_PARAMETER_HOLD: Register = Register::rw(0x0104, 1, "grouped_parameter_hold");
    /// Bits per pixel, ADC and link.
    pub const CSI_DATA_FORMAT: Register = Register::rw(0x0112, 2, "csi_data_format");
    /// CSI-2 lanes minus one.
    pub const CSI_LANE_MODE: Register = Register::rw(0x0114, 1, "csi_lane_mode");
    /// External clock, MHz in 8.8 fixed point (0x1800 = 24 MHz).
    pub const EXTCLK_FREQUENCY_MHZ: Register = Register::rw(0x0136, 2, "extclk_frequency_mhz");
    /// Fine integration time, pixel clocks.
    pub const FINE_INTEGRATION_TIME: Register = Register::rw(0x0200, 2, "fine_integration_time");
    /// Coarse integration time, lines.
    pub const COARSE_INTEGRATION_TIME: Register =
        Register::rw(0x0202, 2, "coarse_integration_time");
    /// Global analogue gain code.
    pub const ANALOGUE_GAIN_CODE_GLOBAL: Register =
        Register::rw(0x0204, 2, "analogue_gain_code_global");
    /// Digital gain, green of red rows (8.8 fixed point, 0x0100 = 1x).
    pub const DIGITAL_GAIN_GREENR: Register = Register::rw(0x020E, 2, "digital_gain_greenr");
    /// Digital gain, red.
    pub const DIGITAL_GAIN_RED: Register = Register::rw(0x0210, 2, "digital_gain_red");
    /// Digital gain, blue.
    pub const DIGITAL_GAIN_BLUE: Register = Register::rw(0x0212, 2, "digital_gain_blue");
    /// Digital gain, green of blue rows.
    pub const DIGITAL_GAIN_GREENB: Register = Register::rw(0x0214, 2, "digital_gain_greenb");
    /// Video timing pixel clock divider.
    pub const VT_PIX_CLK_DIV: Register = Register::rw(0x0300, 2, "vt_pix_clk_div");
    /// Video timing system clock divider.
    pub const VT_SYS_CLK_DIV: Register = Register::rw(0x0302, 2, "vt_sys_clk_div");
    /// PLL input divider.
    pub const PRE_PLL_CLK_DIV: Register = Register::rw(0x0304, 2, "pre_pll_clk_div");
    /// PLL multiplier.
    pub const PLL_MULTIPLIER: Register = Register::rw(0x0306, 2, "pll_multiplier");
    /// Output pixel clock divider.
    pub const OP_PIX_CLK_DIV: Register = Register::rw(0x0308, 2, "op_pix_clk_div");
    /// Output system clock divider.
    pub const OP_SYS_CLK_DIV: Register = Register::rw(0x030A, 2, "op_sys_clk_div");
    /// PLL mode (0 single, 1 dual).
    pub const PLL_MODE: Register = Register::rw(0x0310, 1, "pll_mode");
    /// Frame length, lines.
    pub const FRAME_LENGTH_LINES: Register = Register::rw(0x0340, 2, "frame_length_lines");
    /// Line length, pixel clocks.
    pub const LINE_LENGTH_PCK: Register = Register::rw(0x0342, 2, "line_length_pck");
    /// First column read.
    pub const X_ADDR_START: Register = Register::rw(0x0344, 2, "x_addr_start");
    /// First row read.
    pub const Y_ADDR_START: Register = Register::rw(0x0346, 2, "y_addr_start");
    /// Last column read.
    pub const X_ADDR_END: Register = Register::rw(0x0348, 2, "x_addr_end");
    /// Last row read.
    pub const Y_ADDR_END: Register = Register::rw(0x034A, 2, "y_addr_end");
    /// Output width.
    pub const X_OUTPUT_SIZE: Register = Register::rw(0x034C, 2, "x_output_size");
    /// Output height.
    pub const Y_OUTPUT_SIZE: Register = Register::rw(0x034E, 2, "y_output_size");
    /// Column increment for even pixels.
    pub const X_EVEN_INC: Register = Register::rw(0x0380, 2, "x_even_inc");
    /// Column increment for odd pixels (3 with x_even_inc 1: skip every other pair).
    pub const X_ODD_INC: Register = Register::rw(0x0382, 2, "x_odd_inc");
    /// Row increment for even rows.
    pub const Y_EVEN_INC: Register = Register::rw(0x0384, 2, "y_even_inc");
    /// Row increment for odd rows.
    pub const Y_ODD_INC: Register = Register::rw(0x0386, 2, "y_odd_inc");
    /// 0 no scaling, 1 horizontal, 2 horizontal and vertical.
    pub const SCALING_MODE: Register = Register::rw(0x0400, 2, "scaling_mode");
    /// 0 bayer sampling, 1 co-sited.
    pub const SPATIAL_SAMPLING: Register = Register::rw(0x0402, 2, "spatial_sampling");
    /// Scaler numerator (output = input x scale_n / scale_m).
    pub const SCALE_M: Register = Register::rw(0x0404, 2, "scale_m");
    /// Scaler denominator base (16 in CCS).
    pub const SCALE_N: Register = Register::rw(0x0406, 2, "scale_n");
    /// Digital crop, x offset.
    pub const DIGITAL_CROP_X_OFFSET: Register = Register::rw(0x0408, 2, "digital_crop_x_offset");
    /// Digital crop, y offset.
    pub const DIGITAL_CROP_Y_OFFSET: Register = Register::rw(0x040A, 2, "digital_crop_y_offset");
    /// Digital crop, width.
    pub const DIGITAL_CROP_IMAGE_WIDTH: Register =
        Register::rw(0x040C, 2, "digital_crop_image_width");
    /// Digital crop, height.
    pub const DIGITAL_CROP_IMAGE_HEIGHT: Register =
        Register::rw(0x040E, 2, "digital_crop_image_height");
    /// Test pattern.
    pub const TEST_PATTERN_MODE: Register = Register::rw(0x0600, 2, "test_pattern_mode");
    /// 0 binning off, 1 on.
    pub const BINNING_MODE: Register = Register::rw(0x0900, 1, "binning_mode");
    /// Binning factors, horizontal nibble, vertical nibble.
    pub const BINNING_TYPE: Register = Register::rw(0x0901, 1, "binning_type");
    /// 0 averaged, 1 summed.
    pub const BINNING_WEIGHTING: Register = Register::rw(0x0902, 1, "binning_weighting");
    /// Limit: shortest coarse integration, lines.
    pub const COARSE_INTEGRATION_TIME_MIN: Register =
        Register::ro(0x1004, 2, "coarse_integration_time_min");
    /// Limit: coarse integration must stay this many lines under frame_length_lines.
    pub const COARSE_INTEGRATION_TIME_MAX_MARGIN: Register =
        Register::ro(0x1006, 2, "coarse_integration_time_max_margin");
    /// Limit: shortest frame length, lines.
    pub const MIN_FRAME_LENGTH_LINES: Register = Register::ro(0x1140, 2, "min_frame_length_lines");
    /// Limit: longest frame length, lines.
    pub const MAX_FRAME_LENGTH_LINES: Register = Register::ro(0x1142, 2, "max_frame_length_lines");
    /// Limit: shortest line length, pixel clocks.
    pub const MIN_LINE_LENGTH_PCK: Register = Register::ro(0x1144, 2, "min_line_length_pck");
    /// Limit: longest line length, pixel clocks.
    pub const MAX_LINE_LENGTH_PCK: Register = Register::ro(0x1146, 2, "max_line_length_pck");
    /// Limit: least horizontal blanking, pixel clocks.
    pub const MIN_LINE_BLANKING_PCK: Register = Register::ro(0x1148, 2, "min_line_blanking_pck");
    /// Limit: least vertical blanking, lines.
    pub const MIN_FRAME_BLANKING_LINES: Register =
        Register::ro(0x114A, 2, "min_frame_blanking_lines");
}

/// Vendor-specific registers the MCAM uses (above [`VENDOR_BASE`]; not in [`ALL`], which holds
/// the standard map). Sony's IMX datasheets, which define the external-sync (XVS) input, are not
/// public: this address and its meaning are the simulator's and the firmware's shared choice,
/// to be replaced by the datasheet's on a real part.
pub mod vendor {
    use super::Register;

    /// Bit 0: start on the trigger input. With it set, `mode_select = 1` arms the sensor (PLL
    /// locked, no frames) and the first rising edge on XVS starts it; frames then free-run.
    pub const EXTERNAL_TRIGGER: Register = Register::rw(0x3F00, 1, "external_trigger");
}

/// Every register above, in address order.
pub const ALL: &[Register] = &[
    reg::MODEL_ID,
    reg::REVISION_NUMBER,
    reg::FRAME_COUNT,
    reg::SENSOR_MODEL_ID,
    reg::MODE_SELECT,
    reg::IMAGE_ORIENTATION,
    reg::SOFTWARE_RESET,
    reg::GROUPED_PARAMETER_HOLD,
    reg::CSI_DATA_FORMAT,
    reg::CSI_LANE_MODE,
    reg::EXTCLK_FREQUENCY_MHZ,
    reg::FINE_INTEGRATION_TIME,
    reg::COARSE_INTEGRATION_TIME,
    reg::ANALOGUE_GAIN_CODE_GLOBAL,
    reg::DIGITAL_GAIN_GREENR,
    reg::DIGITAL_GAIN_RED,
    reg::DIGITAL_GAIN_BLUE,
    reg::DIGITAL_GAIN_GREENB,
    reg::VT_PIX_CLK_DIV,
    reg::VT_SYS_CLK_DIV,
    reg::PRE_PLL_CLK_DIV,
    reg::PLL_MULTIPLIER,
    reg::OP_PIX_CLK_DIV,
    reg::OP_SYS_CLK_DIV,
    reg::PLL_MODE,
    reg::FRAME_LENGTH_LINES,
    reg::LINE_LENGTH_PCK,
    reg::X_ADDR_START,
    reg::Y_ADDR_START,
    reg::X_ADDR_END,
    reg::Y_ADDR_END,
    reg::X_OUTPUT_SIZE,
    reg::Y_OUTPUT_SIZE,
    reg::X_EVEN_INC,
    reg::X_ODD_INC,
    reg::Y_EVEN_INC,
    reg::Y_ODD_INC,
    reg::SCALING_MODE,
    reg::SPATIAL_SAMPLING,
    reg::SCALE_M,
    reg::SCALE_N,
    reg::DIGITAL_CROP_X_OFFSET,
    reg::DIGITAL_CROP_Y_OFFSET,
    reg::DIGITAL_CROP_IMAGE_WIDTH,
    reg::DIGITAL_CROP_IMAGE_HEIGHT,
    reg::TEST_PATTERN_MODE,
    reg::BINNING_MODE,
    reg::BINNING_TYPE,
    reg::BINNING_WEIGHTING,
    reg::COARSE_INTEGRATION_TIME_MIN,
    reg::COARSE_INTEGRATION_TIME_MAX_MARGIN,
    reg::MIN_FRAME_LENGTH_LINES,
    reg::MAX_FRAME_LENGTH_LINES,
    reg::MIN_LINE_LENGTH_PCK,
    reg::MAX_LINE_LENGTH_PCK,
    reg::MIN_LINE_BLANKING_PCK,
    reg::MIN_FRAME_BLANKING_LINES,
];

/// The register whose bytes include `addr`, if it is a standard one.
pub fn lookup(addr: u16) -> Option<&'static Register> {
    ALL.iter().find(|r| r.span().contains(&addr))
}

/// The register named `name` (CCS spelling).
pub fn by_name(name: &str) -> Option<&'static Register> {
    ALL.iter().find(|r| r.name == name)
}

/// Default value of each standard register after power-up or software reset, as
/// `(register, value)`; registers not listed reset to 0.
pub const DEFAULTS: &[(Register, u32)] = &[
    (reg::MODEL_ID, MODEL_ID_VALUE as u32),
    (reg::REVISION_NUMBER, 0x10),
    (reg::FRAME_COUNT, 0xFF),
    (reg::SENSOR_MODEL_ID, MODEL_ID_VALUE as u32),
    (reg::CSI_DATA_FORMAT, data_format::RAW10 as u32),
    (reg::CSI_LANE_MODE, 3),
    (reg::EXTCLK_FREQUENCY_MHZ, 0x1800),
    (reg::COARSE_INTEGRATION_TIME, 0x0C70),
    (reg::DIGITAL_GAIN_GREENR, 0x0100),
    (reg::DIGITAL_GAIN_RED, 0x0100),
    (reg::DIGITAL_GAIN_BLUE, 0x0100),
    (reg::DIGITAL_GAIN_GREENB, 0x0100),
    (reg::VT_PIX_CLK_DIV, 10),
    (reg::VT_SYS_CLK_DIV, 2),
    (reg::PRE_PLL_CLK_DIV, 2),
    (reg::PLL_MULTIPLIER, 96),
    (reg::OP_PIX_CLK_DIV, 10),
    (reg::OP_SYS_CLK_DIV, 2),
    (reg::FRAME_LENGTH_LINES, 3200),
    (reg::LINE_LENGTH_PCK, 4608),
    (reg::X_ADDR_END, limits::PIXEL_ARRAY_WIDTH as u32 - 1),
    (reg::Y_ADDR_END, limits::PIXEL_ARRAY_HEIGHT as u32 - 1),
    (reg::X_OUTPUT_SIZE, limits::PIXEL_ARRAY_WIDTH as u32),
    (reg::Y_OUTPUT_SIZE, limits::PIXEL_ARRAY_HEIGHT as u32),
    (reg::X_EVEN_INC, 1),
    (reg::X_ODD_INC, 1),
    (reg::Y_EVEN_INC, 1),
    (reg::Y_ODD_INC, 1),
    (reg::SCALE_M, 16),
    (reg::SCALE_N, 16),
    (
        reg::DIGITAL_CROP_IMAGE_WIDTH,
        limits::PIXEL_ARRAY_WIDTH as u32,
    ),
    (
        reg::DIGITAL_CROP_IMAGE_HEIGHT,
        limits::PIXEL_ARRAY_HEIGHT as u32,
    ),
    (reg::BINNING_TYPE, binning::NONE as u32),
    (
        reg::COARSE_INTEGRATION_TIME_MIN,
        limits::COARSE_INTEGRATION_TIME_MIN as u32,
    ),
    (
        reg::COARSE_INTEGRATION_TIME_MAX_MARGIN,
        limits::COARSE_INTEGRATION_TIME_MAX_MARGIN as u32,
    ),
    (
        reg::MIN_FRAME_LENGTH_LINES,
        limits::MIN_FRAME_LENGTH_LINES as u32,
    ),
    (
        reg::MAX_FRAME_LENGTH_LINES,
        limits::MAX_FRAME_LENGTH_LINES as u32,
    ),
    (reg::MIN_LINE_LENGTH_PCK, limits::MIN_LINE_LENGTH_PCK as u32),
    (reg::MAX_LINE_LENGTH_PCK, limits::MAX_LINE_LENGTH_PCK as u32),
    (
        reg::MIN_LINE_BLANKING_PCK,
        limits::MIN_LINE_BLANKING_PCK as u32,
    ),
    (
        reg::MIN_FRAME_BLANKING_LINES,
        limits::MIN_FRAME_BLANKING_LINES as u32,
    ),
];
