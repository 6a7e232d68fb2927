//! Synthetic multi-camera streams, laid out as the FPGA's aggregator sends them: per snapshot,
//! every camera's frame start, then row packets taken round-robin over the cameras, then every
//! camera's frame end. For tests, benchmarks, fuzz seeds and the offline demo; pixels are a
//! seeded pseudo-random pattern, so CRCs and false magic matches are as on real images.

use alloc::vec::Vec;

use crate::wire::WireError;
use crate::wire::stream::{
    Flags, FrameEnd, FrameStatus, PacketType, PixelFormat, StreamRepr, encode_into,
};

/// The clock the synthetic timestamps count (the MCAM's 230.4 MHz pixel clock), stated in
/// every frame end.
pub const CLOCK_HZ: u32 = 230_400_000;

/// Shape of a synthetic stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SynthConfig {
    /// Cameras (at most 64).
    pub cameras: u8,
    /// Pixels per row.
    pub width: u16,
    /// Rows per camera frame.
    pub height: u16,
    /// Rows per row packet.
    pub rows_per_packet: u16,
    /// Snapshots.
    pub frames: u32,
    /// Sensor cycles per row (line_length_pck).
    pub line_cycles: u64,
    /// Seed of the pixel pattern.
    pub seed: u64,
}

impl Default for SynthConfig {
    /// Six cameras of 256 x 64 RAW8, 8 rows per packet, 2 snapshots.
    fn default() -> Self {
        Self {
            cameras: 6,
            width: 256,
            height: 64,
            rows_per_packet: 8,
            frames: 2,
            line_cycles: 4800,
            seed: 1,
        }
    }
}

/// Where one packet lies in a synthetic stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PacketSpan {
    /// Byte offset of the packet.
    pub offset: usize,
    /// Packet length on the wire.
    pub len: usize,
    /// Its header.
    pub header: StreamRepr,
}

/// A synthetic stream and the layout of its packets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SynthStream {
    /// The bytes on the link.
    pub bytes: Vec<u8>,
    /// Every packet, in order.
    pub packets: Vec<PacketSpan>,
}

/// Build the stream `config` describes.
pub fn build(config: &SynthConfig) -> Result<SynthStream, WireError> {
    if config.cameras == 0
        || config.cameras > 64
        || config.rows_per_packet == 0
        || config.height == 0
    {
        return Err(WireError::Malformed {
            field: "synth config",
            value: u64::from(config.cameras),
        });
    }
    let mut rng = config.seed | 1;
    let mut next = move || {
        // xorshift64*: fast, seeded, good enough for pixel noise.
        rng ^= rng >> 12;
        rng ^= rng << 25;
        rng ^= rng >> 27;
        rng.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    let row_bytes = config.width as usize;
    let per_packet = config.rows_per_packet as usize * row_bytes;
    let mut pixels = Vec::with_capacity(per_packet);
    let mut out = SynthStream {
        bytes: Vec::new(),
        packets: Vec::new(),
    };
    let mut link_seq = 0u32;
    let mut camera_seq = [0u32; 64];
    let frame_cycles = config.line_cycles * u64::from(config.height);
    let push = |out: &mut SynthStream, repr: StreamRepr, payload: &[u8]| -> Result<(), WireError> {
        let offset = out.bytes.len();
        encode_into(&repr, payload, &mut out.bytes)?;
        let len = out.bytes.len() - offset;
        out.packets.push(PacketSpan {
            offset,
            len,
            header: StreamRepr {
                payload_len: payload.len() as u32,
                ..repr
            },
        });
        Ok(())
    };
    for frame in 0..config.frames {
        let sof = u64::from(frame) * frame_cycles;
        let base = |camera: u8, packet_type, link_seq, camera_seq: u32| StreamRepr {
            packet_type,
            camera,
            pixel_format: PixelFormat::Raw8,
            frame_id: frame,
            first_row: 0,
            row_count: config.height,
            row_width: config.width,
            flags: Flags::default(),
            payload_len: 0,
            timestamp: sof,
            link_seq,
            camera_seq,
            dropped_rows: 0,
        };
        for camera in 0..config.cameras {
            let c = camera as usize;
            push(
                &mut out,
                base(camera, PacketType::FrameStart, link_seq, camera_seq[c]),
                &[],
            )?;
            link_seq = link_seq.wrapping_add(1);
            camera_seq[c] = camera_seq[c].wrapping_add(1);
        }
        let mut first = 0u16;
        while first < config.height {
            let rows = config.rows_per_packet.min(config.height - first);
            let last = first + rows == config.height;
            for camera in 0..config.cameras {
                let c = camera as usize;
                pixels.clear();
                while pixels.len() < rows as usize * row_bytes {
                    pixels.extend_from_slice(&next().to_le_bytes());
                }
                pixels.truncate(rows as usize * row_bytes);
                let repr = StreamRepr {
                    first_row: first,
                    row_count: rows,
                    flags: Flags(if last { Flags::LAST_ROWS } else { 0 }),
                    timestamp: sof + u64::from(first) * config.line_cycles,
                    ..base(camera, PacketType::Rows, link_seq, camera_seq[c])
                };
                push(&mut out, repr, &pixels)?;
                link_seq = link_seq.wrapping_add(1);
                camera_seq[c] = camera_seq[c].wrapping_add(1);
            }
            first += rows;
        }
        for camera in 0..config.cameras {
            let c = camera as usize;
            let end = FrameEnd {
                status: FrameStatus::Complete,
                rows_sent: u32::from(config.height),
                rows_dropped: 0,
                clock_hz: CLOCK_HZ,
            };
            let repr = StreamRepr {
                timestamp: sof + frame_cycles,
                ..base(camera, PacketType::FrameEnd, link_seq, camera_seq[c])
            };
            push(&mut out, repr, &end.to_bytes())?;
            link_seq = link_seq.wrapping_add(1);
            camera_seq[c] = camera_seq[c].wrapping_add(1);
        }
    }
    Ok(out)
}
/// The seed inputs of the `stream_decoder` fuzz target (`fuzz/corpus/stream_decoder/`), by
/// file name: small synthetic streams at the firmware's default rows per packet and at 8 rows,
/// one of them with a camera's frame split over packets of odd length, each prefixed with the
/// target's chunk-size byte. A test checks that the files hold exactly these bytes; `cargo run
/// -p fpga-proto --example fuzz_seeds` writes them.
pub fn fuzz_seeds() -> Result<Vec<(&'static str, Vec<u8>)>, WireError> {
    let small = SynthConfig {
        cameras: 2,
        width: 64,
        height: 64,
        rows_per_packet: crate::wire::stream::DEFAULT_ROWS_PER_PACKET,
        frames: 2,
        line_cycles: 4800,
        seed: 3,
    };
    let seeds = [
        ("default_rows", 36u8, small),
        (
            "eight_rows",
            0,
            SynthConfig {
                rows_per_packet: 8,
                ..small
            },
        ),
        (
            "odd_rows",
            5,
            SynthConfig {
                rows_per_packet: 23,
                height: 50,
                ..small
            },
        ),
    ];
    let mut out = Vec::new();
    for (name, split, config) in seeds {
        let mut bytes = alloc::vec![split];
        bytes.extend(build(&config)?.bytes);
        out.push((name, bytes));
    }
    Ok(out)
}
