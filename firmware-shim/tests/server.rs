//! The command server over simulated sensors: every request kind, per-camera failures,
//! idempotent repeats, CRC errors, and a round trip with the host's client over a pty pair.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::num::NonZeroU32;
use std::time::Duration;

use ccs::reg;
use firmware_shim::bringup::{ArrayController, FaultPolicy};
use firmware_shim::parallel::first;
use firmware_shim::server::CommandServer;
use firmware_shim::service;
use firmware_shim::sim::SimArray;
use fpga_proto::link::control::ControlClient;
use fpga_proto::link::serial;
use fpga_proto::wire::control::{
    CameraValue, ModifyRegister, Opcode, ReadRegister, Request, RequestFrame, ResponseBody,
    ResponseFrame, Status, StreamConfig, Target, TriggerConfig, TriggerMode, WriteRegister,
    WriteRegisterEach,
};
use sensor_sim::{SensorConfig, SimTime, modes};

/// Six cameras brought up in the 230fps mode, camera 4 missing.
fn server() -> CommandServer<SimArray> {
    let mut array = SimArray::new(6, SensorConfig::default());
    array.slot_mut(4).unwrap().sensor = None;
    let mut c = ArrayController::new(array, first(6), 0x10, FaultPolicy::MaskOut);
    let table = modes::preset("230fps").unwrap();
    c.identify().unwrap();
    c.write_table(&table).unwrap();
    let present = c.active();
    let failed = first(6) & !present;
    CommandServer::new(c.destroy(), 0x10, present, failed)
}

fn ask(s: &mut CommandServer<SimArray>, id: u32, request: Request) -> ResponseFrame {
    let mut bytes = Vec::new();
    RequestFrame {
        id: NonZeroU32::new(id).unwrap(),
        request,
    }
    .emit(&mut bytes)
    .unwrap();
    ResponseFrame::parse(&s.handle(&bytes).unwrap()).unwrap()
}

fn cameras(r: &ResponseFrame) -> Vec<(u8, u8, u32)> {
    match &r.body {
        ResponseBody::Cameras(c) => c
            .results
            .iter()
            .map(|x| (x.camera, x.status, x.value))
            .collect(),
        other => panic!("{other:?}"),
    }
}

#[test]
fn ping_and_status_describe_the_array() {
    let mut s = server();
    let r = ask(&mut s, 1, Request::Ping);
    assert_eq!((r.id.get(), r.status), (1, Status::Ok));
    let ResponseBody::Ping(p) = r.body else {
        panic!()
    };
    assert_eq!(
        (p.camera_slots, p.present, p.stream_version),
        (6, 0b10_1111, 1)
    );
    let r = ask(&mut s, 2, Request::GetStatus);
    let ResponseBody::Status(st) = r.body else {
        panic!()
    };
    assert_eq!(
        (st.present, st.failed, st.streaming),
        (0b10_1111, 0b01_0000, 0)
    );
}

#[test]
fn reads_and_writes_report_each_camera() {
    let mut s = server();
    let r = ask(
        &mut s,
        1,
        Request::ReadRegister(ReadRegister {
            target: Target::All,
            addr: 0x0016,
            width: 2,
        }),
    );
    assert_eq!(r.status, Status::Ok);
    assert_eq!(
        cameras(&r),
        [
            (0, 0, 0x214),
            (1, 0, 0x214),
            (2, 0, 0x214),
            (3, 0, 0x214),
            (5, 0, 0x214)
        ]
    );
    // Asking the missing camera by name: its own status, and the request's status names it.
    let r = ask(
        &mut s,
        2,
        Request::ReadRegister(ReadRegister {
            target: Target::Set(0b11_0000),
            addr: 0x0342,
            width: 2,
        }),
    );
    assert_eq!((r.status, r.detail), (Status::NoSuchCamera, 4));
    assert_eq!(
        cameras(&r),
        [(4, Status::NoSuchCamera as u8, 0), (5, 0, 2304)]
    );
    let w = WriteRegister {
        target: Target::One(2),
        addr: reg::COARSE_INTEGRATION_TIME.addr,
        data: vec![0x00, 0x64],
    };
    assert_eq!(ask(&mut s, 3, Request::WriteRegister(w)).status, Status::Ok);
    assert_eq!(
        s.bus()
            .sensor(2)
            .unwrap()
            .registers()
            .get(reg::COARSE_INTEGRATION_TIME),
        100
    );
    assert_eq!(
        s.bus()
            .sensor(1)
            .unwrap()
            .registers()
            .get(reg::COARSE_INTEGRATION_TIME),
        250
    );
}

#[test]
fn per_camera_values_and_masked_modify() {
    let mut s = server();
    let values = vec![
        CameraValue {
            camera: 0,
            value: 300,
        },
        CameraValue {
            camera: 5,
            value: 301,
        },
    ];
    let r = ask(
        &mut s,
        1,
        Request::WriteRegisterEach(WriteRegisterEach {
            addr: 0x0202,
            width: 2,
            values,
        }),
    );
    assert_eq!(r.status, Status::Ok);
    assert_eq!(
        s.bus()
            .sensor(5)
            .unwrap()
            .registers()
            .get(reg::COARSE_INTEGRATION_TIME),
        301
    );
    // Set bits 0-1 of image_orientation to 0b10, keep the rest: twice, same result.
    for id in [2, 3] {
        let m = ModifyRegister {
            target: Target::All,
            addr: 0x0101,
            width: 1,
            mask: 0b11,
            value: 0b10,
        };
        assert_eq!(
            ask(&mut s, id, Request::ModifyRegister(m)).status,
            Status::Ok
        );
    }
    assert_eq!(
        s.bus()
            .sensor(3)
            .unwrap()
            .registers()
            .get(reg::IMAGE_ORIENTATION),
        0b10
    );
}

#[test]
fn streaming_is_idempotent_and_repeats_come_from_the_cache() {
    let mut s = server();
    let mut start = Vec::new();
    RequestFrame {
        id: NonZeroU32::new(9).unwrap(),
        request: Request::StreamStart(Target::All),
    }
    .emit(&mut start)
    .unwrap();
    let first_reply = s.handle(&start).unwrap();
    let transactions = s.bus().stats().transactions;
    // The same request again (a host retry): the same answer, no bus traffic.
    assert_eq!(s.handle(&start).unwrap(), first_reply);
    assert_eq!(s.bus().stats().transactions, transactions);
    assert_eq!(s.stats().repeats, 1);
    assert_eq!(s.streaming(), 0b10_1111);
    // A new start (new id) while streaming: nothing to send, still success.
    assert_eq!(
        ask(&mut s, 10, Request::StreamStart(Target::All)).status,
        Status::Ok
    );
    assert_eq!(s.bus().stats().transactions, transactions);
    // Naming the missing camera names it back.
    let r = ask(&mut s, 13, Request::StreamStart(Target::Set(0b11_0000)));
    assert_eq!((r.status, r.detail), (Status::NoSuchCamera, 4));
    assert!(s.bus().sensor(0).unwrap().is_streaming());
    // Packetizer settings cannot change while streaming.
    let cfg = StreamConfig {
        rows_per_packet: 16,
        pixel_format: 1,
        enabled: 0b11,
    };
    assert_eq!(
        ask(&mut s, 11, Request::ConfigureStream(cfg)).status,
        Status::Busy
    );
    assert_eq!(
        ask(&mut s, 12, Request::StreamStop(Target::Set(0b1111))).status,
        Status::Ok
    );
    assert_eq!(s.streaming(), 0b10_0000);
}

#[test]
fn the_external_trigger_arms_the_sensors_and_starts_them_on_one_edge() {
    let mut s = server();
    let t = TriggerConfig {
        mode: TriggerMode::External,
        delay_ns: 2_000,
    };
    assert_eq!(ask(&mut s, 1, Request::SetTrigger(t)).status, Status::Ok);
    assert_eq!(s.trigger(), t);
    assert_eq!(
        ask(&mut s, 2, Request::StreamStart(Target::All)).status,
        Status::Ok,
        "the present cameras (4 is missing)"
    );
    let edge = s.bus().last_trigger().expect("the edge went out");
    let idle = s.bus().now();
    assert!(
        edge >= idle + SimTime::from_us(2),
        "{edge} after the buses at {idle}"
    );
    for cam in [0, 1, 2, 3, 5] {
        let sensor = s.bus().sensor(cam).unwrap();
        assert_eq!(
            sensor.registers().get(ccs::vendor::EXTERNAL_TRIGGER),
            1,
            "camera {cam}"
        );
        assert!(!sensor.is_armed(), "camera {cam} took the edge");
    }
    let events = s.bus().run_until(edge + SimTime::from_ms(10));
    let starts: Vec<SimTime> = events
        .iter()
        .filter_map(|(_, e)| match e {
            sensor_sim::Event::FrameStart(f) if f.index == 0 => Some(f.start()),
            _ => None,
        })
        .collect();
    assert_eq!(starts.len(), 5);
    let spread = *starts.iter().max().unwrap() - *starts.iter().min().unwrap();
    assert!(spread < SimTime::from_ns(42), "one EXTCLK period: {spread}");
    // Back to free-run: the next start clears the trigger bit and starts at once.
    assert_eq!(
        ask(&mut s, 3, Request::StreamStop(Target::All)).status,
        Status::Ok
    );
    let t = TriggerConfig {
        mode: TriggerMode::FreeRun,
        delay_ns: 0,
    };
    assert_eq!(ask(&mut s, 4, Request::SetTrigger(t)).status, Status::Ok);
    let now = s.bus().now();
    s.bus().run_until(now + SimTime::from_ms(10));
    ask(&mut s, 5, Request::StreamStart(Target::All));
    let sensor = s.bus().sensor(0).unwrap();
    assert_eq!(sensor.registers().get(ccs::vendor::EXTERNAL_TRIGGER), 0);
    assert!(sensor.is_streaming() && !sensor.is_armed());
}

#[test]
fn bad_requests_get_status_codes() {
    let mut s = server();
    // One frame per software trigger is not implemented.
    let t = TriggerConfig {
        mode: TriggerMode::Software,
        delay_ns: 0,
    };
    assert_eq!(
        ask(&mut s, 1, Request::SetTrigger(t)).status,
        Status::NotImplemented
    );
    let cfg = StreamConfig {
        rows_per_packet: 16,
        pixel_format: 9,
        enabled: 0b11,
    };
    assert_eq!(
        ask(&mut s, 2, Request::ConfigureStream(cfg)).status,
        Status::InvalidValue
    );
    // A corrupted body: answered with CrcError under the request's id.
    let mut bytes = Vec::new();
    RequestFrame {
        id: NonZeroU32::new(77).unwrap(),
        request: Request::GetStatus,
    }
    .emit(&mut bytes)
    .unwrap();
    let n = bytes.len();
    bytes[n - 1] ^= 0xFF;
    let r = ResponseFrame::parse(&s.handle(&bytes).unwrap()).unwrap();
    assert_eq!(
        (r.id.get(), r.status, r.opcode),
        (77, Status::CrcError, Opcode::GetStatus)
    );
    // A corrupted header cannot be answered.
    bytes[9] ^= 1;
    assert!(s.handle(&bytes).is_none());
}

#[test]
fn the_hosts_client_drives_the_firmware_over_a_pty() {
    let (host, device) = serial::pty_pair().unwrap();
    let (mut dev_tx, mut dev_rx) = serial::split(device).unwrap();
    let firmware = std::thread::spawn(move || {
        let mut s = server();
        let mut served = 0;
        service::serve(
            &mut s,
            &mut dev_tx,
            &mut dev_rx,
            Duration::from_millis(50),
            |srv| {
                served = srv.stats().requests;
                served < 3
            },
        )
        .unwrap();
        // Hand the ports back too: closing them before the host read the last answer would
        // lose it.
        (served, s.streaming(), dev_tx, dev_rx)
    });
    let (tx, rx) = serial::split(host).unwrap();
    let mut client = ControlClient::new(tx, rx, Duration::from_secs(2), 2);
    let id = client
        .request(Request::ReadRegister(ReadRegister {
            target: Target::One(0),
            addr: 0x0016,
            width: 2,
        }))
        .unwrap();
    assert_eq!(cameras(&id), [(0, 0, 0x0214)]);
    let r = client
        .request(Request::StreamStart(Target::Set(0b1111)))
        .unwrap();
    assert_eq!(r.status, Status::Ok);
    let ResponseBody::Status(st) = client.request(Request::GetStatus).unwrap().body else {
        panic!()
    };
    assert_eq!(st.streaming, 0b1111);
    let (served, streaming, _, _) = firmware.join().unwrap();
    assert_eq!((served, streaming), (3, 0b1111));
}

#[test]
fn state_changes_through_plain_writes_are_tracked() {
    let mut s = server();
    // Streaming started by writing mode_select directly, then stopped by a software reset.
    let on = WriteRegister {
        target: Target::Set(0b11),
        addr: 0x0100,
        data: vec![1],
    };
    assert_eq!(
        ask(&mut s, 1, Request::WriteRegister(on)).status,
        Status::Ok
    );
    assert_eq!(s.streaming(), 0b11);
    let reset = WriteRegister {
        target: Target::One(0),
        addr: 0x0103,
        data: vec![1],
    };
    assert_eq!(
        ask(&mut s, 2, Request::WriteRegister(reset)).status,
        Status::Ok
    );
    assert_eq!(s.streaming(), 0b10);
    // A reset sensor answers again once it has settled.
    s.bus().wait(SimTime::from_us(
        firmware_shim::driver::RESET_SETTLE_US.into(),
    ));
    // Two values for one camera are refused; so is a 10-bit link.
    let dup = vec![
        CameraValue {
            camera: 1,
            value: 5,
        },
        CameraValue {
            camera: 1,
            value: 6,
        },
    ];
    let r = ask(
        &mut s,
        3,
        Request::WriteRegisterEach(WriteRegisterEach {
            addr: 0x0202,
            width: 2,
            values: dup,
        }),
    );
    assert_eq!(r.status, Status::InvalidValue);
    assert_eq!(
        ask(&mut s, 4, Request::StreamStop(Target::All)).status,
        Status::Ok
    );
    let cfg = StreamConfig {
        rows_per_packet: 16,
        pixel_format: 2,
        enabled: 0b11,
    };
    assert_eq!(
        ask(&mut s, 5, Request::ConfigureStream(cfg)).status,
        Status::NotImplemented
    );
    // Cameras disabled by ConfigureStream are answered as unavailable by a start.
    let cfg = StreamConfig {
        rows_per_packet: 16,
        pixel_format: 1,
        enabled: 0b01,
    };
    assert_eq!(
        ask(&mut s, 6, Request::ConfigureStream(cfg)).status,
        Status::Ok
    );
    let r = ask(&mut s, 7, Request::StreamStart(Target::Set(0b11)));
    assert_eq!((r.status, r.detail), (Status::NoSuchCamera, 1));
    assert_eq!(s.streaming(), 0b01);
}
