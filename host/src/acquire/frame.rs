//! Frame and snapshot assembly: verified packets in, camera frames and synchronized snapshots
//! out. Row payloads stay the decoder's `Bytes` slices (no copy); a frame is complete only if
//! it started, every row arrived exactly once at the announced size, and its frame-end record
//! says complete with nothing dropped. Anything else is delivered marked, with what is missing.
//!
//! A snapshot (one frame id, all cameras) is released once every expected camera has ended
//! that frame or started a later one, or when more than [`MAX_OPEN`] snapshots are pending (a
//! camera that fell silent), or when the stream ends.

use std::collections::{BTreeMap, VecDeque};
use std::ops::Range;

use bytes::Bytes;
use fpga_proto::decoder::Decoded;
use fpga_proto::wire::stream::{FrameEnd, FrameStatus, PacketType};
use serde::Serialize;

/// Snapshots held open waiting for late cameras before the oldest is released regardless.
pub const MAX_OPEN: usize = 4;

/// Rows received in one packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RowChunk {
    /// First row.
    pub first_row: u16,
    /// Rows.
    pub rows: u16,
    /// Pixels, row-major (a slice of the received buffer).
    pub payload: Bytes,
}

/// What is wrong with an incomplete camera frame.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Defects {
    /// The frame-start record never arrived.
    pub no_start: bool,
    /// The frame-end record never arrived.
    pub no_end: bool,
    /// The frame-end record's status, when it was not `complete`.
    pub end_status: Option<String>,
    /// Rows the firmware said it dropped.
    pub rows_dropped_by_firmware: u32,
    /// Row ranges that never arrived.
    pub missing_rows: Vec<Range<u16>>,
    /// Row packets that arrived twice.
    pub duplicate_packets: u32,
    /// Row packets that did not fit the frame (size or position).
    pub misfit_packets: u32,
}

impl Defects {
    /// Nothing is wrong.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// One camera's frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraFrame {
    /// Camera index.
    pub camera: u8,
    /// Sensor frame counter.
    pub frame_id: u32,
    /// Pixels per row.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// Row packets, in arrival order.
    pub chunks: Vec<RowChunk>,
    /// The FPGA's counter at the frame start (one clock for all sensors, 230.4 MHz).
    pub start_cycle: Option<u64>,
    /// The FPGA's counter at the frame end.
    pub end_cycle: Option<u64>,
    /// The frame-end record.
    pub end: Option<FrameEnd>,
    /// Host time of the last packet, nanoseconds since the acquisition began.
    pub host_time_ns: u64,
    have: Vec<bool>,
    received: u32,
    duplicates: u32,
    misfits: u32,
    closed: bool,
}

impl CameraFrame {
    fn new(camera: u8, frame_id: u32, width: u16, height: u16) -> Self {
        Self {
            camera,
            frame_id,
            width,
            height,
            chunks: Vec::new(),
            start_cycle: None,
            end_cycle: None,
            end: None,
            host_time_ns: 0,
            have: vec![false; usize::from(height)],
            received: 0,
            duplicates: 0,
            misfits: 0,
            closed: false,
        }
    }

    /// Rows received (each counted once).
    pub fn rows_received(&self) -> u32 {
        self.received
    }

    /// What is wrong (empty for a complete frame).
    pub fn defects(&self) -> Defects {
        let mut missing = Vec::new();
        let mut i = 0;
        while i < self.have.len() {
            if self.have[i] {
                i += 1;
                continue;
            }
            let s = i;
            while i < self.have.len() && !self.have[i] {
                i += 1;
            }
            missing.push(s as u16..i as u16);
        }
        Defects {
            no_start: self.start_cycle.is_none(),
            no_end: self.end.is_none(),
            end_status: self
                .end
                .filter(|e| e.status != FrameStatus::Complete)
                .map(|e| format!("{:?}", e.status)),
            rows_dropped_by_firmware: self.end.map_or(0, |e| e.rows_dropped),
            missing_rows: missing,
            duplicate_packets: self.duplicates,
            misfit_packets: self.misfits,
        }
    }

    /// Every row arrived once, verified, and the firmware says the frame is whole: what
    /// [`Self::defects`] would find empty, without building it (a snapshot asks once per
    /// camera, and the list of missing rows is only wanted when something is wrong).
    pub fn is_complete(&self) -> bool {
        self.start_cycle.is_some()
            && self.duplicates == 0
            && self.misfits == 0
            && self.received as usize == self.have.len()
            && self.end.is_some_and(|e| {
                e.status == FrameStatus::Complete
                    && e.rows_dropped == 0
                    && e.rows_sent == self.received
            })
    }

    /// Copy the pixels into `out` (`width x height`, row-major); missing rows are left as
    /// they are. Returns `false` if `out` is the wrong size.
    pub fn copy_into(&self, out: &mut [u8]) -> bool {
        let w = usize::from(self.width);
        if out.len() != w * usize::from(self.height) {
            return false;
        }
        for c in &self.chunks {
            let at = usize::from(c.first_row) * w;
            if let Some(dst) = out.get_mut(at..at + c.payload.len()) {
                dst.copy_from_slice(&c.payload);
            }
        }
        true
    }

    fn add_rows(&mut self, first: u16, rows: u16, width: u16, payload: Bytes) {
        let end = usize::from(first) + usize::from(rows);
        if width != self.width
            || end > self.have.len()
            || payload.len() != usize::from(rows) * usize::from(width)
        {
            self.misfits += 1;
            return;
        }
        if self.have[usize::from(first)..end].iter().any(|h| *h) {
            self.duplicates += 1;
            return;
        }
        self.have[usize::from(first)..end].fill(true);
        self.received += u32::from(rows);
        if self.chunks.capacity() == 0 {
            // Room for the whole frame in packets like this one: no regrowth on the way.
            self.chunks
                .reserve(self.have.len().div_ceil(usize::from(rows.max(1))));
        }
        self.chunks.push(RowChunk {
            first_row: first,
            rows,
            payload,
        });
    }
}

/// All cameras' frames of one frame id.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Sensor frame counter.
    pub frame_id: u32,
    /// By camera index (`None`: nothing arrived from that camera).
    pub frames: Vec<Option<CameraFrame>>,
    /// Expected cameras that sent nothing for this frame.
    pub missing_cameras: Vec<u8>,
    /// The exposure and gain each camera used for this frame, by camera index, where known
    /// (see [`SettingsSource`](crate::acquire::pipeline::SettingsSource)).
    pub settings: Vec<Option<firmware_shim::instrument::FrameSettings>>,
    /// The organisms' ground truth for this snapshot, where the backend knows it.
    pub truth: Vec<crate::store::truth::OrganismTruth>,
}

impl Snapshot {
    /// Every expected camera's frame arrived complete.
    pub fn is_complete(&self) -> bool {
        self.missing_cameras.is_empty()
            && self.frames.iter().flatten().all(CameraFrame::is_complete)
    }

    /// Largest spread of the cameras' frame-start cycles.
    pub fn start_spread_cycles(&self) -> u64 {
        let starts = self.frames.iter().flatten().filter_map(|f| f.start_cycle);
        let (mut lo, mut hi) = (u64::MAX, 0);
        for s in starts {
            lo = lo.min(s);
            hi = hi.max(s);
        }
        hi.saturating_sub(lo)
    }
}

/// Assembly counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct AssemblyStats {
    /// Packets for a snapshot already released.
    pub late_packets: u64,
    /// Packets from cameras outside the expected set.
    pub unexpected_packets: u64,
    /// Snapshots released because too many were pending.
    pub forced_releases: u64,
    /// Packets of frames that began before this acquisition did (a camera's packets before
    /// its first frame-start record, or of earlier frames): what the previous run left on the
    /// link, discarded so that the first snapshot starts whole.
    pub stale_packets: u64,
}

/// Builds camera frames and snapshots from verified packets.
#[derive(Debug)]
pub struct Assembler {
    cameras: usize,
    expected: u64,
    size: Option<(u16, u16)>,
    /// The snapshots being assembled, by frame id; each camera's frame by camera index.
    open: BTreeMap<u32, Vec<Option<CameraFrame>>>,
    latest: Vec<Option<u32>>,
    /// Each camera's first frame in this acquisition (its first frame-start record).
    first: Vec<Option<u32>>,
    released_up_to: Option<u32>,
    ready: VecDeque<Snapshot>,
    stats: AssemblyStats,
}

impl Assembler {
    /// Assemble for `cameras` camera slots of which `expected` (bit per camera) stream;
    /// `size` is the planned `(width, height)`, used when a frame's start record is lost.
    pub fn new(cameras: usize, expected: u64, size: Option<(u16, u16)>) -> Self {
        Self {
            cameras,
            expected,
            size,
            open: BTreeMap::new(),
            latest: vec![None; cameras],
            first: vec![None; cameras],
            released_up_to: None,
            ready: VecDeque::new(),
            stats: AssemblyStats::default(),
        }
    }

    /// Counters.
    pub fn stats(&self) -> AssemblyStats {
        self.stats
    }

    /// Take one packet, received at `host_ns`.
    pub fn push(&mut self, p: Decoded, host_ns: u64) {
        let h = p.header;
        let c = usize::from(h.camera);
        if c >= self.cameras || self.expected & (1 << c) == 0 {
            self.stats.unexpected_packets += 1;
            return;
        }
        // Resynchronization: a camera's stream begins at its first frame-start record; what
        // comes before it (the tail of a frame begun before the acquisition) is not a frame.
        match (h.packet_type, self.first[c]) {
            (PacketType::FrameStart, None) => self.first[c] = Some(h.frame_id),
            (_, Some(first)) if h.frame_id < first => {
                self.stats.stale_packets += 1;
                return;
            }
            (PacketType::Rows | PacketType::FrameEnd, None) => {
                self.stats.stale_packets += 1;
                return;
            }
            _ => {}
        }
        if self.released_up_to.is_some_and(|r| h.frame_id <= r) {
            self.stats.late_packets += 1;
            return;
        }
        if h.packet_type == PacketType::FrameStart {
            // A camera starting frame k has ended everything before k.
            for (_, frames) in self.open.range_mut(..h.frame_id) {
                if let Some(Some(f)) = frames.get_mut(c) {
                    f.closed = true;
                }
            }
            self.latest[c] = Some(self.latest[c].map_or(h.frame_id, |l| l.max(h.frame_id)));
        }
        let size = self.size;
        let cameras = self.cameras;
        let slot = &mut self
            .open
            .entry(h.frame_id)
            .or_insert_with(|| vec![None; cameras])[c];
        let frame = slot.get_or_insert_with(|| {
            let (w, ht) = match (h.packet_type, size) {
                (PacketType::Rows, Some(s)) => s,
                _ => (h.row_width, h.row_count),
            };
            CameraFrame::new(h.camera, h.frame_id, w, ht)
        });
        frame.host_time_ns = host_ns;
        match h.packet_type {
            PacketType::FrameStart => {
                if frame.start_cycle.is_none() && frame.chunks.is_empty() {
                    *frame = CameraFrame {
                        host_time_ns: host_ns,
                        ..CameraFrame::new(h.camera, h.frame_id, h.row_width, h.row_count)
                    };
                }
                frame.start_cycle = Some(h.timestamp);
            }
            PacketType::Rows => {
                // Rows settle nothing: only frame records can release a snapshot.
                frame.add_rows(h.first_row, h.row_count, h.row_width, p.payload);
                return;
            }
            PacketType::FrameEnd => {
                frame.end = FrameEnd::parse(&p.payload).ok();
                frame.end_cycle = Some(h.timestamp);
                frame.closed = true;
            }
        }
        self.release(false);
    }

    fn release(&mut self, all: bool) {
        while let Some((&id, frames)) = self.open.first_key_value() {
            let settled = (0..self.cameras).all(|c| {
                self.expected & (1 << c) == 0
                    || frames
                        .get(c)
                        .is_some_and(|f| f.as_ref().is_some_and(|f| f.closed))
                    || self.latest[c].is_some_and(|l| l > id)
            });
            let forced = !settled && self.open.len() > MAX_OPEN;
            if !(settled || forced || all) {
                break;
            }
            if forced {
                self.stats.forced_releases += 1;
            }
            let Some((id, slots)) = self.open.pop_first() else {
                break;
            };
            self.released_up_to = Some(id);
            let missing_cameras = (0..self.cameras)
                .filter(|&c| self.expected & (1 << c) != 0 && slots[c].is_none())
                .map(|c| c as u8)
                .collect();
            self.ready.push_back(Snapshot {
                frame_id: id,
                frames: slots,
                missing_cameras,
                settings: Vec::new(),
                truth: Vec::new(),
            });
        }
    }

    /// The next released snapshot.
    pub fn pop(&mut self) -> Option<Snapshot> {
        self.ready.pop_front()
    }

    /// The stream ended: release everything still open (marked as it is).
    pub fn finish(&mut self) {
        self.release(true);
    }
}

#[cfg(test)]
mod tests {
    use fpga_proto::decoder::Decoder;
    use fpga_proto::synth::{self, SynthConfig};

    use super::*;

    /// Snapshots assembled from a synthetic stream of 3 snapshots of 2 cameras, starting at
    /// byte `skip` (a packet boundary).
    fn assemble(skip: usize) -> (Vec<Snapshot>, AssemblyStats) {
        let s = synth::build(&SynthConfig {
            cameras: 2,
            frames: 3,
            ..SynthConfig::default()
        })
        .unwrap();
        let mut d = Decoder::new();
        let mut a = Assembler::new(2, 0b11, Some((256, 64)));
        d.feed(Bytes::from(s.bytes[skip..].to_vec()), &mut |p| a.push(p, 0));
        d.finish(&mut |p| a.push(p, 0));
        a.finish();
        let mut out = Vec::new();
        while let Some(snap) = a.pop() {
            out.push(snap);
        }
        (out, a.stats())
    }

    #[test]
    fn what_a_previous_run_left_on_the_link_is_not_a_snapshot() {
        // Issue 19, case 3: the tail of a frame begun before the acquisition (its start record
        // and first rows drained by the last stop) became the next acquisition's first,
        // incomplete, snapshot.
        let s = synth::build(&SynthConfig {
            cameras: 2,
            frames: 3,
            ..SynthConfig::default()
        })
        .unwrap();
        let (whole, stats) = assemble(0);
        assert_eq!(whole.len(), 3);
        assert!(whole.iter().all(Snapshot::is_complete));
        assert_eq!(stats.stale_packets, 0);
        // Cut inside frame 0: both cameras' start records and first rows are gone.
        let cut = s
            .packets
            .iter()
            .filter(|p| p.header.frame_id == 0 && p.header.packet_type == PacketType::Rows)
            .nth(3)
            .unwrap();
        let (rest, stats) = assemble(cut.offset);
        let ids: Vec<u32> = rest.iter().map(|s| s.frame_id).collect();
        assert_eq!(ids, [1, 2], "frame 0's tail is discarded, not released");
        assert!(rest.iter().all(Snapshot::is_complete));
        let tail = s.packets.iter().filter(|p| p.header.frame_id == 0).count()
            - s.packets
                .iter()
                .take_while(|p| p.offset < cut.offset)
                .count();
        assert_eq!(stats.stale_packets as usize, tail);
    }
}
