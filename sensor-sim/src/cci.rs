//! The CCI (I2C) bus timing at the bit level, standard mode (100 kHz), on the simulator's
//! timebase: the datasheet's timing ([`datasheet::cci`], where the phases are tabulated) as
//! [`SimTime`]s.

use crate::time::SimTime;
use datasheet::cci as ds;

/// SCL frequency, Hz.
pub const SCL_HZ: u64 = ds::SCL_HZ;
/// One SCL period.
pub const SCL_PERIOD: SimTime = SimTime(ds::SCL_PERIOD_PS);
/// START condition.
pub const START: SimTime = SimTime(ds::START_PS);
/// Repeated START.
pub const REPEATED_START: SimTime = SimTime(ds::REPEATED_START_PS);
/// STOP condition.
pub const STOP: SimTime = SimTime(ds::STOP_PS);
/// Bus free time between a STOP and the next START.
pub const BUS_FREE: SimTime = SimTime(ds::BUS_FREE_PS);
/// One byte with its acknowledge: 9 clocks.
pub const BYTE: SimTime = SimTime(ds::BYTE_PS);

/// End of the acknowledge of byte `i` (0 = the address byte) of a transaction started at
/// `start`.
pub const fn ack_of_byte(start: SimTime, i: u64) -> SimTime {
    SimTime(ds::ack_of_byte_ps(start.0, i))
}

/// Duration of a write transaction of `n` bytes after the address byte (index bytes included),
/// START to the end of STOP.
pub const fn write_duration(n: u64) -> SimTime {
    SimTime(ds::write_duration_ps(n))
}

/// Duration of a CCI register read of `n` bytes: address, two index bytes, repeated START,
/// address, `n` data bytes, STOP.
pub const fn read_duration(n: u64) -> SimTime {
    SimTime(ds::read_duration_ps(n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_byte_register_write_takes_370_us() {
        // START 5 + 9 clocks x (3 + 1) bytes x 10 us + STOP 5.
        assert_eq!(write_duration(3), SimTime::from_us(370));
        assert_eq!(write_duration(3) + BUS_FREE, SimTime(374_700_000));
    }

    #[test]
    fn two_byte_read_takes_560_us() {
        // 5 + 3 x 90 + 10 + 3 x 90 + 5.
        assert_eq!(read_duration(2), SimTime::from_us(560));
    }
}
