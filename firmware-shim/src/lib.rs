//! The FPGA-side logic of the MCAM, written once against `embedded-hal` 1.0 so the same code
//! drives simulated buses here and real ones on a Linux board beside the FPGA.
//!
//! - [`driver`]: one sensor behind any `I2c` bus (power-up, identity, tables, grouped exposure
//!   and gain, streaming), typed errors, `destroy()`.
//! - [`parallel`]: the lockstep master over one bus per sensor; [`bringup`]: the whole array
//!   through it, with per-camera faults and masking.
//! - [`buffering`]: the FPGA's FIFOs and frame buffer and the link draining them, one model for
//!   the packetizer and the host's planner.
//! - [`packetizer`]: per-camera row FIFOs, the shared frame buffer and the round-robin arbiter
//!   onto the link, as `fpga-proto` stream packets; overflow counted, never hidden.
//! - [`server`]: the command server for `fpga-proto` control requests (ids, status codes,
//!   per-camera results, a cache that makes repeats safe); `service` (with `std`) runs it on a link.
//! - `sim` (with `std`): `embedded-hal` peripherals and the parallel master backed by `sensor-sim`
//!   targets, advancing simulated time by the exact bus timing; `linux` (with `std`, on Linux):
//!   the real buses through `linux-embedded-hal`; `threaded` (with `std`): the parallel master
//!   over one thread per `I2c` bus, through the driver, with the buses' start spread measured.
//!
//! The core is `no_std` + `alloc`; the default `std` feature adds the peripherals.

#![cfg_attr(not(feature = "std"), no_std)]

extern crate alloc;

pub mod bringup;
pub mod buffering;
pub mod driver;
pub mod packetizer;
pub mod parallel;
pub mod server;

#[cfg(feature = "std")]
pub mod instrument;
#[cfg(all(feature = "std", target_os = "linux"))]
pub mod linux;
#[cfg(feature = "std")]
pub mod service;
#[cfg(feature = "std")]
pub mod sim;
#[cfg(feature = "std")]
pub mod threaded;
