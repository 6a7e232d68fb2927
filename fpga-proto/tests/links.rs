//! Links end to end: control round trips over a pseudo-terminal pair (with line noise, a lost
//! request and a duplicated answer), the stream over a Unix socket, the PCIe and USB models and
//! the fault injector feeding the decoder.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use fpga_proto::Decoder;
use fpga_proto::control_codec::ControlDecoder;
use fpga_proto::link::clock::{Clock, ManualClock, SystemClock};
use fpga_proto::link::control::ControlClient;
use fpga_proto::link::fault::{FaultConfig, FaultStats, FaultyRx};
use fpga_proto::link::ring::{Overflow, RingConfig};
use fpga_proto::link::{LinkError, LinkRx, LinkTx, pcie, serial, unix, usb_model};
use fpga_proto::synth::{self, SynthConfig, SynthStream};
use fpga_proto::wire::control::{
    CameraResult, CameraResults, Opcode, PingInfo, ReadRegister, Request, ResponseBody, Status,
    Target, WriteRegister,
};
use fpga_proto::{RequestFrame, ResponseFrame};

const T: Duration = Duration::from_secs(5);

/// A stand-in responder that answers every request like a firmware with six cameras would:
/// enough to exercise the transport (the real command server is the firmware's).
fn answer(req: &RequestFrame) -> ResponseFrame {
    let cameras = |t: &Target| -> Vec<u8> {
        match *t {
            Target::One(c) => vec![c],
            Target::Set(m) => (0..6).filter(|c| m >> c & 1 == 1).collect(),
            Target::All => (0..6).collect(),
        }
    };
    let results = |t: &Target, value: u32| {
        ResponseBody::Cameras(CameraResults {
            results: cameras(t)
                .into_iter()
                .map(|camera| CameraResult {
                    camera,
                    status: 0,
                    value,
                })
                .collect(),
        })
    };
    let body = match &req.request {
        Request::Ping => ResponseBody::Ping(PingInfo {
            stream_version: 1,
            camera_slots: 54,
            present: 0x3F,
            firmware: [0, 1, 0],
            capabilities: 0,
        }),
        Request::ReadRegister(r) => results(&r.target, 0x0214),
        Request::WriteRegister(w) => results(&w.target, 0),
        Request::StreamStart(t) | Request::StreamStop(t) => results(t, 0),
        _ => ResponseBody::Empty,
    };
    ResponseFrame {
        id: req.id,
        opcode: req.request.opcode(),
        status: Status::Ok,
        detail: 0,
        body,
    }
}

/// Serve control requests on a link until it closes. Before each answer it writes line noise;
/// it ignores the first request with id `drop_id` (a lost frame) and answers id `dup_id` twice.
/// Returns the requests it answered.
fn serve(mut tx: impl LinkTx, mut rx: impl LinkRx, drop_id: u32, dup_id: u32) -> u64 {
    let mut decoder = ControlDecoder::new();
    let mut dropped = false;
    let mut served = 0;
    loop {
        match rx.recv(Duration::from_millis(200)) {
            Ok(bytes) => decoder.push(&bytes),
            Err(LinkError::Timeout { .. }) => continue,
            Err(_) => return served,
        }
        while let Some(frame) = decoder.next_frame() {
            let req = RequestFrame::parse(&frame).expect("valid request");
            if req.id.get() == drop_id && !dropped {
                dropped = true;
                continue;
            }
            let mut out = b"\x00noise MC\xff".to_vec();
            answer(&req).emit(&mut out).unwrap();
            if req.id.get() == dup_id {
                answer(&req).emit(&mut out).unwrap();
            }
            // Counted once written: a client that has read its answer may close the link
            // before the send's drain returns (an error then, with the bytes delivered).
            let sent = tx.send(&out, T);
            served += 1;
            if sent.is_err() {
                return served;
            }
        }
    }
}

#[test]
fn control_round_trips_over_a_pty_pair() {
    let (host, device) = serial::pty_pair().unwrap();
    let (dev_tx, dev_rx) = serial::split(device).unwrap();
    let server = thread::spawn(move || serve(dev_tx, dev_rx, 3, 4));
    let (tx, rx) = serial::split(host).unwrap();
    let mut client = ControlClient::new(tx, rx, Duration::from_millis(300), 3);

    let ping = client.request(Request::Ping).unwrap();
    assert_eq!(
        (ping.id.get(), ping.opcode, ping.status),
        (1, Opcode::Ping, Status::Ok)
    );
    assert!(matches!(
        ping.body,
        ResponseBody::Ping(PingInfo {
            camera_slots: 54,
            present: 0x3F,
            ..
        })
    ));

    let read = client
        .request(Request::ReadRegister(ReadRegister {
            target: Target::Set(0b101),
            addr: 0x0016,
            width: 2,
        }))
        .unwrap();
    let ResponseBody::Cameras(c) = read.body else {
        panic!("cameras expected")
    };
    assert_eq!(
        c.results
            .iter()
            .map(|r| (r.camera, r.value))
            .collect::<Vec<_>>(),
        [(0, 0x0214), (2, 0x0214)]
    );

    // Request 3 is lost once: the client resends it with the same id and gets its answer.
    let write = client
        .request(Request::WriteRegister(WriteRegister {
            target: Target::All,
            addr: 0x0100,
            data: vec![1],
        }))
        .unwrap();
    assert_eq!(write.id.get(), 3);
    assert_eq!(client.stats().retries, 1);

    // Request 4 is answered twice: the second copy is recognised as stale at request 5.
    assert_eq!(
        client
            .request(Request::StreamStart(Target::All))
            .unwrap()
            .id
            .get(),
        4
    );
    assert_eq!(client.request(Request::GetStatus).unwrap().id.get(), 5);
    let stats = client.stats();
    assert_eq!(stats.stale_responses, 1);
    assert_eq!(stats.requests, 5);
    assert!(
        stats.framing.bytes_skipped > 0,
        "the line noise was skipped"
    );

    drop(client);
    assert_eq!(server.join().unwrap(), 5);
}

#[test]
fn unanswered_request_names_what_was_asked() {
    let (host, _device) = serial::pty_pair().unwrap();
    let (tx, rx) = serial::split(host).unwrap();
    let mut client = ControlClient::new(tx, rx, Duration::from_millis(20), 2);
    let err = client.request(Request::GetStatus).unwrap_err().to_string();
    assert!(
        err.contains("GetStatus") && err.contains("2 attempts"),
        "{err}"
    );
}

#[test]
fn serial_open_of_a_missing_device_is_a_clear_error() {
    let err = serial::open("/dev/does-not-exist-mcam", 115_200)
        .unwrap_err()
        .to_string();
    assert!(err.contains("serial port open"), "{err}");
}

fn small_stream() -> SynthStream {
    synth::build(&SynthConfig {
        cameras: 6,
        width: 512,
        height: 64,
        rows_per_packet: 8,
        frames: 3,
        ..SynthConfig::default()
    })
    .unwrap()
}

fn decode_link(rx: &mut impl LinkRx, timeout: Duration) -> (usize, fpga_proto::DecoderStats) {
    let mut d = Decoder::new();
    let mut n = 0;
    loop {
        match rx.recv(timeout) {
            Ok(b) => d.feed(b, &mut |_| n += 1),
            Err(LinkError::Closed | LinkError::Timeout { .. }) => break,
            Err(e) => panic!("{e}"),
        }
    }
    d.finish(&mut |_| n += 1);
    (n, *d.stats())
}

#[test]
fn stream_over_a_unix_socket() {
    let dir = std::env::temp_dir().join(format!("mcam-link-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("stream.sock");
    let _ = std::fs::remove_file(&path);
    let listener = std::os::unix::net::UnixListener::bind(&path).unwrap();
    let s = small_stream();
    let bytes = s.bytes.clone();
    let device = thread::spawn(move || {
        let (mut tx, _rx) = unix::accept(&listener).unwrap();
        for piece in bytes.chunks(10_000) {
            tx.send(piece, T).unwrap();
        }
    });
    let (_tx, mut rx) = unix::connect(&path).unwrap();
    let (n, stats) = decode_link(&mut rx, T);
    device.join().unwrap();
    assert_eq!(n, s.packets.len());
    assert_eq!(stats.problems(), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unix_connect_without_a_listener_is_no_device() {
    let err = unix::connect(std::path::Path::new("/tmp/no-such-mcam.sock")).unwrap_err();
    assert!(matches!(err, LinkError::NoDevice(_)), "{err}");
}

#[test]
fn pcie_model_carries_a_stream_and_counts_ring_overflow() {
    let s = small_stream();
    // A host that keeps up: every packet arrives.
    let (mut tx, mut rx) = pcie::channel(
        pcie::PcieConfig::default(),
        Arc::new(SystemClock::new(Instant::now())),
    )
    .unwrap();
    let bytes = s.bytes.clone();
    let sender = thread::spawn(move || {
        for piece in bytes.chunks(64 * 1024) {
            tx.send(piece, T).unwrap();
        }
    });
    let (n, stats) = decode_link(&mut rx, T);
    sender.join().unwrap();
    assert_eq!((n, stats.problems()), (s.packets.len(), 0));

    // A host that reads nothing until the end, with a ring in overwrite mode: the loss is
    // counted by the ring, and the decoder never takes the torn edge for good data.
    let ring = RingConfig {
        buffers: 4,
        buffer_size: 16 * 1024,
        overflow: Overflow::Overwrite,
    };
    let (mut tx, mut rx) = pcie::channel(
        pcie::PcieConfig {
            ring,
            ..pcie::PcieConfig::default()
        },
        Arc::new(ManualClock::new()),
    )
    .unwrap();
    for piece in s.bytes.chunks(16 * 1024) {
        tx.send(piece, T).unwrap();
    }
    let ring_stats = tx.stats().ring;
    drop(tx);
    let (n, stats) = decode_link(&mut rx, Duration::from_millis(10));
    let total = s.bytes.len().div_ceil(16 * 1024) as u64;
    assert_eq!(ring_stats.buffers_overwritten, total - 4);
    // What is left starts mid-packet: the decoder resyncs on the first whole header it finds.
    assert!(n < s.packets.len());
    assert_eq!((stats.bad_headers, stats.resyncs), (1, 1));
}

#[test]
fn usb_model_carries_a_stream() {
    let s = small_stream();
    let (mut tx, mut rx) = usb_model::channel(usb_model::UsbModelConfig::default()).unwrap();
    let bytes = s.bytes.clone();
    let sender = thread::spawn(move || {
        for piece in bytes.chunks(3000) {
            tx.send(piece, T).unwrap();
        }
        tx.stats()
    });
    let (n, stats) = decode_link(&mut rx, Duration::from_millis(500));
    let usb = sender.join().unwrap();
    assert_eq!((n, stats.problems()), (s.packets.len(), 0));
    assert_eq!(
        usb.packets,
        s.bytes
            .chunks(3000)
            .map(|c| c.len().div_ceil(1024) as u64)
            .sum::<u64>()
    );
}

/// Send `s` through a PCIe model of 2 KiB DMA buffers and a fault injector; decode it all.
fn through_faults(
    s: &SynthStream,
    faults: FaultConfig,
) -> (
    Vec<fpga_proto::Decoded>,
    fpga_proto::DecoderStats,
    FaultStats,
) {
    let ring = RingConfig {
        buffers: 1024,
        buffer_size: 2048,
        overflow: Overflow::Backpressure,
    };
    let config = pcie::PcieConfig {
        ring,
        ..pcie::PcieConfig::default()
    };
    let (mut tx, rx) = pcie::channel(config, Arc::new(ManualClock::new())).unwrap();
    tx.send(&s.bytes, T).unwrap();
    drop(tx);
    let mut rx = FaultyRx::new(rx, faults, Arc::new(ManualClock::new())).unwrap();
    let mut d = Decoder::new();
    let mut got = Vec::new();
    while let Ok(b) = rx.recv(Duration::from_millis(10)) {
        d.feed(b, &mut |p| got.push(p));
    }
    d.finish(&mut |p| got.push(p));
    (got, *d.stats(), rx.stats())
}

#[test]
fn faulty_link_never_delivers_corrupted_packets() {
    let s = small_stream();
    let faults = FaultConfig {
        bit_error_rate: 2e-6,
        drop: 0.03,
        duplicate: 0.03,
        reorder: 0.03,
        truncate: 0.03,
        ..FaultConfig::seeded(11)
    };
    let (got, stats, f) = through_faults(&s, faults);
    assert!(
        f.bits_flipped > 0
            && f.dropped > 0
            && f.duplicated > 0
            && f.reordered > 0
            && f.truncated > 0,
        "{f:?}"
    );
    assert!(stats.bad_payload_crc + stats.bad_headers + stats.truncated > 0);
    assert!(stats.seq_missing > 0, "{stats:?}");
    let mut seqs: Vec<u32> = got.iter().map(|p| p.header.link_seq).collect();
    seqs.sort_unstable();
    seqs.dedup();
    assert_eq!(seqs.len(), got.len(), "no packet delivered twice");
    for p in &got {
        let sent = s
            .packets
            .iter()
            .find(|o| o.header == p.header)
            .expect("only sent headers");
        let start = sent.offset + 48;
        assert_eq!(
            &p.payload[..],
            &s.bytes[start..start + sent.header.payload_len as usize]
        );
    }
    // Same seed, same faults, same counts.
    let (_, again, f_again) = through_faults(&s, faults);
    assert_eq!((again, f_again), (stats, f));
}

#[test]
fn stalls_time_out_on_a_manual_clock_and_lose_nothing() {
    let (mut tx, rx) =
        pcie::channel(pcie::PcieConfig::default(), Arc::new(ManualClock::new())).unwrap();
    tx.send(&small_stream().bytes, T).unwrap();
    drop(tx);
    let clock = ManualClock::new();
    let faults = FaultConfig {
        stall: 1.0,
        stall_for: Duration::from_millis(30),
        ..FaultConfig::seeded(2)
    };
    let mut rx = FaultyRx::new(rx, faults, Arc::new(clock.clone())).unwrap();
    let err = rx.recv(Duration::from_millis(20)).unwrap_err();
    assert!(err.is_timeout());
    assert_eq!(clock.now(), Duration::from_millis(20));
    let b = rx.recv(Duration::from_millis(20)).unwrap();
    assert_eq!(
        clock.now(),
        Duration::from_millis(30),
        "the rest of the stall, then data"
    );
    assert!(!b.is_empty());
}
