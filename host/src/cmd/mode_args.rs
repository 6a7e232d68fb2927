//! The mode options shared by `mcam plan`, `mcam acquire` and friends: a preset, or a custom
//! mode built from the options, or a preset with some of them overridden.

use anyhow::{Context, bail};
use clap::Args;
use host::plan::{self, Crop, Exposure, ModeRequest, Plan, Rate};

/// Mode selection.
#[derive(Debug, Clone, Args)]
pub struct ModeArgs {
    /// Preset: 15fps, 60fps, 230fps or full. Other options override its values.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(plan::PRESETS))]
    pub mode: Option<String>,
    /// Readout window: `WxH` (centred) or `X,Y,WxH`, array pixels.
    #[arg(long, value_parser = Crop::parse)]
    pub crop: Option<Crop>,
    /// Downsampling: 1, 2 or 4.
    #[arg(long)]
    pub downsample: Option<u32>,
    /// Frame rate: a number of fps, or `max`.
    #[arg(long)]
    pub fps: Option<String>,
    /// Exposure: milliseconds, or `auto` (the rolling-shutter calculation).
    #[arg(long)]
    pub exposure_ms: Option<String>,
    /// Required overlap of neighbouring cameras' exposure windows (0..1).
    #[arg(long)]
    pub overlap: Option<f64>,
    /// Worst-case misalignment of corresponding rows, output rows (default 100 at 1x,
    /// scaled by the downsampling).
    #[arg(long)]
    pub misalignment_rows: Option<f64>,
    /// Cross-sensor start skew, microseconds.
    #[arg(long)]
    pub start_skew_us: Option<f64>,
    /// Camera grid to plan for, `ROWSxCOLS` (default 9x6).
    #[arg(long = "plan-cameras", value_parser = datasheet::grid::parse)]
    pub grid: Option<(usize, usize)>,
    /// Link payload capacity, GB/s.
    #[arg(long)]
    pub link_gbps: Option<f64>,
    /// The FPGA's frame buffer behind the per-camera FIFOs, MiB (default 1024; 0: FIFOs only).
    /// An instrument's own buffers replace it when acquiring.
    #[arg(long)]
    pub frame_buffer_mib: Option<u64>,
    /// Line length, pixel clocks (default: the sensor's minimum for the line).
    #[arg(long)]
    pub line_length_pck: Option<u32>,
    /// Analogue gain, 1 to 16.
    #[arg(long)]
    pub gain: Option<f64>,
    /// How the sensors start together: `free-run` (one lockstep stream-on write) or `trigger`
    /// (armed, then started by one edge of the FPGA's trigger line).
    #[arg(long, value_enum)]
    pub sync: Option<plan::Sync>,
}

impl ModeArgs {
    /// True when no option was given at all.
    pub fn is_empty(&self) -> bool {
        self.mode.is_none() && self.custom_fields() == 0 && self.sync.is_none()
    }

    fn custom_fields(&self) -> usize {
        [
            self.crop.is_some(),
            self.downsample.is_some(),
            self.fps.is_some(),
            self.exposure_ms.is_some(),
            self.overlap.is_some(),
            self.misalignment_rows.is_some(),
            self.start_skew_us.is_some(),
            self.grid.is_some(),
            self.link_gbps.is_some(),
            self.frame_buffer_mib.is_some(),
            self.line_length_pck.is_some(),
            self.gain.is_some(),
        ]
        .iter()
        .filter(|b| **b)
        .count()
    }

    /// The request these options describe.
    pub fn request(&self) -> anyhow::Result<ModeRequest> {
        let mut r = match &self.mode {
            Some(name) => {
                let mut r = ModeRequest::preset(name)
                    .ok_or_else(|| plan::PlanError::UnknownMode(name.clone()))?;
                if self.custom_fields() > 0 {
                    r.name = format!("{name}+custom");
                }
                r
            }
            None => ModeRequest::default(),
        };
        if let Some(c) = self.crop {
            r.crop = c;
        }
        if let Some(d) = self.downsample {
            r.downsample = d;
            if self.crop.is_none() && self.mode.as_deref() == Some("full") {
                r.crop = Crop::full();
            }
        }
        if let Some(f) = &self.fps {
            r.rate = if f == "max" {
                Rate::Max
            } else {
                Rate::Fps(
                    f.parse()
                        .with_context(|| format!("--fps `{f}` is neither a number nor `max`"))?,
                )
            };
        }
        if let Some(e) = &self.exposure_ms {
            r.exposure = if e == "auto" {
                Exposure::Auto
            } else {
                let ms: f64 = e.parse().with_context(|| {
                    format!("--exposure-ms `{e}` is neither a number nor `auto`")
                })?;
                Exposure::Seconds(ms * 1e-3)
            };
        }
        if let Some(o) = self.overlap {
            r.overlap = o;
        }
        if self.misalignment_rows.is_some() {
            r.misalignment_rows = self.misalignment_rows;
        }
        if let Some(s) = self.start_skew_us {
            r.start_skew_s = s * 1e-6;
        }
        if let Some(g) = self.grid {
            r.grid = g;
        }
        if let Some(l) = self.link_gbps {
            if !(l.is_finite() && l > 0.0) {
                bail!("--link-gbps must be a positive number, got {l}");
            }
            r.link_bytes_per_s = l * 1e9;
        }
        if let Some(mib) = self.frame_buffer_mib {
            if mib > 1 << 20 {
                bail!("--frame-buffer-mib must be 0 to 1048576, got {mib}");
            }
            r.frame_buffer_bytes = mib << 20;
        }
        if self.line_length_pck.is_some() {
            r.line_length_pck = self.line_length_pck;
        } else if self.mode.is_some() && (self.downsample.is_some() || self.crop.is_some()) {
            // A preset's line length belongs to its own readout.
            r.line_length_pck = None;
        }
        if let Some(g) = self.gain {
            r.gain = g;
        }
        if let Some(s) = self.sync {
            r.sync = s;
        }
        Ok(r)
    }

    /// Plan these options (a refused request names its constraint).
    pub fn plan(&self) -> anyhow::Result<Plan> {
        Ok(plan::plan(&self.request()?)?)
    }
}
