//! The decoder against each corruption class, with the exact counts the recovery rules predict.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use bytes::Bytes;
use fpga_proto::decoder::{self, Decoded, DecoderStats};
use fpga_proto::synth::{self, SynthConfig, SynthStream};
use fpga_proto::wire::stream::{PacketType, field};

/// 2 snapshots of 3 cameras, 16 rows in packets of 4: 36 packets.
fn stream() -> SynthStream {
    synth::build(&SynthConfig {
        cameras: 3,
        width: 64,
        height: 16,
        rows_per_packet: 4,
        frames: 2,
        ..SynthConfig::default()
    })
    .unwrap()
}

fn decode(bytes: Vec<u8>) -> (Vec<Decoded>, DecoderStats) {
    let total = bytes.len() as u64;
    let (packets, stats) = decoder::decode_all(Bytes::from(bytes));
    assert_eq!(stats.bytes_in, total);
    assert_eq!(
        stats.bytes_in,
        stats.bytes_delivered + stats.bytes_skipped,
        "every byte is accounted for"
    );
    assert_eq!(stats.packets, packets.len() as u64);
    (packets, stats)
}

/// The stats of a clean decode of `n` packets, to compare against with struct update syntax.
fn clean(s: &SynthStream, delivered: &[usize]) -> DecoderStats {
    DecoderStats {
        bytes_in: 0,
        bytes_delivered: delivered.iter().map(|&i| s.packets[i].len as u64).sum(),
        packets: delivered.len() as u64,
        ..DecoderStats::default()
    }
}

fn without_bytes_in(mut s: DecoderStats) -> DecoderStats {
    s.bytes_in = 0;
    s
}

fn all_but(s: &SynthStream, skip: &[usize]) -> Vec<usize> {
    (0..s.packets.len()).filter(|i| !skip.contains(i)).collect()
}

#[test]
fn clean_stream_has_no_problems() {
    let s = stream();
    assert_eq!(s.packets.len(), 36);
    let (packets, stats) = decode(s.bytes.clone());
    assert_eq!(without_bytes_in(stats), clean(&s, &all_but(&s, &[])));
    for (got, want) in packets.iter().zip(&s.packets) {
        assert_eq!(got.header, want.header);
        assert_eq!(
            &got.payload[..],
            &s.bytes[want.offset + 48..want.offset + 48 + want.header.payload_len as usize]
        );
    }
}

#[test]
fn garbage_before_the_first_packet() {
    let s = stream();
    let garbage: Vec<u8> = (0..100u32).map(|i| (i * 37 % 251) as u8).collect();
    let (_, stats) = decode([garbage, s.bytes.clone()].concat());
    let want = DecoderStats {
        bad_headers: 1,
        resyncs: 1,
        bytes_skipped: 100,
        ..clean(&s, &all_but(&s, &[]))
    };
    assert_eq!(without_bytes_in(stats), want);
}

#[test]
fn garbage_between_packets() {
    let s = stream();
    let cut = s.packets[10].offset;
    let garbage = vec![0xA5u8; 333];
    let (_, stats) = decode([&s.bytes[..cut], &garbage, &s.bytes[cut..]].concat());
    let want = DecoderStats {
        bad_headers: 1,
        resyncs: 1,
        bytes_skipped: 333,
        ..clean(&s, &all_but(&s, &[]))
    };
    assert_eq!(without_bytes_in(stats), want);
}

#[test]
fn garbage_containing_a_false_magic() {
    let s = stream();
    let cut = s.packets[4].offset;
    let mut garbage = vec![0u8; 200];
    garbage[50..54].copy_from_slice(b"MCAM"); // a candidate whose header CRC cannot match
    let (_, stats) = decode([&s.bytes[..cut], &garbage, &s.bytes[cut..]].concat());
    let want = DecoderStats {
        bad_headers: 1,
        resyncs: 1,
        bytes_skipped: 200,
        ..clean(&s, &all_but(&s, &[]))
    };
    assert_eq!(without_bytes_in(stats), want);
}

#[test]
fn flipped_header_bit_costs_one_packet() {
    let s = stream();
    let mut bytes = s.bytes.clone();
    let p = s.packets[5];
    bytes[p.offset + field::FRAME_ID.start] ^= 0x10;
    let (packets, stats) = decode(bytes);
    let want = DecoderStats {
        bad_headers: 1,
        resyncs: 1,
        bytes_skipped: p.len as u64,
        seq_missing: 1,
        camera_seq_gaps: 1,
        ..clean(&s, &all_but(&s, &[5]))
    };
    assert_eq!(without_bytes_in(stats), want);
    assert!(
        packets
            .iter()
            .all(|d| d.header.link_seq != p.header.link_seq)
    );
}

#[test]
fn flipped_payload_bit_costs_one_packet_and_keeps_sync() {
    let s = stream();
    let mut bytes = s.bytes.clone();
    let p = s.packets[7];
    assert_eq!(p.header.packet_type, PacketType::Rows);
    bytes[p.offset + 48 + 100] ^= 0x01;
    let (_, stats) = decode(bytes);
    let want = DecoderStats {
        bad_payload_crc: 1,
        bytes_skipped: p.len as u64,
        seq_missing: 1,
        camera_seq_gaps: 1,
        ..clean(&s, &all_but(&s, &[7]))
    };
    assert_eq!(without_bytes_in(stats), want);
}

#[test]
fn flipped_trailer_bit_is_a_payload_error() {
    let s = stream();
    let mut bytes = s.bytes.clone();
    let p = s.packets[8];
    bytes[p.offset + 48 + p.header.payload_len as usize] ^= 0x80;
    let (_, stats) = decode(bytes);
    assert_eq!(
        (stats.bad_payload_crc, stats.bad_headers, stats.packets),
        (1, 0, 35)
    );
}

#[test]
fn truncated_packet_resyncs_on_the_next_header() {
    let s = stream();
    let p = s.packets[9];
    let kept = p.len / 2;
    let bytes = [&s.bytes[..p.offset + kept], &s.bytes[p.offset + p.len..]].concat();
    let (_, stats) = decode(bytes);
    let want = DecoderStats {
        truncated: 1,
        bytes_skipped: kept as u64,
        seq_missing: 1,
        camera_seq_gaps: 1,
        ..clean(&s, &all_but(&s, &[9]))
    };
    assert_eq!(without_bytes_in(stats), want);
}

#[test]
fn truncated_header_resyncs_on_the_next_header() {
    let s = stream();
    let p = s.packets[12];
    let bytes = [&s.bytes[..p.offset + 20], &s.bytes[p.offset + p.len..]].concat();
    let (_, stats) = decode(bytes);
    let want = DecoderStats {
        bad_headers: 1,
        resyncs: 1,
        bytes_skipped: 20,
        seq_missing: 1,
        camera_seq_gaps: 1,
        ..clean(&s, &all_but(&s, &[12]))
    };
    assert_eq!(without_bytes_in(stats), want);
}

#[test]
fn stream_ending_inside_a_packet() {
    let s = stream();
    let last = *s.packets.last().unwrap();
    let bytes = s.bytes[..last.offset + 30].to_vec();
    let (_, stats) = decode(bytes);
    let want = DecoderStats {
        truncated: 1,
        bytes_skipped: 30,
        ..clean(&s, &all_but(&s, &[35]))
    };
    assert_eq!(without_bytes_in(stats), want);
}

#[test]
fn duplicated_packet_is_dropped() {
    let s = stream();
    let p = s.packets[10];
    let dup = &s.bytes[p.offset..p.offset + p.len];
    let end = p.offset + p.len;
    let (packets, stats) = decode([&s.bytes[..end], dup, &s.bytes[end..]].concat());
    let want = DecoderStats {
        duplicates: 1,
        bytes_skipped: p.len as u64,
        ..clean(&s, &all_but(&s, &[]))
    };
    assert_eq!(without_bytes_in(stats), want);
    assert_eq!(
        packets
            .iter()
            .filter(|d| d.header.link_seq == p.header.link_seq)
            .count(),
        1
    );
}

#[test]
fn reordered_packets_are_delivered_and_counted() {
    let s = stream();
    let (a, b) = (s.packets[11], s.packets[12]);
    let bytes = [
        &s.bytes[..a.offset],
        &s.bytes[b.offset..b.offset + b.len],
        &s.bytes[a.offset..a.offset + a.len],
        &s.bytes[b.offset + b.len..],
    ]
    .concat();
    let (packets, stats) = decode(bytes);
    let want = DecoderStats {
        reordered: 1,
        ..clean(&s, &all_but(&s, &[]))
    };
    assert_eq!(without_bytes_in(stats), want);
    assert_eq!(packets[11].header.link_seq, b.header.link_seq);
    assert_eq!(packets[12].header.link_seq, a.header.link_seq);
}

#[test]
fn lost_packet_is_a_sequence_gap() {
    let s = stream();
    let p = s.packets[13];
    let bytes = [&s.bytes[..p.offset], &s.bytes[p.offset + p.len..]].concat();
    let (_, stats) = decode(bytes);
    let want = DecoderStats {
        seq_missing: 1,
        camera_seq_gaps: 1,
        ..clean(&s, &all_but(&s, &[13]))
    };
    assert_eq!(without_bytes_in(stats), want);
}

#[test]
fn header_with_valid_crc_but_impossible_length_is_a_bad_header() {
    let s = stream();
    let mut bytes = s.bytes.clone();
    let p = s.packets[3];
    let h = &mut bytes[p.offset..p.offset + 48];
    h[field::PAYLOAD_LEN].copy_from_slice(&(5u32 << 20).to_le_bytes());
    let crc = fpga_proto::crc::crc32c(&h[..44]);
    h[field::HEADER_CRC].copy_from_slice(&crc.to_le_bytes());
    let (_, stats) = decode(bytes);
    assert_eq!(
        (stats.bad_headers, stats.resyncs, stats.packets),
        (1, 1, 35)
    );
}

#[test]
fn sender_restart_is_counted() {
    let shape = SynthConfig {
        cameras: 3,
        width: 64,
        height: 16,
        rows_per_packet: 4,
        ..SynthConfig::default()
    };
    // 80 snapshots take the link sequence number past the tracker's window...
    let long = synth::build(&SynthConfig {
        frames: 80,
        ..shape
    })
    .unwrap();
    // ...then the FPGA restarts and numbers from zero again.
    let restarted = synth::build(&SynthConfig {
        frames: 1,
        seed: 9,
        ..shape
    })
    .unwrap();
    let (packets, stats) = decode([long.bytes, restarted.bytes].concat());
    assert_eq!(stats.seq_restarts, 1);
    assert_eq!(
        (stats.duplicates, stats.reordered, stats.seq_missing),
        (0, 0, 0)
    );
    assert_eq!(packets.len(), 80 * 18 + 18);
}

#[test]
fn endless_garbage_holds_no_memory() {
    let mut d = fpga_proto::Decoder::new();
    let mut delivered = 0;
    let chunk: Vec<u8> = (0..1024u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
        .collect();
    for _ in 0..10_000 {
        d.feed(Bytes::copy_from_slice(&chunk), &mut |_| delivered += 1);
        assert!(d.buffered() < 48, "held {} bytes", d.buffered());
    }
    assert_eq!(delivered, 0);
    assert_eq!(d.stats().bytes_skipped + d.buffered() as u64, 10_240_000);
}

#[test]
fn one_byte_chunks_decode_like_one_buffer() {
    let s = stream();
    let (whole, whole_stats) = decode(s.bytes.clone());
    let mut d = fpga_proto::Decoder::new();
    let mut got = Vec::new();
    for b in &s.bytes {
        d.feed(Bytes::copy_from_slice(&[*b]), &mut |p| got.push(p));
    }
    d.finish(&mut |p| got.push(p));
    assert_eq!(got, whole);
    assert_eq!(
        DecoderStats {
            joined: 0,
            ..*d.stats()
        },
        whole_stats
    );
    assert_eq!(d.stats().joined, 36, "every packet straddled chunks");
}
