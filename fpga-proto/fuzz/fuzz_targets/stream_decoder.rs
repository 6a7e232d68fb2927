//! The stream decoder on arbitrary bytes, cut into arbitrary chunks. It must not panic, must
//! account for every byte, must stay within its memory bound, and must deliver only packets
//! that verify.
#![no_main]

use bytes::Bytes;
use fpga_proto::Decoder;
use fpga_proto::wire::stream::{Packet, StreamRepr, encode_into, packet_len};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The first byte picks a chunk size, so the same stream is also fed split in odd places.
    let Some((&split, rest)) = data.split_first() else { return };
    let chunk = 1 + split as usize * 7;
    let mut decoder = Decoder::new();
    let mut delivered = Vec::new();
    let mut biggest = 0usize;
    for piece in rest.chunks(chunk) {
        decoder.feed(Bytes::copy_from_slice(piece), &mut |p| delivered.push(p));
        biggest = biggest.max(decoder.buffered());
    }
    decoder.finish(&mut |p| delivered.push(p));
    let stats = *decoder.stats();
    assert_eq!(stats.bytes_in, rest.len() as u64);
    assert_eq!(stats.bytes_in, stats.bytes_delivered + stats.bytes_skipped);
    assert_eq!(decoder.buffered(), 0);
    // At most one maximum packet plus a header plus one chunk is ever held.
    assert!(biggest <= packet_len(fpga_proto::wire::stream::MAX_PAYLOAD_LEN) + 48 + chunk);
    for p in delivered {
        // Re-encoding what was delivered gives a packet that verifies, with the same payload.
        let mut again = Vec::new();
        encode_into(&p.header, &p.payload, &mut again).expect("a delivered header is valid");
        let view = Packet::new_checked(&again[..]).expect("length");
        assert_eq!(StreamRepr::parse(&view).expect("header"), p.header);
        assert!(view.payload_crc_ok());
    }
});
