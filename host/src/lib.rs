//! The MCAM host library: everything the `mcam` command does, callable from scripts and tests.
//!
//! So far it holds the demonstrations: [`sim_demo`], the simulated instrument end to end
//! (firmware, sensors, scene, stream, frame assembly, previews), and [`demo`], synthetic
//! snapshots over the link models with fault injection. Mode planning, device control,
//! acquisition, storage, scripting and reconstruction join them as they are built.

pub mod acquire;
pub mod bench;
pub mod demo;
pub mod device;
pub mod plan;
pub mod script;
pub mod sim_demo;
pub mod store;
