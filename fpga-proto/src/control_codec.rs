//! Control frames over a byte stream (serial line, socket): feed bytes in any pieces, take whole
//! verified frames out. Resynchronizes on the next magic after noise or a bad CRC, counts what it
//! dropped, and never holds more than one maximum-size frame plus the last piece fed.

use alloc::vec::Vec;

use crate::wire::control::{Frame, HEADER_LEN, MAGIC, MAX_BODY_LEN, frame_len};

/// Counters of a [`ControlDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControlStats {
    /// Frames delivered.
    pub frames: u64,
    /// Bytes discarded while looking for a frame.
    pub bytes_skipped: u64,
    /// Headers rejected (magic present, header CRC or fields wrong).
    pub bad_headers: u64,
    /// Frames dropped for a bad body CRC.
    pub bad_body_crc: u64,
}

/// Splits a byte stream into verified control frames (header and body CRC checked; the body is
/// not parsed: use [`RequestFrame::parse`](crate::RequestFrame::parse) or
/// [`ResponseFrame::parse`](crate::ResponseFrame::parse)).
#[derive(Debug, Default)]
pub struct ControlDecoder {
    buf: Vec<u8>,
    stats: ControlStats,
}

impl ControlDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Counters so far.
    pub fn stats(&self) -> &ControlStats {
        &self.stats
    }

    /// Bytes held waiting for the rest of a frame.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Append received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete, verified frame, if the bytes pushed so far hold one.
    pub fn next_frame(&mut self) -> Option<Vec<u8>> {
        loop {
            let Some(at) = memchr::memmem::find(&self.buf, &MAGIC) else {
                let keep = self.buf.len().min(MAGIC.len() - 1);
                self.discard(self.buf.len() - keep);
                return None;
            };
            self.discard(at);
            if self.buf.len() < HEADER_LEN {
                return None;
            }
            let frame = Frame::new_unchecked(&self.buf[..]);
            if frame.check_header().is_err() {
                self.stats.bad_headers += 1;
                self.discard(1);
                continue;
            }
            let len = frame_len(frame.body_len() as usize);
            debug_assert!(len <= frame_len(MAX_BODY_LEN));
            if self.buf.len() < len {
                return None;
            }
            if Frame::new_unchecked(&self.buf[..len]).check().is_err() {
                self.stats.bad_body_crc += 1;
                self.discard(1);
                continue;
            }
            let rest = self.buf.split_off(len);
            let out = core::mem::replace(&mut self.buf, rest);
            self.stats.frames += 1;
            return Some(out);
        }
    }

    fn discard(&mut self, n: usize) {
        self.buf.drain(..n);
        self.stats.bytes_skipped += n as u64;
    }
}
