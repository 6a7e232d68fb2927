//! The whole 54-sensor array brought up through the parallel master over simulated buses:
//! every preset, the cross-sensor start skew from the sensors' own frame timestamps, the bus time
//! of a full-array mode switch against the bit-level model, and every bus fault.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::cell::RefCell;
use std::rc::Rc;

use ccs::reg;
use firmware_shim::bringup::{ArrayController, BringUpError, CameraFault, FaultPolicy};
use firmware_shim::driver::Sensor as Driver;
use firmware_shim::parallel::first;
use firmware_shim::sim::{SimArray, SimBus, SimDelay};
use sensor_sim::{Event, Sensor, SensorConfig, SimTime, modes};

const A: u8 = ccs::DEFAULT_I2C_ADDRESS;

fn controller(policy: FaultPolicy) -> ArrayController<SimArray> {
    ArrayController::new(
        SimArray::new(54, SensorConfig::default()),
        first(54),
        A,
        policy,
    )
}

/// Start times of frame `index` on every camera that streamed it.
fn frame_starts(array: &mut SimArray, until: SimTime, index: u64) -> Vec<(usize, SimTime)> {
    array
        .run_until(until)
        .into_iter()
        .filter_map(|(cam, e)| match e {
            Event::FrameStart(f) if f.index == index => Some((cam, f.start())),
            _ => None,
        })
        .collect()
}

fn spread(starts: &[(usize, SimTime)]) -> SimTime {
    let min = starts.iter().map(|s| s.1).min().unwrap();
    let max = starts.iter().map(|s| s.1).max().unwrap();
    max - min
}

#[test]
fn all_54_start_within_one_scl_period_in_every_preset() {
    for (mode, fps) in [("15fps", 15.0), ("60fps", 60.0), ("230fps", 230.0)] {
        let mut c = controller(FaultPolicy::Abort);
        let table = modes::preset(mode).unwrap();
        assert_eq!(c.bring_up(&table).unwrap(), first(54));
        let now = c.bus().now();
        let starts = frame_starts(c.bus(), now + SimTime::from_ms(100), 1);
        assert_eq!(starts.len(), 54, "{mode}");
        let skew = spread(&starts);
        assert!(skew <= SimTime::from_us(10), "{mode}: skew {skew}");
        assert_eq!(
            skew,
            SimTime::ZERO,
            "{mode}: every stream-on byte was acknowledged on the same edge"
        );
        // And the sensors run at the preset's rate.
        let f = c.bus().sensor(0).unwrap().current_frame().unwrap();
        let rate = 1.0 / f.clock.seconds(f.timing.frame_cycles());
        assert!((rate - fps).abs() / fps < 0.005, "{mode}: {rate} fps");
    }
}

#[test]
fn one_bus_after_another_would_spread_the_start_over_20_ms() {
    // The same sensors started one at a time through the single-bus driver: each stream-on write
    // takes 374.7 us of bus time, so camera 53 starts ~19.9 ms after camera 0.
    let array = Rc::new(RefCell::new(SimArray::new(54, SensorConfig::default())));
    let table = modes::preset("60fps").unwrap();
    for cam in 0..54 {
        let mut d = Driver::new(
            SimBus::new(array.clone(), cam),
            SimDelay::new(array.clone()),
            A,
        );
        d.write_table(&table, false).unwrap();
    }
    for cam in 0..54 {
        let mut d = Driver::new(
            SimBus::new(array.clone(), cam),
            SimDelay::new(array.clone()),
            A,
        );
        d.stream_on().unwrap();
    }
    let now = array.borrow().now();
    let starts = frame_starts(&mut array.borrow_mut(), now + SimTime::from_ms(50), 1);
    assert_eq!(spread(&starts), SimTime(53 * 374_700_000));
}

/// Bus time of a table by the bit-level model, restated here: START 5 us, 9 clocks of 10 us per
/// byte (address, two index bytes, the data), STOP 5 us, 4.7 us bus free.
fn model_bus_time(table: &[(ccs::Register, u32)]) -> SimTime {
    let ps: u64 = table
        .iter()
        .map(|(r, _)| 5_000_000 + 9 * (3 + u64::from(r.width)) * 10_000_000 + 5_000_000 + 4_700_000)
        .sum();
    SimTime(ps)
}

#[test]
fn full_array_mode_switch_takes_the_bit_level_bus_time() {
    let mut c = controller(FaultPolicy::Abort);
    c.bring_up(&modes::preset("15fps").unwrap()).unwrap();
    for mode in ["60fps", "230fps", "15fps"] {
        let table = modes::preset(mode).unwrap();
        let before = c.bus().now();
        c.write_table(&table).unwrap();
        let took = c.bus().now() - before;
        assert_eq!(took, model_bus_time(&table), "{mode}");
    }
    // The 60fps table by hand: 15 16-bit registers (464.7 us each) and 3 8-bit ones
    // (374.7 us): 8.0946 ms for all 54 sensors at once.
    let t60 = modes::preset("60fps").unwrap();
    assert_eq!(
        (t60.iter().filter(|(r, _)| r.width == 2).count(), t60.len()),
        (15, 18)
    );
    assert_eq!(model_bus_time(&t60), SimTime(8_094_600_000));
}

#[test]
fn a_missing_camera_is_reported_and_masked_out() {
    let mut c = controller(FaultPolicy::MaskOut);
    c.bus().slot_mut(7).unwrap().sensor = None;
    let active = c.bring_up(&modes::preset("230fps").unwrap()).unwrap();
    assert_eq!(active, first(54) & !(1 << 7));
    assert_eq!(c.faults(), &[(7, CameraFault::Missing)]);
    let now = c.bus().now();
    let starts = frame_starts(c.bus(), now + SimTime::from_ms(20), 1);
    assert_eq!(starts.len(), 53);
    assert_eq!(spread(&starts), SimTime::ZERO);
    // Abort policy: the bring-up stops and names the camera.
    let mut c = controller(FaultPolicy::Abort);
    c.bus().slot_mut(7).unwrap().sensor = None;
    let e = c.bring_up(&modes::preset("230fps").unwrap()).unwrap_err();
    assert_eq!(
        e,
        BringUpError {
            camera: 7,
            fault: CameraFault::Missing
        }
    );
    assert_eq!(e.to_string(), "camera 7: Missing");
}

#[test]
fn a_nack_names_camera_and_register() {
    let mut c = controller(FaultPolicy::MaskOut);
    c.bus().slot_mut(12).unwrap().nack_at = Some(reg::LINE_LENGTH_PCK.addr);
    c.bring_up(&modes::preset("60fps").unwrap()).unwrap();
    assert_eq!(c.faults(), &[(12, CameraFault::Nack { register: 0x0342 })]);
    assert!(
        !c.bus().sensor(12).unwrap().is_streaming(),
        "masked out before stream-on"
    );
    assert!(c.bus().sensor(13).unwrap().is_streaming());
}

#[test]
fn a_nacked_write_is_retried_before_the_camera_counts_as_failed() {
    use firmware_shim::bringup::NACK_RETRIES;
    let mut c = controller(FaultPolicy::Abort);
    c.bus().slot_mut(5).unwrap().nack_next = NACK_RETRIES as u32;
    c.bring_up(&modes::preset("60fps").unwrap()).unwrap();
    assert!(c.faults().is_empty(), "{:?}", c.faults());
    assert_eq!(c.nack_retries(), NACK_RETRIES as u64);
    assert!(c.bus().sensor(5).unwrap().is_streaming());
    // One more refusal than the retries: the camera fails, named with the register.
    let mut c = controller(FaultPolicy::MaskOut);
    c.bus().slot_mut(5).unwrap().nack_next = NACK_RETRIES as u32 + 1;
    c.bring_up(&modes::preset("60fps").unwrap()).unwrap();
    assert_eq!(
        c.faults(),
        &[(5, CameraFault::Nack { register: 0x0103 })],
        "the first write of the bring-up is the software reset"
    );
}

#[test]
fn a_table_written_straight_after_a_reset_is_refused_by_every_sensor() {
    // Without the settle time every sensor is still initialising and refuses the first write
    // of the table, even with the retries.
    let table = modes::preset("230fps").unwrap();
    let mut c = controller(FaultPolicy::MaskOut);
    c.identify().unwrap();
    c.write(reg::SOFTWARE_RESET, 1).unwrap();
    c.write_table(&table).unwrap();
    assert_eq!(c.active(), 0);
    assert_eq!(c.faults().len(), 54);
    assert_eq!(
        c.faults()[0].1,
        CameraFault::Nack {
            register: table[0].0.addr
        }
    );
    // With it (what `software_reset` and `bring_up` do) every sensor takes the table.
    let mut c = controller(FaultPolicy::Abort);
    c.identify().unwrap();
    c.software_reset().unwrap();
    c.write_table(&table).unwrap();
    assert_eq!(c.active(), first(54));
    assert_eq!(c.nack_retries(), 0);
}

#[test]
fn a_wrong_sensor_is_caught_at_identification() {
    let mut c = controller(FaultPolicy::MaskOut);
    c.bus().slot_mut(20).unwrap().sensor = Some(Sensor::new(SensorConfig {
        model_id: 0x0219,
        ..SensorConfig::default()
    }));
    c.bring_up(&modes::preset("15fps").unwrap()).unwrap();
    assert_eq!(
        c.faults(),
        &[(20, CameraFault::WrongModel { found: 0x0219 })]
    );
    assert!(!c.bus().sensor(20).unwrap().is_streaming());
}

#[test]
fn stuck_sda_is_recovered_with_nine_clocks() {
    let mut c = controller(FaultPolicy::Abort);
    c.bus().slot_mut(30).unwrap().sda_stuck = true;
    c.bring_up(&modes::preset("230fps").unwrap()).unwrap();
    assert!(c.faults().is_empty());
    assert_eq!(c.bus().stats().recoveries, 1);
    let now = c.bus().now();
    let starts = frame_starts(c.bus(), now + SimTime::from_ms(20), 1);
    assert_eq!(starts.len(), 54);
    // A bus that stays low after the recovery fails that camera only.
    let mut c = controller(FaultPolicy::MaskOut);
    c.bus().slot_mut(31).unwrap().sda_shorted = true;
    c.bring_up(&modes::preset("230fps").unwrap()).unwrap();
    assert_eq!(c.faults(), &[(31, CameraFault::StuckBus)]);
}

#[test]
fn per_camera_values_go_out_in_lockstep() {
    let mut c = controller(FaultPolicy::Abort);
    c.bring_up(&modes::preset("60fps").unwrap()).unwrap();
    let values: Vec<(u8, u32)> = (0..54u8).map(|cam| (cam, 400 + u32::from(cam))).collect();
    let before = c.bus().now();
    c.write_each(reg::COARSE_INTEGRATION_TIME, &values).unwrap();
    assert_eq!(
        c.bus().now() - before,
        model_bus_time(&[(reg::COARSE_INTEGRATION_TIME, 0)])
    );
    for cam in [0usize, 17, 53] {
        let got = c
            .bus()
            .sensor(cam)
            .unwrap()
            .registers()
            .get(reg::COARSE_INTEGRATION_TIME);
        assert_eq!(got, 400 + cam as u32);
    }
    c.verify(reg::COARSE_INTEGRATION_TIME, 400).unwrap_err();
}
