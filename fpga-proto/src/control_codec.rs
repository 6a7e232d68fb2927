//! Control frames over a byte stream (serial line, socket): feed bytes in any pieces, take whole
//! verified frames out. Resynchronizes on the next magic after noise or a bad CRC, counts what it
//! dropped, and never holds more than one maximum-size frame plus the last piece fed.

use alloc::vec::Vec;

use crate::wire::control::{Frame, HEADER_LEN, MAGIC, MAX_BODY_LEN, frame_len};

/// Counters of a [`ControlDecoder`].
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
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

/// What [`ControlDecoder::next_item`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ControlItem {
    /// A whole frame whose header and body CRCs match.
    Frame(Vec<u8>),
    /// The (verified) header of a frame whose body CRC failed.
    BadBody([u8; HEADER_LEN]),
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

    /// The next complete, verified frame, if the bytes pushed so far hold one. Frames whose
    /// body failed its CRC are skipped (see [`ControlDecoder::next_item`] to answer them).
    pub fn next_frame(&mut self) -> Option<Vec<u8>> {
        loop {
            match self.next_item()? {
                ControlItem::Frame(f) => return Some(f),
                ControlItem::BadBody(_) => {}
            }
        }
    }

    /// The next verified frame, or the header of a frame whose header was intact but whose body
    /// failed its CRC: a server answers that with [`Status::CrcError`](crate::wire::control::Status)
    /// under the header's request id, and the client resends.
    pub fn next_item(&mut self) -> Option<ControlItem> {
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
                let mut header = [0u8; HEADER_LEN];
                header.copy_from_slice(&self.buf[..HEADER_LEN]);
                // The body may hold the start of the next frame (a truncated one): rescan it.
                self.discard(1);
                return Some(ControlItem::BadBody(header));
            }
            let rest = self.buf.split_off(len);
            let out = core::mem::replace(&mut self.buf, rest);
            self.stats.frames += 1;
            return Some(ControlItem::Frame(out));
        }
    }

    fn discard(&mut self, n: usize) {
        self.buf.drain(..n);
        self.stats.bytes_skipped += n as u64;
    }
}

#[cfg(test)]
mod tests {
    use core::num::NonZeroU32;

    use super::*;
    use crate::RequestFrame;
    use crate::wire::control::{Request, Target, WriteRegister};

    fn write_frame(id: u32) -> Vec<u8> {
        let request = Request::WriteRegister(WriteRegister {
            target: Target::All,
            addr: 0x0202,
            data: vec![1, 2],
        });
        let mut out = Vec::new();
        RequestFrame {
            id: NonZeroU32::new(id).unwrap(),
            request,
        }
        .emit(&mut out)
        .unwrap();
        out
    }

    #[test]
    fn bad_body_is_reported_with_its_request_id_and_the_next_frame_survives() {
        let mut bytes = write_frame(41);
        bytes[HEADER_LEN + 2] ^= 0x04;
        bytes.extend_from_slice(&write_frame(42));
        let mut d = ControlDecoder::new();
        d.push(&bytes);
        let Some(ControlItem::BadBody(h)) = d.next_item() else {
            panic!("bad body expected")
        };
        assert_eq!(Frame::new_unchecked(&h[..]).request_id(), 41);
        let Some(ControlItem::Frame(f)) = d.next_item() else {
            panic!("frame expected")
        };
        assert_eq!(RequestFrame::parse(&f).unwrap().id.get(), 42);
        assert_eq!(d.next_item(), None);
        assert_eq!((d.stats().bad_body_crc, d.stats().frames), (1, 1));
    }

    #[test]
    fn noise_and_bad_headers_are_skipped() {
        let mut bytes = b"MCTL\x01\x01garbage".to_vec();
        bytes.extend_from_slice(&[0u8; 30]);
        bytes.extend_from_slice(&write_frame(7));
        let mut d = ControlDecoder::new();
        for b in bytes.chunks(5) {
            d.push(b);
        }
        assert_eq!(
            RequestFrame::parse(&d.next_frame().unwrap())
                .unwrap()
                .id
                .get(),
            7
        );
        assert_eq!(d.stats().bad_headers, 1);
        assert_eq!(d.buffered(), 0);
    }
}
