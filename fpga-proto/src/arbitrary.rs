//! Proptest strategies for control requests (feature `proptest`): every request kind with
//! values across their whole valid ranges, for the property tests and fuzzing of any crate that
//! parses or serves control frames.

use proptest::prelude::*;

use crate::wire::control::{
    CameraValue, ModifyRegister, ReadRegister, Request, StreamConfig, Target, TriggerConfig,
    TriggerMode, WriteRegister, WriteRegisterEach,
};

/// Any target: one camera, any mask, all.
pub fn target() -> impl Strategy<Value = Target> {
    prop_oneof![
        (0u8..64).prop_map(Target::One),
        any::<u64>().prop_map(Target::Set),
        Just(Target::All)
    ]
}

/// A register width the protocol allows.
pub fn width() -> impl Strategy<Value = u8> {
    prop_oneof![Just(1u8), Just(2), Just(4)]
}

/// Any valid request.
pub fn request() -> impl Strategy<Value = Request> {
    prop_oneof![
        Just(Request::Ping),
        Just(Request::GetStatus),
        Just(Request::ResetCounters),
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
            .prop_map(
                |(addr, width, v)| Request::WriteRegisterEach(WriteRegisterEach {
                    addr,
                    width,
                    values: v
                        .into_iter()
                        .map(|(camera, value)| CameraValue { camera, value })
                        .collect(),
                })
            ),
        (target(), any::<u16>(), width(), any::<u32>(), any::<u32>()).prop_map(
            |(target, addr, width, mask, value)| {
                Request::ModifyRegister(ModifyRegister {
                    target,
                    addr,
                    width,
                    mask,
                    value,
                })
            }
        ),
        target().prop_map(Request::StreamStart),
        target().prop_map(Request::StreamStop),
        target().prop_map(Request::SoftwareTrigger),
        (1u16..=1024, any::<u8>(), any::<u64>()).prop_map(
            |(rows_per_packet, pixel_format, enabled)| {
                Request::ConfigureStream(StreamConfig {
                    rows_per_packet,
                    pixel_format,
                    enabled,
                })
            }
        ),
        (
            prop_oneof![
                Just(TriggerMode::FreeRun),
                Just(TriggerMode::Software),
                Just(TriggerMode::External)
            ],
            any::<u32>()
        )
            .prop_map(|(mode, delay_ns)| Request::SetTrigger(TriggerConfig { mode, delay_ns })),
    ]
}
