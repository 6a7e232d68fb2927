//! Whatever the host sends, the command server answers or ignores it without panicking, and
//! never loses track of the cameras.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::num::NonZeroU32;

use firmware_shim::parallel::first;
use firmware_shim::server::CommandServer;
use firmware_shim::sim::SimArray;
use fpga_proto::wire::control::{RequestFrame, ResponseFrame};
use proptest::prelude::*;
use sensor_sim::SensorConfig;

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn any_request_sequence_is_answered(requests in proptest::collection::vec(fpga_proto::arbitrary::request(), 1..12), junk in proptest::collection::vec(any::<u8>(), 0..64)) {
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
