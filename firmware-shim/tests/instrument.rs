//! The whole simulated instrument in-process: commands act at the instrument's present time.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::num::NonZeroU32;

use bytes::Bytes;
use firmware_shim::bringup::FaultPolicy;
use firmware_shim::buffering::Buffering;
use firmware_shim::instrument::{Instrument, InstrumentConfig, Pixels};
use fpga_proto::decoder::decode_all;
use fpga_proto::wire::control::{Request, RequestFrame, ResponseFrame, Status, Target};
use fpga_proto::wire::stream::{FrameEnd, FrameStatus, PacketType};
use sensor_sim::SimTime;
use sensor_sim::scene::Scene;

fn instrument() -> Instrument {
    Instrument::new(InstrumentConfig {
        rows: 1,
        cols: 2,
        scene: Scene::load("calibration-target").unwrap(),
        mode: "230fps".into(),
        pixels: Pixels::Pattern,
        seed: 1,
        buffering: Buffering {
            fifo_rows: 64,
            ..Buffering::default()
        },
        on_fault: FaultPolicy::Abort,
        missing: None,
        buses: Default::default(),
    })
    .unwrap()
}

fn ask(inst: &mut Instrument, id: u32, request: Request) -> Status {
    let mut bytes = Vec::new();
    RequestFrame {
        id: NonZeroU32::new(id).unwrap(),
        request,
    }
    .emit(&mut bytes)
    .unwrap();
    let r = inst.server().handle(&bytes).unwrap();
    ResponseFrame::parse(&r).unwrap().status
}

/// Regression: the buses' clock stayed at the end of the last transaction while the sensors
/// ran on, so a stream start that came after idle time was executed in the sensors' past and
/// the packetizer (already at the present) dropped the first frames as FIFO overflows.
#[test]
fn a_start_after_idle_time_streams_whole_frames() {
    let mut inst = instrument();
    for _ in 0..100 {
        assert!(inst.step(SimTime::from_us(500)).is_empty());
    }
    assert_eq!(
        ask(&mut inst, 1, Request::StreamStart(Target::All)),
        Status::Ok
    );
    let mut bytes = Vec::new();
    for _ in 0..40 {
        bytes.extend(inst.step(SimTime::from_us(500)));
    }
    let (packets, stats) = decode_all(Bytes::from(bytes));
    assert_eq!(stats.problems(), 0);
    let ends: Vec<FrameEnd> = packets
        .iter()
        .filter(|p| p.header.packet_type == PacketType::FrameEnd)
        .map(|p| FrameEnd::parse(&p.payload).unwrap())
        .collect();
    assert!(ends.len() >= 4, "{}", ends.len());
    assert!(
        ends.iter().all(|e| e.status == FrameStatus::Complete
            && e.rows_sent == 384
            && e.rows_dropped == 0),
        "{ends:?}"
    );
}
