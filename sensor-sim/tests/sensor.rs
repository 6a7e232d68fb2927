//! The simulated sensor against hand-computed timing, the CCI protocol, latching rules, a real
//! driver's stream-on table, and the rolling-shutter overlap of the paper's 1x configuration.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use ccs::reg;
use sensor_sim::cci;
use sensor_sim::modes;
use sensor_sim::replay;
use sensor_sim::sensor::{Event, Frame, I2cError, Op, Sensor, SensorConfig};
use sensor_sim::time::SimTime;
use std::sync::Arc;

/// Write a 16-bit register at `t`; returns when the bus is free again.
fn write16(s: &mut Sensor, t: SimTime, r: ccs::Register, v: u16) -> SimTime {
    s.write_registers(t, r.addr, &v.to_be_bytes()).unwrap() + cci::BUS_FREE
}

fn write8(s: &mut Sensor, t: SimTime, r: ccs::Register, v: u8) -> SimTime {
    s.write_registers(t, r.addr, &[v]).unwrap() + cci::BUS_FREE
}

/// The MCAM 1x mode (`15fps` preset): 4096 x 1536 crop, 20 us lines (4608 pck at 230.4 MHz),
/// 3333-line frames (15.0 fps), 1000-line (20 ms) integration. Returns when the bus is free.
fn program_1x(s: &mut Sensor, t: SimTime) -> SimTime {
    modes::program(s, t, &modes::preset("15fps").unwrap()).unwrap()
}

fn frames(events: &[Event]) -> Vec<Arc<Frame>> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::FrameStart(f) => Some(f.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn frames_start_at_hand_computed_cycles() {
    let mut s = Sensor::new(SensorConfig::default());
    let t = program_1x(&mut s, SimTime::ZERO);
    // The stream-on write starts at `t`; its data byte (the 4th byte) is acknowledged at
    // t + 5 us + 4 x 90 us.
    let ack = t + SimTime::from_us(5 + 4 * 90);
    write8(&mut s, t, reg::MODE_SELECT, 1);
    let events = s.run_until(ack + SimTime::from_ms(250));
    let f = frames(&events);
    assert_eq!(f.len(), 4, "250 ms at 15 fps");
    for (k, frame) in f.iter().enumerate() {
        // SOF(k) = 2304 (stream-on delay) + k x 4608 x 3333 cycles after the acknowledge.
        assert_eq!(frame.start_cycle, 2304 + k as u64 * 15_358_464);
        assert_eq!(frame.anchor, ack);
        assert_eq!(frame.exposure_cycles, 4_608_000);
    }
    // 15,358,464 cycles at 230.4 MHz = 66.66 ms exactly: 15.0 fps (to 10^-5).
    let period = (f[1].start() - f[0].start()).as_secs_f64();
    assert!((period - 15_358_464.0 / 230.4e6).abs() < 1e-11, "{period}");
    // Row 100 of frame 1 is read 100 lines after its start, and integrated for 20 ms.
    let row = f[1].row(100);
    assert_eq!(row.readout_cycle, 2304 + 15_358_464 + 100 * 4608);
    assert_eq!(row.readout_cycle - row.exposure_start_cycle, 4_608_000);
    assert_eq!(row.array_row, 792 + 100);
    // The first frame starts 2304 cycles (10 us) after the acknowledge.
    assert_eq!(f[0].start() - ack, SimTime(10_000_000));
    // Frame 3 starts at 200 ms and its last line is read 30.7 ms later.
    assert_eq!(s.stats().frames, 4, "four frames ended in 250 ms");
}

#[test]
fn cci_auto_increment_write_and_read_back() {
    let mut s = Sensor::new(SensorConfig::default());
    // One transaction: index 0x0340, then frame_length_lines and line_length_pck (4 bytes).
    let end = s
        .write_registers(SimTime::ZERO, 0x0340, &[0x0C, 0x7A, 0x13, 0x90])
        .unwrap();
    assert_eq!(
        end,
        cci::write_duration(6),
        "START + 7 bytes x 9 clocks + STOP"
    );
    assert_eq!(end, SimTime::from_us(5 + 7 * 90 + 5));
    assert_eq!(s.registers().get(reg::FRAME_LENGTH_LINES), 3194);
    assert_eq!(s.registers().get(reg::LINE_LENGTH_PCK), 5008);
    let mut buf = [0u8; 4];
    let end = s
        .read_registers(end + cci::BUS_FREE, 0x0340, &mut buf)
        .unwrap();
    assert_eq!(buf, [0x0C, 0x7A, 0x13, 0x90]);
    assert_eq!(
        end - (SimTime::from_us(640) + cci::BUS_FREE),
        cci::read_duration(4)
    );
    // The model id, as drivers read it.
    let mut id = [0u8; 2];
    s.read_registers(end + cci::BUS_FREE, 0x0016, &mut id)
        .unwrap();
    assert_eq!(u16::from_be_bytes(id), 0x0214);
}

#[test]
fn wrong_address_is_not_acknowledged() {
    let mut s = Sensor::new(SensorConfig::default());
    let mut ops = [Op::Write(&[0x01, 0x00, 0x01])];
    let err = s.transaction(SimTime::ZERO, 0x1A, &mut ops).unwrap_err();
    // NACK on the address byte; the master stops right after it.
    assert_eq!(
        err,
        I2cError::Nack {
            byte: 0,
            end: SimTime::from_us(5 + 90 + 5)
        }
    );
    assert!(!s.is_streaming());
    assert_eq!(s.stats().foreign_transactions, 1);
    // A sensor strapped to 0x1A answers there.
    let mut s = Sensor::new(SensorConfig {
        i2c_address: 0x1A,
        ..SensorConfig::default()
    });
    assert!(s.transaction(SimTime::ZERO, 0x1A, &mut ops).is_ok());
}

#[test]
fn starting_before_the_bus_is_free_is_counted() {
    let mut s = Sensor::new(SensorConfig::default());
    let end = s.write_registers(SimTime::ZERO, 0x0340, &[0x0C]).unwrap();
    s.write_registers(end + SimTime::from_us(2), 0x0341, &[0x7A])
        .unwrap();
    assert_eq!(s.stats().bus_free_violations, 1);
}

#[test]
fn low_byte_only_writes_work() {
    let mut s = Sensor::new(SensorConfig::default());
    write16(&mut s, SimTime::ZERO, reg::COARSE_INTEGRATION_TIME, 0x0C70);
    s.write_registers(SimTime::from_ms(1), 0x0203, &[0x10])
        .unwrap();
    assert_eq!(s.registers().get(reg::COARSE_INTEGRATION_TIME), 0x0C10);
}

/// Stream, then return the sensor and the time its first frame started.
fn streaming_1x() -> (Sensor, SimTime) {
    let mut s = Sensor::new(SensorConfig::default());
    let t = program_1x(&mut s, SimTime::ZERO);
    write8(&mut s, t, reg::MODE_SELECT, 1);
    let f = frames(&s.run_until(t + SimTime::from_ms(1)));
    (s, f[0].start())
}

#[test]
fn exposure_takes_two_frames_and_gain_one() {
    let (mut s, sof0) = streaming_1x();
    // During frame 0 (5 ms in): new integration time and new gain.
    let t = write16(
        &mut s,
        sof0 + SimTime::from_ms(5),
        reg::COARSE_INTEGRATION_TIME,
        500,
    );
    write16(&mut s, t, reg::ANALOGUE_GAIN_CODE_GLOBAL, 64);
    let f = frames(&s.run_until(sof0 + SimTime::from_ms(250)));
    let exposure: Vec<u64> = f.iter().map(|f| f.exposure_cycles).collect();
    let gain: Vec<u32> = f.iter().map(|f| f.timing.analogue_gain).collect();
    // Frames 1, 2, 3 after writes during frame 0: the integration time changes at frame 2,
    // the gain at frame 1.
    assert_eq!(exposure, [4_608_000, 500 * 4608, 500 * 4608]);
    assert_eq!(gain, [64, 64, 64]);
    assert_eq!(s.registers().get(reg::ANALOGUE_GAIN_CODE_GLOBAL), 64);
}

#[test]
fn a_grouped_exposure_and_gain_change_lands_in_one_frame() {
    let (mut s, sof0) = streaming_1x();
    // During frame 0: hold, new integration time and gain, release.
    let mut t = write8(
        &mut s,
        sof0 + SimTime::from_ms(5),
        reg::GROUPED_PARAMETER_HOLD,
        1,
    );
    t = write16(&mut s, t, reg::COARSE_INTEGRATION_TIME, 500);
    t = write16(&mut s, t, reg::ANALOGUE_GAIN_CODE_GLOBAL, 64);
    write8(&mut s, t, reg::GROUPED_PARAMETER_HOLD, 0);
    let f = frames(&s.run_until(sof0 + SimTime::from_ms(250)));
    let used: Vec<(u64, u32)> = f
        .iter()
        .map(|f| (f.exposure_cycles, f.timing.analogue_gain))
        .collect();
    // Frame 1 is all old, frame 2 all new: the gain waited for its integration time.
    assert_eq!(
        used,
        [(4_608_000, 0), (500 * 4608, 64), (500 * 4608, 64)],
        "frames 1, 2, 3"
    );
}

#[test]
fn frame_zero_keeps_the_gain_it_latched() {
    let (mut s, sof0) = streaming_1x();
    let frame0 = s.current_frame().unwrap();
    write16(
        &mut s,
        sof0 + SimTime::from_ms(5),
        reg::ANALOGUE_GAIN_CODE_GLOBAL,
        64,
    );
    assert_eq!(s.current_frame().unwrap().timing.analogue_gain, 0);
    assert_eq!(frame0.timing.analogue_gain, 0);
}

#[test]
fn grouped_hold_applies_writes_together() {
    let (mut s, sof0) = streaming_1x();
    let mut t = write8(
        &mut s,
        sof0 + SimTime::from_ms(10),
        reg::GROUPED_PARAMETER_HOLD,
        1,
    );
    t = write16(&mut s, t, reg::LINE_LENGTH_PCK, 5000);
    // Frame 1 starts while the hold is on: it keeps the old line length.
    t = t.max(sof0 + SimTime::from_ms(70));
    t = write16(&mut s, t, reg::FRAME_LENGTH_LINES, 3000);
    write8(&mut s, t, reg::GROUPED_PARAMETER_HOLD, 0);
    let f = frames(&s.run_until(sof0 + SimTime::from_ms(220)));
    let timing: Vec<(u32, u32)> = f
        .iter()
        .map(|f| (f.timing.line_length_pck, f.timing.frame_length_lines))
        .collect();
    assert_eq!(
        timing,
        [(4608, 3333), (5000, 3000), (5000, 3000)],
        "frame 1 held; both at frame 2"
    );
}

#[test]
fn standby_stops_at_the_end_of_the_frame() {
    let (mut s, sof0) = streaming_1x();
    write8(&mut s, sof0 + SimTime::from_ms(20), reg::MODE_SELECT, 0);
    let events = s.run_until(sof0 + SimTime::from_ms(500));
    let ends: Vec<_> = events
        .iter()
        .filter(|e| matches!(e, Event::FrameEnd { .. }))
        .collect();
    assert_eq!(ends.len(), 1, "frame 0 completes");
    let stopped = events
        .iter()
        .find(|e| matches!(e, Event::Stopped { .. }))
        .expect("stopped");
    // 1536 lines of 4608 cycles after the start of frame 0.
    let frame_end =
        sof0 + SimTime(((1536u128 * 4608 * 1_000_000_000_000).div_ceil(230_400_000)) as u64);
    assert!(
        stopped.time().as_ps().abs_diff(frame_end.as_ps()) <= 4340,
        "{} vs {}",
        stopped.time(),
        frame_end
    );
    assert!(frames(&events).is_empty());
    assert!(!s.is_streaming());
    assert_eq!(s.registers().get(reg::FRAME_COUNT), 0, "0xFF + 1 frame");
}

#[test]
fn software_reset_restores_defaults_and_stops() {
    let (mut s, sof0) = streaming_1x();
    write8(&mut s, sof0 + SimTime::from_ms(3), reg::SOFTWARE_RESET, 1);
    assert!(!s.is_streaming());
    assert_eq!(s.registers().get(reg::LINE_LENGTH_PCK), 4608);
    assert_eq!(s.registers().get(reg::Y_ADDR_START), 0);
    assert_eq!(s.registers().get(reg::COARSE_INTEGRATION_TIME), 0x0C70);
}

#[test]
fn after_a_software_reset_the_sensor_answers_only_once_it_has_settled() {
    let mut s = Sensor::new(SensorConfig::default());
    let free = write8(&mut s, SimTime::ZERO, reg::SOFTWARE_RESET, 1);
    // The reset's data byte is acknowledged 365 us in; a read started at once is refused.
    let mut id = [0u8; 2];
    let early = s.read_registers(free, reg::SENSOR_MODEL_ID.addr, &mut id);
    assert!(
        matches!(early, Err(I2cError::Nack { byte: 0, .. })),
        "{early:?}"
    );
    assert_eq!(s.stats().busy_nacks, 1);
    // 365 us + 500 us later it answers.
    let settled = SimTime::from_us(365) + sensor_sim::sensor::RESET_BUSY;
    s.read_registers(settled, reg::SENSOR_MODEL_ID.addr, &mut id)
        .unwrap();
    assert_eq!(u16::from_be_bytes(id), 0x0214);
}

#[test]
fn a_stretching_sensor_lengthens_each_written_byte() {
    let mut plain = Sensor::new(SensorConfig::default());
    let mut slow = Sensor::new(SensorConfig {
        clock_stretch: SimTime::from_us(20),
        ..SensorConfig::default()
    });
    let data = [0x01, 0x2C];
    let a = plain
        .write_registers(SimTime::ZERO, reg::COARSE_INTEGRATION_TIME.addr, &data)
        .unwrap();
    let b = slow
        .write_registers(SimTime::ZERO, reg::COARSE_INTEGRATION_TIME.addr, &data)
        .unwrap();
    // Two data bytes, each held 20 us: the index bytes are not stretched.
    assert_eq!(b - a, SimTime::from_us(40));
    assert_eq!(slow.registers().get(reg::COARSE_INTEGRATION_TIME), 300);
}

#[test]
fn an_armed_sensor_starts_on_the_first_extclk_edge_after_its_trigger() {
    let mut s = Sensor::new(SensorConfig {
        extclk_phase: SimTime(10_000),
        trigger_delay: SimTime(1_500),
        ..SensorConfig::default()
    });
    let t = program_1x(&mut s, SimTime::ZERO);
    let t = write8(&mut s, t, ccs::vendor::EXTERNAL_TRIGGER, 1);
    let t = write8(&mut s, t, reg::MODE_SELECT, 1);
    assert!(s.is_armed());
    // Armed, no frame however long we wait.
    assert!(frames(&s.run_until(t + SimTime::from_ms(200))).is_empty());
    let edge = t + SimTime::from_ms(200);
    let took = s.trigger(edge).unwrap();
    // EXTCLK is 24 MHz (41,667 ps, rounded up) from 10 ns: the first edge at or after the
    // arrival (1.5 ns after the FPGA's edge).
    let period = 41_667;
    let arrival = edge.as_ps() + 1_500;
    assert!(
        took.as_ps() >= arrival && took.as_ps() < arrival + period,
        "{took}"
    );
    assert_eq!((took.as_ps() - 10_000) % period, 0);
    let f = frames(&s.run_until(edge + SimTime::from_ms(100)));
    assert_eq!(f[0].anchor, took);
    assert_eq!(f[0].start_cycle, 2304, "the stream-on delay after the edge");
    assert!(
        s.trigger(edge + SimTime::from_ms(150)).is_none(),
        "only an armed sensor starts"
    );
    // Without the vendor bit, stream-on starts at once, as before.
    let mut plain = Sensor::new(SensorConfig::default());
    let t = program_1x(&mut plain, SimTime::ZERO);
    write8(&mut plain, t, reg::MODE_SELECT, 1);
    assert!(!plain.is_armed());
    assert_eq!(frames(&plain.run_until(t + SimTime::from_ms(80))).len(), 2);
}

#[test]
fn impossible_settings_are_clamped_and_reported() {
    let mut s = Sensor::new(SensorConfig::default());
    let t = program_1x(&mut s, SimTime::ZERO);
    write16(&mut s, t, reg::LINE_LENGTH_PCK, 1000);
    let timing = s.next_timing();
    assert_eq!(timing.line_length_pck, 4096 + 160);
    assert_eq!(timing.clamps[0].register, "line_length_pck");
}

#[test]
fn emitted_rows_match_the_frame_formula() {
    let mut s = Sensor::new(SensorConfig {
        emit_rows: true,
        ..SensorConfig::default()
    });
    let t = program_1x(&mut s, SimTime::ZERO);
    write8(&mut s, t, reg::MODE_SELECT, 1);
    let events = s.run_until(t + SimTime::from_ms(80));
    let f = frames(&events)[0].clone();
    let rows: Vec<_> = events
        .iter()
        .filter_map(|e| {
            if let Event::Row(r) = e {
                Some(*r)
            } else {
                None
            }
        })
        .filter(|r| r.frame == 0)
        .collect();
    assert_eq!(rows.len(), 1536);
    for r in rows.iter().step_by(97) {
        assert_eq!(*r, f.row(r.row));
    }
    assert!(
        rows.windows(2)
            .all(|w| w[1].readout_cycle - w[0].readout_cycle == 4608)
    );
}

#[test]
fn linux_imx214_stream_on_table_gives_the_documented_30_fps() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/imx214_4096x2304.regs"
    ))
    .unwrap();
    let steps = replay::parse(&text).unwrap();
    let (_, r) = replay::run(&steps, SensorConfig::default(), SimTime::from_ms(200));
    // 24 MHz / 3 x 150 / 2 / 5 x 4 paths: the 480 Mpix/s the upstream fix derives.
    assert_eq!(r.pixel_rate_hz, 480e6);
    assert_eq!((r.line_length_pck, r.frame_length_lines), (5008, 3194));
    assert_eq!((r.output_width, r.output_height), (4096, 2304));
    assert!(
        (r.frame_rate_hz - 30.0).abs() < 0.01,
        "the driver's IMX214_FPS: {}",
        r.frame_rate_hz
    );
    let measured = r.measured_frame_period_s.unwrap();
    assert!(
        (measured - 5008.0 * 3194.0 / 480e6).abs() < 1e-9,
        "{measured}"
    );
    assert!((r.exposure_s - 3184.0 * 5008.0 / 480e6).abs() < 1e-12);
    assert!(r.clamps.is_empty(), "{:?}", r.clamps);
    assert!(r.streaming);
    assert_eq!(r.writes, 179);
}

/// Fraction of the shorter of two integration windows that both share.
fn overlap(a: (u64, u64), b: (u64, u64)) -> f64 {
    let shared = a.1.min(b.1).saturating_sub(a.0.max(b.0));
    shared as f64 / (a.1 - a.0).min(b.1 - b.0) as f64
}

#[test]
fn rolling_shutter_overlap_of_neighbours_at_1x_is_90_percent() {
    // Two horizontally adjacent cameras with the same crop, whose mounts put the same object
    // point 100 rows lower on camera B's array (the paper's worst case at 1x). Each has its own
    // bus; both stream-on writes end on the same SCL edge (the firmware's parallel master).
    let mut a = Sensor::new(SensorConfig::default());
    let mut b = Sensor::new(SensorConfig::default());
    let t = program_1x(&mut a, SimTime::ZERO);
    assert_eq!(program_1x(&mut b, SimTime::ZERO), t);
    write8(&mut a, t, reg::MODE_SELECT, 1);
    write8(&mut b, t, reg::MODE_SELECT, 1);
    let fa = frames(&a.run_until(t + SimTime::from_ms(200)));
    let fb = frames(&b.run_until(t + SimTime::from_ms(200)));
    assert_eq!(fa[1].start(), fb[1].start(), "no start skew");
    let mut worst: f64 = 1.0;
    for row in (0..1436u16).step_by(7) {
        let ra = fa[1].row(row);
        let rb = fb[1].row(row + 100);
        let wa = (ra.exposure_start_cycle, ra.readout_cycle);
        let wb = (rb.exposure_start_cycle, rb.readout_cycle);
        worst = worst.min(overlap(wa, wb));
    }
    // Windows 20 ms long, 100 lines x 20 us = 2 ms apart: 90.0 %, exactly at the requirement.
    assert!(worst >= 0.9, "overlap {worst}");
    assert!((worst - 0.9).abs() < 1e-12, "{worst}");
    // A start skew of one SCL period (10 us) on top would leave 89.95 %: the 20 ms exposure has
    // no margin, which is why the planner rounds skew / (1 - 0.9) up to whole lines.
    let late = fb[1].row(100);
    let skewed = (late.exposure_start_cycle + 2304, late.readout_cycle + 2304);
    let ra = fa[1].row(0);
    assert!(overlap((ra.exposure_start_cycle, ra.readout_cycle), skewed) < 0.9);
}
