//! The sensor driver byte by byte against scripted buses (embedded-hal-mock, `eh1`), every mock
//! checked with `.done()`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use ccs::reg;
use embedded_hal::i2c::{ErrorKind, NoAcknowledgeSource};
use embedded_hal_mock::eh1::delay::{CheckedDelay, NoopDelay, Transaction as Delay};
use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as Pin};
use embedded_hal_mock::eh1::i2c::{Mock as I2cMock, Transaction as I2c};
use firmware_shim::driver::{Error, Sensor};

const A: u8 = 0x10;

#[test]
fn identify_reads_sensor_model_id() {
    let mut bus = I2cMock::new(&[I2c::write_read(A, vec![0x00, 0x16], vec![0x02, 0x14])]);
    let mut s = Sensor::new(bus.clone(), NoopDelay::new(), A);
    assert_eq!(s.identify().unwrap(), 0x0214);
    let (_, _) = s.destroy();
    bus.done();
}

#[test]
fn a_wrong_part_is_named() {
    let mut bus = I2cMock::new(&[I2c::write_read(A, vec![0x00, 0x16], vec![0x02, 0x19])]);
    let mut s = Sensor::new(bus.clone(), NoopDelay::new(), A);
    let e = s.identify().unwrap_err();
    assert_eq!(
        e,
        Error::WrongModel {
            found: 0x0219,
            expected: 0x0214
        }
    );
    assert!(e.to_string().contains("0x0219"), "{e}");
    bus.done();
}

#[test]
fn nack_names_the_register() {
    let nack = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data);
    let mut bus = I2cMock::new(&[I2c::write(A, vec![0x03, 0x40, 0x0D, 0x05]).with_error(nack)]);
    let mut s = Sensor::new(bus.clone(), NoopDelay::new(), A);
    let e = s.write(reg::FRAME_LENGTH_LINES, 3333).unwrap_err();
    assert_eq!(
        e,
        Error::Nack {
            register: 0x0340,
            name: "frame_length_lines"
        }
    );
    assert_eq!(e.register(), Some(0x0340));
    bus.done();
    // Other bus errors are carried through with the register.
    let mut bus = I2cMock::new(&[
        I2c::write(A, vec![0x01, 0x00, 0x01]).with_error(ErrorKind::ArbitrationLoss)
    ]);
    let mut s = Sensor::new(bus.clone(), NoopDelay::new(), A);
    assert!(matches!(
        s.stream_on().unwrap_err(),
        Error::Bus {
            register: 0x0100,
            ..
        }
    ));
    bus.done();
}

#[test]
fn table_writes_big_endian_and_verifies() {
    let table = [(reg::LINE_LENGTH_PCK, 4608), (reg::BINNING_MODE, 1)];
    let mut bus = I2cMock::new(&[
        I2c::write(A, vec![0x03, 0x42, 0x12, 0x00]),
        I2c::write_read(A, vec![0x03, 0x42], vec![0x12, 0x00]),
        I2c::write(A, vec![0x09, 0x00, 0x01]),
        I2c::write_read(A, vec![0x09, 0x00], vec![0x00]),
    ]);
    let mut s = Sensor::new(bus.clone(), NoopDelay::new(), A);
    let e = s.write_table(&table, true).unwrap_err();
    assert_eq!(
        e,
        Error::Verify {
            register: 0x0900,
            name: "binning_mode",
            wrote: 1,
            read: 0
        }
    );
    bus.done();
}

#[test]
fn exposure_and_gain_go_in_one_grouped_hold() {
    let mut bus = I2cMock::new(&[
        I2c::write(A, vec![0x01, 0x04, 0x01]),
        I2c::write(A, vec![0x02, 0x02, 0x03, 0xE8]),
        I2c::write(A, vec![0x02, 0x04, 0x01, 0x80]),
        I2c::write(A, vec![0x01, 0x04, 0x00]),
    ]);
    let mut s = Sensor::new(bus.clone(), NoopDelay::new(), A);
    s.set_exposure_and_gain(1000, 384).unwrap();
    bus.done();
}

#[test]
fn power_up_drives_xclr_with_the_delays_then_resets() {
    let mut xclr = PinMock::new(&[Pin::set(State::Low), Pin::set(State::High)]);
    let delay = CheckedDelay::new(&[
        Delay::delay_us(1_000),
        Delay::delay_us(2_000),
        Delay::delay_us(1_000),
    ]);
    let bus = I2cMock::new(&[
        I2c::write(A, vec![0x01, 0x03, 0x01]),
        I2c::write(A, vec![0x01, 0x00, 0x00]),
    ]);
    let mut s = Sensor::new(bus, delay, A);
    s.power_up(&mut xclr).unwrap();
    s.software_reset().unwrap();
    s.stream_off().unwrap();
    // destroy() gives the bus and the delay back; every expectation was met.
    let (mut bus, mut delay) = s.destroy();
    bus.done();
    delay.done();
    xclr.done();
}

/// The threaded master on the host's clock, each bus scripted: the lockstep bring-up puts the
/// same driver-encoded bytes on every bus, a NACK on one bus is retried on that bus only, and
/// the master reports how far apart the threads really started.
#[test]
fn the_threaded_master_drives_scripted_buses_through_the_driver() {
    use firmware_shim::bringup::{ArrayController, FaultPolicy};
    use firmware_shim::threaded::{HostClock, ThreadedI2c};
    let nack = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data);
    let script = |bus: usize| {
        let mut t = vec![
            I2c::write_read(A, vec![0x00, 0x16], vec![0x02, 0x14]),
            I2c::write(A, vec![0x01, 0x03, 0x01]),
            I2c::write(A, vec![0x02, 0x02, 0x01, 0x2C]),
        ];
        if bus == 2 {
            // Refused once, then taken.
            t.insert(
                2,
                I2c::write(A, vec![0x02, 0x02, 0x01, 0x2C]).with_error(nack),
            );
        }
        t.push(I2c::write(A, vec![0x01, 0x00, 0x01]));
        t
    };
    let mocks: Vec<I2cMock> = (0..4).map(|b| I2cMock::new(&script(b))).collect();
    let clock = HostClock::new();
    let mut now = clock;
    let buses = mocks
        .iter()
        .map(|m| (Sensor::new(m.clone(), NoopDelay::new(), A), clock))
        .collect();
    let master = ThreadedI2c::new(
        buses,
        Box::new(move || firmware_shim::threaded::BusClock::now_ns(&mut now)),
        200_000,
    );
    let mut c = ArrayController::new(master, 0b1111, A, FaultPolicy::Abort);
    c.identify().unwrap();
    c.software_reset().unwrap();
    c.write(reg::COARSE_INTEGRATION_TIME, 300).unwrap();
    assert_eq!(c.nack_retries(), 1);
    c.stream_on().unwrap();
    let spread = c.bus().stream_on_spread().unwrap();
    assert_eq!(spread.buses, 4);
    // Real threads on this host: whatever they measured, it is a measurement of four buses
    // (printed for the record; no timing bound in a test).
    println!("host threads started {} ns apart", spread.start_ns);
    for (sensor, _) in c.destroy().destroy() {
        let (_, _) = sensor.destroy();
    }
    for mut m in mocks {
        m.done();
    }
}
