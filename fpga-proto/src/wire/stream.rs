//! Stream-channel packets (FPGA to host): rows of one camera's frame, and the frame-start and
//! frame-end records that bracket them.
//!
//! [`Packet`] is a zero-copy view over any byte buffer with named field offsets ([`field`]);
//! [`StreamRepr`] is the parsed, validated header with [`StreamRepr::parse`] and
//! [`StreamRepr::emit`]. The layout is documented in the crate root.
//!
//! One file, long, as smoltcp keeps one file per wire format: the packet view, its fields, the parsed representation, emit and parse.

use super::{WireError, get_u16, get_u32, get_u64, put_u16, put_u32, put_u64};
use crate::crc::crc32c;

/// Byte offsets of the header fields.
pub mod field {
    /// A byte range inside the header.
    pub type Field = core::ops::Range<usize>;
    /// `b"MCAM"`.
    pub const MAGIC: Field = 0..4;
    /// Protocol version.
    pub const VERSION: usize = 4;
    /// [`PacketType`](super::PacketType).
    pub const TYPE: usize = 5;
    /// Camera index, 0-based.
    pub const CAMERA: usize = 6;
    /// [`PixelFormat`](super::PixelFormat).
    pub const FORMAT: usize = 7;
    /// Frame id, shared by every camera of one synchronized snapshot.
    pub const FRAME_ID: Field = 8..12;
    /// First row carried (rows packets) or first row of the frame (records).
    pub const FIRST_ROW: Field = 12..14;
    /// Rows carried (rows packets) or rows in the frame (records).
    pub const ROW_COUNT: Field = 14..16;
    /// Pixels per row.
    pub const ROW_WIDTH: Field = 16..18;
    /// [`Flags`](super::Flags).
    pub const FLAGS: Field = 18..20;
    /// Payload bytes, without trailer and padding.
    pub const PAYLOAD_LEN: Field = 20..24;
    /// Sensor pixel-clock cycles.
    pub const TIMESTAMP: Field = 24..32;
    /// Link-wide sequence number.
    pub const LINK_SEQ: Field = 32..36;
    /// Per-camera sequence number.
    pub const CAMERA_SEQ: Field = 36..40;
    /// Rows the FPGA dropped for this camera since streaming started.
    pub const DROPPED_ROWS: Field = 40..44;
    /// CRC-32C over bytes 0..44.
    pub const HEADER_CRC: Field = 44..48;
    /// Start of the payload.
    pub const PAYLOAD: usize = 48;
}

/// The packet's first four bytes.
pub const MAGIC: [u8; 4] = *b"MCAM";
/// The stream protocol version this crate speaks.
pub const VERSION: u8 = 1;
/// Header length in bytes.
pub const HEADER_LEN: usize = field::PAYLOAD;
/// Trailer (CRC-32C over header and payload) length in bytes.
pub const TRAILER_LEN: usize = 4;
/// Every packet starts and ends on this alignment (the FPGA's 64-bit datapath).
pub const ALIGN: usize = 8;
/// Largest payload a header may announce (4 MiB); a longer one is a malformed header.
pub const MAX_PAYLOAD_LEN: usize = 1 << 22;
/// Payload length of a frame-end record.
pub const FRAME_END_LEN: usize = 16;
/// Rows per rows packet unless the host configures otherwise (the firmware's power-on value
/// and the planner's default): 32 rows, 32 KiB of a 1024-pixel RAW8 row, so that the two CRCs
/// and the bookkeeping of each packet cost a few percent of checking its bytes (measured by
/// `mcam bench ingest --rows-per-packet`: at 8 rows the per-packet CRC calls alone ran at
/// 0.76-0.83x one CRC pass over the same bytes, at 32 rows 0.89-0.99x).
pub const DEFAULT_ROWS_PER_PACKET: u16 = 32;

/// Total packet length on the wire for a payload of `payload_len` bytes: header, payload,
/// trailer, zero padding up to [`ALIGN`].
pub const fn packet_len(payload_len: usize) -> usize {
    (HEADER_LEN + payload_len + TRAILER_LEN).next_multiple_of(ALIGN)
}

/// What a stream packet carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PacketType {
    /// A run of consecutive rows of one camera frame.
    Rows = 1,
    /// Start of a camera frame: its geometry and start-of-frame time.
    FrameStart = 2,
    /// End of a camera frame: a [`FrameEnd`] payload with its status.
    FrameEnd = 3,
}

impl PacketType {
    /// Decode the wire value.
    pub fn from_u8(v: u8) -> Result<Self, WireError> {
        match v {
            1 => Ok(Self::Rows),
            2 => Ok(Self::FrameStart),
            3 => Ok(Self::FrameEnd),
            other => Err(WireError::PacketType(other)),
        }
    }
}

/// How pixels are laid out in a rows payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PixelFormat {
    /// One byte per pixel (the MCAM's link format; CSI-2 RAW8).
    Raw8 = 1,
    /// 10-bit pixels, one little-endian u16 per pixel (upper 6 bits zero).
    Raw10 = 2,
}

impl PixelFormat {
    /// Decode the wire value.
    pub fn from_u8(v: u8) -> Result<Self, WireError> {
        match v {
            1 => Ok(Self::Raw8),
            2 => Ok(Self::Raw10),
            other => Err(WireError::PixelFormat(other)),
        }
    }

    /// Bytes each pixel occupies in the payload.
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Raw8 => 1,
            Self::Raw10 => 2,
        }
    }
}

/// Header flag bits. Unknown bits are carried through unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Flags(pub u16);

impl Flags {
    /// These rows end the camera frame.
    pub const LAST_ROWS: u16 = 1 << 0;
    /// The camera's FIFO overflowed since its previous packet (rows were dropped before these).
    pub const OVERFLOW: u16 = 1 << 1;
    /// The pixels are the sensor's test pattern, not an image.
    pub const TEST_PATTERN: u16 = 1 << 2;

    /// Whether every bit of `mask` is set.
    pub const fn contains(self, mask: u16) -> bool {
        self.0 & mask == mask
    }
}

/// Status carried by a frame-end record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum FrameStatus {
    /// Every row of the frame was sent.
    Complete = 0,
    /// Some rows were dropped (link backpressure, sensor error).
    RowsDropped = 1,
    /// The camera's FIFO overflowed during this frame.
    Overflow = 2,
    /// Streaming stopped before the frame ended.
    Aborted = 3,
}

impl FrameStatus {
    /// Decode the wire value.
    pub fn from_u8(v: u8) -> Result<Self, WireError> {
        match v {
            0 => Ok(Self::Complete),
            1 => Ok(Self::RowsDropped),
            2 => Ok(Self::Overflow),
            3 => Ok(Self::Aborted),
            other => Err(WireError::Malformed {
                field: "frame_end.status",
                value: other as u64,
            }),
        }
    }
}

/// Payload of a frame-end record (16 bytes: status, 3 reserved, rows sent, rows dropped,
/// the timestamps' clock; little-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameEnd {
    /// How the frame ended.
    pub status: FrameStatus,
    /// Rows of this frame that were put on the link.
    pub rows_sent: u32,
    /// Rows of this frame that the FPGA dropped.
    pub rows_dropped: u32,
    /// Frequency of the counter the packets' timestamps count, Hz (one clock for every
    /// camera; 0: the firmware does not say).
    pub clock_hz: u32,
}

impl FrameEnd {
    /// Parse the 16-byte payload.
    pub fn parse(payload: &[u8]) -> Result<Self, WireError> {
        if payload.len() != FRAME_END_LEN {
            return Err(WireError::PayloadMismatch {
                len: payload.len(),
                expected: FRAME_END_LEN,
            });
        }
        Ok(Self {
            status: FrameStatus::from_u8(payload[0])?,
            rows_sent: get_u32(payload, 4..8),
            rows_dropped: get_u32(payload, 8..12),
            clock_hz: get_u32(payload, 12..16),
        })
    }

    /// The 16-byte payload.
    pub fn to_bytes(&self) -> [u8; FRAME_END_LEN] {
        let mut b = [0u8; FRAME_END_LEN];
        b[0] = self.status as u8;
        put_u32(&mut b, 4..8, self.rows_sent);
        put_u32(&mut b, 8..12, self.rows_dropped);
        put_u32(&mut b, 12..16, self.clock_hz);
        b
    }
}

/// A zero-copy view of a stream packet in a byte buffer.
#[derive(Debug, Clone)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wrap a buffer without checking its length; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wrap a buffer and check that it holds the header and everything it announces.
    pub fn new_checked(buffer: T) -> Result<Self, WireError> {
        let p = Self::new_unchecked(buffer);
        p.check_len()?;
        Ok(p)
    }

    /// Check that the buffer holds a header and the payload, trailer and padding it announces.
    pub fn check_len(&self) -> Result<(), WireError> {
        let have = self.buffer.as_ref().len();
        if have < HEADER_LEN {
            return Err(WireError::Truncated {
                needed: HEADER_LEN,
                have,
            });
        }
        let payload_len = self.payload_len() as usize;
        if payload_len > MAX_PAYLOAD_LEN {
            return Err(WireError::PayloadTooLong {
                len: payload_len,
                max: MAX_PAYLOAD_LEN,
            });
        }
        let needed = packet_len(payload_len);
        if have < needed {
            return Err(WireError::Truncated { needed, have });
        }
        Ok(())
    }

    /// The underlying buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn b(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    /// The four magic bytes.
    pub fn magic(&self) -> [u8; 4] {
        let m = &self.b()[field::MAGIC];
        [m[0], m[1], m[2], m[3]]
    }
    /// Protocol version.
    pub fn version(&self) -> u8 {
        self.b()[field::VERSION]
    }
    /// Raw packet type.
    pub fn packet_type(&self) -> u8 {
        self.b()[field::TYPE]
    }
    /// Camera index.
    pub fn camera(&self) -> u8 {
        self.b()[field::CAMERA]
    }
    /// Raw pixel format.
    pub fn pixel_format(&self) -> u8 {
        self.b()[field::FORMAT]
    }
    /// Frame id.
    pub fn frame_id(&self) -> u32 {
        get_u32(self.b(), field::FRAME_ID)
    }
    /// First row.
    pub fn first_row(&self) -> u16 {
        get_u16(self.b(), field::FIRST_ROW)
    }
    /// Row count.
    pub fn row_count(&self) -> u16 {
        get_u16(self.b(), field::ROW_COUNT)
    }
    /// Pixels per row.
    pub fn row_width(&self) -> u16 {
        get_u16(self.b(), field::ROW_WIDTH)
    }
    /// Flag bits.
    pub fn flags(&self) -> Flags {
        Flags(get_u16(self.b(), field::FLAGS))
    }
    /// Payload length in bytes.
    pub fn payload_len(&self) -> u32 {
        get_u32(self.b(), field::PAYLOAD_LEN)
    }
    /// Timestamp in sensor pixel-clock cycles.
    pub fn timestamp(&self) -> u64 {
        get_u64(self.b(), field::TIMESTAMP)
    }
    /// Link-wide sequence number.
    pub fn link_seq(&self) -> u32 {
        get_u32(self.b(), field::LINK_SEQ)
    }
    /// Per-camera sequence number.
    pub fn camera_seq(&self) -> u32 {
        get_u32(self.b(), field::CAMERA_SEQ)
    }
    /// Rows dropped by the FPGA for this camera since streaming started.
    pub fn dropped_rows(&self) -> u32 {
        get_u32(self.b(), field::DROPPED_ROWS)
    }
    /// Header CRC as stored.
    pub fn header_crc(&self) -> u32 {
        get_u32(self.b(), field::HEADER_CRC)
    }
    /// Total packet length on the wire (header, payload, trailer, padding).
    pub fn total_len(&self) -> usize {
        packet_len(self.payload_len() as usize)
    }
    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        let n = self.payload_len() as usize;
        &self.b()[field::PAYLOAD..field::PAYLOAD + n]
    }
    /// Payload CRC as stored in the trailer.
    pub fn payload_crc(&self) -> u32 {
        let at = field::PAYLOAD + self.payload_len() as usize;
        get_u32(self.b(), at..at + TRAILER_LEN)
    }
    /// CRC-32C of the header bytes before the CRC field.
    pub fn compute_header_crc(&self) -> u32 {
        crc32c(&self.b()[..field::HEADER_CRC.start])
    }
    /// Whether the stored header CRC matches.
    pub fn header_crc_ok(&self) -> bool {
        self.compute_header_crc() == self.header_crc()
    }
    /// CRC-32C the trailer should hold: over the header fields (bytes 0..44) followed by the
    /// payload, so that a payload never passes under another packet's header. (The header CRC
    /// itself is left out: a message followed by its own CRC always has the same CRC, which
    /// would make every header look alike to the trailer.)
    pub fn compute_payload_crc(&self) -> u32 {
        crate::crc::crc32c_continue(self.compute_header_crc(), self.payload())
    }
    /// Whether the stored payload CRC matches.
    pub fn payload_crc_ok(&self) -> bool {
        self.compute_payload_crc() == self.payload_crc()
    }
    /// Whether the stored payload CRC matches, for a packet whose header CRC was already
    /// verified (it is not computed again).
    pub fn payload_crc_ok_after_header(&self) -> bool {
        crate::crc::crc32c_continue(self.header_crc(), self.payload()) == self.payload_crc()
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    fn bm(&mut self) -> &mut [u8] {
        self.buffer.as_mut()
    }
    /// The payload bytes, for writing.
    pub fn payload_mut(&mut self) -> &mut [u8] {
        let n = self.payload_len() as usize;
        &mut self.bm()[field::PAYLOAD..field::PAYLOAD + n]
    }
    /// Compute and store the header CRC (after every other header field is set).
    pub fn fill_header_crc(&mut self) {
        let crc = self.compute_header_crc();
        put_u32(self.bm(), field::HEADER_CRC, crc);
    }
    /// Compute and store the payload CRC (after the header and payload are written), and zero
    /// the padding.
    pub fn fill_trailer(&mut self) {
        let n = self.payload_len() as usize;
        let crc = self.compute_payload_crc();
        let at = field::PAYLOAD + n;
        let total = self.total_len();
        let b = self.bm();
        put_u32(b, at..at + TRAILER_LEN, crc);
        b[at + TRAILER_LEN..total].fill(0);
    }
}

/// The parsed header of a stream packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StreamRepr {
    /// What the packet carries.
    pub packet_type: PacketType,
    /// Camera index.
    pub camera: u8,
    /// Pixel format of the rows.
    pub pixel_format: PixelFormat,
    /// Frame id shared by one synchronized snapshot.
    pub frame_id: u32,
    /// First row (rows) or first row of the frame (records).
    pub first_row: u16,
    /// Rows carried (rows) or rows in the frame (records).
    pub row_count: u16,
    /// Pixels per row.
    pub row_width: u16,
    /// Flag bits.
    pub flags: Flags,
    /// Payload length in bytes.
    pub payload_len: u32,
    /// Sensor pixel-clock cycles: first row's readout (rows), start of frame, end of frame.
    pub timestamp: u64,
    /// Link-wide sequence number.
    pub link_seq: u32,
    /// Per-camera sequence number.
    pub camera_seq: u32,
    /// Rows this camera lost on the FPGA since streaming started.
    pub dropped_rows: u32,
}

impl StreamRepr {
    /// Parse and validate a header: magic, version, header CRC, known type and format, and a
    /// payload length that fits the type. The payload CRC is checked separately
    /// ([`Packet::payload_crc_ok`]) so that a bad payload can be told from a bad header.
    pub fn parse<T: AsRef<[u8]>>(packet: &Packet<T>) -> Result<Self, WireError> {
        let have = packet.b().len();
        if have < HEADER_LEN {
            return Err(WireError::Truncated {
                needed: HEADER_LEN,
                have,
            });
        }
        let magic = packet.magic();
        if magic != MAGIC {
            return Err(WireError::BadMagic { found: magic });
        }
        let stored = packet.header_crc();
        let computed = packet.compute_header_crc();
        if stored != computed {
            return Err(WireError::HeaderCrc { stored, computed });
        }
        if packet.version() != VERSION {
            return Err(WireError::Version(packet.version()));
        }
        let repr = Self {
            packet_type: PacketType::from_u8(packet.packet_type())?,
            camera: packet.camera(),
            pixel_format: PixelFormat::from_u8(packet.pixel_format())?,
            frame_id: packet.frame_id(),
            first_row: packet.first_row(),
            row_count: packet.row_count(),
            row_width: packet.row_width(),
            flags: packet.flags(),
            payload_len: packet.payload_len(),
            timestamp: packet.timestamp(),
            link_seq: packet.link_seq(),
            camera_seq: packet.camera_seq(),
            dropped_rows: packet.dropped_rows(),
        };
        repr.check_payload_len()?;
        Ok(repr)
    }

    /// The payload length this header's type and geometry require.
    pub fn expected_payload_len(&self) -> usize {
        match self.packet_type {
            PacketType::Rows => {
                self.row_count as usize
                    * self.row_width as usize
                    * self.pixel_format.bytes_per_pixel()
            }
            PacketType::FrameStart => 0,
            PacketType::FrameEnd => FRAME_END_LEN,
        }
    }

    fn check_payload_len(&self) -> Result<(), WireError> {
        let len = self.payload_len as usize;
        if len > MAX_PAYLOAD_LEN {
            return Err(WireError::PayloadTooLong {
                len,
                max: MAX_PAYLOAD_LEN,
            });
        }
        if self.packet_type == PacketType::Rows && self.row_count == 0 {
            return Err(WireError::Malformed {
                field: "row_count",
                value: 0,
            });
        }
        let expected = self.expected_payload_len();
        if len != expected {
            return Err(WireError::PayloadMismatch { len, expected });
        }
        Ok(())
    }

    /// Total packet length on the wire.
    pub fn packet_len(&self) -> usize {
        packet_len(self.payload_len as usize)
    }

    /// Write the header, including its CRC, into `packet`. The payload and trailer are the
    /// caller's ([`Packet::payload_mut`], then [`Packet::fill_trailer`]).
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        let b = packet.bm();
        b[field::MAGIC].copy_from_slice(&MAGIC);
        b[field::VERSION] = VERSION;
        b[field::TYPE] = self.packet_type as u8;
        b[field::CAMERA] = self.camera;
        b[field::FORMAT] = self.pixel_format as u8;
        put_u32(b, field::FRAME_ID, self.frame_id);
        put_u16(b, field::FIRST_ROW, self.first_row);
        put_u16(b, field::ROW_COUNT, self.row_count);
        put_u16(b, field::ROW_WIDTH, self.row_width);
        put_u16(b, field::FLAGS, self.flags.0);
        put_u32(b, field::PAYLOAD_LEN, self.payload_len);
        put_u64(b, field::TIMESTAMP, self.timestamp);
        put_u32(b, field::LINK_SEQ, self.link_seq);
        put_u32(b, field::CAMERA_SEQ, self.camera_seq);
        put_u32(b, field::DROPPED_ROWS, self.dropped_rows);
        packet.fill_header_crc();
    }
}

/// Append a complete packet for `repr` carrying `payload` to `out` (the encoder the firmware's
/// packetizer and the tests use). `repr.payload_len` is replaced by `payload.len()`, which must
/// fit the type and geometry.
pub fn encode_into(
    repr: &StreamRepr,
    payload: &[u8],
    out: &mut alloc::vec::Vec<u8>,
) -> Result<(), WireError> {
    let mut repr = *repr;
    repr.payload_len = u32::try_from(payload.len()).map_err(|_| WireError::PayloadTooLong {
        len: payload.len(),
        max: MAX_PAYLOAD_LEN,
    })?;
    repr.check_payload_len()?;
    let start = out.len();
    out.resize(start + repr.packet_len(), 0);
    let mut packet = Packet::new_unchecked(&mut out[start..]);
    repr.emit(&mut packet);
    packet.payload_mut().copy_from_slice(payload);
    packet.fill_trailer();
    Ok(())
}
