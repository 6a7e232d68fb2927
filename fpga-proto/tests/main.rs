//! One test binary for the protocol's integration tests: golden bytes, properties, corruption, and the links
//! (one binary per crate, as ripgrep lays its tests out: every file here is a module of it).
#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

mod corruption;
mod golden;
mod links;
mod properties;
