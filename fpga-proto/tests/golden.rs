//! Golden-byte tests: every packet type and control message against bytes written by an
//! independent encoder (`fixtures/gen.py`, its own bitwise CRC-32C), both ways: parse the
//! bytes, and emit them.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::num::NonZeroU32;

use bytes::Bytes;
use fpga_proto::wire::control::{
    CameraResult, CameraResults, CameraValue, DeviceStatus, ModifyRegister, Opcode, PingInfo,
    ReadRegister, Request, ResponseBody, Status, StreamConfig, Target, TriggerConfig, TriggerMode,
    WriteRegister, WriteRegisterEach,
};
use fpga_proto::wire::stream::{
    Flags, FrameEnd, FrameStatus, Packet, PacketType, PixelFormat, StreamRepr, encode_into,
};
use fpga_proto::{RequestFrame, ResponseFrame, decoder};

#[path = "fixtures/bytes.rs"]
mod fixture;

fn rows_repr() -> StreamRepr {
    StreamRepr {
        packet_type: PacketType::Rows,
        camera: 5,
        pixel_format: PixelFormat::Raw8,
        frame_id: 0x0102_0304,
        first_row: 16,
        row_count: 2,
        row_width: 4,
        flags: Flags(Flags::LAST_ROWS),
        payload_len: 8,
        timestamp: 0x1122_3344_5566_7788,
        link_seq: 1000,
        camera_seq: 7,
        dropped_rows: 3,
    }
}

fn start_repr() -> StreamRepr {
    StreamRepr {
        packet_type: PacketType::FrameStart,
        camera: 53,
        pixel_format: PixelFormat::Raw8,
        frame_id: 9,
        first_row: 0,
        row_count: 1536,
        row_width: 4096,
        flags: Flags::default(),
        payload_len: 0,
        timestamp: 230_400_000,
        link_seq: 0,
        camera_seq: 0,
        dropped_rows: 0,
    }
}

fn end_repr() -> StreamRepr {
    StreamRepr {
        packet_type: PacketType::FrameEnd,
        payload_len: 16,
        timestamp: 230_400_000 + 13_271_040,
        link_seq: 97,
        camera_seq: 97,
        dropped_rows: 6,
        ..start_repr()
    }
}

fn frame_end() -> FrameEnd {
    FrameEnd {
        status: FrameStatus::RowsDropped,
        rows_sent: 1530,
        rows_dropped: 6,
        clock_hz: 230_400_000,
    }
}

#[test]
fn rows_packet_parses() {
    let p = Packet::new_checked(&fixture::ROWS[..]).unwrap();
    assert_eq!(StreamRepr::parse(&p).unwrap(), rows_repr());
    assert!(p.payload_crc_ok());
    assert_eq!(
        p.payload(),
        &[0x10, 0x11, 0x12, 0x13, 0x14, 0x15, 0x16, 0x17]
    );
    assert_eq!(p.total_len(), 64);
}

#[test]
fn rows_packet_emits() {
    let mut out = Vec::new();
    encode_into(
        &rows_repr(),
        &[0x10, 0x11, 0x12, 0x13, 0x14, 0x15, 0x16, 0x17],
        &mut out,
    )
    .unwrap();
    assert_eq!(out, fixture::ROWS);
}

#[test]
fn frame_start_round_trips() {
    let p = Packet::new_checked(&fixture::FRAME_START[..]).unwrap();
    assert_eq!(StreamRepr::parse(&p).unwrap(), start_repr());
    let mut out = Vec::new();
    encode_into(&start_repr(), &[], &mut out).unwrap();
    assert_eq!(out, fixture::FRAME_START);
}

#[test]
fn frame_end_round_trips() {
    let p = Packet::new_checked(&fixture::FRAME_END[..]).unwrap();
    assert_eq!(StreamRepr::parse(&p).unwrap(), end_repr());
    assert_eq!(FrameEnd::parse(p.payload()).unwrap(), frame_end());
    let mut out = Vec::new();
    encode_into(&end_repr(), &frame_end().to_bytes(), &mut out).unwrap();
    assert_eq!(out, fixture::FRAME_END);
}

#[test]
fn golden_stream_decodes_without_problems() {
    let stream = [
        &fixture::FRAME_START[..],
        &fixture::ROWS[..],
        &fixture::FRAME_END[..],
    ]
    .concat();
    let (packets, stats) = decoder::decode_all(Bytes::from(stream));
    let types: Vec<_> = packets.iter().map(|p| p.header.packet_type).collect();
    assert_eq!(
        types,
        [
            PacketType::FrameStart,
            PacketType::Rows,
            PacketType::FrameEnd
        ]
    );
    assert_eq!(
        (
            stats.bad_headers,
            stats.bad_payload_crc,
            stats.truncated,
            stats.duplicates
        ),
        (0, 0, 0, 0)
    );
}

#[test]
fn view_setters_reproduce_the_golden_header() {
    let mut buf = [0u8; 64];
    let mut p = Packet::new_unchecked(&mut buf[..]);
    rows_repr().emit(&mut p);
    p.payload_mut().copy_from_slice(&fixture::ROWS[48..56]);
    p.fill_trailer();
    assert_eq!(buf, fixture::ROWS);
}

#[test]
fn short_buffers_are_refused_by_check_len() {
    for cut in [0, 10, 47, 48, 59] {
        let err = Packet::new_checked(&fixture::ROWS[..cut]).unwrap_err();
        assert!(err.to_string().starts_with("truncated"), "cut {cut}: {err}");
    }
}

fn id(n: u32) -> NonZeroU32 {
    NonZeroU32::new(n).unwrap()
}

fn requests() -> Vec<(&'static [u8], RequestFrame)> {
    let all54 = (1u64 << 54) - 1;
    vec![
        (
            &fixture::REQ_PING[..],
            RequestFrame {
                id: id(1),
                request: Request::Ping,
            },
        ),
        (
            &fixture::REQ_READ[..],
            RequestFrame {
                id: id(2),
                request: Request::ReadRegister(ReadRegister {
                    target: Target::One(7),
                    addr: 0x0016,
                    width: 2,
                }),
            },
        ),
        (
            &fixture::REQ_WRITE[..],
            RequestFrame {
                id: id(3),
                request: Request::WriteRegister(WriteRegister {
                    target: Target::All,
                    addr: 0x0340,
                    data: vec![0x0c, 0x30],
                }),
            },
        ),
        (
            &fixture::REQ_WRITE_EACH[..],
            RequestFrame {
                id: id(4),
                request: Request::WriteRegisterEach(WriteRegisterEach {
                    addr: 0x0202,
                    width: 2,
                    values: vec![
                        CameraValue {
                            camera: 0,
                            value: 0x0100,
                        },
                        CameraValue {
                            camera: 1,
                            value: 0x0101,
                        },
                    ],
                }),
            },
        ),
        (
            &fixture::REQ_MODIFY[..],
            RequestFrame {
                id: id(5),
                request: Request::ModifyRegister(ModifyRegister {
                    target: Target::Set(0x3F),
                    addr: 0x0101,
                    width: 1,
                    mask: 0x03,
                    value: 0x01,
                }),
            },
        ),
        (
            &fixture::REQ_START[..],
            RequestFrame {
                id: id(6),
                request: Request::StreamStart(Target::All),
            },
        ),
        (
            &fixture::REQ_STOP[..],
            RequestFrame {
                id: id(7),
                request: Request::StreamStop(Target::Set(0x30_0000_0000_0003)),
            },
        ),
        (
            &fixture::REQ_CONFIGURE[..],
            RequestFrame {
                id: id(8),
                request: Request::ConfigureStream(StreamConfig {
                    rows_per_packet: 16,
                    pixel_format: 1,
                    enabled: all54,
                }),
            },
        ),
        (
            &fixture::REQ_TRIGGER[..],
            RequestFrame {
                id: id(9),
                request: Request::SetTrigger(TriggerConfig {
                    mode: TriggerMode::Software,
                    delay_ns: 2500,
                }),
            },
        ),
        (
            &fixture::REQ_SOFT_TRIGGER[..],
            RequestFrame {
                id: id(10),
                request: Request::SoftwareTrigger(Target::All),
            },
        ),
        (
            &fixture::REQ_STATUS[..],
            RequestFrame {
                id: id(11),
                request: Request::GetStatus,
            },
        ),
        (
            &fixture::REQ_RESET[..],
            RequestFrame {
                id: id(12),
                request: Request::ResetCounters,
            },
        ),
    ]
}

fn responses() -> Vec<(&'static [u8], ResponseFrame)> {
    vec![
        (
            &fixture::RESP_PING[..],
            ResponseFrame {
                id: id(1),
                opcode: Opcode::Ping,
                status: Status::Ok,
                detail: 0,
                body: ResponseBody::Ping(PingInfo {
                    stream_version: 1,
                    camera_slots: 54,
                    present: (1 << 54) - 1,
                    firmware: [0, 1, 0],
                    capabilities: 0,
                }),
            },
        ),
        (
            &fixture::RESP_READ_NACK[..],
            ResponseFrame {
                id: id(2),
                opcode: Opcode::ReadRegister,
                status: Status::Nack,
                detail: 8,
                body: ResponseBody::Cameras(CameraResults {
                    results: vec![
                        CameraResult {
                            camera: 7,
                            status: Status::Ok as u8,
                            value: 0x0214,
                        },
                        CameraResult {
                            camera: 8,
                            status: Status::Nack as u8,
                            value: 0,
                        },
                    ],
                }),
            },
        ),
        (
            &fixture::RESP_STATUS[..],
            ResponseFrame {
                id: id(11),
                opcode: Opcode::GetStatus,
                status: Status::Ok,
                detail: 0,
                body: ResponseBody::Status(DeviceStatus {
                    streaming: 3,
                    present: 0x3F,
                    failed: 0,
                    packets_sent: 1000,
                    bytes_sent: 64_000_000,
                    rows_dropped: 12,
                    fifo_overflows: 1,
                    i2c_errors: 0,
                    crc_errors: 2,
                    uptime_cycles: 230_400_000,
                }),
            },
        ),
        (
            &fixture::RESP_BUSY[..],
            ResponseFrame {
                id: id(8),
                opcode: Opcode::ConfigureStream,
                status: Status::Busy,
                detail: 0,
                body: ResponseBody::Empty,
            },
        ),
    ]
}

#[test]
fn every_request_parses_and_emits_its_golden_bytes() {
    for (bytes, frame) in requests() {
        assert_eq!(
            RequestFrame::parse(bytes).unwrap(),
            frame,
            "parse {:?}",
            frame.request.opcode()
        );
        let mut out = Vec::new();
        frame.emit(&mut out).unwrap();
        assert_eq!(out, bytes, "emit {:?}", frame.request.opcode());
    }
}

#[test]
fn every_response_parses_and_emits_its_golden_bytes() {
    for (bytes, frame) in responses() {
        assert_eq!(
            ResponseFrame::parse(bytes).unwrap(),
            frame,
            "parse {:?}",
            frame.opcode
        );
        let mut out = Vec::new();
        frame.emit(&mut out).unwrap();
        assert_eq!(out, bytes, "emit {:?}", frame.opcode);
    }
}

#[test]
fn a_request_is_not_a_response() {
    let err = ResponseFrame::parse(&fixture::REQ_PING).unwrap_err();
    assert!(
        err.to_string().contains("expected a Response frame"),
        "{err}"
    );
}

/// The decoder's fuzz seeds on disk are what `synth::fuzz_seeds` builds (regenerate with
/// `cargo run -p fpga-proto --example fuzz_seeds`), and each decodes whole: every packet
/// verified, nothing skipped.
#[test]
fn fuzz_seeds_are_the_corpus() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/stream_decoder");
    for (name, bytes) in fpga_proto::synth::fuzz_seeds().unwrap() {
        let on_disk = std::fs::read(dir.join(name)).unwrap_or_default();
        assert!(
            on_disk == bytes,
            "fuzz/corpus/stream_decoder/{name} is not the seed synth::fuzz_seeds builds: \
             cargo run -p fpga-proto --example fuzz_seeds"
        );
        let mut d = fpga_proto::Decoder::new();
        let mut n = 0;
        d.feed(bytes::Bytes::copy_from_slice(&bytes[1..]), &mut |_| n += 1);
        d.finish(&mut |_| n += 1);
        assert!(
            n > 0 && d.stats().problems() == 0 && d.stats().bytes_skipped == 0,
            "{name}"
        );
    }
}
