//! The CCI (I2C) bus timing at the bit level, standard mode (100 kHz), in picoseconds.
//!
//! Every byte is 9 SCL clocks (8 data bits and the acknowledge). A transaction is a START, the
//! bytes, and a STOP; a read adds a repeated START and the address byte again. Before the next
//! START the bus must be free for at least 4.7 us. The durations are the standard's minimums
//! rounded to half clock periods:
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

/// SCL frequency, Hz.
pub const SCL_HZ: u64 = 100_000;
/// One SCL period, ps.
pub const SCL_PERIOD_PS: u64 = 1_000_000_000_000 / SCL_HZ;
/// START condition, ps.
pub const START_PS: u64 = SCL_PERIOD_PS / 2;
/// Repeated START, ps.
pub const REPEATED_START_PS: u64 = SCL_PERIOD_PS;
/// STOP condition, ps.
pub const STOP_PS: u64 = SCL_PERIOD_PS / 2;
/// Bus free time between a STOP and the next START, ps.
pub const BUS_FREE_PS: u64 = 4_700_000;
/// One byte with its acknowledge (9 clocks), ps.
pub const BYTE_PS: u64 = 9 * SCL_PERIOD_PS;

/// End of the acknowledge of byte `i` (0 = the address byte) of a transaction started at
/// `start_ps`.
pub const fn ack_of_byte_ps(start_ps: u64, i: u64) -> u64 {
    start_ps + START_PS + (i + 1) * BYTE_PS
}

/// Duration of a write transaction of `n` bytes after the address byte (index bytes included),
/// START to the end of STOP, ps.
pub const fn write_duration_ps(n: u64) -> u64 {
    START_PS + (1 + n) * BYTE_PS + STOP_PS
}

/// Duration of a CCI register read of `n` bytes: address, two index bytes, repeated START,
/// address, `n` data bytes, STOP; ps.
pub const fn read_duration_ps(n: u64) -> u64 {
    START_PS + 3 * BYTE_PS + REPEATED_START_PS + (1 + n) * BYTE_PS + STOP_PS
}

/// Bus time one register write of `width` data bytes occupies, the bus-free time before the
/// next transaction included, ps: what a register table costs to apply.
pub const fn register_write_ps(width: u8) -> u64 {
    write_duration_ps(2 + width as u64) + BUS_FREE_PS
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_byte_register_write_takes_370_us() {
        // START 5 + 9 clocks x (3 + 1) bytes x 10 us + STOP 5.
        assert_eq!(write_duration_ps(3), 370_000_000);
        assert_eq!(register_write_ps(1), 374_700_000);
    }

    #[test]
    fn two_byte_read_takes_560_us() {
        // 5 + 3 x 90 + 10 + 3 x 90 + 5.
        assert_eq!(read_duration_ps(2), 560_000_000);
    }

    #[test]
    fn data_byte_ack_is_at_the_end_of_its_ninth_clock() {
        assert_eq!(ack_of_byte_ps(0, 3), 365_000_000);
    }
}
