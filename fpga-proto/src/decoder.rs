//! The streaming decoder: byte chunks split anywhere in, verified packets out.
//!
//! Feed it the link's receive buffers as [`Bytes`]; it calls back with each verified packet
//! ([`Decoded`]) whose payload is a slice of the buffer it arrived in (no copy). A packet that
//! straddles two buffers is joined into one new buffer, once, and counted in
//! [`DecoderStats::joined`].
//!
//! Recovery rules, each counted in [`DecoderStats`]:
//! - Where a header is expected but the bytes are not a valid header (magic, header CRC, version,
//!   type, lengths): `bad_headers`, then scan forward for the next valid header (`resyncs`).
//!   Candidates rejected while scanning are not counted again; their bytes are `bytes_skipped`.
//! - A valid header whose payload CRC fails: if a valid header starts inside the packet's extent,
//!   the packet was cut short (`truncated`) and decoding continues at that header; otherwise the
//!   payload was corrupted (`bad_payload_crc`) and only that packet is dropped.
//! - Input that ends inside a packet: `truncated`, at [`Decoder::finish`].
//! - Link sequence numbers: `seq_missing` (not seen, net of late arrivals), `reordered` (arrived
//!   after a later one), `duplicates` (dropped, not delivered), `seq_restarts`; per-camera
//!   sequence numbers: `camera_seq_gaps`.
//!
//! Invariant: `bytes_in == bytes_delivered + bytes_skipped + buffered()`. The decoder holds at
//! most one packet plus one header plus the last chunk fed, whatever the input.

use alloc::collections::VecDeque;
use alloc::vec;
use alloc::vec::Vec;

use bytes::{Buf, Bytes, BytesMut};

use crate::seq::{SeqTracker, SeqVerdict};
use crate::wire::stream::{HEADER_LEN, MAGIC, Packet, StreamRepr};

/// A verified packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Decoded {
    /// The parsed header.
    pub header: StreamRepr,
    /// The payload: a slice of the received buffer.
    pub payload: Bytes,
}

/// Everything the decoder counted.
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Bytes fed.
    pub bytes_in: u64,
    /// Bytes of delivered packets (headers, payloads, trailers, padding).
    pub bytes_delivered: u64,
    /// Bytes discarded: garbage, bad and truncated packets, duplicates.
    pub bytes_skipped: u64,
    /// Packets delivered.
    pub packets: u64,
    /// Invalid headers where a header was expected.
    pub bad_headers: u64,
    /// Packets dropped for a bad payload CRC.
    pub bad_payload_crc: u64,
    /// Packets cut short.
    pub truncated: u64,
    /// Times the decoder found a valid header again after losing sync.
    pub resyncs: u64,
    /// Link sequence numbers skipped over and not (yet) filled by late packets.
    pub seq_missing: u64,
    /// Packets that arrived after a later one.
    pub reordered: u64,
    /// Packets with a sequence number already seen (dropped).
    pub duplicates: u64,
    /// Times the link sequence numbering jumped back beyond the window (sender restart).
    pub seq_restarts: u64,
    /// Per-camera sequence numbers skipped over.
    pub camera_seq_gaps: u64,
    /// Packets that straddled input chunks and were copied into one buffer.
    pub joined: u64,
}

impl DecoderStats {
    /// Problems of any kind (a clean stream has zero).
    pub fn problems(&self) -> u64 {
        self.bad_headers
            + self.bad_payload_crc
            + self.truncated
            + self.seq_missing
            + self.reordered
            + self.duplicates
            + self.seq_restarts
            + self.camera_seq_gaps
    }
}

/// Outcome of waiting for bytes.
enum Step {
    /// Progress was made; run the loop again.
    Continue,
    /// Nothing more can be done until more bytes arrive.
    NeedMore,
}

/// The streaming decoder. See the module docs for its rules.
#[derive(Debug)]
pub struct Decoder {
    chunks: VecDeque<Bytes>,
    buffered: usize,
    in_sync: bool,
    link_seq: SeqTracker,
    camera_next: Vec<Option<u32>>,
    stats: DecoderStats,
    joins: JoinPool,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// A decoder that expects a packet header as the first byte.
    pub fn new() -> Self {
        Self {
            chunks: VecDeque::new(),
            buffered: 0,
            in_sync: true,
            link_seq: SeqTracker::new(),
            camera_next: vec![None; 256],
            stats: DecoderStats::default(),
            joins: JoinPool::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Bytes held while waiting for the rest of a packet.
    pub fn buffered(&self) -> usize {
        self.buffered
    }

    /// Feed one chunk; `on_packet` is called for each packet completed by it, in order.
    pub fn feed(&mut self, chunk: Bytes, on_packet: &mut impl FnMut(Decoded)) {
        self.stats.bytes_in += chunk.len() as u64;
        if chunk.is_empty() {
            return;
        }
        self.buffered += chunk.len();
        self.chunks.push_back(chunk);
        self.run(false, on_packet);
    }

    /// End of input: decode what can be, count a partial packet as truncated and drop it.
    pub fn finish(&mut self, on_packet: &mut impl FnMut(Decoded)) {
        self.run(true, on_packet);
        if self.buffered > 0 {
            self.skip(self.buffered);
        }
    }

    fn run(&mut self, eof: bool, on_packet: &mut impl FnMut(Decoded)) {
        loop {
            let step = if self.in_sync {
                self.decode_at_head(eof, on_packet)
            } else {
                self.scan(eof)
            };
            if let Step::NeedMore = step {
                return;
            }
        }
    }

    /// In sync: a packet header should start at the first buffered byte.
    fn decode_at_head(&mut self, eof: bool, on_packet: &mut impl FnMut(Decoded)) -> Step {
        if self.buffered == 0 {
            return Step::NeedMore;
        }
        let Some(head) = self.peek_header(0) else {
            if eof {
                self.stats.truncated += 1;
                self.skip(self.buffered);
            }
            return Step::NeedMore;
        };
        let Ok(repr) = StreamRepr::parse(&Packet::new_unchecked(&head[..])) else {
            self.stats.bad_headers += 1;
            self.in_sync = false;
            self.skip(1);
            return Step::Continue;
        };
        let len = repr.packet_len();
        if self.buffered < len {
            if eof {
                self.stats.truncated += 1;
                self.skip(self.buffered);
            }
            return Step::NeedMore;
        }
        if self.make_contiguous(len) {
            self.stats.joined += 1;
        }
        let front = &self.chunks[0];
        // `parse` verified the header CRC, so the trailer check starts from it.
        if Packet::new_unchecked(&front[..len]).payload_crc_ok_after_header() {
            self.deliver(repr, len, on_packet);
            return Step::Continue;
        }
        match self.find_header_within(len, eof) {
            Some(Some(at)) => {
                self.stats.truncated += 1;
                self.skip(at);
            }
            Some(None) => {
                self.stats.bad_payload_crc += 1;
                self.skip(len);
            }
            None => return Step::NeedMore,
        }
        Step::Continue
    }

    /// Out of sync: skip to the next valid header.
    fn scan(&mut self, eof: bool) -> Step {
        let Some(front) = self.chunks.front() else {
            return Step::NeedMore;
        };
        match memchr::memmem::find(front, &MAGIC) {
            Some(at) => {
                self.skip(at);
                match self.peek_header(0) {
                    None if eof => {
                        self.skip(self.buffered);
                        Step::NeedMore
                    }
                    None => Step::NeedMore,
                    Some(head) if header_ok(&head) => {
                        self.in_sync = true;
                        self.stats.resyncs += 1;
                        Step::Continue
                    }
                    Some(_) => {
                        self.skip(1);
                        Step::Continue
                    }
                }
            }
            None => {
                // Keep a tail that could be the start of a magic straddling into the next chunk.
                let keep = front.len().min(MAGIC.len() - 1);
                self.skip(front.len() - keep);
                if keep == 0 {
                    return Step::Continue;
                }
                if self.chunks.len() < 2 {
                    if eof {
                        self.skip(self.buffered);
                    }
                    return Step::NeedMore;
                }
                // The tail plus the next chunk's first bytes: does a magic straddle the boundary?
                let mut window = [0u8; 2 * (MAGIC.len() - 1)];
                let n = self.copy_out(0, &mut window);
                match memchr::memmem::find(&window[..n], &MAGIC) {
                    Some(at) if at < keep => {
                        // Join the straddling candidate so the next scan finds it in one chunk.
                        self.skip(at);
                        self.make_contiguous(self.buffered.min(HEADER_LEN));
                    }
                    _ => self.skip(keep),
                }
                Step::Continue
            }
        }
    }

    /// A payload CRC failed for the packet of `len` bytes at the head: the first offset in
    /// `1..len` where a valid header starts (`Some(Some)`), none (`Some(None)`), or `None` when
    /// a candidate needs bytes that have not arrived.
    fn find_header_within(&self, len: usize, eof: bool) -> Option<Option<usize>> {
        let front = &self.chunks[0][..len];
        let mut from = 1;
        while let Some(rel) = memchr::memmem::find(&front[from..], &MAGIC) {
            let at = from + rel;
            match self.peek_header(at) {
                Some(head) if header_ok(&head) => return Some(Some(at)),
                Some(_) => {}
                None if eof => {}
                None => return None,
            }
            from = at + 1;
        }
        Some(None)
    }

    fn deliver(&mut self, header: StreamRepr, len: usize, on_packet: &mut impl FnMut(Decoded)) {
        let verdict = self.link_seq.observe(header.link_seq);
        match verdict {
            SeqVerdict::InOrder { missing } => self.stats.seq_missing += u64::from(missing),
            SeqVerdict::Late => {
                self.stats.reordered += 1;
                self.stats.seq_missing = self.stats.seq_missing.saturating_sub(1);
            }
            SeqVerdict::Duplicate => {
                self.stats.duplicates += 1;
                self.skip(len);
                return;
            }
            SeqVerdict::Restart => {
                // The sender renumbers every camera too.
                self.stats.seq_restarts += 1;
                self.camera_next.fill(None);
            }
        }
        let next = &mut self.camera_next[header.camera as usize];
        if let Some(expected) = *next {
            let ahead = header.camera_seq.wrapping_sub(expected) as i32;
            if ahead > 0 {
                self.stats.camera_seq_gaps += ahead as u64;
            }
            if ahead >= 0 {
                *next = Some(header.camera_seq.wrapping_add(1));
            }
        } else {
            *next = Some(header.camera_seq.wrapping_add(1));
        }
        let payload = self.take_payload(len, header.payload_len as usize);
        self.stats.packets += 1;
        self.stats.bytes_delivered += len as u64;
        on_packet(Decoded { header, payload });
    }

    /// Copy of the header-sized bytes at `offset`, if buffered.
    fn peek_header(&self, offset: usize) -> Option<[u8; HEADER_LEN]> {
        if self.buffered < offset + HEADER_LEN {
            return None;
        }
        let mut head = [0u8; HEADER_LEN];
        if let Some(front) = self.chunks.front()
            && front.len() >= offset + HEADER_LEN
        {
            head.copy_from_slice(&front[offset..offset + HEADER_LEN]);
            return Some(head);
        }
        self.copy_out(offset, &mut head);
        Some(head)
    }

    /// Copy buffered bytes from `offset` into `out`; returns how many were available.
    fn copy_out(&self, mut offset: usize, out: &mut [u8]) -> usize {
        let mut filled = 0;
        for chunk in &self.chunks {
            if offset >= chunk.len() {
                offset -= chunk.len();
                continue;
            }
            let part = &chunk[offset..];
            offset = 0;
            let n = part.len().min(out.len() - filled);
            out[filled..filled + n].copy_from_slice(&part[..n]);
            filled += n;
            if filled == out.len() {
                break;
            }
        }
        filled
    }

    /// Make the first `n` buffered bytes one chunk; true if that took a copy.
    fn make_contiguous(&mut self, n: usize) -> bool {
        match self.chunks.front() {
            Some(front) if front.len() >= n => return false,
            None => return false,
            Some(_) => {}
        }
        let mut merged = self.joins.take(n);
        while merged.len() < n {
            let need = n - merged.len();
            let Some(front) = self.chunks.front_mut() else {
                break;
            };
            if front.len() <= need {
                merged.extend_from_slice(front);
                self.chunks.pop_front();
            } else {
                merged.extend_from_slice(&front.split_to(need));
            }
        }
        let capacity = merged.capacity();
        let merged = merged.freeze();
        self.joins.keep(&merged, capacity);
        self.chunks.push_front(merged);
        true
    }

    /// Remove a packet of `len` bytes from the front (it must be within the front chunk),
    /// returning its `payload_len` bytes of payload: one new reference to the chunk, the
    /// header, trailer and padding passed over.
    fn take_payload(&mut self, len: usize, payload_len: usize) -> Bytes {
        self.buffered -= len;
        let front = &mut self.chunks[0];
        front.advance(HEADER_LEN);
        let payload = front.split_to(payload_len);
        front.advance(len - HEADER_LEN - payload_len);
        if front.is_empty() {
            self.chunks.pop_front();
        }
        payload
    }

    /// Discard `n` bytes from the front.
    fn skip(&mut self, mut n: usize) {
        n = n.min(self.buffered);
        self.buffered -= n;
        self.stats.bytes_skipped += n as u64;
        while n > 0 {
            let Some(front) = self.chunks.front_mut() else {
                break;
            };
            if front.len() <= n {
                n -= front.len();
                self.chunks.pop_front();
            } else {
                front.advance(n);
                n = 0;
            }
        }
    }
}

fn header_ok(head: &[u8; HEADER_LEN]) -> bool {
    StreamRepr::parse(&Packet::new_unchecked(&head[..])).is_ok()
}

/// Decode a whole byte slice at once (tests, replay of small recordings).
pub fn decode_all(bytes: Bytes) -> (Vec<Decoded>, DecoderStats) {
    let mut d = Decoder::new();
    let mut out = Vec::new();
    d.feed(bytes, &mut |p| out.push(p));
    d.finish(&mut |p| out.push(p));
    (out, *d.stats())
}

/// Idle capacity the join buffers may keep, bytes.
const JOIN_POOL_BYTES: usize = 16 << 20;

/// The buffers that joined packets straddling two chunks, kept so that each is reused once
/// everything delivered from it is dropped: a long acquisition then joins into memory it has
/// touched before instead of faulting in fresh pages for every join (measured by `mcam bench
/// ingest`: with 64 KiB packets, about 190 page faults per 85 MB of stream without the pool).
/// It holds at most [`JOIN_POOL_BYTES`] of buffers, in use or idle.
#[derive(Debug, Default)]
struct JoinPool {
    buffers: Vec<Bytes>,
    bytes: usize,
}

impl JoinPool {
    /// An empty buffer with room for `n` bytes: a kept one nobody holds any more, or a new one.
    fn take(&mut self, n: usize) -> BytesMut {
        let mut k = 0;
        while k < self.buffers.len() {
            if self.buffers[k].is_unique() {
                let b = self.buffers.swap_remove(k);
                if let Ok(mut m) = b.try_into_mut() {
                    self.bytes = self.bytes.saturating_sub(m.capacity());
                    m.clear();
                    if m.capacity() >= n {
                        return m;
                    }
                }
                continue;
            }
            k += 1;
        }
        BytesMut::with_capacity(n)
    }

    /// Keep a handle to `joined` (a buffer of [`Self::take`] of `capacity` bytes, frozen) for
    /// reuse, while the pool has room.
    fn keep(&mut self, joined: &Bytes, capacity: usize) {
        if self.bytes + capacity <= JOIN_POOL_BYTES {
            self.bytes += capacity;
            self.buffers.push(joined.clone());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{self, SynthConfig};

    /// A stream fed in pieces smaller than its packets, so every packet is joined.
    fn straddling() -> (Vec<Bytes>, usize) {
        let s = synth::build(&SynthConfig {
            cameras: 2,
            width: 64,
            height: 64,
            rows_per_packet: 32,
            frames: 3,
            line_cycles: 4800,
            seed: 5,
        })
        .unwrap_or_else(|e| panic!("{e}"));
        let pieces = s.bytes.chunks(1500).map(Bytes::copy_from_slice).collect();
        (pieces, s.packets.len())
    }

    #[test]
    fn join_buffers_are_reused_once_their_packets_are_dropped() {
        let (pieces, packets) = straddling();
        let mut d = Decoder::new();
        let mut n = 0;
        for p in &pieces {
            d.feed(p.clone(), &mut |_| n += 1);
        }
        d.finish(&mut |_| n += 1);
        assert_eq!(n, packets);
        assert!(d.stats().joined > 10, "{:?}", d.stats());
        // Each payload was dropped as it was delivered: one buffer served every join.
        assert_eq!(d.joins.buffers.len(), 1, "{}", d.joins.buffers.len());
        assert_eq!(d.stats().problems(), 0);
    }

    #[test]
    fn join_buffers_held_downstream_are_not_reused_and_the_pool_is_bounded() {
        let (pieces, packets) = straddling();
        let mut d = Decoder::new();
        let mut held = Vec::new();
        for p in &pieces {
            d.feed(p.clone(), &mut |x| held.push(x));
        }
        d.finish(&mut |x| held.push(x));
        assert_eq!(held.len(), packets);
        // Every joined packet is still held: each got a buffer of its own, none was
        // overwritten (the payloads still verify against the stream).
        let joined = d.stats().joined as usize;
        assert_eq!(d.joins.buffers.len(), joined);
        let (fresh, _) = straddling();
        let stream: Vec<u8> = fresh.iter().flat_map(|b| b.iter().copied()).collect();
        for x in &held {
            assert!(memchr::memmem::find(&stream, &x.payload).is_some());
        }
        assert!(d.joins.bytes <= JOIN_POOL_BYTES);
    }
}
