//! Standard output for the verbs (`outln!`, `out!`): a reader that went away (`mcam modes |
//! head -1`) ends the output quietly instead of panicking, as `outln!` does on a closed pipe.
//! Only the printing stops: the work is done and what it wrote (a finished store) is kept.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once stdout's reader is gone: later output is dropped without another attempt.
static CLOSED: AtomicBool = AtomicBool::new(false);

/// Write `args` (and a newline) to stdout.
pub(crate) fn write(args: std::fmt::Arguments<'_>, newline: bool) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut stdout = std::io::stdout().lock();
    let written = stdout
        .write_fmt(args)
        .and_then(|()| {
            if newline {
                stdout.write_all(b"\n")
            } else {
                Ok(())
            }
        })
        .and_then(|()| stdout.flush());
    if let Err(e) = written {
        CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            tracing::warn!("cannot write to standard output: {e}");
        }
    }
}
