//! The row aggregator and packetizer: rows from every sensor's CSI-2 receiver land in a finite
//! per-camera FIFO, and what a full FIFO cannot take in the frame buffer all cameras share (the
//! [`Buffering`] model); an arbiter takes them round-robin onto the link as `fpga-proto` stream
//! packets (frame-start record, rows packets, frame-end record per camera frame), paced by the
//! link's payload rate. A camera's rows leave in the order they came, so the FIFO always holds
//! its oldest `fifo_rows` waiting rows and the frame buffer the rest.
//!
//! Time is passed in (picoseconds of the simulation or the FPGA's clock). Before anything new is
//! accepted at time `t`, the link is run up to `t`, so occupancy is what it would be in
//! hardware. A row that finds its camera's FIFO and the frame buffer full is dropped and
//! counted three ways: the
//! camera's cumulative `dropped_rows` in every later packet header, the `OVERFLOW` flag on that
//! camera's next rows packet, and the frame-end record (`rows_dropped`, status `Overflow`).
//! Nothing is ever hidden: rows sent + rows dropped = rows the sensor delivered.

use alloc::collections::VecDeque;
use alloc::vec::Vec;

use fpga_proto::wire::stream::{
    Flags, FrameEnd, FrameStatus, PacketType, PixelFormat, StreamRepr, encode_into,
};

pub use crate::buffering::Buffering;

/// Packetizer settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PacketizerConfig {
    /// Cameras (at most 64).
    pub cameras: u8,
    /// Rows per rows packet.
    pub rows_per_packet: u16,
    /// The FIFOs, the frame buffer and the link.
    pub buffering: Buffering,
    /// Frequency of the counter the timestamps count, stated in every frame end, Hz.
    pub clock_hz: u32,
}

/// Counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PacketizerStats {
    /// Packets sent.
    pub packets: u64,
    /// Bytes sent.
    pub bytes: u64,
    /// Rows accepted into FIFOs.
    pub rows_in: u64,
    /// Rows sent.
    pub rows_sent: u64,
    /// Rows dropped at a full FIFO with the frame buffer full too.
    pub rows_dropped: u64,
    /// Times a row found its FIFO and the frame buffer full.
    pub overflows: u64,
    /// Most rows waiting in any one FIFO.
    pub fifo_high_water: u64,
    /// Rows that waited in the frame buffer (their FIFO was full).
    pub rows_buffered: u64,
    /// Most bytes of pixels in the frame buffer at once.
    pub frame_buffer_high_water: u64,
}

#[derive(Debug)]
enum Item {
    Start {
        frame: u32,
        rows: u16,
        width: u16,
        timestamp: u64,
    },
    Row {
        frame: u32,
        row: u16,
        timestamp: u64,
        pixels: Vec<u8>,
    },
    End {
        frame: u32,
        rows: u16,
        width: u16,
        timestamp: u64,
        dropped: u32,
    },
}

#[derive(Debug, Default)]
struct Camera {
    queue: VecDeque<Item>,
    rows_queued: usize,
    /// Bytes of this camera's rows in the frame buffer (those beyond its FIFO's depth).
    buffered_bytes: u64,
    camera_seq: u32,
    dropped_total: u32,
    overflow_pending: bool,
    /// Rows sent of the frame being sent (since its start record went out).
    sent: u32,
    /// Rows dropped of the frame being received (since its start arrived).
    dropped: u32,
}

/// The aggregator and packetizer.
#[derive(Debug)]
pub struct Packetizer {
    config: PacketizerConfig,
    cameras: Vec<Camera>,
    link_seq: u32,
    link_free_at: u64,
    next_camera: usize,
    /// Bytes of pixels in the frame buffer, all cameras.
    buffered_bytes: u64,
    out: Vec<u8>,
    stats: PacketizerStats,
}

impl Packetizer {
    /// A packetizer with empty FIFOs and an idle link.
    pub fn new(config: PacketizerConfig) -> Self {
        let n = usize::from(config.cameras.min(64));
        Self {
            config,
            cameras: (0..n).map(|_| Camera::default()).collect(),
            link_seq: 0,
            link_free_at: 0,
            next_camera: 0,
            buffered_bytes: 0,
            out: Vec::new(),
            stats: PacketizerStats::default(),
        }
    }

    /// Counters.
    pub fn stats(&self) -> PacketizerStats {
        self.stats
    }

    /// Rows per packet from now on (the host's `ConfigureStream`).
    pub fn set_rows_per_packet(&mut self, rows: u16) {
        self.config.rows_per_packet = rows.max(1);
    }

    /// Take the bytes put on the link so far.
    pub fn take_output(&mut self) -> Vec<u8> {
        core::mem::take(&mut self.out)
    }

    /// A camera's frame started at `at` (sensor timestamp `timestamp` cycles).
    pub fn frame_start(
        &mut self,
        at: u64,
        camera: u8,
        frame: u32,
        rows: u16,
        width: u16,
        timestamp: u64,
    ) {
        self.advance(at);
        if let Some(c) = self.cameras.get_mut(usize::from(camera)) {
            c.dropped = 0;
            c.queue.push_back(Item::Start {
                frame,
                rows,
                width,
                timestamp,
            });
        }
    }

    /// A row arrived from a camera's receiver at `at`.
    pub fn row(
        &mut self,
        at: u64,
        camera: u8,
        frame: u32,
        row: u16,
        timestamp: u64,
        pixels: &[u8],
    ) {
        self.advance(at);
        let depth = self.config.buffering.fifo_rows;
        let Some(c) = self.cameras.get_mut(usize::from(camera)) else {
            return;
        };
        let bytes = pixels.len() as u64;
        let to_frame_buffer = c.rows_queued >= depth;
        if to_frame_buffer && self.buffered_bytes + bytes > self.config.buffering.frame_buffer_bytes
        {
            c.dropped += 1;
            c.dropped_total = c.dropped_total.wrapping_add(1);
            c.overflow_pending = true;
            self.stats.rows_dropped += 1;
            self.stats.overflows += 1;
            return;
        }
        c.rows_queued += 1;
        self.stats.rows_in += 1;
        if to_frame_buffer {
            c.buffered_bytes += bytes;
            self.buffered_bytes += bytes;
            self.stats.rows_buffered += 1;
            self.stats.frame_buffer_high_water =
                self.stats.frame_buffer_high_water.max(self.buffered_bytes);
        }
        self.stats.fifo_high_water = self
            .stats
            .fifo_high_water
            .max(c.rows_queued.min(depth) as u64);
        c.queue.push_back(Item::Row {
            frame,
            row,
            timestamp,
            pixels: pixels.to_vec(),
        });
    }

    /// A camera's frame ended at `at`.
    pub fn frame_end(
        &mut self,
        at: u64,
        camera: u8,
        frame: u32,
        rows: u16,
        width: u16,
        timestamp: u64,
    ) {
        self.advance(at);
        if let Some(c) = self.cameras.get_mut(usize::from(camera)) {
            let dropped = c.dropped;
            c.queue.push_back(Item::End {
                frame,
                rows,
                width,
                timestamp,
                dropped,
            });
        }
    }

    /// Run the link up to `t`: send what is ready, round-robin, as fast as the link allows.
    pub fn advance(&mut self, t: u64) {
        loop {
            let start = self.link_free_at;
            if start > t {
                return;
            }
            let n = self.cameras.len();
            let Some(cam) = (0..n)
                .map(|k| (self.next_camera + k) % n)
                .find(|&i| self.ready(i))
            else {
                // Idle: the link waits for data.
                self.link_free_at = self.link_free_at.max(t);
                return;
            };
            self.next_camera = (cam + 1) % n;
            let len = self.send(cam);
            let ps = (len as u128 * 1_000_000_000_000u128)
                .div_ceil(u128::from(self.config.buffering.link_bytes_per_s.max(1)));
            self.link_free_at = start + u64::try_from(ps).unwrap_or(u64::MAX);
        }
    }

    /// Flush everything queued (end of streaming), link pacing ignored.
    pub fn flush(&mut self) {
        while let Some(cam) = (0..self.cameras.len()).find(|&i| !self.cameras[i].queue.is_empty()) {
            self.send(cam);
        }
    }

    /// Whether camera `i` has something worth a packet: a record, a full packet of rows, or the
    /// rows that end its frame.
    fn ready(&self, i: usize) -> bool {
        let c = &self.cameras[i];
        match c.queue.front() {
            None => false,
            Some(Item::Start { .. } | Item::End { .. }) => true,
            Some(Item::Row { .. }) => {
                c.rows_queued >= usize::from(self.config.rows_per_packet)
                    || c.queue.iter().any(|it| matches!(it, Item::End { .. }))
            }
        }
    }

    fn header(&mut self, cam: usize, packet_type: PacketType, frame: u32) -> StreamRepr {
        let c = &mut self.cameras[cam];
        let repr = StreamRepr {
            packet_type,
            camera: cam as u8,
            pixel_format: PixelFormat::Raw8,
            frame_id: frame,
            first_row: 0,
            row_count: 0,
            row_width: 0,
            flags: Flags::default(),
            payload_len: 0,
            timestamp: 0,
            link_seq: self.link_seq,
            camera_seq: c.camera_seq,
            dropped_rows: c.dropped_total,
        };
        self.link_seq = self.link_seq.wrapping_add(1);
        c.camera_seq = c.camera_seq.wrapping_add(1);
        repr
    }

    /// Send one packet from camera `cam`; returns its length on the wire.
    fn send(&mut self, cam: usize) -> usize {
        let before = self.out.len();
        let Some(item) = self.cameras[cam].queue.pop_front() else {
            return 0;
        };
        match item {
            Item::Start {
                frame,
                rows,
                width,
                timestamp,
            } => {
                self.cameras[cam].sent = 0;
                let h = StreamRepr {
                    row_count: rows,
                    row_width: width,
                    timestamp,
                    ..self.header(cam, PacketType::FrameStart, frame)
                };
                self.emit(&h, &[]);
            }
            Item::End {
                frame,
                rows,
                width,
                timestamp,
                dropped,
            } => {
                let status = if dropped > 0 {
                    FrameStatus::Overflow
                } else {
                    FrameStatus::Complete
                };
                let end = FrameEnd {
                    status,
                    rows_sent: self.cameras[cam].sent,
                    rows_dropped: dropped,
                    clock_hz: self.config.clock_hz,
                };
                let h = StreamRepr {
                    row_count: rows,
                    row_width: width,
                    timestamp,
                    ..self.header(cam, PacketType::FrameEnd, frame)
                };
                self.emit(&h, &end.to_bytes());
            }
            Item::Row {
                frame,
                row,
                timestamp,
                pixels,
            } => {
                let width = pixels.len();
                let mut payload = pixels;
                let mut count = 1u16;
                // Consecutive rows of the same frame, up to a packet's worth and never more than
                // one packet's payload can hold.
                let fit = (fpga_proto::wire::stream::MAX_PAYLOAD_LEN / width.max(1)).max(1);
                let most = self
                    .config
                    .rows_per_packet
                    .min(u16::try_from(fit).unwrap_or(u16::MAX));
                while count < most {
                    match self.cameras[cam].queue.front() {
                        Some(Item::Row {
                            frame: f,
                            row: r,
                            pixels: p,
                            ..
                        }) if *f == frame && *r == row + count && p.len() == width => {
                            payload.extend_from_slice(p);
                            self.cameras[cam].queue.pop_front();
                            count += 1;
                        }
                        _ => break,
                    }
                }
                let depth = self.config.buffering.fifo_rows;
                let c = &mut self.cameras[cam];
                // The oldest rows leave the FIFO, and as many move up from the frame buffer.
                let before = c.rows_queued.saturating_sub(depth);
                c.rows_queued -= usize::from(count);
                let moved = before - c.rows_queued.saturating_sub(depth);
                let freed = if c.rows_queued <= depth {
                    c.buffered_bytes
                } else {
                    (moved as u64 * width as u64).min(c.buffered_bytes)
                };
                c.buffered_bytes -= freed;
                self.buffered_bytes = self.buffered_bytes.saturating_sub(freed);
                c.sent += u32::from(count);
                let overflow = core::mem::take(&mut c.overflow_pending);
                self.stats.rows_sent += u64::from(count);
                let last = matches!(self.cameras[cam].queue.front(), Some(Item::End { .. }));
                let mut flags = 0;
                if overflow {
                    flags |= Flags::OVERFLOW;
                }
                if last {
                    flags |= Flags::LAST_ROWS;
                }
                let h = StreamRepr {
                    first_row: row,
                    row_count: count,
                    row_width: width as u16,
                    flags: Flags(flags),
                    timestamp,
                    ..self.header(cam, PacketType::Rows, frame)
                };
                self.emit(&h, &payload);
            }
        }
        let len = self.out.len() - before;
        self.stats.packets += 1;
        self.stats.bytes += len as u64;
        len
    }

    fn emit(&mut self, header: &StreamRepr, payload: &[u8]) {
        // Lengths are the packetizer's own and always valid; a failure would be a bug here, and
        // sends nothing rather than a malformed packet.
        let _ = encode_into(header, payload, &mut self.out);
    }
}
