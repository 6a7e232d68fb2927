//! Control-channel frames (both directions): requests from the host, responses from the FPGA.
//!
//! A frame is a 20-byte header with its own CRC ([`Frame`], a zero-copy view with [`field`]
//! offsets), a body whose layout depends on the opcode (binrw structs below), and a CRC-32C over
//! header fields and the body (so a body never passes under another frame's header).
//! [`RequestFrame`] and [`ResponseFrame`] parse and emit whole frames. The layout and
//! the retry rules are documented in the crate root.
//!
//! One file, long, as smoltcp keeps one file per wire format: every request's and response's layout, view and representation.

use alloc::vec::Vec;
use core::num::NonZeroU32;

use binrw::io::Cursor;
use binrw::{BinRead, BinWrite, binrw};

use super::{WireError, get_u16, get_u32, put_u16, put_u32};
use crate::crc::crc32c;

/// Byte offsets of the header fields.
pub mod field {
    /// A byte range inside the header.
    pub type Field = core::ops::Range<usize>;
    /// `b"MCTL"`.
    pub const MAGIC: Field = 0..4;
    /// Protocol version.
    pub const VERSION: usize = 4;
    /// [`Kind`](super::Kind).
    pub const KIND: usize = 5;
    /// [`Opcode`](super::Opcode).
    pub const OPCODE: Field = 6..8;
    /// Request id (non-zero), echoed by the response.
    pub const REQUEST_ID: Field = 8..12;
    /// [`Status`](super::Status) (zero in requests).
    pub const STATUS: usize = 12;
    /// Status detail: the camera a NACK or missing-camera status refers to.
    pub const DETAIL: usize = 13;
    /// Body length in bytes.
    pub const BODY_LEN: Field = 14..16;
    /// CRC-32C over bytes 0..16.
    pub const HEADER_CRC: Field = 16..20;
    /// Start of the body.
    pub const BODY: usize = 20;
}

/// The frame's first four bytes.
pub const MAGIC: [u8; 4] = *b"MCTL";
/// The control protocol version this crate speaks.
pub const VERSION: u8 = 1;
/// Header length in bytes.
pub const HEADER_LEN: usize = field::BODY;
/// Trailer (CRC-32C over header fields and body) length in bytes.
pub const TRAILER_LEN: usize = 4;
/// Largest body a frame may carry.
pub const MAX_BODY_LEN: usize = 2048;
/// Most bytes one register write may carry (CCI auto-increment).
pub const MAX_WRITE_LEN: usize = 64;
/// Cameras a target mask can address.
pub const MAX_CAMERAS: u8 = 64;

/// Total frame length for a body of `body_len` bytes.
pub const fn frame_len(body_len: usize) -> usize {
    HEADER_LEN + body_len + TRAILER_LEN
}

/// Direction of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Kind {
    /// Host to FPGA.
    Request = 1,
    /// FPGA to host.
    Response = 2,
}

/// What a request asks for. Responses carry the opcode of their request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum Opcode {
    /// Liveness and version.
    Ping = 0x0001,
    /// Read a register of each targeted sensor.
    ReadRegister = 0x0010,
    /// Write the same bytes to each targeted sensor (auto-increment from `addr`).
    WriteRegister = 0x0011,
    /// Write a different value to each listed sensor, in lockstep.
    WriteRegisterEach = 0x0012,
    /// Read-modify-write: `new = (old & !mask) | (value & mask)`.
    ModifyRegister = 0x0013,
    /// Start streaming on the targeted sensors.
    StreamStart = 0x0020,
    /// Stop streaming on the targeted sensors (at the end of their current frame).
    StreamStop = 0x0021,
    /// Packetizer settings: rows per packet, pixel format, enabled cameras.
    ConfigureStream = 0x0022,
    /// Trigger mode.
    SetTrigger = 0x0030,
    /// One software trigger.
    SoftwareTrigger = 0x0031,
    /// Streaming state and counters.
    GetStatus = 0x0040,
    /// Zero the counters.
    ResetCounters = 0x0041,
}

impl Opcode {
    /// Decode the wire value.
    pub fn from_u16(v: u16) -> Option<Self> {
        Some(match v {
            0x0001 => Self::Ping,
            0x0010 => Self::ReadRegister,
            0x0011 => Self::WriteRegister,
            0x0012 => Self::WriteRegisterEach,
            0x0013 => Self::ModifyRegister,
            0x0020 => Self::StreamStart,
            0x0021 => Self::StreamStop,
            0x0022 => Self::ConfigureStream,
            0x0030 => Self::SetTrigger,
            0x0031 => Self::SoftwareTrigger,
            0x0040 => Self::GetStatus,
            0x0041 => Self::ResetCounters,
            _ => return None,
        })
    }
}

/// Outcome of a request (whole request in the header; per sensor in result lists).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Status {
    /// Done.
    Ok = 0,
    /// The firmware does not implement this opcode or setting.
    NotImplemented = 1,
    /// Register address out of range or not writable.
    InvalidAddress = 2,
    /// Value out of range for the register or setting.
    InvalidValue = 3,
    /// A sensor did not acknowledge (header detail: the first such camera).
    Nack = 4,
    /// The firmware cannot take the request now; repeat it later.
    Busy = 5,
    /// A bus or sensor did not answer in time.
    Timeout = 6,
    /// The request arrived with a bad CRC.
    CrcError = 7,
    /// The request's body was malformed.
    Malformed = 8,
    /// A targeted camera is not present or is masked out (detail: the camera).
    NoSuchCamera = 9,
    /// Internal firmware error.
    Internal = 10,
}

impl Status {
    /// Decode the wire value.
    pub fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => Self::Ok,
            1 => Self::NotImplemented,
            2 => Self::InvalidAddress,
            3 => Self::InvalidValue,
            4 => Self::Nack,
            5 => Self::Busy,
            6 => Self::Timeout,
            7 => Self::CrcError,
            8 => Self::Malformed,
            9 => Self::NoSuchCamera,
            10 => Self::Internal,
            _ => return None,
        })
    }
}

/// Which sensors a request addresses.
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Target {
    /// One camera (index < 64).
    #[brw(magic = 0u8)]
    One(#[br(assert(self_0 < MAX_CAMERAS))] u8),
    /// A set of cameras, bit `i` for camera `i`.
    #[brw(magic = 1u8)]
    Set(u64),
    /// Every present camera.
    #[brw(magic = 2u8)]
    All,
}

/// Body of [`Opcode::ReadRegister`].
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ReadRegister {
    /// Sensors to read.
    pub target: Target,
    /// 16-bit CCI register address.
    pub addr: u16,
    /// Register width in bytes: 1, 2 or 4 (big-endian on the sensor).
    #[br(assert(matches!(width, 1 | 2 | 4)))]
    pub width: u8,
}

/// Body of [`Opcode::WriteRegister`].
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct WriteRegister {
    /// Sensors to write.
    pub target: Target,
    /// First register address; further bytes go to the following addresses.
    pub addr: u16,
    #[br(temp, assert(len >= 1 && len as usize <= MAX_WRITE_LEN))]
    #[bw(calc = data.len() as u8)]
    len: u8,
    /// Bytes to write, in address order.
    #[br(count = len)]
    pub data: Vec<u8>,
}

/// One sensor's value in [`WriteRegisterEach`].
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CameraValue {
    /// Camera index.
    #[br(assert(camera < MAX_CAMERAS))]
    pub camera: u8,
    /// Value; its low `width` bytes are written big-endian.
    pub value: u32,
}

/// Body of [`Opcode::WriteRegisterEach`].
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct WriteRegisterEach {
    /// Register address.
    pub addr: u16,
    /// Register width in bytes: 1, 2 or 4.
    #[br(assert(matches!(width, 1 | 2 | 4)))]
    pub width: u8,
    #[br(temp, assert((1..=MAX_CAMERAS).contains(&count)))]
    #[bw(calc = values.len() as u8)]
    count: u8,
    /// One value per camera.
    #[br(count = count)]
    pub values: Vec<CameraValue>,
}

/// Body of [`Opcode::ModifyRegister`].
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ModifyRegister {
    /// Sensors to modify.
    pub target: Target,
    /// Register address.
    pub addr: u16,
    /// Register width in bytes: 1, 2 or 4.
    #[br(assert(matches!(width, 1 | 2 | 4)))]
    pub width: u8,
    /// Bits to change.
    pub mask: u32,
    /// New values of the masked bits.
    pub value: u32,
}

/// Body of [`Opcode::ConfigureStream`].
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StreamConfig {
    /// Rows per stream packet (1..=1024).
    #[br(assert((1..=1024).contains(&rows_per_packet)))]
    pub rows_per_packet: u16,
    /// Wire pixel format ([`PixelFormat`](crate::wire::stream::PixelFormat) value).
    pub pixel_format: u8,
    /// Cameras whose rows are forwarded.
    pub enabled: u64,
}

/// Trigger modes of [`TriggerConfig`].
#[binrw]
#[brw(little, repr = u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TriggerMode {
    /// Sensors free-run at their frame rate.
    FreeRun = 0,
    /// One frame per [`Opcode::SoftwareTrigger`].
    Software = 1,
    /// One frame per edge on the external trigger input.
    External = 2,
}

/// Body of [`Opcode::SetTrigger`].
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TriggerConfig {
    /// Trigger mode.
    pub mode: TriggerMode,
    /// Delay from trigger to exposure start, nanoseconds.
    pub delay_ns: u32,
}

/// Body of a [`Opcode::Ping`] response.
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PingInfo {
    /// Stream protocol version the firmware emits.
    pub stream_version: u8,
    /// Cameras the hardware has slots for.
    pub camera_slots: u8,
    /// Cameras detected at bring-up.
    pub present: u64,
    /// Firmware version, major.minor.patch.
    pub firmware: [u16; 3],
    /// Capability bits (reserved, zero).
    pub capabilities: u32,
}

/// One sensor's outcome.
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CameraResult {
    /// Camera index.
    pub camera: u8,
    /// Raw [`Status`] value.
    pub status: u8,
    /// Value read (register reads), zero otherwise.
    pub value: u32,
}

/// Body of register and streaming responses: one entry per targeted sensor.
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct CameraResults {
    #[br(temp, assert(count <= MAX_CAMERAS))]
    #[bw(calc = results.len() as u8)]
    count: u8,
    /// Per-camera outcomes.
    #[br(count = count)]
    pub results: Vec<CameraResult>,
}

/// Body of a [`Opcode::GetStatus`] response.
#[binrw]
#[brw(little)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct DeviceStatus {
    /// Cameras streaming now.
    pub streaming: u64,
    /// Cameras present.
    pub present: u64,
    /// Cameras that failed (bus error, wrong id) and are masked out.
    pub failed: u64,
    /// Stream packets sent.
    pub packets_sent: u64,
    /// Stream bytes sent.
    pub bytes_sent: u64,
    /// Rows dropped in the FPGA's FIFOs.
    pub rows_dropped: u64,
    /// FIFO overflow events.
    pub fifo_overflows: u64,
    /// I2C transactions that failed.
    pub i2c_errors: u64,
    /// Control requests rejected for a bad CRC.
    pub crc_errors: u64,
    /// FPGA time, sensor pixel-clock cycles.
    pub uptime_cycles: u64,
}

impl DeviceStatus {
    /// The counters by name, as scripts and Python show them (the uptime is a clock, not a
    /// counter, and is left out).
    pub fn counters(&self) -> [(&'static str, u64); 9] {
        [
            ("streaming", self.streaming),
            ("present", self.present),
            ("failed", self.failed),
            ("packets_sent", self.packets_sent),
            ("bytes_sent", self.bytes_sent),
            ("rows_dropped", self.rows_dropped),
            ("fifo_overflows", self.fifo_overflows),
            ("i2c_errors", self.i2c_errors),
            ("crc_errors", self.crc_errors),
        ]
    }
}

/// A request, by opcode.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Request {
    /// [`Opcode::Ping`].
    Ping,
    /// [`Opcode::ReadRegister`].
    ReadRegister(ReadRegister),
    /// [`Opcode::WriteRegister`].
    WriteRegister(WriteRegister),
    /// [`Opcode::WriteRegisterEach`].
    WriteRegisterEach(WriteRegisterEach),
    /// [`Opcode::ModifyRegister`].
    ModifyRegister(ModifyRegister),
    /// [`Opcode::StreamStart`].
    StreamStart(Target),
    /// [`Opcode::StreamStop`].
    StreamStop(Target),
    /// [`Opcode::ConfigureStream`].
    ConfigureStream(StreamConfig),
    /// [`Opcode::SetTrigger`].
    SetTrigger(TriggerConfig),
    /// [`Opcode::SoftwareTrigger`].
    SoftwareTrigger(Target),
    /// [`Opcode::GetStatus`].
    GetStatus,
    /// [`Opcode::ResetCounters`].
    ResetCounters,
}

impl Request {
    /// The opcode this request travels under.
    pub fn opcode(&self) -> Opcode {
        match self {
            Self::Ping => Opcode::Ping,
            Self::ReadRegister(_) => Opcode::ReadRegister,
            Self::WriteRegister(_) => Opcode::WriteRegister,
            Self::WriteRegisterEach(_) => Opcode::WriteRegisterEach,
            Self::ModifyRegister(_) => Opcode::ModifyRegister,
            Self::StreamStart(_) => Opcode::StreamStart,
            Self::StreamStop(_) => Opcode::StreamStop,
            Self::ConfigureStream(_) => Opcode::ConfigureStream,
            Self::SetTrigger(_) => Opcode::SetTrigger,
            Self::SoftwareTrigger(_) => Opcode::SoftwareTrigger,
            Self::GetStatus => Opcode::GetStatus,
            Self::ResetCounters => Opcode::ResetCounters,
        }
    }

    fn check(&self) -> Result<(), ControlError> {
        let too_many = |what, n: usize, max: usize| ControlError::TooMany { what, n, max };
        match self {
            Self::WriteRegister(w) if w.data.is_empty() || w.data.len() > MAX_WRITE_LEN => Err(
                too_many("write data bytes (1 at least)", w.data.len(), MAX_WRITE_LEN),
            ),
            Self::WriteRegisterEach(w)
                if w.values.is_empty() || w.values.len() > MAX_CAMERAS as usize =>
            {
                Err(too_many(
                    "per-camera values (1 at least)",
                    w.values.len(),
                    MAX_CAMERAS as usize,
                ))
            }
            _ => Ok(()),
        }
    }

    fn write_body(&self, out: &mut Cursor<&mut Vec<u8>>) -> binrw::BinResult<()> {
        match self {
            Self::Ping | Self::GetStatus | Self::ResetCounters => Ok(()),
            Self::ReadRegister(b) => b.write(out),
            Self::WriteRegister(b) => b.write(out),
            Self::WriteRegisterEach(b) => b.write(out),
            Self::ModifyRegister(b) => b.write(out),
            Self::StreamStart(t) | Self::StreamStop(t) | Self::SoftwareTrigger(t) => t.write(out),
            Self::ConfigureStream(b) => b.write(out),
            Self::SetTrigger(b) => b.write(out),
        }
    }

    fn read_body(opcode: Opcode, body: &[u8]) -> Result<Self, ControlError> {
        let mut c = Cursor::new(body);
        let bad = |_| ControlError::BadBody {
            opcode,
            len: body.len(),
        };
        let r = match opcode {
            Opcode::Ping => Self::Ping,
            Opcode::GetStatus => Self::GetStatus,
            Opcode::ResetCounters => Self::ResetCounters,
            Opcode::ReadRegister => Self::ReadRegister(ReadRegister::read(&mut c).map_err(bad)?),
            Opcode::WriteRegister => Self::WriteRegister(WriteRegister::read(&mut c).map_err(bad)?),
            Opcode::WriteRegisterEach => {
                Self::WriteRegisterEach(WriteRegisterEach::read(&mut c).map_err(bad)?)
            }
            Opcode::ModifyRegister => {
                Self::ModifyRegister(ModifyRegister::read(&mut c).map_err(bad)?)
            }
            Opcode::StreamStart => Self::StreamStart(Target::read(&mut c).map_err(bad)?),
            Opcode::StreamStop => Self::StreamStop(Target::read(&mut c).map_err(bad)?),
            Opcode::SoftwareTrigger => Self::SoftwareTrigger(Target::read(&mut c).map_err(bad)?),
            Opcode::ConfigureStream => {
                Self::ConfigureStream(StreamConfig::read(&mut c).map_err(bad)?)
            }
            Opcode::SetTrigger => Self::SetTrigger(TriggerConfig::read(&mut c).map_err(bad)?),
        };
        check_consumed(opcode, body, c.position())?;
        Ok(r)
    }
}

/// A response body, by what the request asked.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ResponseBody {
    /// No body (settings acknowledged, or a failure status with nothing to add).
    Empty,
    /// Answer to [`Opcode::Ping`].
    Ping(PingInfo),
    /// Per-camera outcomes of register and streaming requests.
    Cameras(CameraResults),
    /// Answer to [`Opcode::GetStatus`].
    Status(DeviceStatus),
}

impl ResponseBody {
    fn write_body(&self, out: &mut Cursor<&mut Vec<u8>>) -> binrw::BinResult<()> {
        match self {
            Self::Empty => Ok(()),
            Self::Ping(b) => b.write(out),
            Self::Cameras(b) => b.write(out),
            Self::Status(b) => b.write(out),
        }
    }

    fn read_body(opcode: Opcode, body: &[u8]) -> Result<Self, ControlError> {
        if body.is_empty() {
            return Ok(Self::Empty);
        }
        let mut c = Cursor::new(body);
        let bad = |_| ControlError::BadBody {
            opcode,
            len: body.len(),
        };
        let r = match opcode {
            Opcode::Ping => Self::Ping(PingInfo::read(&mut c).map_err(bad)?),
            Opcode::GetStatus => Self::Status(DeviceStatus::read(&mut c).map_err(bad)?),
            Opcode::ReadRegister
            | Opcode::WriteRegister
            | Opcode::WriteRegisterEach
            | Opcode::ModifyRegister
            | Opcode::StreamStart
            | Opcode::StreamStop
            | Opcode::SoftwareTrigger => Self::Cameras(CameraResults::read(&mut c).map_err(bad)?),
            Opcode::ConfigureStream | Opcode::SetTrigger | Opcode::ResetCounters => {
                return Err(ControlError::BadBody {
                    opcode,
                    len: body.len(),
                });
            }
        };
        check_consumed(opcode, body, c.position())?;
        Ok(r)
    }
}

fn check_consumed(opcode: Opcode, body: &[u8], pos: u64) -> Result<(), ControlError> {
    let used = usize::try_from(pos).unwrap_or(usize::MAX);
    if used != body.len() {
        return Err(ControlError::TrailingBytes {
            opcode,
            extra: body.len().saturating_sub(used),
        });
    }
    Ok(())
}

/// What is wrong with a control frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    /// Framing: truncated, bad magic, version, CRC.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// A request where a response was expected, or the reverse.
    #[error("expected a {expected:?} frame, found kind {found}")]
    Kind {
        /// The kind the parser was asked for.
        expected: Kind,
        /// The raw kind byte.
        found: u8,
    },
    /// An opcode this crate does not know.
    #[error("unknown opcode {0:#06x}")]
    UnknownOpcode(u16),
    /// An unknown status code.
    #[error("unknown status code {0}")]
    UnknownStatus(u8),
    /// Request ids must be non-zero.
    #[error("request id is zero")]
    ZeroRequestId,
    /// The body does not parse as the opcode's body.
    #[error("body of {len} bytes is not a valid {opcode:?} body")]
    BadBody {
        /// The frame's opcode.
        opcode: Opcode,
        /// Body length.
        len: usize,
    },
    /// Bytes left over after the opcode's body.
    #[error("{extra} bytes after the end of the {opcode:?} body")]
    TrailingBytes {
        /// The frame's opcode.
        opcode: Opcode,
        /// Bytes left over.
        extra: usize,
    },
    /// A list longer than the protocol allows (when encoding).
    #[error("{n} {what}: at most {max}")]
    TooMany {
        /// What the list holds.
        what: &'static str,
        /// Entries given.
        n: usize,
        /// Protocol maximum.
        max: usize,
    },
}

/// A zero-copy view of a control frame in a byte buffer.
#[derive(Debug, Clone)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wrap a buffer without checking it; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wrap a buffer and check that it holds the header and the body it announces.
    pub fn new_checked(buffer: T) -> Result<Self, WireError> {
        let f = Self::new_unchecked(buffer);
        f.check_len()?;
        Ok(f)
    }

    /// Check that the buffer holds a header, the announced body and the trailer.
    pub fn check_len(&self) -> Result<(), WireError> {
        let have = self.buffer.as_ref().len();
        if have < HEADER_LEN {
            return Err(WireError::Truncated {
                needed: HEADER_LEN,
                have,
            });
        }
        let body_len = self.body_len() as usize;
        if body_len > MAX_BODY_LEN {
            return Err(WireError::PayloadTooLong {
                len: body_len,
                max: MAX_BODY_LEN,
            });
        }
        let needed = frame_len(body_len);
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
    /// Raw kind.
    pub fn kind(&self) -> u8 {
        self.b()[field::KIND]
    }
    /// Raw opcode.
    pub fn opcode(&self) -> u16 {
        get_u16(self.b(), field::OPCODE)
    }
    /// Request id.
    pub fn request_id(&self) -> u32 {
        get_u32(self.b(), field::REQUEST_ID)
    }
    /// Raw status.
    pub fn status(&self) -> u8 {
        self.b()[field::STATUS]
    }
    /// Status detail.
    pub fn detail(&self) -> u8 {
        self.b()[field::DETAIL]
    }
    /// Body length.
    pub fn body_len(&self) -> u16 {
        get_u16(self.b(), field::BODY_LEN)
    }
    /// Header CRC as stored.
    pub fn header_crc(&self) -> u32 {
        get_u32(self.b(), field::HEADER_CRC)
    }
    /// The body bytes.
    pub fn body(&self) -> &[u8] {
        &self.b()[field::BODY..field::BODY + self.body_len() as usize]
    }
    /// Body CRC as stored.
    pub fn body_crc(&self) -> u32 {
        let at = field::BODY + self.body_len() as usize;
        get_u32(self.b(), at..at + TRAILER_LEN)
    }
    /// Total frame length.
    pub fn total_len(&self) -> usize {
        frame_len(self.body_len() as usize)
    }
    /// Validate magic, header CRC and version (the header alone: enough to know the length).
    pub fn check_header(&self) -> Result<(), WireError> {
        let have = self.b().len();
        if have < HEADER_LEN {
            return Err(WireError::Truncated {
                needed: HEADER_LEN,
                have,
            });
        }
        let found = self.magic();
        if found != MAGIC {
            return Err(WireError::BadMagic { found });
        }
        let computed = crc32c(&self.b()[..field::HEADER_CRC.start]);
        let stored = self.header_crc();
        if computed != stored {
            return Err(WireError::HeaderCrc { stored, computed });
        }
        if self.version() != VERSION {
            return Err(WireError::Version(self.version()));
        }
        let len = self.body_len() as usize;
        if len > MAX_BODY_LEN {
            return Err(WireError::PayloadTooLong {
                len,
                max: MAX_BODY_LEN,
            });
        }
        Ok(())
    }
    /// Validate the whole frame: header, length, body CRC.
    pub fn check(&self) -> Result<(), WireError> {
        self.check_header()?;
        self.check_len()?;
        let computed =
            crate::crc::crc32c_parts(&[&self.b()[..field::HEADER_CRC.start], self.body()]);
        let stored = self.body_crc();
        if computed != stored {
            return Err(WireError::PayloadCrc { stored, computed });
        }
        Ok(())
    }
}

/// Header fields common to both directions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Head {
    kind: Kind,
    opcode: Opcode,
    request_id: u32,
    status: u8,
    detail: u8,
}

fn emit_frame(
    head: Head,
    out: &mut Vec<u8>,
    body: impl FnOnce(&mut Cursor<&mut Vec<u8>>) -> binrw::BinResult<()>,
) {
    let mut b = Vec::with_capacity(64);
    // Writing into a Vec cannot fail; the body types' `calc` lengths are checked before this.
    let _ = body(&mut Cursor::new(&mut b));
    let start = out.len();
    out.resize(start + HEADER_LEN, 0);
    let h = &mut out[start..];
    h[field::MAGIC].copy_from_slice(&MAGIC);
    h[field::VERSION] = VERSION;
    h[field::KIND] = head.kind as u8;
    put_u16(h, field::OPCODE, head.opcode as u16);
    put_u32(h, field::REQUEST_ID, head.request_id);
    h[field::STATUS] = head.status;
    h[field::DETAIL] = head.detail;
    put_u16(h, field::BODY_LEN, b.len() as u16);
    let crc = crc32c(&h[..field::HEADER_CRC.start]);
    put_u32(h, field::HEADER_CRC, crc);
    let body_crc = crate::crc::crc32c_parts(&[&out[start..start + field::HEADER_CRC.start], &b]);
    out.extend_from_slice(&b);
    out.extend_from_slice(&body_crc.to_le_bytes());
}

fn parse_frame(bytes: &[u8], expected: Kind) -> Result<(Head, &[u8]), ControlError> {
    let f = Frame::new_unchecked(bytes);
    f.check()?;
    if f.total_len() != bytes.len() {
        return Err(WireError::PayloadMismatch {
            len: bytes.len(),
            expected: f.total_len(),
        }
        .into());
    }
    if f.kind() != expected as u8 {
        return Err(ControlError::Kind {
            expected,
            found: f.kind(),
        });
    }
    let opcode = Opcode::from_u16(f.opcode()).ok_or(ControlError::UnknownOpcode(f.opcode()))?;
    let head = Head {
        kind: expected,
        opcode,
        request_id: f.request_id(),
        status: f.status(),
        detail: f.detail(),
    };
    Ok((
        head,
        &bytes[field::BODY..field::BODY + f.body_len() as usize],
    ))
}

/// A complete request: id and what is asked.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RequestFrame {
    /// Request id; the response echoes it. Repeating a request with the same id is safe.
    pub id: NonZeroU32,
    /// What is asked.
    pub request: Request,
}

impl RequestFrame {
    /// Parse exactly one request frame.
    pub fn parse(bytes: &[u8]) -> Result<Self, ControlError> {
        let (head, body) = parse_frame(bytes, Kind::Request)?;
        let id = NonZeroU32::new(head.request_id).ok_or(ControlError::ZeroRequestId)?;
        Ok(Self {
            id,
            request: Request::read_body(head.opcode, body)?,
        })
    }

    /// Append the encoded frame to `out`.
    pub fn emit(&self, out: &mut Vec<u8>) -> Result<(), ControlError> {
        self.request.check()?;
        let head = Head {
            kind: Kind::Request,
            opcode: self.request.opcode(),
            request_id: self.id.get(),
            status: 0,
            detail: 0,
        };
        emit_frame(head, out, |c| self.request.write_body(c));
        Ok(())
    }
}

/// A complete response.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ResponseFrame {
    /// The request id this answers.
    pub id: NonZeroU32,
    /// The request's opcode.
    pub opcode: Opcode,
    /// Outcome of the whole request.
    pub status: Status,
    /// Camera a [`Status::Nack`] or [`Status::NoSuchCamera`] refers to, else zero.
    pub detail: u8,
    /// What the request returns.
    pub body: ResponseBody,
}

impl ResponseFrame {
    /// Parse exactly one response frame.
    pub fn parse(bytes: &[u8]) -> Result<Self, ControlError> {
        let (head, body) = parse_frame(bytes, Kind::Response)?;
        let id = NonZeroU32::new(head.request_id).ok_or(ControlError::ZeroRequestId)?;
        let status =
            Status::from_u8(head.status).ok_or(ControlError::UnknownStatus(head.status))?;
        Ok(Self {
            id,
            opcode: head.opcode,
            status,
            detail: head.detail,
            body: ResponseBody::read_body(head.opcode, body)?,
        })
    }

    /// Append the encoded frame to `out`.
    pub fn emit(&self, out: &mut Vec<u8>) -> Result<(), ControlError> {
        if let ResponseBody::Cameras(c) = &self.body
            && c.results.len() > MAX_CAMERAS as usize
        {
            return Err(ControlError::TooMany {
                what: "camera results",
                n: c.results.len(),
                max: MAX_CAMERAS as usize,
            });
        }
        let head = Head {
            kind: Kind::Response,
            opcode: self.opcode,
            request_id: self.id.get(),
            status: self.status as u8,
            detail: self.detail,
        };
        emit_frame(head, out, |c| self.body.write_body(c));
        Ok(())
    }
}
