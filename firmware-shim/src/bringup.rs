//! Bringing up the whole array through the parallel master: identify every sensor, write the
//! register tables in lockstep, start streaming on one SCL edge, and keep track of which camera
//! failed how. A NACKed write is retried [`NACK_RETRIES`] times and a stuck bus recovered
//! before a camera is counted failed; a software reset is followed by the driver's settle
//! time. With [`FaultPolicy::MaskOut`] a failing camera is reported and left out, and the
//! rest carry on; with [`FaultPolicy::Abort`] the first failure stops the bring-up.

use alloc::vec::Vec;

use ccs::{Register, reg};

use crate::driver::{CciWrite, RESET_SETTLE_US};
use crate::parallel::{Lockstep, ParallelI2c, bits};

/// How many times a write that a camera did not acknowledge is tried again before the camera
/// counts as failed (a busy sensor, a glitch on the line).
pub const NACK_RETRIES: usize = 2;

/// What happened to one camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraFault {
    /// No acknowledge to its address at identification: not there.
    Missing,
    /// It stopped acknowledging at this register.
    Nack {
        /// Register index.
        register: u16,
    },
    /// A different part.
    WrongModel {
        /// Model id read.
        found: u16,
    },
    /// Its bus stayed stuck (SDA low) after the nine-clock recovery.
    StuckBus,
    /// A register read back differently.
    Verify {
        /// Register index.
        register: u16,
        /// Value written.
        wrote: u32,
        /// Value read.
        read: u32,
    },
}

/// What to do when a camera fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FaultPolicy {
    /// Stop at the first failure.
    #[default]
    Abort,
    /// Record it, leave the camera out, continue with the others.
    MaskOut,
}

/// A failure that stopped the bring-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("camera {camera}: {fault:?}")]
pub struct BringUpError {
    /// Camera index (= bus).
    pub camera: u8,
    /// What went wrong.
    pub fault: CameraFault,
}

/// The array of sensors behind a parallel master.
#[derive(Debug)]
pub struct ArrayController<P> {
    bus: P,
    address: u8,
    active: u64,
    policy: FaultPolicy,
    faults: Vec<(u8, CameraFault)>,
    retries: u64,
}

impl<P: ParallelI2c> ArrayController<P> {
    /// A controller for the cameras in `mask`, each at 7-bit `address` on its own bus.
    pub fn new(bus: P, mask: u64, address: u8, policy: FaultPolicy) -> Self {
        let all = crate::parallel::first(bus.buses());
        Self {
            bus,
            address,
            active: mask & all,
            policy,
            faults: Vec::new(),
            retries: 0,
        }
    }

    /// Writes tried again after a NACK, so far (per camera and attempt).
    pub fn nack_retries(&self) -> u64 {
        self.retries
    }

    /// Cameras still in use.
    pub fn active(&self) -> u64 {
        self.active
    }

    /// Every fault so far, in order.
    pub fn faults(&self) -> &[(u8, CameraFault)] {
        &self.faults
    }

    /// The master, for its own controls (simulation time, fault injection).
    pub fn bus(&mut self) -> &mut P {
        &mut self.bus
    }

    /// Give the master back.
    pub fn destroy(self) -> P {
        self.bus
    }

    fn fail(&mut self, camera: usize, fault: CameraFault) -> Result<(), BringUpError> {
        let camera = camera as u8;
        self.faults.push((camera, fault));
        self.active &= !(1u64 << camera);
        match self.policy {
            FaultPolicy::MaskOut => Ok(()),
            FaultPolicy::Abort => Err(BringUpError { camera, fault }),
        }
    }

    /// After attempt `attempt` of a transaction: stuck buses are recovered and run again (or
    /// fail), NACKed ones are run again while `retry_nacks` and attempts remain (or fail).
    /// Returns the buses to run again.
    fn settle(
        &mut self,
        result: Lockstep,
        attempt: usize,
        retry_nacks: bool,
        on_nack: impl Fn() -> CameraFault,
    ) -> Result<u64, BringUpError> {
        let last = attempt >= NACK_RETRIES;
        let mut again = 0;
        for b in bits(result.faulted) {
            if !last && self.bus.recover(b) {
                again |= 1 << b;
            } else {
                self.fail(b, CameraFault::StuckBus)?;
            }
        }
        for b in bits(result.nacked) {
            if retry_nacks && !last {
                self.retries += 1;
                again |= 1 << b;
            } else {
                self.fail(b, on_nack())?;
            }
        }
        Ok(again)
    }

    /// Read the model id of every active camera; missing and wrong parts fail.
    pub fn identify(&mut self) -> Result<u64, BringUpError> {
        let mut out = [[0u8; 4]; 64];
        let mut mask = self.active;
        let mut attempt = 0;
        while mask != 0 {
            let r = self
                .bus
                .read_all(mask, self.address, reg::SENSOR_MODEL_ID.addr, 2, &mut out);
            for b in bits(r.acked) {
                let found = u16::from_be_bytes([out[b][0], out[b][1]]);
                if found != ccs::MODEL_ID_VALUE {
                    self.fail(b, CameraFault::WrongModel { found })?;
                }
            }
            mask = self.settle(r, attempt, false, || CameraFault::Missing)?;
            attempt += 1;
        }
        Ok(self.active)
    }

    /// Write one register with the same value on every active camera (NACKs retried).
    pub fn write(&mut self, register: Register, value: u32) -> Result<(), BringUpError> {
        let w = CciWrite::new(register, value);
        let mut mask = self.active;
        let mut attempt = 0;
        while mask != 0 {
            let r = self.bus.write_all(mask, self.address, w.as_bytes());
            mask = self.settle(r, attempt, true, || CameraFault::Nack {
                register: register.addr,
            })?;
            attempt += 1;
        }
        Ok(())
    }

    /// Software reset on every active camera, then the driver's settle time
    /// ([`RESET_SETTLE_US`]) before anything else goes on the buses.
    pub fn software_reset(&mut self) -> Result<(), BringUpError> {
        self.write(reg::SOFTWARE_RESET, 1)?;
        self.bus.delay_us(RESET_SETTLE_US);
        Ok(())
    }

    /// Write a register table to every active camera, in lockstep, register by register.
    pub fn write_table(&mut self, table: &[(Register, u32)]) -> Result<(), BringUpError> {
        for &(register, value) in table {
            self.write(register, value)?;
        }
        Ok(())
    }

    /// Read a register back from every active camera and fail those that differ.
    pub fn verify(&mut self, register: Register, value: u32) -> Result<(), BringUpError> {
        let mut out = [[0u8; 4]; 64];
        let n = register.width as usize;
        let r = self
            .bus
            .read_all(self.active, self.address, register.addr, n, &mut out);
        self.settle(r, NACK_RETRIES, false, || CameraFault::Nack {
            register: register.addr,
        })?;
        for b in bits(r.acked) {
            let read = register.from_bytes(&out[b][..n]);
            if read != value {
                self.fail(
                    b,
                    CameraFault::Verify {
                        register: register.addr,
                        wrote: value,
                        read,
                    },
                )?;
            }
        }
        Ok(())
    }

    /// A different value per camera (e.g. per-camera exposure), in lockstep (NACKs retried).
    pub fn write_each(
        &mut self,
        register: Register,
        values: &[(u8, u32)],
    ) -> Result<(), BringUpError> {
        let encoded: Vec<(u8, CciWrite)> = values
            .iter()
            .filter(|(c, _)| self.active >> c & 1 == 1)
            .map(|&(c, v)| (c, CciWrite::new(register, v)))
            .collect();
        let mut mask = encoded.iter().fold(0u64, |m, (c, _)| m | 1 << c);
        let mut attempt = 0;
        while mask != 0 {
            let writes: Vec<(u8, &[u8])> = encoded
                .iter()
                .filter(|(c, _)| mask >> c & 1 == 1)
                .map(|(c, w)| (*c, w.as_bytes()))
                .collect();
            let r = self.bus.write_each(self.address, &writes);
            mask = self.settle(r, attempt, true, || CameraFault::Nack {
                register: register.addr,
            })?;
            attempt += 1;
        }
        Ok(())
    }

    /// Start streaming on every active camera: one lockstep write, so every stream-on byte is
    /// acknowledged on the same SCL edge.
    pub fn stream_on(&mut self) -> Result<(), BringUpError> {
        self.write(reg::MODE_SELECT, u32::from(ccs::mode::STREAMING))
    }

    /// Stop streaming everywhere (each sensor at the end of its frame).
    pub fn stream_off(&mut self) -> Result<(), BringUpError> {
        self.write(reg::MODE_SELECT, u32::from(ccs::mode::STANDBY))
    }

    /// The full bring-up: identify, software reset (and its settle time), the table, stream
    /// on.
    pub fn bring_up(&mut self, table: &[(Register, u32)]) -> Result<u64, BringUpError> {
        self.identify()?;
        self.software_reset()?;
        self.write_table(table)?;
        self.stream_on()?;
        Ok(self.active)
    }
}
