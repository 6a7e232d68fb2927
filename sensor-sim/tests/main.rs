//! One test binary for the simulator's integration tests: the sensor, its pixels, realism, robustness and the CLI
//! (one binary per crate, as ripgrep lays its tests out: every file here is a module of it).
#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

mod cli;
mod pixels;
mod realism;
mod robustness;
mod sensor;
