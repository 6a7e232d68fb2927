//! One test binary for whole-instrument tests: host, firmware and simulator together
//! (one binary per crate, as ripgrep lays its tests out: every file here is a module of it).
#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

mod control_under_load;
mod driver_path;
mod full_array;
mod grouped_hold;
mod link_demo;
mod quiet_stream;
mod timebase;
