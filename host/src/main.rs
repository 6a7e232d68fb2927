//! `mcam`: the command-line interface to the MCAM / 3D-RAPID instrument.
fn main() {}
