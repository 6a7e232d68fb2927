//! The MCAM host library: everything the `mcam` command does, callable from scripts and tests.
