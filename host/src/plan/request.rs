//! What a user asks of a mode: the crop, downsampling, frame rate, exposure and the constraints
//! the plan must meet. The presets are requests too, so they go through the same checks.

use serde::Serialize;

/// Sensor pixel rate, pixels per second: 24 MHz / 2 x 96 / 2 / 10 x 4 parallel paths.
pub const PIXEL_RATE_HZ: f64 = datasheet::sensor::PIXEL_RATE_HZ as f64;
/// Default link payload capacity, bytes per second (PCIe Gen3 x8 after DMA overhead; the
/// firmware's [`firmware_shim::buffering::DEFAULT_LINK_BYTES_PER_S`]).
pub const DEFAULT_LINK_BYTES_PER_S: f64 = firmware_shim::buffering::DEFAULT_LINK_BYTES_PER_S as f64;
/// Default required overlap of neighbouring cameras' exposure windows.
pub const DEFAULT_OVERLAP: f64 = 0.9;
/// Worst-case misalignment of corresponding rows of neighbouring cameras at 1x, rows.
pub const MISALIGNMENT_ROWS_1X: f64 = 100.0;
/// Default cross-sensor start skew, seconds: the lockstep I2C masters write `mode_select` on
/// the same SCL edge of every bus, and `firmware-shim` measures 0 us. The bound the design
/// allows is one SCL period (10 us): pass it to plan for the worst case.
pub const DEFAULT_START_SKEW_S: f64 = 0.0;
/// Rows per stream packet the firmware uses unless configured otherwise (the wire format's
/// [`fpga_proto::wire::stream::DEFAULT_ROWS_PER_PACKET`]).
pub const DEFAULT_ROWS_PER_PACKET: u16 = fpga_proto::wire::stream::DEFAULT_ROWS_PER_PACKET;

/// A readout window on the pixel array, in array pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Crop {
    /// First column.
    pub x: u32,
    /// First row.
    pub y: u32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

impl Crop {
    /// A `width x height` window centred on the array (start rounded down to an even pixel,
    /// so the Bayer phase is kept). A window larger than the array is returned as asked, to be
    /// refused by the planner with its numbers.
    pub fn centred(width: u32, height: u32) -> Self {
        let w = u32::from(ccs::limits::PIXEL_ARRAY_WIDTH);
        let h = u32::from(ccs::limits::PIXEL_ARRAY_HEIGHT);
        Self {
            x: (w.saturating_sub(width) / 2) & !1,
            y: (h.saturating_sub(height) / 2) & !1,
            width,
            height,
        }
    }

    /// The whole array.
    pub fn full() -> Self {
        Self::centred(
            u32::from(ccs::limits::PIXEL_ARRAY_WIDTH),
            u32::from(ccs::limits::PIXEL_ARRAY_HEIGHT),
        )
    }

    /// Parse `WxH` (centred) or `X,Y,WxH`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let size = |t: &str| -> Result<(u32, u32), String> {
            let (w, h) = t
                .split_once(['x', 'X'])
                .ok_or_else(|| format!("crop size `{t}` is not WIDTHxHEIGHT"))?;
            let n = |v: &str| {
                v.trim()
                    .parse::<u32>()
                    .map_err(|_| format!("crop size `{t}`: `{v}` is not a whole number"))
            };
            Ok((n(w)?, n(h)?))
        };
        let parts: Vec<&str> = s.split(',').collect();
        match parts.as_slice() {
            [wh] => {
                let (w, h) = size(wh)?;
                Ok(Self::centred(w, h))
            }
            [x, y, wh] => {
                let n = |v: &str| {
                    v.trim()
                        .parse::<u32>()
                        .map_err(|_| format!("crop `{s}`: `{v}` is not a whole number"))
                };
                let (width, height) = size(wh)?;
                Ok(Self {
                    x: n(x)?,
                    y: n(y)?,
                    width,
                    height,
                })
            }
            _ => Err(format!("crop `{s}` is neither WxH nor X,Y,WxH")),
        }
    }
}

/// How fast to run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rate {
    /// As fast as the sensor and the link allow (and the exposure, when it is automatic).
    Max,
    /// This many frames per second, refused if the sensor or the link cannot.
    Fps(f64),
}

/// How long to integrate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Exposure {
    /// The rolling-shutter calculation: the shortest exposure meeting the overlap.
    Auto,
    /// This many seconds; refused if it misses the overlap or does not fit the frame.
    Seconds(f64),
    /// This many seconds when it meets the overlap, else automatic (how the presets keep the
    /// paper's exposures).
    Preferred(f64),
}

/// How the sensors' frames are started together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Sync {
    /// One lockstep stream-on write on every bus: the sensors start on its acknowledge,
    /// within the I2C masters' start spread (a microsecond in simulation).
    #[default]
    FreeRun,
    /// Armed by the stream-on write, then started by one edge of the FPGA's trigger line on
    /// every sensor's XVS input (within an EXTCLK period, 42 ns).
    Trigger,
}

impl Sync {
    /// Its name as the CLI, `--json` and the store spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::FreeRun => "free-run",
            Self::Trigger => "trigger",
        }
    }
}

/// A mode request: everything the planner needs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModeRequest {
    /// Name (a preset's, or `custom`).
    pub name: String,
    /// Readout window on the array.
    pub crop: Crop,
    /// Downsampling: 1 (none), 2 (2 x 2 charge binning), 4 (2 x 2 binning of every other
    /// pixel pair).
    pub downsample: u32,
    /// Frame rate.
    pub rate: Rate,
    /// Exposure.
    pub exposure: Exposure,
    /// Required overlap of neighbouring cameras' exposure windows, 0..1.
    pub overlap: f64,
    /// Worst-case misalignment of corresponding rows, output rows; `None` is 100 at 1x
    /// scaled by the downsampling.
    pub misalignment_rows: Option<f64>,
    /// Cross-sensor start skew, seconds.
    pub start_skew_s: f64,
    /// Camera grid, rows x columns (9 x 6 on the MCAM).
    pub grid: (usize, usize),
    /// Link payload capacity, bytes per second.
    pub link_bytes_per_s: f64,
    /// The FPGA's FIFO depth per camera, rows.
    pub fifo_rows: usize,
    /// The FPGA's frame buffer shared by all cameras, bytes.
    pub frame_buffer_bytes: u64,
    /// Line length in pixel clocks; `None` is the sensor's minimum for the line.
    pub line_length_pck: Option<u32>,
    /// Analogue gain, 1 to 16.
    pub gain: f64,
    /// Rows per stream packet.
    pub rows_per_packet: u16,
    /// How the sensors are started together.
    pub sync: Sync,
}

impl Default for ModeRequest {
    /// A custom mode: the 4096 x 1536 crop at 1x, as fast as possible, automatic exposure.
    fn default() -> Self {
        Self {
            name: "custom".into(),
            crop: Crop::centred(4096, 1536),
            downsample: 1,
            rate: Rate::Max,
            exposure: Exposure::Auto,
            overlap: DEFAULT_OVERLAP,
            misalignment_rows: None,
            start_skew_s: DEFAULT_START_SKEW_S,
            grid: (9, 6),
            link_bytes_per_s: DEFAULT_LINK_BYTES_PER_S,
            fifo_rows: firmware_shim::buffering::DEFAULT_FIFO_ROWS,
            frame_buffer_bytes: firmware_shim::buffering::DEFAULT_FRAME_BUFFER_BYTES,
            line_length_pck: None,
            gain: 1.0,
            rows_per_packet: DEFAULT_ROWS_PER_PACKET,
            sync: Sync::FreeRun,
        }
    }
}

/// The preset names, in table order.
pub const PRESETS: &[&str] = &["15fps", "60fps", "230fps", "full"];

impl ModeRequest {
    /// A preset of the paper's Table 1: `15fps`, `60fps`, `230fps` or `full`.
    ///
    /// Line lengths are the paper's (20 us at 1x; 10 us at 2x and 4x, the sensor's minimum),
    /// exposures the paper's where they meet the overlap, gains what keeps the binned modes'
    /// brightness in range.
    pub fn preset(name: &str) -> Option<Self> {
        let base = Self {
            name: name.to_string(),
            ..Self::default()
        };
        Some(match name {
            "15fps" => Self {
                rate: Rate::Fps(15.0),
                exposure: Exposure::Preferred(0.020),
                line_length_pck: Some(4608),
                ..base
            },
            "60fps" => Self {
                downsample: 2,
                rate: Rate::Fps(60.0),
                exposure: Exposure::Preferred(0.005),
                line_length_pck: Some(2304),
                gain: 4.0,
                ..base
            },
            "230fps" => Self {
                downsample: 4,
                rate: Rate::Fps(230.0),
                exposure: Exposure::Preferred(0.0025),
                line_length_pck: Some(2304),
                gain: 8.0,
                ..base
            },
            "full" => Self {
                crop: Crop::full(),
                rate: Rate::Max,
                exposure: Exposure::Auto,
                line_length_pck: Some(4608),
                ..base
            },
            _ => return None,
        })
    }

    /// Cameras in the grid.
    pub fn cameras(&self) -> usize {
        self.grid.0 * self.grid.1
    }
}
