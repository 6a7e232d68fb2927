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
    assert_eq!(frames[1].timing.coarse, 400);
    assert_eq!(frames[1].timing.analogue_gain, 256);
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
