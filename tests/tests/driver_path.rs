//! The firmware's hardware path, end to end against simulated buses: 54 buses, one thread each
//! (as `/dev/i2c-N` adapters on the board beside the FPGA), every transaction through the
//! embedded-hal sensor driver, the array brought up and then driven by the command server
//! exactly as the host drives it. Each simulated bus keeps its own clock, so the start spread
//! the master measures is the buses' own: their masters' jitter, an injected 50 us late start
//! and a sensor that stretches the clock all show in it, and the sensors' own frame starts
//! agree with what the master measured.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::num::NonZeroU32;

use ccs::reg;
use firmware_shim::bringup::{ArrayController, FaultPolicy};
use firmware_shim::driver::Sensor as Driver;
use firmware_shim::parallel::first;
use firmware_shim::server::CommandServer;
use firmware_shim::sim::{SimArray, SimLane};
use firmware_shim::threaded::ThreadedI2c;
use fpga_proto::wire::control::{
    CameraValue, ReadRegister, Request, RequestFrame, ResponseBody, ResponseFrame, Status, Target,
    WriteRegisterEach,
};
use sensor_sim::{Event, Sensor, SensorConfig, SimTime, modes};

type Master = ThreadedI2c<SimLane, SimLane, SimLane>;

/// `n` simulated buses, each master within `jitter` of the common start, sensor `i` configured
/// by `config(i)`.
fn lanes(n: usize, jitter_ns: u64, config: impl Fn(usize) -> SensorConfig) -> Vec<SimLane> {
    (0..n)
        .map(|i| {
            let lane = SimLane::new(i, Sensor::new(config(i)));
            lane.set_start_jitter(SimTime::from_ns(jitter_ns), 11);
            lane
        })
        .collect()
}

fn master(lanes: &[SimLane]) -> Master {
    let drivers = lanes
        .iter()
        .map(|l| {
            (
                Driver::new(l.clone(), l.clone(), ccs::DEFAULT_I2C_ADDRESS),
                l.clone(),
            )
        })
        .collect();
    ThreadedI2c::new(drivers, Box::new(|| 0), 0)
}

/// When each sensor started its first frame, from the sensors themselves.
fn first_frames(lanes: &[SimLane]) -> Vec<SimTime> {
    let until = lanes.iter().map(SimLane::now).max().unwrap() + SimTime::from_ms(40);
    lanes
        .iter()
        .map(|l| {
            l.with_slot(|slot| {
                let events = slot.sensor.as_mut().unwrap().run_until(until);
                events
                    .iter()
                    .find_map(|e| match e {
                        Event::FrameStart(f) if f.index == 0 => Some(f.start()),
                        _ => None,
                    })
                    .expect("every sensor streams")
            })
        })
        .collect()
}

fn spread(times: &[SimTime]) -> SimTime {
    *times.iter().max().unwrap() - *times.iter().min().unwrap()
}

#[test]
fn the_driver_path_brings_up_54_buses_and_measures_how_far_apart_they_started() {
    let lanes = lanes(54, 1_000, |_| SensorConfig::default());
    let mut c = ArrayController::new(
        master(&lanes),
        first(54),
        ccs::DEFAULT_I2C_ADDRESS,
        FaultPolicy::Abort,
    );
    let table = modes::preset("60fps").unwrap();
    assert_eq!(c.bring_up(&table).unwrap(), first(54));
    let measured = c.bus().stream_on_spread().expect("a stream-on was written");
    assert_eq!(measured.buses, 54);
    // Measured, not zero: 54 masters each up to 1 us late.
    assert!(measured.ns() > 0 && measured.ns() <= 1_000, "{measured:?}");
    // The sensors' own first frames spread as the master measured (to the clocks' 1 ns).
    let truth = spread(&first_frames(&lanes));
    assert!(
        truth.as_ps().abs_diff(measured.ns() * 1_000) <= 1_000,
        "sensors {truth} against measured {} ns",
        measured.ns()
    );
    // The driver path programs every sensor exactly as the one-clock simulated master does.
    let mut reference = ArrayController::new(
        SimArray::new(1, SensorConfig::default()),
        1,
        ccs::DEFAULT_I2C_ADDRESS,
        FaultPolicy::Abort,
    );
    reference.bring_up(&table).unwrap();
    let want = reference.bus().sensor(0).unwrap().registers().clone();
    for (i, lane) in lanes.iter().enumerate() {
        lane.with_slot(|slot| {
            let regs = slot.sensor.as_ref().unwrap().registers();
            for (r, _) in &table {
                assert_eq!(regs.get(*r), want.get(*r), "camera {i} {}", r.name);
            }
        });
    }
}

#[test]
fn a_late_bus_and_a_stretching_sensor_show_in_the_measured_spread() {
    let lanes = lanes(54, 1_000, |i| SensorConfig {
        clock_stretch: if i == 3 {
            SimTime::from_us(20)
        } else {
            SimTime::ZERO
        },
        ..SensorConfig::default()
    });
    lanes[7].with_slot(|s| s.start_delay = SimTime::from_us(50));
    let mut c = ArrayController::new(
        master(&lanes),
        first(54),
        ccs::DEFAULT_I2C_ADDRESS,
        FaultPolicy::Abort,
    );
    c.bring_up(&modes::preset("230fps").unwrap()).unwrap();
    let measured = c.bus().stream_on_spread().unwrap();
    assert!(measured.ns() >= 50_000, "{measured:?}");
    assert_eq!(measured.latest, 7);
    let starts = first_frames(&lanes);
    let others: Vec<SimTime> = (0..54)
        .filter(|i| *i != 3 && *i != 7)
        .map(|i| starts[i])
        .collect();
    let earliest = *others.iter().min().unwrap();
    let lag = |i: usize| (starts[i] - earliest).as_secs_f64() * 1e6;
    // Camera 7 starts every transaction 50 us late. Camera 3 holds SCL 20 us after each
    // written byte: that lengthens its transactions but not its start, which is the stream-on
    // byte's acknowledge.
    assert!((50.0..=51.0).contains(&lag(7)), "camera 7 {} us", lag(7));
    assert!(lag(3) <= 1.0, "camera 3 {} us", lag(3));
    assert!(spread(&others) <= SimTime::from_us(1));

    // Stretching alone: the master sees bus 3 end 20 us after the rest (its bound on the
    // skew is conservative); the sensors themselves started within the jitter.
    let lanes = self::lanes(6, 1_000, |i| SensorConfig {
        clock_stretch: if i == 3 {
            SimTime::from_us(20)
        } else {
            SimTime::ZERO
        },
        ..SensorConfig::default()
    });
    let mut c = ArrayController::new(
        master(&lanes),
        first(6),
        ccs::DEFAULT_I2C_ADDRESS,
        FaultPolicy::Abort,
    );
    c.bring_up(&modes::preset("230fps").unwrap()).unwrap();
    let measured = c.bus().stream_on_spread().unwrap();
    assert_eq!(measured.latest, 3);
    assert!(
        measured.end_ns >= 20_000 && measured.start_ns <= 1_000,
        "{measured:?}"
    );
    assert!(spread(&first_frames(&lanes)) <= SimTime::from_us(1));
}

fn ask(s: &mut CommandServer<Master>, id: u32, request: Request) -> ResponseFrame {
    let mut bytes = Vec::new();
    RequestFrame {
        id: NonZeroU32::new(id).unwrap(),
        request,
    }
    .emit(&mut bytes)
    .unwrap();
    ResponseFrame::parse(&s.handle(&bytes).unwrap()).unwrap()
}

#[test]
fn the_command_server_drives_the_array_through_the_driver_path() {
    let lanes = lanes(6, 1_000, |_| SensorConfig::default());
    // A glitch on bus 4: its first data write is refused once, and retried.
    lanes[4].with_slot(|s| s.nack_next = 1);
    let mut c = ArrayController::new(
        master(&lanes),
        first(6),
        ccs::DEFAULT_I2C_ADDRESS,
        FaultPolicy::Abort,
    );
    c.identify().unwrap();
    c.software_reset().unwrap();
    c.write_table(&modes::preset("230fps").unwrap()).unwrap();
    assert_eq!(c.nack_retries(), 1);
    let mut s = CommandServer::new(c.destroy(), ccs::DEFAULT_I2C_ADDRESS, first(6), 0);
    // Per-camera exposure, as the host's replan writes it; read back.
    let values = (0..6)
        .map(|camera| CameraValue {
            camera,
            value: 100 + u32::from(camera),
        })
        .collect();
    let r = ask(
        &mut s,
        1,
        Request::WriteRegisterEach(WriteRegisterEach {
            addr: reg::COARSE_INTEGRATION_TIME.addr,
            width: 2,
            values,
        }),
    );
    assert_eq!(r.status, Status::Ok);
    let r = ask(
        &mut s,
        2,
        Request::ReadRegister(ReadRegister {
            target: Target::All,
            addr: reg::COARSE_INTEGRATION_TIME.addr,
            width: 2,
        }),
    );
    let ResponseBody::Cameras(read) = r.body else {
        panic!("{r:?}")
    };
    let got: Vec<u32> = read.results.iter().map(|x| x.value).collect();
    assert_eq!(got, vec![100, 101, 102, 103, 104, 105]);
    assert_eq!(
        ask(&mut s, 3, Request::StreamStart(Target::All)).status,
        Status::Ok
    );
    assert_eq!(s.streaming(), first(6));
    let on = s.bus().stream_on_spread().unwrap();
    assert!(on.buses == 6 && on.ns() <= 1_000, "{on:?}");
    assert_eq!(
        ask(&mut s, 4, Request::StreamStop(Target::All)).status,
        Status::Ok
    );
    assert_eq!(s.streaming(), 0);
    // The buses come back from their threads with the sensors as the requests left them.
    let back = s.destroy().destroy();
    assert_eq!(back.len(), 6);
    for lane in &lanes {
        lane.with_slot(|slot| {
            let sensor = slot.sensor.as_mut().unwrap();
            let t = sensor.registers().get(reg::COARSE_INTEGRATION_TIME);
            assert!((100..106).contains(&t));
            sensor.run_until(SimTime::from_ms(200));
            assert!(!sensor.is_streaming(), "stopped at the end of its frame");
        });
    }
}
