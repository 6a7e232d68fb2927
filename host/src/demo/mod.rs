//! The demonstrations: `mcam demo` on the simulated instrument end to end ([`instrument`]:
//! sensors, firmware, acquisition, calibration, reconstruction and the Table S1 figures), and
//! the synthetic link under fault injection (`mcam demo --synthetic`, [`link`]).

pub mod instrument;
pub mod link;
