//! One simulated MIPI CCS image sensor, the MCAM array geometry, optics and scenes.
//!
//! Not built yet: the register file, CCI target, timing engine and pixel pipeline arrive with the
//! simulator issue. The crate exists so that the workspace has its final shape.
