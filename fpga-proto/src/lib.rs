//! The wire between the MCAM's FPGA and the host, and nothing else: packet layouts, CRC,
//! encoding and decoding, the streaming decoder with resynchronization and loss accounting, and
//! the links that carry the bytes. It knows nothing of sensors or optics.
//!
//! Without the default `std` feature the crate is `no_std` + `alloc` ([`wire`], [`crc`],
//! [`decoder`], [`control_codec`], [`seq`]): the firmware core shares these layouts. With `std`
//! it adds [`link`]: the byte-stream link trait, the in-process DMA ring, the PCIe and USB models,
//! the real USB (`rusb`) and serial (`serialport`) backends, a Unix-socket link, and a seeded fault
//! injector.
//!
//! # Byte order and CRC
//! All multi-byte fields are little-endian (the FPGA's AXI datapath and the host are both
//! little-endian; CCI register values inside bodies are plain integers, the firmware puts them on
//! the I2C bus big-endian). Every CRC is CRC-32C (Castagnoli), see [`crc`].
//!
//! # Stream channel (FPGA to host)
//! A sequence of packets, each starting on an 8-byte boundary of the stream:
//!
//! ```text
//! offset size field
//!   0     4  magic          "MCAM" (4D 43 41 4D)
//!   4     1  version        1
//!   5     1  type           1 rows, 2 frame start, 3 frame end
//!   6     1  camera         camera index, 0-based (row-major over the array)
//!   7     1  pixel format   1 RAW8, 2 RAW10 in little-endian u16
//!   8     4  frame id       shared by all cameras of one synchronized snapshot
//!  12     2  first row      rows: first row carried; records: first row of the frame
//!  14     2  row count      rows: rows carried; records: rows in the frame
//!  16     2  row width      pixels per row
//!  18     2  flags          bit 0 last rows of the frame, bit 1 FIFO overflowed before these
//!                           rows, bit 2 test pattern; other bits reserved (carried through)
//!  20     4  payload length bytes of payload, without trailer and padding
//!  24     8  timestamp      sensor pixel-clock cycles: readout of the first row carried (rows),
//!                           start of frame (frame start), end of frame (frame end)
//!  32     4  link sequence  +1 per packet on the link, wrapping
//!  36     4  camera seq     +1 per packet of this camera, wrapping
//!  40     4  dropped rows   rows the FPGA dropped for this camera since streaming started
//!  44     4  header CRC     CRC-32C of bytes 0..44
//!  48     n  payload        rows: row count x row width x bytes per pixel, row-major;
//!                           frame start: empty; frame end: 16 bytes, below
//! 48+n    4  payload CRC    CRC-32C of bytes 0..44 followed by the payload, so that a
//!                           payload never passes under another packet's header
//! 52+n    p  padding        zeros, so that the packet length is a multiple of 8
//! ```
//!
//! Frame-end payload: `status u8` (0 complete, 1 rows dropped, 2 FIFO overflow, 3 aborted),
//! 3 reserved bytes, `rows_sent u32`, `rows_dropped u32`, `clock_hz u32` (the frequency of the
//! counter the timestamps count, so the stream states its own timebase; 0: not stated).
//!
//! Per camera frame the FPGA sends a frame start, the rows packets, and a frame end. The header
//! CRC lets a decoder trust the length before the payload has arrived; the magic lets it find the
//! next header by scanning after garbage or loss; the payload CRC tells corrupted pixels from a
//! corrupted header, so that a flipped pixel bit costs one packet and nothing more; it covers the
//! header too, because loss can splice one packet's header onto the next one's payload. See
//! [`decoder`] for the recovery rules.
//!
//! # Control channel (both directions)
//! Frames with a 20-byte header, a body and a CRC. No alignment (it runs over serial lines too):
//!
//! ```text
//! offset size field
//!   0     4  magic          "MCTL" (4D 43 54 4C)
//!   4     1  version        1
//!   5     1  kind           1 request, 2 response
//!   6     2  opcode         see wire::control::Opcode
//!   8     4  request id     non-zero; a response echoes its request's id
//!  12     1  status         0 in requests; see wire::control::Status
//!  13     1  detail         the camera a NACK / missing-camera status refers to
//!  14     2  body length    at most 2048
//!  16     4  header CRC     CRC-32C of bytes 0..16
//!  20     n  body           by opcode (below)
//! 20+n    4  body CRC       CRC-32C of bytes 0..16 followed by the body
//! ```
//!
//! Targets (`Target`): `00 cc` one camera `cc`; `01` + u64 mask, a set (bit i = camera i);
//! `02`, all present cameras. Request bodies by opcode:
//!
//! | opcode | request | body |
//! |---|---|---|
//! | 0x0001 | ping | empty |
//! | 0x0010 | read register | target, addr u16, width u8 (1, 2, 4) |
//! | 0x0011 | write register | target, addr u16, len u8 (1..=64), len data bytes (auto-increment) |
//! | 0x0012 | write register, a value per camera | addr u16, width u8, count u8, count x (camera u8, value u32) |
//! | 0x0013 | read-modify-write | target, addr u16, width u8, mask u32, value u32 |
//! | 0x0020 / 0x0021 | stream start / stop | target |
//! | 0x0022 | configure stream | rows per packet u16, pixel format u8, enabled cameras u64 |
//! | 0x0030 | set trigger | mode u8 (0 free-run, 1 software, 2 external), delay ns u32 |
//! | 0x0031 | software trigger | target |
//! | 0x0040 | get status | empty |
//! | 0x0041 | reset counters | empty |
//!
//! Response bodies: ping gives stream version u8, camera slots u8, present u64, firmware
//! version 3 x u16, capabilities u32. Register and streaming requests give `count u8` then per
//! targeted camera `(camera u8, status u8, value u32)` (the value read, or 0). Get status gives ten
//! u64 counters (`DeviceStatus`). Settings give an empty body. A failed request may have an empty
//! body; its status says why.
//!
//! **Repeating requests is safe.** Every request is idempotent by design: writes set absolute
//! values, read-modify-write sets the masked bits to given values (`(old & !mask) | (value &
//! mask)`, never a toggle or increment), starting a stream that runs or stopping one that is
//! stopped succeeds without effect. A host that timed out resends the same frame with the same
//! request id; the firmware answers a repeated id from its cache of recent responses without
//! executing it twice.

#![cfg_attr(not(feature = "std"), no_std)]

extern crate alloc;

#[cfg(feature = "proptest")]
pub mod arbitrary;
pub mod control_codec;
pub mod crc;
pub mod decoder;
pub mod seq;
pub mod synth;
pub mod wire;

#[cfg(feature = "std")]
pub mod link;

pub use decoder::{Decoded, Decoder, DecoderStats};
pub use wire::WireError;
pub use wire::control::{ControlError, RequestFrame, ResponseFrame};
pub use wire::stream::{Packet, StreamRepr};
