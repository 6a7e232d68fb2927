//! One test binary for the firmware's integration tests: the driver on mock and simulated buses, the array, the packetizer, the command server, the instrument and the process
//! (one binary per crate, as ripgrep lays its tests out: every file here is a module of it).
#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

mod array;
mod driver_mock;
mod driver_sim;
mod instrument;
mod packetizer;
mod process;
mod server;
mod server_fuzz;
