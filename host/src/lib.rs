//! The MCAM host library: everything the `mcam` command does, callable from scripts and tests.
//!
//! - [`plan`]: mode planning, the presets of the paper's Table 1 and custom modes, down to the
//!   CCS register values and the I2C time to apply them.
//! - [`device`]: the [`device::Mcam`] handle, opened from an address (`sim`, `unix:`,
//!   `serial:`, `usb:`), one API for all: identify, apply a plan, start, stop, counters.
//! - [`acquire`]: the tokio acquisition pipeline (decode, frame and snapshot assembly, sinks,
//!   counters), and the replay of raw link recordings.
//! - [`store`]: Zarr v3 stores laid out like the MCAM netCDF files; [`run_reader`] reads them
//!   back for the reconstruction (`recon`, the `host/recon` sub-crate).
//! - [`script`]: Rhai acquisition scripts on the same API.
//! - [`bench`](mod@bench): the ingest benchmark.
//! - [`sim_demo`] and [`demo`]: the demonstrations (the simulated instrument end to end; the
//!   synthetic link with fault injection).
//!
//! - [`recon_run`] and [`preview`]: calibration, reconstruction and evaluation on stores;
//!   [`recon_store`]: `RECON.zarr`; [`output`]: the write protocol of everything written.
//! - [`instrument_file`] and [`import`]: recordings `mcam` did not capture (netCDF or Zarr,
//!   with an instrument description), turned into stores the reconstruction reads.

pub mod acquire;
pub mod bench;
pub mod bench_cnn;
pub mod demo;
pub mod device;
pub mod gauge_layout;
pub mod import;
pub mod instrument_file;
pub mod output;
pub mod peer;
pub mod plan;
pub mod preview;
pub mod recon_run;
pub mod recon_store;
pub mod run_reader;
pub mod schema;
pub mod script;
pub mod sim_demo;
pub mod store;
