//! Bringing up the whole array through the parallel master: identify every sensor, write the
//! register tables in lockstep, start streaming on one SCL edge, and keep track of which camera
//! failed how. With [`FaultPolicy::MaskOut`] a failing camera is reported and left out, and the
//! rest carry on; with [`FaultPolicy::Abort`] the first failure stops the bring-up.

use alloc::vec::Vec;

use ccs::{Register, reg};

use crate::parallel::{Lockstep, ParallelI2c, bits};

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
        }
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

    /// Recover stuck buses once; those still stuck fail.
    fn settle(
        &mut self,
        result: Lockstep,
        on_nack: impl Fn() -> CameraFault,
    ) -> Result<u64, BringUpError> {
        let mut retry = 0;
        for b in bits(result.faulted) {
            if self.bus.recover(b) {
                retry |= 1 << b;
            } else {
                self.fail(b, CameraFault::StuckBus)?;
            }
        }
        for b in bits(result.nacked) {
            self.fail(b, on_nack())?;
        }
        Ok(retry)
    }

    /// Read the model id of every active camera; missing and wrong parts fail.
    pub fn identify(&mut self) -> Result<u64, BringUpError> {
        let mut out = [[0u8; 4]; 64];
        let mut mask = self.active;
        for _attempt in 0..2 {
            let r = self
                .bus
                .read_all(mask, self.address, reg::SENSOR_MODEL_ID.addr, 2, &mut out);
            let retry = self.settle(r, || CameraFault::Missing)?;
            for b in bits(r.acked) {
                let found = u16::from_be_bytes([out[b][0], out[b][1]]);
                if found != ccs::MODEL_ID_VALUE {
                    self.fail(b, CameraFault::WrongModel { found })?;
                }
            }
            if retry == 0 {
                break;
            }
            mask = retry;
        }
        Ok(self.active)
    }

    /// Write one register with the same value on every active camera.
    pub fn write(&mut self, register: Register, value: u32) -> Result<(), BringUpError> {
        let (v, n) = register.to_bytes(value);
        let mut buf = [0u8; 6];
        buf[..2].copy_from_slice(&register.addr.to_be_bytes());
        buf[2..2 + n].copy_from_slice(&v[..n]);
        let mut mask = self.active;
        for _attempt in 0..2 {
            let r = self.bus.write_all(mask, self.address, &buf[..2 + n]);
            mask = self.settle(r, || CameraFault::Nack {
                register: register.addr,
            })?;
            if mask == 0 {
                break;
            }
        }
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
        self.settle(r, || CameraFault::Nack {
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

    /// A different value per camera (e.g. per-camera exposure), in lockstep.
    pub fn write_each(
        &mut self,
        register: Register,
        values: &[(u8, u32)],
    ) -> Result<(), BringUpError> {
        let n = register.width as usize;
        let mut bufs: Vec<(u8, [u8; 6])> = Vec::with_capacity(values.len());
        for &(camera, value) in values.iter().filter(|(c, _)| self.active >> c & 1 == 1) {
            let (v, _) = register.to_bytes(value);
            let mut buf = [0u8; 6];
            buf[..2].copy_from_slice(&register.addr.to_be_bytes());
            buf[2..2 + n].copy_from_slice(&v[..n]);
            bufs.push((camera, buf));
        }
        let writes: Vec<(u8, &[u8])> = bufs.iter().map(|(c, b)| (*c, &b[..2 + n])).collect();
        let r = self.bus.write_each(self.address, &writes);
        self.settle(r, || CameraFault::Nack {
            register: register.addr,
        })?;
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

    /// The full bring-up: identify, software reset, the table, stream on.
    pub fn bring_up(&mut self, table: &[(Register, u32)]) -> Result<u64, BringUpError> {
        self.identify()?;
        self.write(reg::SOFTWARE_RESET, 1)?;
        self.write_table(table)?;
        self.stream_on()?;
        Ok(self.active)
    }
}
