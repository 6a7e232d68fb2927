//! Standard output for the verbs (`outln!`, `out!`): a reader that went away (`mcam modes |
//! head -1`) ends the output quietly instead of panicking, as `outln!` does on a closed pipe.
//! Only the printing stops: the work is done and what it wrote (a finished store) is kept.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once stdout's reader is gone: later output is dropped without another attempt.
static CLOSED: AtomicBool = AtomicBool::new(false);

/// Set once anything was written to stdout.
static WROTE: AtomicBool = AtomicBool::new(false);

/// Whether the verb has written anything to stdout (a `--json` failure after its result, an
/// interrupted acquisition's account, is not followed by a second JSON document).
pub(crate) fn wrote() -> bool {
    WROTE.load(Ordering::Relaxed)
}

/// Write `args` (and a newline) to stdout.
pub(crate) fn write(args: std::fmt::Arguments<'_>, newline: bool) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    WROTE.store(true, Ordering::Relaxed);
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

/// `value` as pretty JSON with `"out"`, the path the verb wrote, added to it (the one key every
/// verb's `--json` output names its output by).
pub(crate) fn json_with_out(
    value: &impl serde::Serialize,
    out: &std::path::Path,
) -> anyhow::Result<String> {
    let mut v = serde_json::to_value(value)?;
    if let serde_json::Value::Object(map) = &mut v {
        map.insert("out".into(), serde_json::json!(out.display().to_string()));
    }
    Ok(serde_json::to_string_pretty(&v)?)
}

/// A progress bar on stderr (`WHAT [bar] N/TOTAL UNIT [elapsed, eta left] rate`), hidden with
/// `--json` (indicatif draws nothing where stderr is not a terminal either).
pub(crate) fn progress_bar(json: bool, what: &str, unit: &str) -> indicatif::ProgressBar {
    if json {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{what} {{bar:30}} {{pos}}/{{len}} {unit} [{{elapsed_precise}}, {{eta}} left] {{per_sec}}"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Move `bar` to `done` of `total` (setting its length first: a bar of length 0 draws full).
pub(crate) fn advance(bar: &indicatif::ProgressBar, done: u64, total: u64) {
    if bar.length() != Some(total) {
        bar.set_length(total);
        bar.reset_eta();
    }
    bar.set_position(done);
}

/// A text table for a verb's plain output (comfy-table, Markdown style so it pastes into notes
/// and issue comments as it is): `header` names the columns, the first left-aligned and the
/// rest right-aligned, since they hold numbers.
pub(crate) fn table(header: impl Into<comfy_table::Row>) -> comfy_table::Table {
    let mut t = comfy_table::Table::new();
    t.load_style(comfy_table::presets::ASCII_MARKDOWN)
        .set_content_arrangement(comfy_table::ContentArrangement::Disabled)
        .set_header(header);
    for (k, column) in t.column_iter_mut().enumerate() {
        if k > 0 {
            column.set_cell_alignment(comfy_table::CellAlignment::Right);
        }
    }
    t
}
