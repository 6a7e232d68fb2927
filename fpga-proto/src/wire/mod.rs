//! Packet layouts: zero-copy views with named field offsets and parsed representations, in the
//! style of smoltcp's `wire` module. `no_std` + `alloc`.

pub mod control;
pub mod stream;

use core::ops::Range;

/// What is wrong with a packet or control frame's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// The buffer is shorter than the layout requires.
    #[error("truncated: need {needed} bytes, have {have}")]
    Truncated {
        /// Bytes the layout needs.
        needed: usize,
        /// Bytes present.
        have: usize,
    },
    /// The magic bytes are wrong.
    #[error("bad magic {found:02x?}")]
    BadMagic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// A version this crate does not speak.
    #[error("unsupported protocol version {0}")]
    Version(u8),
    /// The header CRC does not match.
    #[error("header CRC mismatch: stored {stored:#010x}, computed {computed:#010x}")]
    HeaderCrc {
        /// CRC in the header.
        stored: u32,
        /// CRC of the received bytes.
        computed: u32,
    },
    /// The payload (or control body) CRC does not match.
    #[error("payload CRC mismatch: stored {stored:#010x}, computed {computed:#010x}")]
    PayloadCrc {
        /// CRC in the trailer.
        stored: u32,
        /// CRC of the received bytes.
        computed: u32,
    },
    /// Unknown stream packet type.
    #[error("unknown packet type {0}")]
    PacketType(u8),
    /// Unknown pixel format.
    #[error("unknown pixel format {0}")]
    PixelFormat(u8),
    /// A payload length over the protocol's maximum.
    #[error("payload length {len} exceeds the maximum of {max} bytes")]
    PayloadTooLong {
        /// Announced length.
        len: usize,
        /// Protocol maximum.
        max: usize,
    },
    /// A payload length that does not fit the packet's type and geometry.
    #[error(
        "payload length {len} does not match the {expected} bytes the header's type and geometry require"
    )]
    PayloadMismatch {
        /// Announced length.
        len: usize,
        /// Length the other fields imply.
        expected: usize,
    },
    /// A field holds a value the protocol does not allow.
    #[error("field `{field}` has invalid value {value}")]
    Malformed {
        /// The field's name.
        field: &'static str,
        /// The value found.
        value: u64,
    },
}

#[inline]
pub(crate) fn get_u16(b: &[u8], r: Range<usize>) -> u16 {
    let mut a = [0u8; 2];
    a.copy_from_slice(&b[r]);
    u16::from_le_bytes(a)
}
#[inline]
pub(crate) fn get_u32(b: &[u8], r: Range<usize>) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[r]);
    u32::from_le_bytes(a)
}
#[inline]
pub(crate) fn get_u64(b: &[u8], r: Range<usize>) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[r]);
    u64::from_le_bytes(a)
}
#[inline]
pub(crate) fn put_u16(b: &mut [u8], r: Range<usize>, v: u16) {
    b[r].copy_from_slice(&v.to_le_bytes());
}
#[inline]
pub(crate) fn put_u32(b: &mut [u8], r: Range<usize>, v: u32) {
    b[r].copy_from_slice(&v.to_le_bytes());
}
#[inline]
pub(crate) fn put_u64(b: &mut [u8], r: Range<usize>, v: u64) {
    b[r].copy_from_slice(&v.to_le_bytes());
}
