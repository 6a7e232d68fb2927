//! Whatever the host sends, the command server answers or ignores it without panicking, and
//! never loses track of the cameras.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::num::NonZeroU32;

use firmware_shim::parallel::first;
use firmware_shim::server::CommandServer;
use firmware_shim::sim::SimArray;
use fpga_proto::wire::control::{
    CameraValue, ModifyRegister, ReadRegister, Request, RequestFrame, ResponseFrame, StreamConfig,
    Target, WriteRegister, WriteRegisterEach,
};
use proptest::prelude::*;
use sensor_sim::SensorConfig;

fn target() -> impl Strategy<Value = Target> {
    prop_oneof![
        (0u8..64).prop_map(Target::One),
        any::<u64>().prop_map(Target::Set),
        Just(Target::All)
    ]
}

fn width() -> impl Strategy<Value = u8> {
    prop_oneof![Just(1u8), Just(2), Just(4)]
}

fn request() -> impl Strategy<Value = Request> {
    prop_oneof![
        Just(Request::Ping),
        Just(Request::GetStatus),
        (target(), any::<u16>(), width()).prop_map(|(target, addr, width)| Request::ReadRegister(
            ReadRegister {
                target,
                addr,
                width
            }
        )),
        (
            target(),
            any::<u16>(),
            proptest::collection::vec(any::<u8>(), 1..=64)
        )
            .prop_map(
                |(target, addr, data)| Request::WriteRegister(WriteRegister { target, addr, data })
            ),
        (
            any::<u16>(),
            width(),
            proptest::collection::vec((0u8..64, any::<u32>()), 1..=64)
        )
            .prop_map(|(addr, width, v)| {
                Request::WriteRegisterEach(WriteRegisterEach {
                    addr,
                    width,
                    values: v
                        .into_iter()
                        .map(|(camera, value)| CameraValue { camera, value })
                        .collect(),
                })
            }),
        (target(), any::<u16>(), width(), any::<u32>(), any::<u32>()).prop_map(
            |(target, addr, width, mask, value)| Request::ModifyRegister(ModifyRegister {
                target,
                addr,
                width,
                mask,
                value
            })
        ),
        target().prop_map(Request::StreamStart),
        target().prop_map(Request::StreamStop),
        (1u16..=1024, any::<u8>(), any::<u64>()).prop_map(
            |(rows_per_packet, pixel_format, enabled)| Request::ConfigureStream(StreamConfig {
                rows_per_packet,
                pixel_format,
                enabled
            })
        ),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn any_request_sequence_is_answered(requests in proptest::collection::vec(request(), 1..12), junk in proptest::collection::vec(any::<u8>(), 0..64)) {
        let mut s = CommandServer::new(SimArray::new(6, SensorConfig::default()), 0x10, first(6), 0);
        for (i, r) in requests.into_iter().enumerate() {
            let mut bytes = Vec::new();
            RequestFrame { id: NonZeroU32::new(i as u32 + 1).unwrap(), request: r }.emit(&mut bytes).unwrap();
            let reply = s.handle(&bytes).expect("an intact request is always answered");
            let resp = ResponseFrame::parse(&reply).unwrap();
            prop_assert_eq!(resp.id.get(), i as u32 + 1);
            prop_assert!(s.streaming() & !first(6) == 0, "only present cameras stream");
        }
        // Garbage is never answered and never panics.
        prop_assert!(s.handle(&junk).is_none());
    }
}
