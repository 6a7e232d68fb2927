//! Line and frame timing: the line for the output width (or the one asked), the frame length
//! for the asked rate under the sensor's and the link's limits, and the readout burst against
//! the FPGA's buffers.

use firmware_shim::buffering::{Buffering, Burst};

use super::{Limit, ModeRequest, PIXEL_RATE_HZ, PlanError, Rate, bytes_per_camera_frame, range};
use ccs::limits;

/// The timing of a valid request.
pub(super) struct Timing {
    /// Output frame width, pixels.
    pub width: u32,
    /// Output rows.
    pub height: u32,
    /// Line length, pixel clocks.
    pub llp: u32,
    /// Seconds a line.
    pub line_time: f64,
    /// Longest frame the sensor allows, lines.
    pub max_fll: u32,
    /// Frame length chosen, lines.
    pub fll: u32,
    /// What limits the rate.
    pub limited_by: Limit,
    /// The sensor's rate limit, fps.
    pub sensor_limited_fps: f64,
    /// The link's rate limit, fps.
    pub link_limited_fps: f64,
    /// Cameras read out.
    pub cameras: usize,
    /// Link bytes a snapshot takes.
    pub bytes_per_snapshot: u64,
    /// The readout burst against the buffers.
    pub burst: Burst,
}

impl Timing {
    /// Frames per second of a frame of `fll` lines.
    pub fn fps_of(&self, fll: u32) -> f64 {
        PIXEL_RATE_HZ / (f64::from(self.llp) * f64::from(fll))
    }
}

/// The timing of `req` (already [validated](super::validate::request)).
pub(super) fn timing(req: &ModeRequest) -> Result<Timing, PlanError> {
    let c = req.crop;
    let ds = req.downsample;
    let width = c.width / ds;
    let height = c.height / ds;
    let blanking = u32::from(limits::MIN_LINE_BLANKING_PCK);
    let floor = u32::from(limits::MIN_LINE_LENGTH_PCK);
    let min_llp = floor.max(width + blanking);
    let llp = req.line_length_pck.unwrap_or(min_llp);
    if llp < min_llp {
        return Err(PlanError::LineTooShort {
            asked: llp,
            min: min_llp,
            width,
            blanking,
            floor,
        });
    }
    if llp > u32::from(limits::MAX_LINE_LENGTH_PCK) {
        return Err(range(
            "line_length_pck",
            llp,
            &format!("at most {}", limits::MAX_LINE_LENGTH_PCK),
        ));
    }
    let line_time = f64::from(llp) / PIXEL_RATE_HZ;
    let min_fll = (height + u32::from(limits::MIN_FRAME_BLANKING_LINES))
        .max(u32::from(limits::MIN_FRAME_LENGTH_LINES));
    let max_fll = u32::from(limits::MAX_FRAME_LENGTH_LINES);
    let fps_of = |fll: u32| PIXEL_RATE_HZ / (f64::from(llp) * f64::from(fll));
    let sensor_limited_fps = fps_of(min_fll);
    let cameras = req.cameras();
    let bytes_per_snapshot =
        cameras as u64 * bytes_per_camera_frame(width, height, req.rows_per_packet);
    let link_limited_fps = req.link_bytes_per_s / bytes_per_snapshot as f64;
    let max_fps = sensor_limited_fps.min(link_limited_fps);
    // The longest frame whose rate is still within the limits.
    let fll_for = |fps: f64| -> u32 {
        let exact = PIXEL_RATE_HZ / (f64::from(llp) * fps);
        let mut fll = exact.ceil().max(f64::from(min_fll)).min(f64::from(max_fll)) as u32;
        while fll < max_fll && fps_of(fll) > max_fps * (1.0 + 1e-12) {
            fll += 1;
        }
        fll
    };
    let (fll, limited_by) = match req.rate {
        Rate::Max => (
            fll_for(max_fps),
            if sensor_limited_fps <= link_limited_fps {
                Limit::Sensor
            } else {
                Limit::Link
            },
        ),
        Rate::Fps(asked) => {
            if !(asked.is_finite() && asked > 0.0) {
                return Err(range("frame rate", asked, "a positive number of fps"));
            }
            // Small tolerance: "15 fps" is met by 14.999..., refused only when truly over.
            let tol = 1.0 + 1e-9;
            if asked > sensor_limited_fps * tol && sensor_limited_fps <= link_limited_fps {
                return Err(PlanError::SensorLimit {
                    asked,
                    limit: sensor_limited_fps,
                    lines: min_fll,
                    line_us: line_time * 1e6,
                });
            }
            if asked > link_limited_fps * tol {
                return Err(PlanError::LinkLimit {
                    asked,
                    limit: link_limited_fps,
                    bytes: bytes_per_snapshot,
                    link_gb_s: req.link_bytes_per_s / 1e9,
                });
            }
            if asked < fps_of(max_fll) {
                return Err(PlanError::TooSlow {
                    asked,
                    slowest: fps_of(max_fll),
                    max_lines: max_fll,
                });
            }
            // Nearest frame length at or above the requested rate (floor of the exact
            // length), unless that would pass a limit.
            let exact = PIXEL_RATE_HZ / (f64::from(llp) * asked);
            let mut fll = ((exact + 1e-9).floor() as u32).clamp(min_fll, max_fll);
            while fll < max_fll && fps_of(fll) > max_fps * (1.0 + 1e-12) {
                fll += 1;
            }
            (fll, Limit::Request)
        }
    };

    // The readout burst against the FPGA's buffers (the same model its packetizer runs).
    let buffering = Buffering {
        fifo_rows: req.fifo_rows,
        frame_buffer_bytes: req.frame_buffer_bytes,
        link_bytes_per_s: req.link_bytes_per_s as u64,
    };
    let per_camera = bytes_per_camera_frame(width, height, req.rows_per_packet);
    let rpp = u32::from(req.rows_per_packet);
    let burst = buffering.burst(cameras as u32, height, per_camera, line_time, rpp);
    if !burst.fits() {
        let lt = buffering.shortest_line_time_s(cameras as u32, height, per_camera, rpp);
        let pck = ((lt * PIXEL_RATE_HZ).ceil() as u32).max(llp);
        let fps_then =
            (PIXEL_RATE_HZ / (f64::from(pck) * f64::from(min_fll))).min(link_limited_fps);
        return Err(PlanError::BufferOverflow {
            cameras,
            snapshot_mb: burst.snapshot_bytes / 1e6,
            readout_ms: burst.readout_s * 1e3,
            arriving_gb_s: burst.arriving_bytes_per_s / 1e9,
            link_gb_s: req.link_bytes_per_s / 1e9,
            hold_mb: burst.hold_bytes / 1e6,
            capacity_mb: burst.capacity_bytes / 1e6,
            line_length_pck: pck,
            line_us: f64::from(pck) / PIXEL_RATE_HZ * 1e6,
            fps_then,
        });
    }
    Ok(Timing {
        width,
        height,
        llp,
        line_time,
        max_fll,
        fll,
        limited_by,
        sensor_limited_fps,
        link_limited_fps,
        cameras,
        bytes_per_snapshot,
        burst,
    })
}
