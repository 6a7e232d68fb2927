//! `mcam calibrate`: poses, distortion and photometry from one snapshot of a flat target.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

/// Options of `mcam calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Acquisition of the flat calibration target.
    target: PathBuf,
    /// Where to write the calibration (JSON).
    #[arg(long)]
    out: PathBuf,
    /// Snapshot to use (default: the last).
    #[arg(long)]
    frame: Option<u64>,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mcam calibrate`.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let t = std::time::Instant::now();
    let cal = host::recon_run::calibrate(&args.target, args.frame)
        .with_context(|| format!("calibration from {}", args.target.display()))?;
    let text = serde_json::to_string_pretty(&cal)?;
    std::fs::write(&args.out, &text)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if args.json {
        println!("{text}");
    } else {
        println!(
            "{} cameras calibrated in {:.1} s: stitching loss {:.3e} -> {:.3e}; {}",
            cal.cameras.len(),
            t.elapsed().as_secs_f64(),
            cal.loss_before,
            cal.loss_after,
            args.out.display()
        );
    }
    Ok(())
}
