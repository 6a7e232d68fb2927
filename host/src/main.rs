//! `mcam`: the command-line interface to the MCAM / 3D-RAPID instrument.
//!
//! A thin shell: parse the arguments, run one verb from [`cmd`], print a one-line cause and exit
//! 1 on failure (usage errors included); with `--json`, a failure before any result is also a
//! JSON object on standard output (`{"error": "...", "causes": [...]}`), where the result would
//! have been (a verb that printed its account before failing keeps it the one document).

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
            let line = one_line(&e.to_string());
            eprintln!("mcam: {line}");
            if wants_json() {
                print_json_error(&line, &[]);
            }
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
            // A verb that already printed its result (an interrupted acquisition's account)
            // keeps stdout one JSON document; the failure is on stderr and in the exit code.
            if wants_json() && !cmd::out::wrote() {
                let causes: Vec<String> = err.chain().skip(1).map(|c| c.to_string()).collect();
                print_json_error(&format!("{err:#}"), &causes);
            }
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

/// Whether the command line asks for JSON (`--json` before any `--`).
fn wants_json() -> bool {
    std::env::args_os()
        .skip(1)
        .take_while(|a| a != "--")
        .any(|a| a == "--json")
}

/// A failure as the JSON object `--json` promises: the whole message on one line, and each
/// cause after the first on its own.
fn print_json_error(message: &str, causes: &[String]) {
    let v = serde_json::json!({ "error": message, "causes": causes });
    if let Ok(text) = serde_json::to_string_pretty(&v) {
        cmd::out::write(format_args!("{text}"), true);
    }
}
