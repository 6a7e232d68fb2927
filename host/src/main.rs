//! `mcam`: the command-line interface to the MCAM / 3D-RAPID instrument.
//!
//! A thin shell: parse the arguments, run one verb from [`cmd`], print a one-line cause and exit
//! non-zero on failure.

mod cmd;

use std::process::ExitCode;

use clap::Parser;

/// mimalloc instead of the system allocator: the reconstruction and the CNN allocate and free
/// images of tens of megabytes per step, which glibc returns to the kernel each time (and maps
/// again, page by page: a fifth of a CNN inference's time went to page faults and the TLB
/// flushes they cause on every core); mimalloc keeps and reuses them.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    // Usage errors exit 1 like every other failure (clap's own exit is 2); --help and
    // --version print to stdout and exit 0.
    let cli = match cmd::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // One line, like every other failure: clap's message and its possible values,
            // without the usage block (`--help` has it).
            eprintln!("mcam: {}", one_line(&e.to_string()));
            return ExitCode::FAILURE;
        }
        Err(e) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    // Logs go to stderr, filtered by RUST_LOG (default: warnings and errors only).
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    match cmd::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // One line: the error and its causes, outermost first.
            eprintln!("mcam: {err:#}");
            ExitCode::FAILURE
        }
    }
}

/// A clap error's text on one line: its lines joined, the usage and the pointer to `--help`
/// left out.
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| {
            !l.is_empty() && !l.starts_with("Usage:") && !l.starts_with("For more information")
        })
        .collect::<Vec<_>>()
        .join(" ")
}
