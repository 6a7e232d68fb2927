//! The CCI (I2C) bus timing at the bit level, standard mode (100 kHz).
//!
//! Every byte is 9 SCL clocks (8 data bits and the acknowledge). A transaction is a START, the
//! bytes, and a STOP; a read adds a repeated START and the address byte again. Before the next
//! START the bus must be free for at least 4.7 us. The durations below are the model's, chosen
//! at the standard's minimums rounded to half clock periods:
//!
//! | phase | duration | standard-mode minimum |
//! |---|---|---|
//! | START (hold) | 5 us (half a clock) | t_HD;STA 4.0 us |
//! | each byte | 9 x 10 us | 9 clocks |
//! | repeated START | 10 us (setup + hold) | t_SU;STA 4.7 + t_HD;STA 4.0 us |
//! | STOP (setup) | 5 us | t_SU;STO 4.0 us |
//! | bus free before the next START | 4.7 us | t_BUF 4.7 us |
//!
//! So a CCI write of N data bytes to a 16-bit register index takes START + 9 x (3 + N) clocks +
//! STOP = (10 + 90 (3 + N)) us, and the next may start 4.7 us later. A byte's acknowledge is
//! complete at the end of its ninth clock; that is when a written byte takes effect.

use crate::time::SimTime;

/// SCL frequency, Hz.
pub const SCL_HZ: u64 = 100_000;
/// One SCL period.
pub const SCL_PERIOD: SimTime = SimTime::from_us(10);
/// START condition.
pub const START: SimTime = SimTime::from_us(5);
/// Repeated START.
pub const REPEATED_START: SimTime = SimTime::from_us(10);
/// STOP condition.
pub const STOP: SimTime = SimTime::from_us(5);
/// Bus free time between a STOP and the next START.
pub const BUS_FREE: SimTime = SimTime(4_700_000);
/// One byte with its acknowledge: 9 clocks.
pub const BYTE: SimTime = SimTime(9 * 10_000_000);

/// End of the acknowledge of byte `i` (0 = the address byte) of a transaction started at
/// `start`.
pub const fn ack_of_byte(start: SimTime, i: u64) -> SimTime {
    SimTime(start.0 + START.0 + (i + 1) * BYTE.0)
}

/// Duration of a write transaction of `n` bytes after the address byte (index bytes included),
/// START to the end of STOP.
pub const fn write_duration(n: u64) -> SimTime {
    SimTime(START.0 + (1 + n) * BYTE.0 + STOP.0)
}

/// Duration of a CCI register read of `n` bytes: address, two index bytes, repeated START,
/// address, `n` data bytes, STOP.
pub const fn read_duration(n: u64) -> SimTime {
    SimTime(START.0 + 3 * BYTE.0 + REPEATED_START.0 + (1 + n) * BYTE.0 + STOP.0)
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

    #[test]
    fn data_byte_ack_is_at_the_end_of_its_ninth_clock() {
        assert_eq!(ack_of_byte(SimTime::ZERO, 3), SimTime::from_us(5 + 360));
    }
}
