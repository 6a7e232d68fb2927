//! `mcam`: the command-line interface to the MCAM / 3D-RAPID instrument.
//!
//! A thin shell: parse the arguments, run one verb from [`cmd`], print a one-line cause and exit
//! non-zero on failure.

mod cmd;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cmd::Cli::parse();
    match cmd::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // One line: the error and its causes, outermost first.
            eprintln!("mcam: {err:#}");
            ExitCode::FAILURE
        }
    }
}
