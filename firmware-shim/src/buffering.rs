//! The FPGA's buffering between the sensors and the link, one model for the firmware (whose
//! [`crate::packetizer`] runs it row by row) and the host's planner (which checks a mode's
//! readout burst against it before any register is written).
//!
//! Rows from each sensor land in that camera's FIFO (`fifo_rows` deep, on chip); what a full
//! FIFO cannot take goes to a frame buffer in DDR shared by every camera
//! (`frame_buffer_bytes`); the link drains them round-robin at `link_bytes_per_s`. A row is
//! lost only when its FIFO and the frame buffer are both full.
//!
//! All sensors of the array read out at once, so a snapshot arrives in a burst: at 9 x 6 in the
//! 15fps preset 340 MB in 30.7 ms (11.1 GB/s against a 5.25 GB/s link), 179 MB of which must
//! wait. [`Buffering::burst`] is that arithmetic; the defaults hold every preset of the paper
//! at the full array (the full-sensor preset's 383 MB is the largest).

/// FIFO depth per camera, rows (the default).
pub const DEFAULT_FIFO_ROWS: usize = 256;

/// The frame buffer's size, bytes (the default): 1 GiB of DDR, room for the largest burst of
/// the paper's presets at the full array (the full-sensor preset's 383 MB) with margin.
pub const DEFAULT_FRAME_BUFFER_BYTES: u64 = 1 << 30;

/// The link's payload rate, bytes per second (the default: PCIe Gen3 x8 less its overheads).
pub const DEFAULT_LINK_BYTES_PER_S: u64 = 5_250_000_000;

/// The buffers and the link that drains them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Buffering {
    /// FIFO depth per camera, rows.
    pub fifo_rows: usize,
    /// The shared frame buffer, bytes (0: FIFOs only).
    pub frame_buffer_bytes: u64,
    /// Link payload rate, bytes per second.
    pub link_bytes_per_s: u64,
}

impl Default for Buffering {
    fn default() -> Self {
        Self {
            fifo_rows: DEFAULT_FIFO_ROWS,
            frame_buffer_bytes: DEFAULT_FRAME_BUFFER_BYTES,
            link_bytes_per_s: DEFAULT_LINK_BYTES_PER_S,
        }
    }
}

/// What one snapshot's readout asks of the buffers: every camera reads `rows` rows, one per
/// line time, and the link sends while they arrive, from the moment the first packet of rows
/// is complete.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Burst {
    /// Seconds the readout lasts (`rows` line times).
    pub readout_s: f64,
    /// Bytes of the snapshot on the link (every camera's records, headers and rows).
    pub snapshot_bytes: f64,
    /// Rate the rows arrive at during the readout, bytes per second.
    pub arriving_bytes_per_s: f64,
    /// Bytes waiting when the readout ends: what arrived less what the link sent meanwhile
    /// (from the first full packet on).
    pub hold_bytes: f64,
    /// What the FIFOs (less a packet each, the arbiter's round) and the frame buffer hold
    /// together, bytes.
    pub capacity_bytes: f64,
    /// Seconds from the readout's start until the link has sent the whole snapshot.
    pub drain_s: f64,
}

impl Burst {
    /// Whether the burst fits the buffers.
    pub fn fits(&self) -> bool {
        self.hold_bytes <= self.capacity_bytes
    }

    /// Megabytes that do not fit (0 when it fits).
    pub fn overflow_mb(&self) -> f64 {
        (self.hold_bytes - self.capacity_bytes).max(0.0) / 1e6
    }
}

impl Buffering {
    /// The burst of `cameras` cameras each reading `rows` rows of `bytes_per_camera_frame`
    /// bytes on the wire (all of a camera's packets for one frame), one row per
    /// `line_time_s`, sent in packets of `rows_per_packet` rows.
    pub fn burst(
        &self,
        cameras: u32,
        rows: u32,
        bytes_per_camera_frame: u64,
        line_time_s: f64,
        rows_per_packet: u32,
    ) -> Burst {
        let link = self.link_bytes_per_s.max(1) as f64;
        let readout_s = f64::from(rows) * line_time_s;
        let sending_s = (readout_s - f64::from(rows_per_packet.min(rows)) * line_time_s).max(0.0);
        let snapshot_bytes = f64::from(cameras) * bytes_per_camera_frame as f64;
        let arriving = if readout_s > 0.0 {
            snapshot_bytes / readout_s
        } else {
            f64::INFINITY
        };
        let hold = (snapshot_bytes - link * sending_s).max(0.0);
        // The round-robin arbiter serves a camera once a round, so one camera may wait a
        // packet longer than the average: a packet's worth of each FIFO is not slack.
        let row_bytes = bytes_per_camera_frame as f64 / f64::from(rows.max(1));
        let slack_rows = self.fifo_rows.saturating_sub(rows_per_packet as usize);
        let fifos = f64::from(cameras) * slack_rows as f64 * row_bytes;
        Burst {
            readout_s,
            snapshot_bytes,
            arriving_bytes_per_s: arriving,
            hold_bytes: hold,
            capacity_bytes: fifos + self.frame_buffer_bytes as f64,
            drain_s: snapshot_bytes / link,
        }
    }

    /// The shortest line time, seconds, whose burst fits (the readout slowed until the link
    /// and the buffers keep up): `(snapshot - capacity) / (link * (rows - rows_per_packet))`.
    pub fn shortest_line_time_s(
        &self,
        cameras: u32,
        rows: u32,
        bytes_per_camera_frame: u64,
        rows_per_packet: u32,
    ) -> f64 {
        let b = self.burst(cameras, rows, bytes_per_camera_frame, 0.0, rows_per_packet);
        let excess = (b.snapshot_bytes - b.capacity_bytes).max(0.0);
        let sending_rows = rows.saturating_sub(rows_per_packet).max(1);
        excess / (self.link_bytes_per_s.max(1) as f64 * f64::from(sending_rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 15fps preset at 9 x 6, restated from its parts: 4096 x 1536 rows, 20 us lines, 192
    /// packets of 8 rows (48-byte header, 4-byte CRC, padded to 8: 32824 bytes) and two
    /// records per camera frame.
    #[test]
    fn the_15fps_burst_at_the_full_array() {
        let per_camera = 192 * 32_824 + 56 + 72;
        let fifo_only = Buffering {
            frame_buffer_bytes: 0,
            ..Buffering::default()
        };
        let b = fifo_only.burst(54, 1536, per_camera, 20e-6, 8);
        assert!((b.readout_s - 30.72e-3).abs() < 1e-9);
        assert!((b.snapshot_bytes - 340_326_144.0).abs() < 1.0);
        assert!((b.arriving_bytes_per_s / 1e9 - 11.078).abs() < 0.001);
        // 340.33 MB less 5.25 GB/s over 30.72 ms less the first packet's 8 lines (0.16 ms).
        assert!(
            (b.hold_bytes / 1e6 - 179.89).abs() < 0.01,
            "{}",
            b.hold_bytes
        );
        assert!(!b.fits());
        let default = Buffering::default();
        assert!(default.burst(54, 1536, per_camera, 20e-6, 8).fits());
        // FIFOs alone (55 MB: 248 rows of 4103 bytes each, a packet short of 256) need the
        // readout slowed to 35.6 us a line.
        let lt = fifo_only.shortest_line_time_s(54, 1536, per_camera, 8);
        assert!((lt * 1e6 - 35.57).abs() < 0.02, "{lt}");
        assert!(fifo_only.burst(54, 1536, per_camera, lt * 1.0001, 8).fits());
        assert!(!fifo_only.burst(54, 1536, per_camera, lt * 0.999, 8).fits());
    }
}
