//! The same driver against a simulated sensor: power-up on XCLR with its delays in simulated
//! time, identity, a verified mode table, grouped exposure and gain, streaming.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::cell::RefCell;
use std::rc::Rc;

use ccs::reg;
use firmware_shim::driver::{Error, Sensor as Driver};
use firmware_shim::sim::{SimArray, SimBus, SimDelay, SimXclr};
use sensor_sim::{Event, SensorConfig, SimTime, modes};

#[test]
fn bring_up_one_sensor_through_embedded_hal() {
    let array = Rc::new(RefCell::new(SimArray::new(1, SensorConfig::default())));
    let mut xclr = SimXclr::new(array.clone(), 0);
    let mut d = Driver::new(
        SimBus::new(array.clone(), 0),
        SimDelay::new(array.clone()),
        0x10,
    );
    d.power_up(&mut xclr).unwrap();
    assert_eq!(
        array.borrow().now(),
        SimTime::from_ms(3),
        "1 ms low + 2 ms before the first transaction"
    );
    assert_eq!(d.identify().unwrap(), 0x0214);
    d.software_reset().unwrap();
    d.write_table(&modes::preset("60fps").unwrap(), true)
        .unwrap();
    d.set_exposure_and_gain(400, 256).unwrap();
    d.stream_on().unwrap();
    let on = array.borrow().now();
    d.wait_first_frame(100).unwrap();
    // 60fps frames are 1666 lines x 10 us: the first ends ~7.7 ms (768 lines) after its start.
    let waited = array.borrow().now() - on;
    assert!(
        waited > SimTime::from_ms(7) && waited < SimTime::from_ms(10),
        "{waited}"
    );
    let now = array.borrow().now();
    let events = array.borrow_mut().run_until(now + SimTime::from_ms(60));
    let frames: Vec<_> = events
        .iter()
        .filter_map(|(_, e)| {
            if let Event::FrameStart(f) = e {
                Some(f.clone())
            } else {
                None
            }
        })
        .collect();
    assert!(frames.len() >= 3);
    // The grouped exposure write before stream-on applies from the first frame.
    assert_eq!(frames[0].timing.coarse, 400);
    assert_eq!(frames[0].timing.analogue_gain, 256);
    assert_eq!(
        array
            .borrow()
            .sensor(0)
            .unwrap()
            .registers()
            .get(reg::LINE_LENGTH_PCK),
        2304
    );
}

#[test]
fn held_in_reset_the_sensor_does_not_answer() {
    let array = Rc::new(RefCell::new(SimArray::new(1, SensorConfig::default())));
    let mut xclr = SimXclr::new(array.clone(), 0);
    embedded_hal::digital::OutputPin::set_low(&mut xclr).unwrap();
    let mut d = Driver::new(
        SimBus::new(array.clone(), 0),
        SimDelay::new(array.clone()),
        0x10,
    );
    assert!(matches!(
        d.identify(),
        Err(Error::Nack {
            register: 0x0016,
            ..
        })
    ));
    embedded_hal::digital::OutputPin::set_high(&mut xclr).unwrap();
    assert_eq!(d.identify().unwrap(), 0x0214);
}

#[test]
fn no_frames_is_a_timeout_naming_frame_count() {
    let array = Rc::new(RefCell::new(SimArray::new(1, SensorConfig::default())));
    let mut d = Driver::new(
        SimBus::new(array.clone(), 0),
        SimDelay::new(array.clone()),
        0x10,
    );
    // Never started: frame_count stays 0xFF.
    let e = d.wait_first_frame(20).unwrap_err();
    assert!(
        matches!(
            e,
            Error::Timeout {
                register: 0x0005,
                waited_ms: 20,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("frame_count"));
}
