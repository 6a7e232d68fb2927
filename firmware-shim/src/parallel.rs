//! The parallel I2C master: the MCAM has one I2C bus per sensor, all clocked by the FPGA from
//! one clock. A lockstep transaction goes out on every selected bus at once, starting on the same
//! SCL edge; equal-length transactions therefore end on the same edge on every bus, which is what
//! starts 54 sensors within one SCL period. Each bus reports its own acknowledge.
//!
//! [`ParallelI2c`] is that master. The simulated one (`sim::SimArray`) drives `sensor-sim`
//! targets on one clock; `threaded::ThreadedI2c` (with `std`) runs one thread per
//! `embedded_hal::i2c::I2c` bus (Linux `/dev/i2c-N`, or simulated buses with their own clocks),
//! each through the sensor driver, and measures how far apart the buses really started.

/// Per-bus outcome of one lockstep transaction: bit `i` for bus `i`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Lockstep {
    /// Buses whose every byte was acknowledged.
    pub acked: u64,
    /// Buses where a byte was not acknowledged.
    pub nacked: u64,
    /// Buses that could not run the transaction (SDA held low, arbitration lost).
    pub faulted: u64,
}

impl Lockstep {
    /// Buses that did not succeed.
    pub fn failed(&self) -> u64 {
        self.nacked | self.faulted
    }
}

/// A master that runs the same (or same-shaped) transaction on many buses in lockstep.
pub trait ParallelI2c {
    /// Number of buses (at most 64).
    fn buses(&self) -> usize;

    /// Write `bytes` (register index first) to `address` on every bus in `mask`.
    fn write_all(&mut self, mask: u64, address: u8, bytes: &[u8]) -> Lockstep;

    /// Write a different payload to each listed bus; payloads have equal length so the buses
    /// stay in lockstep.
    fn write_each(&mut self, address: u8, writes: &[(u8, &[u8])]) -> Lockstep;

    /// Read `len` (1..=4) bytes from register `index` on every bus in `mask` into `out[bus]`.
    fn read_all(
        &mut self,
        mask: u64,
        address: u8,
        index: u16,
        len: usize,
        out: &mut [[u8; 4]],
    ) -> Lockstep;

    /// Wait `us` microseconds with every bus idle before the next transaction (a settle time).
    fn delay_us(&mut self, us: u32);

    /// Whether this master drives a trigger line to the sensors' XVS inputs.
    fn has_trigger(&self) -> bool {
        false
    }

    /// One rising edge on the trigger line of the sensors in `mask`, `delay_ns` after the
    /// buses are idle. Returns whether an edge went out (false without a trigger line).
    fn fire_trigger(&mut self, mask: u64, delay_ns: u32) -> bool {
        let _ = (mask, delay_ns);
        false
    }

    /// The standard bus recovery on `bus`: nine SCL clocks with SDA released (a target holding
    /// SDA low finishes its byte and lets go), then a STOP. Returns whether SDA is free after.
    fn recover(&mut self, bus: usize) -> bool;
}

/// Iterate the set bits of a mask.
pub fn bits(mask: u64) -> impl Iterator<Item = usize> {
    (0..64).filter(move |i| mask >> i & 1 == 1)
}

/// A mask of the first `n` buses.
pub fn first(n: usize) -> u64 {
    if n >= 64 { u64::MAX } else { (1u64 << n) - 1 }
}
