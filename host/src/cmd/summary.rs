//! The account an acquisition or replay prints.

use std::path::Path;

use host::acquire::AcquireStats;
use host::plan::Plan;
use serde::Serialize;

/// What `acquire` and `replay` print.
#[derive(Debug, Serialize)]
pub struct Summary<'a> {
    /// Camera frames that arrived whole and verified.
    pub frames_complete: u64,
    /// Camera frames delivered marked incomplete.
    pub frames_incomplete: u64,
    /// Camera frames that never arrived.
    pub frames_dropped: u64,
    /// Snapshots.
    pub snapshots: u64,
    /// Snapshots with every camera complete.
    pub snapshots_complete: u64,
    /// Bytes received.
    pub bytes: u64,
    /// Gigapixels of complete frames per second.
    pub gigapixels_per_s: f64,
    /// Largest frame-start spread within a snapshot, seconds.
    pub start_skew_s: f64,
    /// Mode name.
    pub mode: Option<&'a str>,
    /// Store written.
    pub store: &'a Path,
    /// Everything counted.
    pub stats: &'a AcquireStats,
}

impl<'a> Summary<'a> {
    /// The summary of `stats`.
    pub fn new(stats: &'a AcquireStats, plan: Option<&'a Plan>, store: &'a Path) -> Self {
        Self {
            frames_complete: stats.frames_complete,
            frames_incomplete: stats.frames_incomplete,
            frames_dropped: stats.frames_dropped,
            snapshots: stats.snapshots,
            snapshots_complete: stats.snapshots_complete,
            bytes: stats.bytes,
            gigapixels_per_s: stats.gigapixels_per_s,
            start_skew_s: stats.start_skew_s,
            mode: plan.map(|p| p.name.as_str()),
            store,
            stats,
        }
    }
}

/// Print a summary as JSON or as a few lines.
pub fn print_summary(s: &Summary<'_>, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(s)?);
        return Ok(());
    }
    let d = &s.stats.decoder;
    println!(
        "{} snapshots ({} complete) -> {}",
        s.snapshots,
        s.snapshots_complete,
        s.store.display()
    );
    println!(
        "camera frames: {} complete, {} incomplete, {} never arrived; {} rows missing",
        s.frames_complete, s.frames_incomplete, s.frames_dropped, s.stats.rows_missing
    );
    println!(
        "{} bytes, {:.4} GP/s, start skew {:.2} us{}",
        s.bytes,
        s.gigapixels_per_s,
        s.start_skew_s * 1e6,
        if s.stats.interrupted {
            ", interrupted"
        } else {
            ""
        }
    );
    println!(
        "decoder: {} packets, {} problems ({} bad payload CRC, {} bad headers, {} bytes skipped)",
        d.packets,
        d.problems(),
        d.bad_payload_crc,
        d.bad_headers,
        d.bytes_skipped
    );
    Ok(())
}
