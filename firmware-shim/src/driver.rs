//! The sensor driver: one IMX214-like CCS sensor behind any `embedded_hal::i2c::I2c` bus, in
//! the style of embedded-hal drivers (generic bus, typed register constants from the shared map
//! [`ccs`], `Error<BusError>`, [`Sensor::destroy`] to give the bus back).
//!
//! Sequences, with the delays the IMX214's datasheet-derived drivers use:
//! - power-up: XCLR (reset, active low) low, at least [`XCLR_LOW_US`], high, then
//!   [`XCLR_TO_I2C_US`] before the first transaction;
//! - identity: `sensor_model_id` (0x0016) must read 0x0214;
//! - software reset: `software_reset = 1`, then [`RESET_SETTLE_US`];
//! - tables: one CCI write per register (big-endian, auto-increment), optionally read back;
//! - exposure and gain: written between `grouped_parameter_hold = 1` and `= 0`, so that they
//!   take effect in the same frame;
//! - streaming: `mode_select` 1 / 0; [`Sensor::wait_first_frame`] polls `frame_count` to
//!   confirm frames are coming.

use ccs::{Register, reg};
use embedded_hal::delay::DelayNs;
use embedded_hal::digital::OutputPin;
use embedded_hal::i2c::{ErrorKind, I2c};

/// XCLR held low at power-up, microseconds.
pub const XCLR_LOW_US: u32 = 1_000;
/// From XCLR high to the first I2C transaction, microseconds.
pub const XCLR_TO_I2C_US: u32 = 2_000;
/// Settling after a software reset, microseconds.
pub const RESET_SETTLE_US: u32 = 1_000;

/// What went wrong, with the bus's own error inside.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error<E> {
    /// The sensor did not acknowledge a transaction with this register.
    #[error("sensor did not acknowledge register {register:#06x} ({name})")]
    Nack {
        /// Register index.
        register: u16,
        /// Its CCS name, or "vendor".
        name: &'static str,
    },
    /// Another bus error during a transaction with this register.
    #[error("bus error at register {register:#06x}: {error:?}")]
    Bus {
        /// Register index.
        register: u16,
        /// The bus's error.
        error: E,
    },
    /// The part answered with a different model id.
    #[error("wrong sensor: model id {found:#06x}, expected {expected:#06x}")]
    WrongModel {
        /// Id read.
        found: u16,
        /// Id expected.
        expected: u16,
    },
    /// A register read back differently than written.
    #[error("register {register:#06x} ({name}) reads back {read:#x}, wrote {wrote:#x}")]
    Verify {
        /// Register index.
        register: u16,
        /// Its name.
        name: &'static str,
        /// Value written.
        wrote: u32,
        /// Value read.
        read: u32,
    },
    /// The reset pin could not be driven.
    #[error("reset pin failed")]
    Pin,
    /// The sensor did not get there in time (e.g. no frame after stream-on).
    #[error("timed out after {waited_ms} ms waiting on register {register:#06x} ({name})")]
    Timeout {
        /// Register polled.
        register: u16,
        /// Its name.
        name: &'static str,
        /// How long we waited.
        waited_ms: u32,
    },
}

impl<E> Error<E> {
    /// The register this error concerns, if any.
    pub fn register(&self) -> Option<u16> {
        match self {
            Self::Nack { register, .. }
            | Self::Bus { register, .. }
            | Self::Verify { register, .. } => Some(*register),
            Self::WrongModel { .. } => Some(reg::SENSOR_MODEL_ID.addr),
            Self::Timeout { register, .. } => Some(*register),
            Self::Pin => None,
        }
    }
}

fn name_of(register: u16) -> &'static str {
    ccs::lookup(register).map_or("vendor", |r| r.name)
}

/// Map a bus error at `register` to a driver error.
pub fn classify<E: embedded_hal::i2c::Error>(register: u16, error: E) -> Error<E> {
    match error.kind() {
        ErrorKind::NoAcknowledge(_) => Error::Nack {
            register,
            name: name_of(register),
        },
        _ => Error::Bus { register, error },
    }
}

/// One CCI register write as it goes on the bus: the 16-bit index, then the value big-endian
/// in the register's width. The one encoder of register writes: the driver and the array's
/// lockstep writes both use it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CciWrite {
    bytes: [u8; 6],
    len: usize,
}

impl CciWrite {
    /// `value` for `register`, truncated to the register's width.
    pub fn new(register: Register, value: u32) -> Self {
        let (v, n) = register.to_bytes(value);
        let mut bytes = [0u8; 6];
        bytes[..2].copy_from_slice(&register.addr.to_be_bytes());
        bytes[2..2 + n].copy_from_slice(&v[..n]);
        Self { bytes, len: 2 + n }
    }

    /// The bytes after the address byte.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

/// One sensor on its bus.
#[derive(Debug)]
pub struct Sensor<I2C, D> {
    i2c: I2C,
    delay: D,
    address: u8,
}

impl<I2C: I2c, D: DelayNs> Sensor<I2C, D> {
    /// A driver for the sensor at 7-bit `address` (usually [`ccs::DEFAULT_I2C_ADDRESS`]).
    pub fn new(i2c: I2C, delay: D, address: u8) -> Self {
        Self {
            i2c,
            delay,
            address,
        }
    }

    /// Give the bus and delay back.
    pub fn destroy(self) -> (I2C, D) {
        (self.i2c, self.delay)
    }

    /// Power-up sequence on the XCLR (reset) pin.
    pub fn power_up<P: OutputPin>(&mut self, xclr: &mut P) -> Result<(), Error<I2C::Error>> {
        xclr.set_low().map_err(|_| Error::Pin)?;
        self.delay.delay_us(XCLR_LOW_US);
        xclr.set_high().map_err(|_| Error::Pin)?;
        self.delay.delay_us(XCLR_TO_I2C_US);
        Ok(())
    }

    /// Read and check the model id.
    pub fn identify(&mut self) -> Result<u16, Error<I2C::Error>> {
        let found = self.read(reg::SENSOR_MODEL_ID)? as u16;
        if found != ccs::MODEL_ID_VALUE {
            return Err(Error::WrongModel {
                found,
                expected: ccs::MODEL_ID_VALUE,
            });
        }
        Ok(found)
    }

    /// Software reset and its settling time.
    pub fn software_reset(&mut self) -> Result<(), Error<I2C::Error>> {
        self.write(reg::SOFTWARE_RESET, 1)?;
        self.delay.delay_us(RESET_SETTLE_US);
        Ok(())
    }

    /// Let `us` microseconds pass on this sensor's delay.
    pub fn delay_us(&mut self, us: u32) {
        self.delay.delay_us(us);
    }

    /// Write one register (big-endian, one transaction).
    pub fn write(&mut self, register: Register, value: u32) -> Result<(), Error<I2C::Error>> {
        self.write_raw(CciWrite::new(register, value).as_bytes())
    }

    /// Write already encoded CCI bytes (16-bit index first, as [`CciWrite`] makes them) in one
    /// transaction.
    pub fn write_raw(&mut self, bytes: &[u8]) -> Result<(), Error<I2C::Error>> {
        let register = match bytes {
            [hi, lo, ..] => u16::from_be_bytes([*hi, *lo]),
            _ => 0,
        };
        self.i2c
            .write(self.address, bytes)
            .map_err(|e| classify(register, e))
    }

    /// Read `out.len()` bytes from register index `index` (index write, repeated START, read).
    pub fn read_raw(&mut self, index: u16, out: &mut [u8]) -> Result<(), Error<I2C::Error>> {
        self.i2c
            .write_read(self.address, &index.to_be_bytes(), out)
            .map_err(|e| classify(index, e))
    }

    /// Read one register.
    pub fn read(&mut self, register: Register) -> Result<u32, Error<I2C::Error>> {
        let mut buf = [0u8; 4];
        let n = (register.width as usize).min(4);
        self.read_raw(register.addr, &mut buf[..n])?;
        Ok(register.from_bytes(&buf[..n]))
    }

    /// Write a table in order; with `verify`, read each writable register back.
    pub fn write_table(
        &mut self,
        table: &[(Register, u32)],
        verify: bool,
    ) -> Result<(), Error<I2C::Error>> {
        for &(register, value) in table {
            self.write(register, value)?;
            if verify && register.access == ccs::Access::ReadWrite {
                let read = self.read(register)?;
                let mask = if register.width >= 4 {
                    u32::MAX
                } else {
                    (1u32 << (8 * register.width)) - 1
                };
                if read != value & mask {
                    return Err(Error::Verify {
                        register: register.addr,
                        name: register.name,
                        wrote: value & mask,
                        read,
                    });
                }
            }
        }
        Ok(())
    }

    /// New integration time (lines) and analogue gain code, applied together (grouped hold).
    pub fn set_exposure_and_gain(
        &mut self,
        coarse_lines: u16,
        gain_code: u16,
    ) -> Result<(), Error<I2C::Error>> {
        self.write(reg::GROUPED_PARAMETER_HOLD, 1)?;
        self.write(reg::COARSE_INTEGRATION_TIME, u32::from(coarse_lines))?;
        self.write(reg::ANALOGUE_GAIN_CODE_GLOBAL, u32::from(gain_code))?;
        self.write(reg::GROUPED_PARAMETER_HOLD, 0)
    }

    /// Start streaming.
    pub fn stream_on(&mut self) -> Result<(), Error<I2C::Error>> {
        self.write(reg::MODE_SELECT, u32::from(ccs::mode::STREAMING))
    }

    /// Wait until the sensor has output a frame (`frame_count` leaves its reset value 0xFF),
    /// polling every millisecond for at most `max_ms`.
    pub fn wait_first_frame(&mut self, max_ms: u32) -> Result<(), Error<I2C::Error>> {
        for _ in 0..=max_ms {
            if self.read(reg::FRAME_COUNT)? != 0xFF {
                return Ok(());
            }
            self.delay.delay_ms(1);
        }
        Err(Error::Timeout {
            register: reg::FRAME_COUNT.addr,
            name: reg::FRAME_COUNT.name,
            waited_ms: max_ms,
        })
    }

    /// Stop streaming (at the end of the current frame).
    pub fn stream_off(&mut self) -> Result<(), Error<I2C::Error>> {
        self.write(reg::MODE_SELECT, u32::from(ccs::mode::STANDBY))
    }
}
