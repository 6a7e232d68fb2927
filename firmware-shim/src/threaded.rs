//! The parallel master over N independent `embedded_hal::i2c::I2c` buses, one thread per bus:
//! how a board beside the FPGA drives the array through Linux `/dev/i2c-N` adapters
//! (`linux-embedded-hal`'s `I2cdev`), and how the same path runs against simulated buses that
//! keep their own clocks ([`crate::sim::SimLane`]).
//!
//! Every bus is owned by one worker thread through the sensor driver ([`crate::driver::Sensor`]:
//! its encoder, its error classification). A lockstep transaction is handed to every selected
//! worker with one start instant on the shared timebase ([`BusClock`]); each waits for it
//! (sleeping, then spinning the last stretch), runs its transaction and reports when it really
//! started and ended. So the spread between buses is measured, not assumed: the last one is in
//! [`ThreadedI2c::last_spread`], and that of the last stream-on (a `mode_select = 1` write) in
//! [`ThreadedI2c::stream_on_spread`].

use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;

use crate::driver::{Error, Sensor};
use crate::parallel::{Lockstep, ParallelI2c, bits};

/// The time a bus's worker sees: nanoseconds since an epoch all the buses share.
pub trait BusClock: Send + 'static {
    /// Now.
    fn now_ns(&mut self) -> u64;
    /// Return at `t` (at once if it has passed). This is where a bus's master starts late:
    /// thread wake-up on a host, the master's own lag in simulation.
    fn wait_until_ns(&mut self, t: u64);
}

/// The host's monotonic clock from one epoch (copy it to every bus): waits sleep until
/// [`SPIN_NS`] before the instant, then spin.
#[derive(Debug, Clone, Copy)]
pub struct HostClock {
    epoch: Instant,
}

/// How long before a start instant a [`HostClock`] stops sleeping and spins.
pub const SPIN_NS: u64 = 300_000;

impl HostClock {
    /// A clock whose epoch is now.
    pub fn new() -> Self {
        Self {
            epoch: Instant::now(),
        }
    }
}

impl Default for HostClock {
    fn default() -> Self {
        Self::new()
    }
}

impl BusClock for HostClock {
    fn now_ns(&mut self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    fn wait_until_ns(&mut self, t: u64) {
        loop {
            let now = self.now_ns();
            if now >= t {
                return;
            }
            if t - now > SPIN_NS {
                std::thread::sleep(Duration::from_nanos(t - now - SPIN_NS));
            } else {
                std::hint::spin_loop();
            }
        }
    }
}

/// How far apart the buses ran one lockstep transaction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Spread {
    /// Buses that ran it.
    pub buses: u32,
    /// Latest start minus earliest start, ns.
    pub start_ns: u64,
    /// Latest end minus earliest end, ns (a sensor acts on the last byte's acknowledge, just
    /// before the end).
    pub end_ns: u64,
    /// The bus that ended last.
    pub latest: u8,
}

impl Spread {
    /// The larger of the start and end spreads: what bounds the sensors' start skew.
    pub fn ns(&self) -> u64 {
        self.start_ns.max(self.end_ns)
    }
}

/// The bus-free time the master keeps between transactions on the timebase, ns (the CCI
/// standard-mode t_BUF).
pub const BUS_FREE_NS: u64 = 4_700;

#[derive(Debug)]
enum Job {
    Write(Vec<u8>),
    Read {
        index: u16,
        len: usize,
    },
    /// Is the bus usable (a read of the model id that is answered, or refused, but not a bus
    /// error)?
    Probe,
}

#[derive(Debug)]
struct Task {
    job: Job,
    at_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Ack,
    Nack,
    Fault,
}

#[derive(Debug)]
struct Done {
    bus: usize,
    outcome: Outcome,
    data: [u8; 4],
    started_ns: u64,
    ended_ns: u64,
}

fn outcome<E>(r: Result<(), Error<E>>) -> Outcome {
    match r {
        Ok(()) => Outcome::Ack,
        Err(Error::Nack { .. }) => Outcome::Nack,
        Err(_) => Outcome::Fault,
    }
}

fn work<B, D, C>(
    bus: usize,
    mut sensor: Sensor<B, D>,
    mut clock: C,
    tasks: Receiver<Task>,
    done: Sender<Done>,
) -> (Sensor<B, D>, C)
where
    B: I2c,
    D: DelayNs,
    C: BusClock,
{
    while let Ok(task) = tasks.recv() {
        clock.wait_until_ns(task.at_ns);
        let started_ns = clock.now_ns();
        let mut data = [0u8; 4];
        let outcome = match task.job {
            Job::Write(bytes) => outcome(sensor.write_raw(&bytes)),
            Job::Read { index, len } => {
                let len = len.clamp(1, 4);
                outcome(sensor.read_raw(index, &mut data[..len]))
            }
            Job::Probe => {
                match outcome(sensor.read_raw(ccs::reg::SENSOR_MODEL_ID.addr, &mut data[..2])) {
                    Outcome::Fault => Outcome::Fault,
                    _ => Outcome::Ack,
                }
            }
        };
        let ended_ns = clock.now_ns();
        let report = Done {
            bus,
            outcome,
            data,
            started_ns,
            ended_ns,
        };
        if done.send(report).is_err() {
            break;
        }
    }
    (sensor, clock)
}

/// [`ParallelI2c`] over one thread per bus.
pub struct ThreadedI2c<B, D, C> {
    tasks: Vec<Sender<Task>>,
    done: Receiver<Done>,
    workers: Vec<JoinHandle<(Sensor<B, D>, C)>>,
    now: Box<dyn FnMut() -> u64 + Send>,
    lead_ns: u64,
    free_at_ns: u64,
    last: Spread,
    stream_on: Option<Spread>,
}

impl<B, D, C> std::fmt::Debug for ThreadedI2c<B, D, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ThreadedI2c")
            .field("buses", &self.tasks.len())
            .field("lead_ns", &self.lead_ns)
            .field("last", &self.last)
            .finish_non_exhaustive()
    }
}

impl<B, D, C> ThreadedI2c<B, D, C>
where
    B: I2c + Send + 'static,
    D: DelayNs + Send + 'static,
    C: BusClock,
{
    /// One worker per `(driver, clock)`, bus `i` being the `i`-th (at most 64). `now` reads
    /// the shared timebase for the master; each lockstep transaction starts `lead_ns` after
    /// the buses are free and `now` (time for every worker to be woken and waiting: a few
    /// hundred microseconds on a host, 0 in simulation).
    pub fn new(
        buses: Vec<(Sensor<B, D>, C)>,
        now: Box<dyn FnMut() -> u64 + Send>,
        lead_ns: u64,
    ) -> Self {
        let (done_tx, done) = channel();
        let mut tasks = Vec::new();
        let mut workers = Vec::new();
        for (i, (sensor, clock)) in buses.into_iter().take(64).enumerate() {
            let (tx, rx) = channel();
            let done_tx = done_tx.clone();
            tasks.push(tx);
            workers.push(std::thread::spawn(move || {
                work(i, sensor, clock, rx, done_tx)
            }));
        }
        Self {
            tasks,
            done,
            workers,
            now,
            lead_ns,
            free_at_ns: 0,
            last: Spread::default(),
            stream_on: None,
        }
    }

    /// How far apart the buses ran the last lockstep transaction.
    pub fn last_spread(&self) -> Spread {
        self.last
    }

    /// How far apart the buses ran the last stream-on (`mode_select = 1`) write, if any.
    pub fn stream_on_spread(&self) -> Option<Spread> {
        self.stream_on
    }

    /// Stop the workers and give every bus's driver and clock back, in bus order.
    pub fn destroy(self) -> Vec<(Sensor<B, D>, C)> {
        drop(self.tasks);
        self.workers
            .into_iter()
            .filter_map(|w| w.join().ok())
            .collect()
    }

    fn lockstep(&mut self, mask: u64, mut job: impl FnMut(usize) -> Job) -> (Lockstep, Vec<Done>) {
        let at_ns = self.free_at_ns.max((self.now)()) + self.lead_ns;
        let mut sent = 0;
        let mut result = Lockstep::default();
        for bus in bits(mask) {
            let Some(tx) = self.tasks.get(bus) else {
                continue;
            };
            let task = Task {
                job: job(bus),
                at_ns,
            };
            if tx.send(task).is_ok() {
                sent += 1;
            } else {
                // The worker is gone (it panicked): the bus cannot run anything.
                result.faulted |= 1 << bus;
            }
        }
        let mut reports = Vec::with_capacity(sent);
        while reports.len() < sent {
            match self.done.recv() {
                Ok(d) => reports.push(d),
                Err(_) => break,
            }
        }
        let mut spread = Spread {
            buses: reports.len() as u32,
            ..Spread::default()
        };
        if let (Some(first_start), Some(last_start), Some(first_end), Some(last)) = (
            reports.iter().map(|d| d.started_ns).min(),
            reports.iter().map(|d| d.started_ns).max(),
            reports.iter().map(|d| d.ended_ns).min(),
            reports.iter().max_by_key(|d| d.ended_ns),
        ) {
            spread.start_ns = last_start - first_start;
            spread.end_ns = last.ended_ns - first_end;
            spread.latest = last.bus as u8;
            self.free_at_ns = last.ended_ns + BUS_FREE_NS;
        }
        for d in &reports {
            let bit = 1u64 << d.bus;
            match d.outcome {
                Outcome::Ack => result.acked |= bit,
                Outcome::Nack => result.nacked |= bit,
                Outcome::Fault => result.faulted |= bit,
            }
        }
        // Buses whose worker died before answering.
        let answered = reports.iter().fold(0u64, |m, d| m | 1 << d.bus);
        result.faulted |= mask & !answered & crate::parallel::first(self.tasks.len());
        self.last = spread;
        (result, reports)
    }
}

fn is_stream_on(bytes: &[u8]) -> bool {
    let mode_select = ccs::reg::MODE_SELECT.addr.to_be_bytes();
    matches!(bytes, [hi, lo, v] if [*hi, *lo] == mode_select && *v & 1 == 1)
}

impl<B, D, C> ParallelI2c for ThreadedI2c<B, D, C>
where
    B: I2c + Send + 'static,
    D: DelayNs + Send + 'static,
    C: BusClock,
{
    fn buses(&self) -> usize {
        self.tasks.len()
    }

    fn write_all(&mut self, mask: u64, _address: u8, bytes: &[u8]) -> Lockstep {
        let (r, _) = self.lockstep(mask, |_| Job::Write(bytes.to_vec()));
        if is_stream_on(bytes) {
            self.stream_on = Some(self.last);
        }
        r
    }

    fn write_each(&mut self, _address: u8, writes: &[(u8, &[u8])]) -> Lockstep {
        let mask = writes.iter().fold(0u64, |m, (c, _)| m | 1 << c);
        let (r, _) = self.lockstep(mask, |bus| {
            let bytes = writes
                .iter()
                .find(|(c, _)| usize::from(*c) == bus)
                .map_or(&[][..], |(_, b)| *b);
            Job::Write(bytes.to_vec())
        });
        r
    }

    fn read_all(
        &mut self,
        mask: u64,
        _address: u8,
        index: u16,
        len: usize,
        out: &mut [[u8; 4]],
    ) -> Lockstep {
        let (r, reports) = self.lockstep(mask, |_| Job::Read { index, len });
        for d in reports {
            if let Some(slot) = out.get_mut(d.bus) {
                *slot = d.data;
            }
        }
        r
    }

    fn delay_us(&mut self, us: u32) {
        self.free_at_ns = self.free_at_ns.max((self.now)()) + u64::from(us) * 1_000;
    }

    /// The adapters behind `I2c` recover their own buses (Linux's i2c core runs the nine-clock
    /// recovery where the adapter supports it); this asks whether `bus` is usable now.
    fn recover(&mut self, bus: usize) -> bool {
        if bus >= self.tasks.len() {
            return false;
        }
        let (r, _) = self.lockstep(1 << bus, |_| Job::Probe);
        r.acked >> bus & 1 == 1
    }
}
