//! The control parser and the control stream decoder on arbitrary bytes. Nothing may panic; a
//! frame that parses must emit back to exactly the same bytes (the encoding is canonical).
#![no_main]

use fpga_proto::control_codec::ControlDecoder;
use fpga_proto::{RequestFrame, ResponseFrame};
use libfuzzer_sys::fuzz_target;

fn check(frame: &[u8]) {
    if let Ok(req) = RequestFrame::parse(frame) {
        let mut out = Vec::new();
        req.emit(&mut out).expect("a parsed request encodes");
        assert_eq!(out, frame, "request re-encodes identically");
    }
    if let Ok(resp) = ResponseFrame::parse(frame) {
        let mut out = Vec::new();
        resp.emit(&mut out).expect("a parsed response encodes");
        assert_eq!(out, frame, "response re-encodes identically");
    }
}

fuzz_target!(|data: &[u8]| {
    check(data);
    let mut decoder = ControlDecoder::new();
    for piece in data.chunks(13) {
        decoder.push(piece);
        while let Some(frame) = decoder.next_frame() {
            check(&frame);
        }
    }
    assert!(decoder.buffered() <= fpga_proto::wire::control::frame_len(fpga_proto::wire::control::MAX_BODY_LEN) + 13);
});
