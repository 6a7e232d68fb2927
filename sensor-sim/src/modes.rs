//! The MCAM presets as sensor register tables (the sensor-side view of the paper's Table 1), and
//! helpers that program a simulated sensor over its bus and capture a frame of pixels.
//!
//! | preset | readout | output | line | frame | integration | gain |
//! |---|---|---|---|---|---|---|
//! | `15fps` | 4096 x 1536 crop | 4096 x 1536 | 4608 pck (20 us) | 3333 lines (15.0 fps) | 1000 lines (20 ms) | 1x |
//! | `60fps` | crop, 2x2 binning (summed) | 2048 x 768 | 2304 pck (10 us) | 1666 lines (60.0 fps) | 500 lines (5 ms) | 4x |
//! | `230fps` | crop, 2x2 binning + 2x skipping | 1024 x 384 | 2304 pck (10 us) | 434 lines (230.4 fps) | 250 lines (2.5 ms) | 8x |
//! | `full` | whole array | 4208 x 3120 | 4608 pck (20 us) | 6755 lines (7.40 fps) | 1000 lines (20 ms) | 1x |
//!
//! All at 230.4 Mpix/s (24 MHz / 2 x 96 / 2 / 10 x 4) and 8 bits on the link (`csi_data_format`
//! 0x0A08). `full` runs at the link limit (5.25 GB/s over 709.3 MB per snapshot in packets of 32 rows:
//! 135.1 ms, 6755 lines of 20 us); the host's
//! planner derives the same numbers from the link and rolling-shutter constraints.

use ccs::{Register, reg};

use crate::cci;
use crate::pixels::Renderer;
use crate::sensor::{Event, Frame, I2cError, Sensor};
use crate::time::SimTime;

/// A preset's register values, in the order a driver writes them (stream-on last, separately).
pub fn preset(name: &str) -> Option<Vec<(Register, u32)>> {
    let crop_1536 = |x0: u32, y0: u32| {
        vec![
            (reg::X_ADDR_START, x0),
            (reg::X_ADDR_END, x0 + 4095),
            (reg::Y_ADDR_START, y0),
            (reg::Y_ADDR_END, y0 + 1535),
        ]
    };
    let out = |w: u32, h: u32| {
        vec![
            (reg::X_OUTPUT_SIZE, w),
            (reg::Y_OUTPUT_SIZE, h),
            (reg::DIGITAL_CROP_IMAGE_WIDTH, w),
            (reg::DIGITAL_CROP_IMAGE_HEIGHT, h),
        ]
    };
    let timing = |llp: u32, fll: u32, coarse: u32, gain: u32| {
        vec![
            (reg::LINE_LENGTH_PCK, llp),
            (reg::FRAME_LENGTH_LINES, fll),
            (reg::COARSE_INTEGRATION_TIME, coarse),
            (reg::ANALOGUE_GAIN_CODE_GLOBAL, gain),
        ]
    };
    let common = vec![(
        reg::CSI_DATA_FORMAT,
        u32::from(ccs::data_format::RAW10_TO_8),
    )];
    let no_binning = vec![
        (reg::BINNING_MODE, 0),
        (reg::X_ODD_INC, 1),
        (reg::Y_ODD_INC, 1),
    ];
    let binning = |odd_inc: u32| {
        vec![
            (reg::BINNING_MODE, 1),
            (reg::BINNING_TYPE, u32::from(ccs::binning::X2)),
            (reg::BINNING_WEIGHTING, 1),
            (reg::X_ODD_INC, odd_inc),
            (reg::Y_ODD_INC, odd_inc),
        ]
    };
    let table = match name {
        "15fps" => [
            common,
            no_binning,
            crop_1536(56, 792),
            out(4096, 1536),
            timing(4608, 3333, 1000, 0),
        ]
        .concat(),
        "60fps" => [
            common,
            binning(1),
            crop_1536(56, 792),
            out(2048, 768),
            timing(2304, 1666, 500, 384),
        ]
        .concat(),
        "230fps" => [
            common,
            binning(3),
            crop_1536(56, 792),
            out(1024, 384),
            timing(2304, 434, 250, 448),
        ]
        .concat(),
        "full" => [
            common,
            no_binning,
            vec![
                (reg::X_ADDR_START, 0),
                (reg::X_ADDR_END, 4207),
                (reg::Y_ADDR_START, 0),
                (reg::Y_ADDR_END, 3119),
            ],
            out(4208, 3120),
            timing(4608, 6755, 1000, 0),
        ]
        .concat(),
        _ => return None,
    };
    Some(table)
}

/// Names of the presets.
pub const PRESETS: &[&str] = &["15fps", "60fps", "230fps", "full"];

/// Write a register table over the sensor's bus from `start`, one transaction per register
/// (index and its bytes, big-endian). Returns when the bus is free after the last one.
pub fn program(
    sensor: &mut Sensor,
    start: SimTime,
    table: &[(Register, u32)],
) -> Result<SimTime, I2cError> {
    let mut t = start;
    for &(r, v) in table {
        let (bytes, n) = r.to_bytes(v);
        t = sensor.write_registers(t, r.addr, &bytes[..n])? + cci::BUS_FREE;
    }
    Ok(t)
}

/// One captured frame of raw pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct RawFrame {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Bits per pixel on the link.
    pub bits: u8,
    /// Row-major Bayer values.
    pub data: Vec<u16>,
    /// The frame's timing.
    pub frame: Frame,
}

impl RawFrame {
    /// The colour filter layout at the frame's origin ([`Readout::bayer`](crate::readout::Readout::bayer)).
    pub fn bayer(&self) -> imaging::BayerPattern {
        self.frame.timing.readout.bayer()
    }

    /// The frame demosaiced by its own colour filter, as interleaved 8-bit RGB (full scale:
    /// the link's bit depth).
    pub fn to_rgb8(&self) -> Vec<u8> {
        let max = if self.bits == 8 { 255.0 } else { 1023.0 };
        let [r, g, b] = imaging::demosaic(&self.data, self.width, self.height, self.bayer(), max);
        imaging::to_rgb8([&r, &g, &b])
    }
}

/// Why a capture failed.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The bus failed.
    #[error(transparent)]
    I2c(#[from] I2cError),
    /// The sensor did not reach the frame (not streaming, or frames longer than a minute).
    #[error("frame {0} did not start within a minute of simulated time (is the sensor streaming?)")]
    NoFrame(u64),
}

/// Program `table`, start streaming, and render frame number `index` (frame 0's integration
/// began before streaming did, so use 1 or later for a real image). Returns the frame.
pub fn capture(
    sensor: &mut Sensor,
    table: &[(Register, u32)],
    index: u64,
    renderer: &Renderer<'_>,
) -> Result<RawFrame, CaptureError> {
    let t = program(sensor, SimTime::ZERO, table)?;
    sensor.write_registers(t, reg::MODE_SELECT.addr, &[ccs::mode::STREAMING])?;
    let mut horizon = t;
    while horizon < t + SimTime::from_ms(60_000) {
        horizon += SimTime::from_ms(10);
        for e in sensor.run_until(horizon) {
            if let Event::FrameStart(f) = e
                && f.index == index
            {
                let ro = f.timing.readout;
                let (w, h) = (usize::from(ro.width), usize::from(ro.height));
                let mut data = vec![0u16; w * h];
                for (r, out) in data.chunks_mut(w).enumerate() {
                    renderer.render_row(&f, &f.row(r as u16), out);
                }
                return Ok(RawFrame {
                    width: w,
                    height: h,
                    bits: f.timing.link_bits,
                    data,
                    frame: (*f).clone(),
                });
            }
        }
    }
    Err(CaptureError::NoFrame(index))
}
