//! The MCAM host library: everything the `mcam` command does, callable from scripts and tests.
//!
//! The stages, each a folder whose module doc says its job:
//!
//! - [`plan`]: mode planning, the presets of the paper's Table 1 and custom modes, down to the
//!   CCS register values and the I2C time to apply them.
//! - [`device`]: the [`device::Mcam`] handle, opened from an address (`sim`, `unix:`,
//!   `serial:`, `usb:`), one API for all: identify, apply a plan, start, stop, counters. The
//!   simulated instrument is its `sim` backend.
//! - [`acquire`]: the tokio acquisition pipeline (decode, frame and snapshot assembly, sinks,
//!   counters), and the replay of raw link recordings.
//! - [`store`]: Zarr v3 acquisition stores laid out like the MCAM netCDF files, their reader,
//!   and the write protocol of everything `mcam` writes ([`store::output`]).
//! - [`export`]: a store as a netCDF file in the reference code's layout (`mcam export`).
//! - [`import`]: recordings `mcam` did not capture (netCDF or Zarr, with an instrument file),
//!   turned into stores the reconstruction reads.
//! - [`reconstruction`]: calibration, reconstruction and evaluation on stores, `RECON.zarr`,
//!   previews, the OpenCV peer and the simulator's ground truth.
//! - [`slurm`]: a run reconstructed by a Slurm job array, one task per shard of frames.
//! - [`schema`]: the typed records of every store and file.
//! - [`script`]: Rhai acquisition scripts on the same API.
//! - [`track`]: organisms from frame to frame (the paper's linking rule).
//! - [`bench`](mod@bench): the ingest and CNN benchmarks.
//! - [`charts`]: figures (the gauge blocks against Table S1, the acquisition timeline).
//! - [`demo`]: the demonstrations (the simulated instrument end to end; the synthetic link
//!   with fault injection).

pub mod acquire;
pub mod bench;
pub mod charts;
pub mod demo;
pub mod device;
pub mod evaluation;
pub mod export;
pub mod import;
pub mod plan;
pub mod reconstruction;
pub mod schema;
pub mod script;
pub mod slurm;
pub mod store;
pub mod track;
pub mod words;

/// This build's version: the package's, and the commit it was built from (`0.1.0 (3f2a...)`).
pub const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (", env!("MCAM_COMMIT"), ")");

/// `e` and the errors behind it, on one line (`a: b: c`), as the command prints failures:
/// for messages that leave the program another way (script errors, JSON reports, logs).
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut line = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        line.push_str(": ");
        line.push_str(&c.to_string());
        cause = c.source();
    }
    line
}
