//! The FPGA-side logic on `embedded-hal` 1.0: sensor bring-up, parallel I2C masters, the row
//! aggregator and packetizer, and the command server.
//!
//! Not built yet: it arrives with the firmware issue. The crate exists so that the workspace has
//! its final shape.
