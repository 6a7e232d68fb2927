//! The MCAM host library: everything the `mcam` command does, callable from scripts and tests.
//!
//! So far it holds the link demonstration ([`demo`]); mode planning, device control,
//! acquisition, storage, scripting and reconstruction join it as they are built.

pub mod demo;
