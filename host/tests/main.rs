//! One test binary for the host's integration tests: the planner, acquisition, stores, the CLI and its processes, scripts, import, reconstruction (whole, in parts, on Slurm) and the OpenCV peer
//! (one binary per crate, as ripgrep lays its tests out: every file here is a module of it).
#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

mod acquire;
mod cli;
mod common;
mod figures;
mod formats;
mod import;
mod peer;
mod plan;
mod process;
mod reconstruct;
mod schema;
mod script;
mod slurm;
