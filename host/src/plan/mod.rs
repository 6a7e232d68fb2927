//! Mode planning: from a [`ModeRequest`] (a preset of the paper's Table 1, or custom) to a
//! [`Plan`]: the CCS register values every sensor gets, the I2C bus time to apply them, and the
//! timing table (frame rate, exposure, line time, pixel rates, composite size).
//!
//! The rules, in order:
//! - The line is the sensor's minimum for the output width (`width + min_line_blanking_pck`,
//!   at least `min_line_length_pck`) unless the request names one; the frame is at least the
//!   output lines plus `min_frame_blanking_lines`.
//! - Frame rate = min(sensor limit `pixel_rate / (line_length_pck x min frame_length_lines)`,
//!   link limit `link capacity / bytes per snapshot` with every packet's header, CRC and
//!   padding counted). A requested rate above either is refused; `frame_length_lines` is the
//!   longest frame still at or above the requested rate, never above the limits.
//! - Exposure (the rolling-shutter calculation): skew = misalignment rows x line time + start
//!   skew; exposure >= skew / (1 - overlap), rounded up to whole lines, and at most the frame
//!   less the sensor's margin. With `Rate::Max` a long automatic exposure lengthens the frame.
//! - Everything is checked before a register value exists: a refused request writes nothing.

pub mod custom;
mod exposure;
mod geometry;
mod request;
mod timing;
mod validate;

pub use request::{
    Crop, DEFAULT_LINK_BYTES_PER_S, DEFAULT_OVERLAP, DEFAULT_ROWS_PER_PACKET, DEFAULT_START_SKEW_S,
    Exposure, MISALIGNMENT_ROWS_1X, ModeRequest, PIXEL_RATE_HZ, PRESETS, Rate, Sync,
};

use ccs::{Register, reg};
use datasheet::{cci, gain};
use fpga_proto::wire::stream::{FRAME_END_LEN, packet_len};
use serde::Serialize;

/// Why a request cannot be planned. Each names the constraint and its numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// Unknown preset.
    #[error("unknown mode `{0}` (presets: 15fps, 60fps, 230fps, full)")]
    UnknownMode(String),
    /// A request field is out of its range.
    #[error("{field} = {value} is out of range: {allowed}")]
    Range {
        /// Which field.
        field: &'static str,
        /// What was asked.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The crop leaves the pixel array.
    #[error(
        "crop {width}x{height} at ({x}, {y}) leaves the {array_w}x{array_h} pixel array (ends at column {x_end}, row {y_end})"
    )]
    CropOutside {
        /// First column.
        x: u32,
        /// First row.
        y: u32,
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Array width.
        array_w: u32,
        /// Array height.
        array_h: u32,
        /// Last column + 1.
        x_end: u64,
        /// Last row + 1.
        y_end: u64,
    },
    /// The requested line is shorter than the sensor allows.
    #[error(
        "line_length_pck {asked} is below the sensor's minimum {min} for a {width}-pixel line ({blanking} pixel clocks of blanking, at least {floor})"
    )]
    LineTooShort {
        /// Asked.
        asked: u32,
        /// Least allowed.
        min: u32,
        /// Output width.
        width: u32,
        /// Least horizontal blanking.
        blanking: u32,
        /// Least line length.
        floor: u32,
    },
    /// The requested rate is above the sensor limit.
    #[error(
        "{asked:.3} fps exceeds the sensor limit of {limit:.3} fps ({lines} lines of {line_us:.3} us)"
    )]
    SensorLimit {
        /// Asked.
        asked: f64,
        /// Limit.
        limit: f64,
        /// Least frame length, lines.
        lines: u32,
        /// Line time, us.
        line_us: f64,
    },
    /// The requested rate is above the link limit.
    #[error(
        "{asked:.3} fps exceeds the link limit of {limit:.3} fps ({bytes} bytes per snapshot over {link_gb_s:.3} GB/s)"
    )]
    LinkLimit {
        /// Asked.
        asked: f64,
        /// Limit.
        limit: f64,
        /// Bytes per snapshot.
        bytes: u64,
        /// Link capacity, GB/s.
        link_gb_s: f64,
    },
    /// Every sensor reads out at once: the snapshot arrives faster than the link sends it, and
    /// what waits does not fit the FPGA's FIFOs and frame buffer.
    #[error(
        "the readout outruns the link: {cameras} cameras read {snapshot_mb:.1} MB in {readout_ms:.2} ms ({arriving_gb_s:.2} GB/s against {link_gb_s:.2} GB/s), leaving {hold_mb:.1} MB to hold where the FIFOs and the frame buffer hold {capacity_mb:.1} MB; a line length of at least {line_length_pck} pixel clocks ({line_us:.2} us a line, at most {fps_then:.3} fps) fits, or a larger --frame-buffer-mib"
    )]
    BufferOverflow {
        /// Cameras.
        cameras: usize,
        /// Bytes per snapshot, MB.
        snapshot_mb: f64,
        /// The readout's duration, ms.
        readout_ms: f64,
        /// Rate the rows arrive at, GB/s.
        arriving_gb_s: f64,
        /// Link capacity, GB/s.
        link_gb_s: f64,
        /// What must wait, MB.
        hold_mb: f64,
        /// What the buffers hold, MB.
        capacity_mb: f64,
        /// The shortest line length that fits, pixel clocks.
        line_length_pck: u32,
        /// Its line time, us.
        line_us: f64,
        /// The fastest rate with that line (sensor and link limits).
        fps_then: f64,
    },
    /// The requested rate is below what the frame length register can reach.
    #[error(
        "{asked:.4} fps is below the slowest this line allows ({slowest:.4} fps at frame_length_lines {max_lines})"
    )]
    TooSlow {
        /// Asked.
        asked: f64,
        /// Slowest possible.
        slowest: f64,
        /// Largest frame length.
        max_lines: u32,
    },
    /// The exposure does not fit the frame.
    #[error(
        "exposure of {lines:.0} lines ({exposure_ms:.3} ms) is longer than the frame allows: {frame_lines} lines less the margin of {margin} = {max_lines} lines ({max_ms:.3} ms)"
    )]
    ExposureTooLong {
        /// Exposure, lines (as asked: it may be beyond any register).
        lines: f64,
        /// Exposure, ms.
        exposure_ms: f64,
        /// Frame length, lines.
        frame_lines: u32,
        /// Sensor margin, lines.
        margin: u32,
        /// Most exposure lines.
        max_lines: u32,
        /// Most exposure, ms.
        max_ms: f64,
    },
    /// The exposure misses the required overlap.
    #[error(
        "exposure {exposure_ms:.3} ms gives {overlap_pct:.2} % exposure overlap, below the required {required_pct:.2} %: the rolling-shutter skew of {skew_us:.1} us needs at least {needed_ms:.3} ms"
    )]
    OverlapMissed {
        /// Exposure, ms.
        exposure_ms: f64,
        /// Overlap it gives, percent.
        overlap_pct: f64,
        /// Required, percent.
        required_pct: f64,
        /// Skew, us.
        skew_us: f64,
        /// Least exposure, ms.
        needed_ms: f64,
    },
}

/// One register write of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RegisterWrite {
    /// CCS address.
    pub addr: u16,
    /// Value.
    pub value: u32,
    /// Register width, bytes.
    pub width: u8,
    /// CCS name.
    pub name: &'static str,
}

/// What limits the frame rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Limit {
    /// The requested rate is below both limits.
    Request,
    /// The sensor's line and frame timing.
    Sensor,
    /// The link's payload capacity.
    Link,
    /// A long automatic exposure lengthened the frame.
    Exposure,
}

/// A planned mode: the timing table, and the registers that make it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    /// Mode name.
    pub name: String,
    /// Downsampling factor.
    pub downsample: u32,
    /// Output pixels per row.
    pub width: u32,
    /// Output rows.
    pub height: u32,
    /// Readout window.
    pub crop: Crop,
    /// Frames per second.
    pub fps: f64,
    /// Exposure, seconds.
    pub exposure_s: f64,
    /// Exposure, lines.
    pub exposure_lines: u32,
    /// Line time, seconds.
    pub line_time_s: f64,
    /// Line length, pixel clocks.
    pub line_length_pck: u32,
    /// Frame length, lines.
    pub frame_length_lines: u32,
    /// The sensor's frame rate limit.
    pub sensor_limited_fps: f64,
    /// The link's frame rate limit.
    pub link_limited_fps: f64,
    /// What set the rate.
    pub limited_by: Limit,
    /// Overlap of neighbouring cameras' exposure windows.
    pub exposure_overlap: f64,
    /// The overlap that was required.
    pub required_overlap: f64,
    /// Rolling-shutter skew between corresponding rows of neighbours, seconds.
    pub skew_s: f64,
    /// Least exposure meeting the overlap, seconds.
    pub required_exposure_s: f64,
    /// Misalignment of corresponding rows assumed, output rows.
    pub misalignment_rows: f64,
    /// Cross-sensor start skew assumed, seconds.
    pub start_skew_s: f64,
    /// How the sensors are started together.
    pub sync: Sync,
    /// Analogue gain.
    pub gain: f64,
    /// Cameras.
    pub cameras: usize,
    /// Camera grid, rows x columns.
    pub grid: (usize, usize),
    /// Raw pixels per second, all cameras.
    pub raw_pixel_rate: f64,
    /// Bytes on the link per snapshot (all cameras, with protocol overhead).
    pub bytes_per_snapshot: u64,
    /// Link bytes per second at this rate.
    pub link_bytes_per_s_used: f64,
    /// Link capacity, bytes per second.
    pub link_bytes_per_s: f64,
    /// Rows per stream packet.
    pub rows_per_packet: u16,
    /// Bytes waiting in the FPGA when a snapshot's readout ends (it arrives faster than the
    /// link sends it).
    pub readout_hold_bytes: f64,
    /// What the FPGA's FIFOs and frame buffer hold, bytes.
    pub buffer_capacity_bytes: f64,
    /// The FPGA's FIFO depth per camera assumed, rows.
    pub fifo_rows: usize,
    /// The FPGA's frame buffer assumed, bytes.
    pub frame_buffer_bytes: u64,
    /// Object-side pixel, micrometres.
    pub object_pixel_um: f64,
    /// Composite width (the sensors' long axis), pixels.
    pub composite_width: u32,
    /// Composite height (the 9-camera direction), pixels.
    pub composite_height: u32,
    /// Register writes, in order (stream on is not part of a plan).
    pub registers: Vec<RegisterWrite>,
    /// I2C bus time to write them (all buses in lockstep), seconds.
    pub i2c_time_s: f64,
}

fn range(field: &'static str, value: impl ToString, allowed: &str) -> PlanError {
    PlanError::Range {
        field,
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

/// Bytes one camera frame takes on the link: frame start, row packets, frame end.
pub fn bytes_per_camera_frame(width: u32, height: u32, rows_per_packet: u16) -> u64 {
    let rpp = u32::from(rows_per_packet.max(1));
    let full = height / rpp;
    let rest = height % rpp;
    let row_bytes = |rows: u32| packet_len((rows * width) as usize) as u64;
    let mut total = u64::from(full) * row_bytes(rpp);
    if rest > 0 {
        total += row_bytes(rest);
    }
    total + packet_len(0) as u64 + packet_len(FRAME_END_LEN) as u64
}

/// The plan of a preset.
pub fn preset(name: &str) -> Result<Plan, PlanError> {
    let request = ModeRequest::preset(name).ok_or_else(|| PlanError::UnknownMode(name.into()))?;
    plan(&request)
}

/// Plan `req`, or say which constraint it violates: the request's ranges (`validate.rs`), the
/// line and frame timing (`timing.rs`), the exposure (`exposure.rs`) and the object-side
/// geometry (`geometry.rs`), in that order, before any register value exists.
pub fn plan(req: &ModeRequest) -> Result<Plan, PlanError> {
    validate::request(req)?;
    let mut t = timing::timing(req)?;
    let e = exposure::exposure(req, &mut t)?;
    let ds = req.downsample;
    let (width, height, fll) = (t.width, t.height, t.fll);
    let fps = t.fps_of(fll);
    let exposure_s = f64::from(e.lines) * t.line_time;
    // Validated: the gain has a code.
    let gain_code = gain::code_for(req.gain).unwrap_or(0);
    let registers = registers(req, width, height, t.llp, fll, e.lines, gain_code);
    let i2c_ps: u64 = registers
        .iter()
        .map(|r| cci::register_write_ps(r.width))
        .sum();
    let g = geometry::geometry(req.grid, ds, width, height);
    Ok(Plan {
        name: req.name.clone(),
        downsample: ds,
        width,
        height,
        crop: req.crop,
        fps,
        exposure_s,
        exposure_lines: e.lines,
        line_time_s: t.line_time,
        line_length_pck: t.llp,
        frame_length_lines: fll,
        sensor_limited_fps: t.sensor_limited_fps,
        link_limited_fps: t.link_limited_fps,
        limited_by: t.limited_by,
        exposure_overlap: (1.0 - e.skew / exposure_s).max(0.0),
        required_overlap: req.overlap,
        skew_s: e.skew,
        required_exposure_s: e.required,
        misalignment_rows: e.misalignment,
        start_skew_s: req.start_skew_s,
        sync: req.sync,
        gain: gain::of_code(gain_code),
        cameras: t.cameras,
        grid: req.grid,
        raw_pixel_rate: t.cameras as f64 * f64::from(width) * f64::from(height) * fps,
        bytes_per_snapshot: t.bytes_per_snapshot,
        link_bytes_per_s_used: t.bytes_per_snapshot as f64 * fps,
        link_bytes_per_s: req.link_bytes_per_s,
        rows_per_packet: req.rows_per_packet,
        readout_hold_bytes: t.burst.hold_bytes,
        buffer_capacity_bytes: t.burst.capacity_bytes,
        fifo_rows: req.fifo_rows,
        frame_buffer_bytes: req.frame_buffer_bytes,
        object_pixel_um: g.object_pixel_mm * 1e3,
        composite_width: g.composite_width,
        composite_height: g.composite_height,
        registers,
        i2c_time_s: i2c_ps as f64 * 1e-12,
    })
}

fn registers(
    req: &ModeRequest,
    width: u32,
    height: u32,
    llp: u32,
    fll: u32,
    coarse: u32,
    gain_code: u32,
) -> Vec<RegisterWrite> {
    let c = req.crop;
    let mut table: Vec<(Register, u32)> = vec![(
        reg::CSI_DATA_FORMAT,
        u32::from(ccs::data_format::RAW10_TO_8),
    )];
    match req.downsample {
        1 => table.extend([
            (reg::BINNING_MODE, 0),
            (reg::X_ODD_INC, 1),
            (reg::Y_ODD_INC, 1),
        ]),
        ds => table.extend([
            (reg::BINNING_MODE, 1),
            (reg::BINNING_TYPE, u32::from(ccs::binning::X2)),
            (reg::BINNING_WEIGHTING, 1),
            (reg::X_ODD_INC, if ds == 4 { 3 } else { 1 }),
            (reg::Y_ODD_INC, if ds == 4 { 3 } else { 1 }),
        ]),
    }
    table.extend([
        (reg::X_ADDR_START, c.x),
        (reg::X_ADDR_END, c.x + c.width - 1),
        (reg::Y_ADDR_START, c.y),
        (reg::Y_ADDR_END, c.y + c.height - 1),
        (reg::X_OUTPUT_SIZE, width),
        (reg::Y_OUTPUT_SIZE, height),
        (reg::DIGITAL_CROP_IMAGE_WIDTH, width),
        (reg::DIGITAL_CROP_IMAGE_HEIGHT, height),
        (reg::LINE_LENGTH_PCK, llp),
        (reg::FRAME_LENGTH_LINES, fll),
        (reg::COARSE_INTEGRATION_TIME, coarse),
        (reg::ANALOGUE_GAIN_CODE_GLOBAL, gain_code),
    ]);
    table
        .into_iter()
        .map(|(r, value)| RegisterWrite {
            addr: r.addr,
            value,
            width: r.width,
            name: r.name,
        })
        .collect()
}

impl Plan {
    /// The colour filter layout at the frames' origin: the datasheet's filter at the first
    /// block this plan reads (the crop's first column and row over the downsampling, as
    /// binning and skipping keep the filter's order).
    pub fn bayer_pattern(&self) -> datasheet::bayer::BayerPattern {
        datasheet::sensor::BAYER.of_readout(
            self.crop.x,
            self.crop.y,
            self.downsample,
            self.downsample,
        )
    }

    /// The register writes as `(Register, value)` pairs of the shared CCS map.
    pub fn table(&self) -> Vec<(Register, u32)> {
        self.registers
            .iter()
            .filter_map(|w| {
                ccs::lookup(w.addr)
                    .filter(|r| r.addr == w.addr)
                    .map(|r| (*r, w.value))
            })
            .collect()
    }
}
