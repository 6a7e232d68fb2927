//! Simulated peripherals backed by `sensor-sim`: the parallel master over one simulated bus per
//! sensor ([`SimArray`]), and `embedded-hal` `I2c` and `DelayNs` for one bus ([`SimBus`],
//! [`SimDelay`]) sharing the array's simulated time.
//!
//! Time advances by the exact bus timing of `sensor-sim`'s CCI model: a lockstep transaction
//! starts on every selected bus at the array's current time, and the next one may start when
//! the longest has ended and the bus-free time has passed. Faults are injected per bus: a missing
//! sensor, one that stops acknowledging at a register, and SDA held low (cleared by the
//! nine-clock recovery).
//!
//! One file, long: the simulated I2C buses, delay and reset lines implement embedded-hal's traits together, over one shared array.

use std::cell::RefCell;
use std::rc::Rc;

use embedded_hal::i2c::{ErrorKind, ErrorType, NoAcknowledgeSource, Operation};
use sensor_sim::sensor::{Event, I2cError, Op};
use sensor_sim::{Sensor, SensorConfig, SimTime, cci};

use crate::parallel::{Lockstep, ParallelI2c, bits};

/// One bus of the simulated array.
#[derive(Debug)]
pub struct Slot {
    /// The sensor on it, or none (a missing camera).
    pub sensor: Option<Sensor>,
    /// SDA is held low: every transaction fails until a recovery.
    pub sda_stuck: bool,
    /// SDA is shorted low: recovery does not help.
    pub sda_shorted: bool,
    /// The sensor stops acknowledging when a write reaches this register index.
    pub nack_at: Option<u16>,
    /// The next this many register writes (with data) are not acknowledged, then all are
    /// again: a transient fault that a retry gets past.
    pub nack_next: u32,
    /// XCLR is low: the sensor is held in reset and answers nothing.
    pub in_reset: bool,
    /// This bus's master starts every lockstep transaction this much late (fault injection:
    /// a camera whose stream-on, and so every frame, comes late).
    pub start_delay: SimTime,
}

impl Slot {
    /// A bus with `sensor` on it and no faults.
    pub fn new(sensor: Sensor) -> Self {
        Self {
            sensor: Some(sensor),
            sda_stuck: false,
            sda_shorted: false,
            nack_at: None,
            nack_next: 0,
            in_reset: false,
            start_delay: SimTime::ZERO,
        }
    }

    /// Run one transaction starting at `start`, with this bus's faults; returns whether it
    /// succeeded and when the master's STOP completed.
    fn run(&mut self, start: SimTime, address: u8, ops: &mut [Op<'_>]) -> (Outcome, SimTime) {
        let slot = self;
        if slot.sda_stuck || slot.sda_shorted {
            // The master sees SDA low at START: it cannot take the bus.
            return (Outcome::Fault, start + cci::START);
        }
        // Only data bytes reach a register: a write whose data spans `nack_at` (the index
        // write before a read carries none).
        let mut writes_nack_register = slot.nack_at.is_some_and(|r| {
            ops.iter().any(|op| {
                matches!(op, Op::Write(b) if b.len() > 2 && {
                    let start = u16::from_be_bytes([b[0], b[1]]);
                    r.wrapping_sub(start) < (b.len() - 2) as u16
                })
            })
        });
        if slot.nack_next > 0
            && ops
                .iter()
                .any(|op| matches!(op, Op::Write(b) if b.len() > 2))
        {
            slot.nack_next -= 1;
            writes_nack_register = true;
        }
        let Some(sensor) = slot.sensor.as_mut().filter(|_| !slot.in_reset) else {
            // Nobody acknowledges the address byte.
            return (Outcome::Nack, start + cci::START + cci::BYTE + cci::STOP);
        };
        if writes_nack_register {
            // The sensor acknowledges its address and the index, then not the data byte.
            return (
                Outcome::Nack,
                start + cci::START + SimTime(4 * cci::BYTE.as_ps()) + cci::STOP,
            );
        }
        match sensor.transaction(start, address, ops) {
            Ok(end) => (Outcome::Ack, end),
            Err(I2cError::Nack { end, .. }) => (Outcome::Nack, end),
        }
    }
}

/// Bus counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimStats {
    /// Lockstep transactions run.
    pub transactions: u64,
    /// Recoveries run.
    pub recoveries: u64,
}

/// The array's buses and their sensors, on one simulated clock.
#[derive(Debug)]
pub struct SimArray {
    slots: Vec<Slot>,
    now: SimTime,
    stats: SimStats,
    /// Largest lag of a bus's master behind the common start of a lockstep transaction.
    jitter: SimTime,
    /// Seed of the jitter.
    seed: u64,
    /// When the trigger line last went high.
    last_trigger: Option<SimTime>,
}

impl SimArray {
    /// `n` sensors, each on its own bus, with the same configuration.
    pub fn new(n: usize, config: SensorConfig) -> Self {
        Self::from_configs(std::iter::repeat_n(config, n))
    }

    /// One bus per configuration, sensor `i` wired as `configs[i]` (at most 64).
    pub fn from_configs(configs: impl IntoIterator<Item = SensorConfig>) -> Self {
        Self {
            slots: configs
                .into_iter()
                .take(64)
                .map(|c| Slot::new(Sensor::new(c)))
                .collect(),
            now: SimTime::ZERO,
            stats: SimStats::default(),
            jitter: SimTime::ZERO,
            seed: 0,
            last_trigger: None,
        }
    }

    /// When the trigger line last went high, if it has.
    pub fn last_trigger(&self) -> Option<SimTime> {
        self.last_trigger
    }

    /// Let each bus's master start a lockstep transaction up to `jitter` after the common
    /// start (uniform, a fresh draw per bus and transaction from `seed`), as the FPGA's
    /// independent I2C masters do; zero (the default) starts them all on the same edge.
    pub fn set_start_jitter(&mut self, jitter: SimTime, seed: u64) {
        self.jitter = jitter;
        self.seed = seed;
    }

    /// When bus `i`'s master starts a lockstep transaction the array starts at `start`.
    fn bus_start(&self, i: usize, start: SimTime) -> SimTime {
        let delay = self.slots.get(i).map_or(SimTime::ZERO, |s| s.start_delay);
        start + delay + lag(self.jitter, self.seed, self.stats.transactions, i)
    }

    /// Simulated time now (when the next transaction may start).
    pub fn now(&self) -> SimTime {
        self.now
    }

    /// Let time pass (a delay).
    pub fn wait(&mut self, d: SimTime) {
        self.now += d;
    }

    /// Counters.
    pub fn stats(&self) -> SimStats {
        self.stats
    }

    /// Bus `i`.
    pub fn slot(&self, i: usize) -> Option<&Slot> {
        self.slots.get(i)
    }

    /// Bus `i`, for fault injection.
    pub fn slot_mut(&mut self, i: usize) -> Option<&mut Slot> {
        self.slots.get_mut(i)
    }

    /// The sensor on bus `i`, if there is one.
    pub fn sensor(&self, i: usize) -> Option<&Sensor> {
        self.slots.get(i).and_then(|s| s.sensor.as_ref())
    }

    /// Run every sensor up to `t`; events tagged with their bus. The buses have been idle
    /// meanwhile, so their clock moves to `t` too: the next transaction starts no earlier
    /// (a command that arrives later than the sensors have run is executed then, not in
    /// their past).
    pub fn run_until(&mut self, t: SimTime) -> Vec<(usize, Event)> {
        self.now = self.now.max(t);
        let mut out = Vec::new();
        for (i, slot) in self.slots.iter_mut().enumerate() {
            if let Some(s) = slot.sensor.as_mut() {
                out.extend(s.run_until(t).into_iter().map(|e| (i, e)));
            }
        }
        out
    }

    /// Run one transaction on bus `i` starting at `start`; returns whether it succeeded and when
    /// the master's STOP completed.
    fn run_on(
        &mut self,
        i: usize,
        start: SimTime,
        address: u8,
        ops: &mut [Op<'_>],
    ) -> (Outcome, SimTime) {
        match self.slots.get_mut(i) {
            Some(slot) => slot.run(start, address, ops),
            None => (Outcome::Fault, start),
        }
    }

    fn lockstep(
        &mut self,
        mask: u64,
        mut each: impl FnMut(&mut Self, usize, SimTime) -> (Outcome, SimTime),
    ) -> Lockstep {
        let start = self.now;
        let mut result = Lockstep::default();
        let mut end = start;
        let n = self.slots.len();
        for i in bits(mask).filter(|&i| i < n) {
            let at = self.bus_start(i, start);
            let (outcome, e) = each(self, i, at);
            end = end.max(e);
            let bit = 1u64 << i;
            match outcome {
                Outcome::Ack => result.acked |= bit,
                Outcome::Nack => result.nacked |= bit,
                Outcome::Fault => result.faulted |= bit,
            }
        }
        self.stats.transactions += 1;
        self.now = end + cci::BUS_FREE;
        result
    }
}

/// A master's lag behind a common start: uniform in `0..=jitter`, a fresh draw per bus and
/// transaction from `seed`.
fn lag(jitter: SimTime, seed: u64, transaction: u64, bus: usize) -> SimTime {
    if jitter == SimTime::ZERO {
        return SimTime::ZERO;
    }
    let h = sensor_sim::optics::mix(
        seed ^ transaction.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (bus as u64) << 56,
    );
    SimTime(h % (jitter.as_ps() + 1))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Ack,
    Nack,
    Fault,
}

impl Outcome {
    /// As an embedded-hal bus reports it.
    fn into_result(self) -> Result<(), SimI2cError> {
        match self {
            Self::Ack => Ok(()),
            Self::Nack => Err(SimI2cError(ErrorKind::NoAcknowledge(
                NoAcknowledgeSource::Unknown,
            ))),
            Self::Fault => Err(SimI2cError(ErrorKind::Bus)),
        }
    }
}

/// embedded-hal's operations as the simulated sensor takes them.
fn sim_ops<'a>(operations: &'a mut [Operation<'_>]) -> Vec<Op<'a>> {
    operations
        .iter_mut()
        .map(|op| match op {
            Operation::Write(b) => Op::Write(b),
            Operation::Read(b) => Op::Read(b),
        })
        .collect()
}

impl ParallelI2c for SimArray {
    fn buses(&self) -> usize {
        self.slots.len()
    }

    fn write_all(&mut self, mask: u64, address: u8, bytes: &[u8]) -> Lockstep {
        self.lockstep(mask, |a, i, start| {
            a.run_on(i, start, address, &mut [Op::Write(bytes)])
        })
    }

    fn write_each(&mut self, address: u8, writes: &[(u8, &[u8])]) -> Lockstep {
        let mask = writes.iter().fold(0u64, |m, (c, _)| m | 1 << c);
        self.lockstep(mask, |a, i, start| {
            let bytes = writes
                .iter()
                .find(|(c, _)| usize::from(*c) == i)
                .map_or(&[][..], |(_, b)| *b);
            a.run_on(i, start, address, &mut [Op::Write(bytes)])
        })
    }

    fn read_all(
        &mut self,
        mask: u64,
        address: u8,
        index: u16,
        len: usize,
        out: &mut [[u8; 4]],
    ) -> Lockstep {
        let len = len.clamp(1, 4);
        let idx = index.to_be_bytes();
        self.lockstep(mask, |a, i, start| {
            let mut buf = [0u8; 4];
            let r = a.run_on(
                i,
                start,
                address,
                &mut [Op::Write(&idx), Op::Read(&mut buf[..len])],
            );
            if let Some(slot) = out.get_mut(i) {
                *slot = buf;
            }
            r
        })
    }

    fn delay_us(&mut self, us: u32) {
        self.wait(SimTime::from_us(u64::from(us)));
    }

    fn has_trigger(&self) -> bool {
        true
    }

    /// The edge leaves the FPGA on its first clock edge (230.4 MHz) at least `delay_ns`
    /// after the buses are idle; each sensor takes it as its wiring says
    /// ([`sensor_sim::Sensor::trigger`]).
    fn fire_trigger(&mut self, mask: u64, delay_ns: u32) -> bool {
        let earliest = self.now + SimTime::from_ns(u64::from(delay_ns));
        let hz = u128::from(crate::instrument::FPGA_CLOCK_HZ);
        let ps = 1_000_000_000_000u128;
        let cycle = (u128::from(earliest.as_ps()) * hz).div_ceil(ps);
        let at = SimTime(u64::try_from((cycle * ps).div_ceil(hz)).unwrap_or(u64::MAX));
        for i in bits(mask) {
            if let Some(s) = self.slots.get_mut(i).and_then(|s| s.sensor.as_mut()) {
                s.trigger(at);
            }
        }
        self.last_trigger = Some(at);
        true
    }

    fn recover(&mut self, bus: usize) -> bool {
        self.stats.recoveries += 1;
        // Nine clocks with SDA released, then a STOP and the bus-free time.
        self.now += SimTime(9 * cci::SCL_PERIOD.as_ps()) + cci::STOP + cci::BUS_FREE;
        match self.slots.get_mut(bus) {
            Some(slot) => {
                slot.sda_stuck = false;
                !slot.sda_shorted
            }
            None => false,
        }
    }
}

/// A simulated array shared by the single-bus peripherals.
pub type SharedArray = Rc<RefCell<SimArray>>;

/// Error of a simulated bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimI2cError(pub ErrorKind);

impl embedded_hal::i2c::Error for SimI2cError {
    fn kind(&self) -> ErrorKind {
        self.0
    }
}

/// `embedded_hal::i2c::I2c` on one bus of a simulated array.
#[derive(Debug, Clone)]
pub struct SimBus {
    array: SharedArray,
    bus: usize,
}

impl SimBus {
    /// Bus `bus` of `array`.
    pub fn new(array: SharedArray, bus: usize) -> Self {
        Self { array, bus }
    }
}

impl ErrorType for SimBus {
    type Error = SimI2cError;
}

impl embedded_hal::i2c::I2c for SimBus {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), Self::Error> {
        let mut ops = sim_ops(operations);
        let mut array = self.array.borrow_mut();
        let start = array.now;
        let (outcome, end) = array.run_on(self.bus, start, address, &mut ops);
        array.now = end + cci::BUS_FREE;
        array.stats.transactions += 1;
        outcome.into_result()
    }
}

/// `embedded_hal::digital::OutputPin` on a sensor's XCLR (reset, active low) line: low holds
/// the sensor in reset (it answers nothing and loses its registers), high releases it.
#[derive(Debug, Clone)]
pub struct SimXclr {
    array: SharedArray,
    bus: usize,
}

impl SimXclr {
    /// The XCLR line of the sensor on bus `bus`.
    pub fn new(array: SharedArray, bus: usize) -> Self {
        Self { array, bus }
    }
}

impl embedded_hal::digital::ErrorType for SimXclr {
    type Error = core::convert::Infallible;
}

impl embedded_hal::digital::OutputPin for SimXclr {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        let mut a = self.array.borrow_mut();
        if let Some(slot) = a.slots.get_mut(self.bus) {
            slot.in_reset = true;
            // Power-on state again: a fresh sensor with the same wiring.
            if let Some(s) = slot.sensor.as_mut() {
                *s = Sensor::new(s.config());
            }
        }
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Self::Error> {
        if let Some(slot) = self.array.borrow_mut().slots.get_mut(self.bus) {
            slot.in_reset = false;
        }
        Ok(())
    }
}

/// `embedded_hal::delay::DelayNs` that advances the array's simulated time.
#[derive(Debug, Clone)]
pub struct SimDelay {
    array: SharedArray,
}

impl SimDelay {
    /// A delay on `array`'s clock.
    pub fn new(array: SharedArray) -> Self {
        Self { array }
    }
}

impl embedded_hal::delay::DelayNs for SimDelay {
    fn delay_ns(&mut self, ns: u32) {
        self.array
            .borrow_mut()
            .wait(SimTime::from_ns(u64::from(ns)));
    }
}

/// One simulated bus with its own clock, safe to hand to a thread of its own: the simulated
/// counterpart of one `/dev/i2c-N` for [`crate::threaded::ThreadedI2c`]. Clones share the bus;
/// the same value serves as the driver's `I2c`, its `DelayNs` and the worker's
/// [`BusClock`](crate::threaded::BusClock).
///
/// Its master lags each lockstep start by the slot's `start_delay` plus a draw within the
/// lane's jitter; its sensor stretches the clock as configured; its faults are the [`Slot`]'s.
#[derive(Debug, Clone)]
pub struct SimLane {
    inner: std::sync::Arc<std::sync::Mutex<LaneState>>,
}

#[derive(Debug)]
struct LaneState {
    slot: Slot,
    now: SimTime,
    bus: usize,
    jitter: SimTime,
    seed: u64,
    starts: u64,
}

impl SimLane {
    /// Bus number `bus` (for the jitter's draws) with `sensor` on it, at time 0.
    pub fn new(bus: usize, sensor: Sensor) -> Self {
        Self {
            inner: std::sync::Arc::new(std::sync::Mutex::new(LaneState {
                slot: Slot::new(sensor),
                now: SimTime::ZERO,
                bus,
                jitter: SimTime::ZERO,
                seed: 0,
                starts: 0,
            })),
        }
    }

    fn state(&self) -> std::sync::MutexGuard<'_, LaneState> {
        // A worker that panicked mid-transaction leaves the state as it was: still usable.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Let this bus's master start each lockstep transaction up to `jitter` late (uniform,
    /// drawn from `seed`).
    pub fn set_start_jitter(&self, jitter: SimTime, seed: u64) {
        let mut s = self.state();
        s.jitter = jitter;
        s.seed = seed;
    }

    /// The bus (its sensor, its faults), for inspection and fault injection.
    pub fn with_slot<R>(&self, f: impl FnOnce(&mut Slot) -> R) -> R {
        f(&mut self.state().slot)
    }

    /// This bus's time now.
    pub fn now(&self) -> SimTime {
        self.state().now
    }
}

impl ErrorType for SimLane {
    type Error = SimI2cError;
}

impl embedded_hal::i2c::I2c for SimLane {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), Self::Error> {
        let mut ops = sim_ops(operations);
        let mut s = self.state();
        let start = s.now;
        let (outcome, end) = s.slot.run(start, address, &mut ops);
        s.now = end + cci::BUS_FREE;
        outcome.into_result()
    }
}

impl embedded_hal::delay::DelayNs for SimLane {
    fn delay_ns(&mut self, ns: u32) {
        let mut s = self.state();
        s.now += SimTime::from_ns(u64::from(ns));
    }
}

impl crate::threaded::BusClock for SimLane {
    fn now_ns(&mut self) -> u64 {
        self.state().now.as_ps() / 1_000
    }

    fn wait_until_ns(&mut self, t: u64) {
        let mut s = self.state();
        let at = s.now.max(SimTime::from_ns(t));
        let late = s.slot.start_delay + lag(s.jitter, s.seed, s.starts, s.bus);
        s.starts += 1;
        s.now = at + late;
    }
}
