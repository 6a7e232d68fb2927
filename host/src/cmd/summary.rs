//! The account an acquisition or replay prints.

use std::path::Path;

use host::acquire::AcquireStats;
use host::plan::Plan;
use serde::Serialize;

/// What `acquire` and `replay` print: every counter of the acquisition at the top level
/// (`frames_complete`, `frames_incomplete`, `snapshots`, `bytes`, `gigapixels_per_s`,
/// `start_skew_s`, ..., `decoder`, `assembly`), the mode and the store.
#[derive(Debug, Serialize)]
pub struct Summary<'a> {
    /// Everything counted.
    #[serde(flatten)]
    pub stats: &'a AcquireStats,
    /// Mode name.
    pub mode: Option<&'a str>,
    /// Store written (`out`, as every verb's JSON names its output).
    #[serde(rename = "out")]
    pub store: &'a Path,
}

impl<'a> Summary<'a> {
    /// The summary of `stats`.
    pub fn new(stats: &'a AcquireStats, plan: Option<&'a Plan>, store: &'a Path) -> Self {
        Self {
            stats,
            mode: plan.map(|p| p.name.as_str()),
            store,
        }
    }
}

/// Print a summary as JSON or as a few lines.
pub fn print_summary(s: &Summary<'_>, json: bool) -> anyhow::Result<()> {
    if json {
        outln!("{}", serde_json::to_string_pretty(s)?);
        return Ok(());
    }
    let st = s.stats;
    let d = &st.decoder;
    outln!(
        "{} snapshots ({} complete) -> {}",
        st.snapshots,
        st.snapshots_complete,
        s.store.display()
    );
    outln!(
        "camera frames: {} complete, {} incomplete, {} never arrived; {} rows missing",
        st.frames_complete,
        st.frames_incomplete,
        st.frames_dropped,
        st.rows_missing
    );
    outln!(
        "{} bytes, {:.4} GP/s, start skew {:.3} us{}{}",
        st.bytes,
        st.gigapixels_per_s,
        st.start_skew_s * 1e6,
        if st.sync.is_empty() {
            String::new()
        } else {
            format!(" ({})", st.sync)
        },
        if st.interrupted { ", interrupted" } else { "" }
    );
    outln!(
        "decoder: {} packets, {} problems ({} bad payload CRC, {} bad headers, {} bytes skipped)",
        d.packets,
        d.problems(),
        d.bad_payload_crc,
        d.bad_headers,
        d.bytes_skipped
    );
    let periods: Vec<f64> = st.camera_period_s.iter().flatten().copied().collect();
    if let (Some(lo), Some(hi)) = (
        periods.iter().copied().reduce(f64::min),
        periods.iter().copied().reduce(f64::max),
    ) {
        outln!(
            "frame period {:.3}-{:.3} ms over {} cameras, jitter {:.2} us (FPGA clock)",
            lo * 1e3,
            hi * 1e3,
            periods.len(),
            st.frame_jitter_s * 1e6
        );
    }
    for w in &st.warnings {
        outln!("warning: {w}");
    }
    Ok(())
}
