//! Property tests: packets and control frames round-trip; any split of a stream decodes the
//! same; corrupted streams never deliver a packet that was not sent, and never lose track of a
//! byte.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::num::NonZeroU32;

use bytes::Bytes;
use fpga_proto::control_codec::ControlDecoder;
use fpga_proto::decoder::{self, Decoded, Decoder};
use fpga_proto::synth::{self, SynthConfig};
use fpga_proto::wire::stream::{Flags, Packet, PacketType, PixelFormat, StreamRepr, encode_into};
use fpga_proto::{RequestFrame, StreamRepr as Repr};
use proptest::prelude::*;

fn rows_header() -> impl Strategy<Value = (StreamRepr, Vec<u8>)> {
    (
        (
            any::<u8>(),
            prop_oneof![Just(PixelFormat::Raw8), Just(PixelFormat::Raw10)],
            any::<u32>(),
            any::<u16>(),
        ),
        (1u16..8, 1u16..64, any::<u16>(), any::<u64>()),
        (any::<u32>(), any::<u32>(), any::<u32>(), any::<u64>()),
    )
        .prop_map(
            |((camera, fmt, frame_id, first_row), (rows, width, flags, ts), (ls, cs, dr, seed))| {
                let n = rows as usize * width as usize * fmt.bytes_per_pixel();
                let payload: Vec<u8> = (0..n)
                    .map(|i| (seed.wrapping_mul(i as u64 + 1) >> 7) as u8)
                    .collect();
                let repr = Repr {
                    packet_type: PacketType::Rows,
                    camera,
                    pixel_format: fmt,
                    frame_id,
                    first_row,
                    row_count: rows,
                    row_width: width,
                    flags: Flags(flags),
                    payload_len: n as u32,
                    timestamp: ts,
                    link_seq: ls,
                    camera_seq: cs,
                    dropped_rows: dr,
                };
                (repr, payload)
            },
        )
}

fn small_stream() -> impl Strategy<Value = SynthConfig> {
    (1u8..5, 1u16..40, 1u16..20, 1u16..6, 1u32..3, any::<u64>()).prop_map(
        |(cameras, width, height, rows_per_packet, frames, seed)| SynthConfig {
            cameras,
            width,
            height,
            rows_per_packet,
            frames,
            line_cycles: 100,
            seed,
        },
    )
}

fn decode_in_pieces(bytes: &[u8], cuts: &[usize]) -> (Vec<Decoded>, fpga_proto::DecoderStats) {
    let mut points: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
    points.sort_unstable();
    let mut d = Decoder::new();
    let mut out = Vec::new();
    let mut at = 0;
    for p in points.into_iter().chain([bytes.len()]) {
        d.feed(Bytes::copy_from_slice(&bytes[at..p]), &mut |x| out.push(x));
        at = p;
    }
    d.finish(&mut |x| out.push(x));
    (out, *d.stats())
}

proptest! {
    #[test]
    fn rows_packets_round_trip((repr, payload) in rows_header()) {
        let mut buf = Vec::new();
        encode_into(&repr, &payload, &mut buf).unwrap();
        prop_assert_eq!(buf.len() % 8, 0);
        let p = Packet::new_checked(&buf[..]).unwrap();
        prop_assert_eq!(StreamRepr::parse(&p).unwrap(), repr);
        prop_assert!(p.payload_crc_ok());
        prop_assert_eq!(p.payload(), &payload[..]);
    }

    #[test]
    fn requests_round_trip(request in fpga_proto::arbitrary::request(), id in 1u32..) {
        let frame = RequestFrame { id: NonZeroU32::new(id).unwrap(), request };
        let mut buf = Vec::new();
        frame.emit(&mut buf).unwrap();
        prop_assert_eq!(RequestFrame::parse(&buf).unwrap(), frame);
    }

    #[test]
    fn any_split_of_a_stream_decodes_the_same(config in small_stream(), cuts in proptest::collection::vec(any::<usize>(), 0..40)) {
        let s = synth::build(&config).unwrap();
        let (whole, whole_stats) = decoder::decode_all(Bytes::from(s.bytes.clone()));
        prop_assert_eq!(whole.len(), s.packets.len());
        let (pieces, stats) = decode_in_pieces(&s.bytes, &cuts);
        prop_assert_eq!(pieces, whole);
        prop_assert_eq!(fpga_proto::DecoderStats { joined: 0, ..stats }, whole_stats);
    }

    #[test]
    fn corruption_never_delivers_what_was_not_sent(
        config in small_stream(),
        edits in proptest::collection::vec((any::<usize>(), any::<u8>(), 0u8..4), 1..12),
        cuts in proptest::collection::vec(any::<usize>(), 0..10),
    ) {
        let s = synth::build(&config).unwrap();
        let mut bytes = s.bytes.clone();
        for (at, v, kind) in edits {
            let at = at % (bytes.len() + 1);
            match kind {
                0 if at < bytes.len() => bytes[at] ^= v | 1,                  // bit flips
                1 => bytes.splice(at..at, std::iter::repeat_n(v, 1 + v as usize % 64)).for_each(drop), // garbage
                2 => { let end = (at + 1 + v as usize).min(bytes.len()); bytes.drain(at..end); } // loss
                _ => { let end = (at + 1 + v as usize).min(bytes.len()); let dup = bytes[at..end].to_vec(); bytes.splice(at..at, dup); } // duplication
            }
        }
        let (packets, stats) = decode_in_pieces(&bytes, &cuts);
        prop_assert_eq!(stats.bytes_in, stats.bytes_delivered + stats.bytes_skipped);
        for p in &packets {
            let sent = s.packets.iter().find(|o| o.header == p.header);
            prop_assert!(sent.is_some(), "delivered a header that was never sent: {:?}", p.header);
            let o = sent.unwrap();
            prop_assert_eq!(&p.payload[..], &s.bytes[o.offset + 48..o.offset + 48 + o.header.payload_len as usize]);
        }
        let mut seqs: Vec<u32> = packets.iter().map(|p| p.header.link_seq).collect();
        let n = seqs.len();
        seqs.sort_unstable();
        seqs.dedup();
        prop_assert_eq!(seqs.len(), n, "no packet is delivered twice");
    }

    #[test]
    fn control_frames_survive_noise_and_any_split(
        requests in proptest::collection::vec(fpga_proto::arbitrary::request(), 1..6),
        noise in proptest::collection::vec(any::<u8>(), 0..64),
        cuts in proptest::collection::vec(any::<usize>(), 0..20),
    ) {
        let mut bytes = noise.clone();
        let mut frames = Vec::new();
        for (i, request) in requests.into_iter().enumerate() {
            let f = RequestFrame { id: NonZeroU32::new(i as u32 + 1).unwrap(), request };
            f.emit(&mut bytes).unwrap();
            bytes.extend_from_slice(&noise);
            frames.push(f);
        }
        let mut points: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
        points.sort_unstable();
        let mut d = ControlDecoder::new();
        let mut got = Vec::new();
        let mut at = 0;
        for p in points.into_iter().chain([bytes.len()]) {
            d.push(&bytes[at..p]);
            at = p;
            while let Some(f) = d.next_frame() {
                got.push(RequestFrame::parse(&f).unwrap());
            }
        }
        prop_assert_eq!(got, frames);
    }

    #[test]
    fn control_parser_rejects_garbage_without_panicking(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = RequestFrame::parse(&bytes);
        let _ = fpga_proto::ResponseFrame::parse(&bytes);
    }
}
