//! One test binary for the reconstruction's integration tests on simulated captures: gauge blocks, the CNN, its loss, zebrafish, photometric correction, realism
//! (one binary per crate, as ripgrep lays its tests out: every file here is a module of it).
#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

mod cnn;
mod common;
mod fish;
mod gauge;
mod loss;
mod photometric;
mod realism;
