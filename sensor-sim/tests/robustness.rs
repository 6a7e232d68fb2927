//! Whatever a host writes to the registers, the sensor neither panics nor stalls: it clamps to
//! what it can do and keeps its timing consistent.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use proptest::prelude::*;
use sensor_sim::{Event, Sensor, SensorConfig, SimTime, cci, modes};

/// Registers that shape the readout and timing, each with its byte addresses.
const TIMING: &[u16] = &[
    0x0101, 0x0112, 0x0113, 0x0200, 0x0201, 0x0202, 0x0203, 0x0204, 0x0205, 0x0300, 0x0301, 0x0302,
    0x0303, 0x0304, 0x0305, 0x0306, 0x0307, 0x0340, 0x0341, 0x0342, 0x0343, 0x0344, 0x0345, 0x0346,
    0x0347, 0x0348, 0x0349, 0x034A, 0x034B, 0x034C, 0x034D, 0x034E, 0x034F, 0x0380, 0x0381, 0x0382,
    0x0383, 0x0384, 0x0385, 0x0386, 0x0387, 0x0400, 0x0401, 0x0404, 0x0405, 0x0408, 0x0409, 0x040A,
    0x040B, 0x040C, 0x040D, 0x040E, 0x040F, 0x0600, 0x0601, 0x0900, 0x0901, 0x0902,
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_register_writes_never_break_the_sensor(
        writes in proptest::collection::vec((0..TIMING.len(), any::<u8>()), 1..40),
        stream_first in any::<bool>(),
    ) {
        let mut s = Sensor::new(SensorConfig { emit_rows: true, ..SensorConfig::default() });
        let mut t = modes::program(&mut s, SimTime::ZERO, &modes::preset("230fps").unwrap()).unwrap();
        if stream_first {
            t = s.write_registers(t, 0x0100, &[1]).unwrap() + cci::BUS_FREE;
        }
        for (i, v) in writes {
            t = s.write_registers(t, TIMING[i], &[v]).unwrap() + cci::BUS_FREE;
        }
        t = s.write_registers(t, 0x0100, &[1]).unwrap() + cci::BUS_FREE;
        let timing = s.next_timing();
        prop_assert!(timing.readout.width >= 1 && timing.readout.height >= 1);
        prop_assert!(timing.line_length_pck >= u32::from(ccs::limits::MIN_LINE_LENGTH_PCK));
        prop_assert!(timing.coarse < timing.frame_length_lines);
        let events = s.run_until(t + SimTime::from_ms(30));
        let mut last = SimTime::ZERO;
        for e in &events {
            prop_assert!(e.time() >= last, "events in time order");
            last = e.time();
            if let Event::Row(r) = e {
                prop_assert!(r.exposure_start <= r.readout);
            }
        }
    }
}
