//! `mcam timeline RUN.zarr --out timeline.png`: every camera's frame starts over the
//! acquisition, on the instrument's clock, with incomplete and missing frames marked
//! ([`host::charts::run_timeline`]).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

/// Options of `mcam timeline`.
#[derive(Debug, Args)]
pub struct TimelineArgs {
    /// The acquisition store.
    run: PathBuf,
    /// The figure to write (PNG).
    #[arg(long)]
    out: PathBuf,
    /// Snapshots to draw, `A..B` (default: all; at most 2000).
    #[arg(long)]
    frames: Option<String>,
    /// Replace the figure if it exists.
    #[arg(long)]
    force: bool,
    /// Print the account as JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mcam timeline`.
pub fn run(args: &TimelineArgs) -> anyhow::Result<()> {
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "{} exists: choose another name, or --force",
            args.out.display()
        );
    }
    let frames = match &args.frames {
        None => None,
        Some(s) => {
            if !s.contains("..") {
                anyhow::bail!("--frames {s} is not a range A..B");
            }
            let f = super::frames_arg::parse_frames(s, "--frames")?;
            f.first().zip(f.last()).map(|(&a, &b)| a..b + 1)
        }
    };
    let r = host::charts::run_timeline(&args.run, &args.out, frames)
        .with_context(|| format!("timeline of {}", args.run.display()))?;
    if args.json {
        outln!("{}", super::out::json_with_out(&r, &args.out)?);
    } else {
        outln!(
            "{} snapshots x {} cameras: {} whole, {} incomplete, {} missing; start spread up to {:.1} us, median period {:.3} ms -> {}",
            r.snapshots,
            r.cameras,
            r.whole,
            r.incomplete,
            r.missing,
            r.max_start_spread_us,
            r.median_period_ms,
            args.out.display()
        );
    }
    Ok(())
}
