//! `mcam evaluate`: gauge-block accuracy and precision of a reconstruction (Table S1).

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;

/// Options of `mcam evaluate`.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The reconstruction (from `mcam reconstruct`).
    recon: PathBuf,
    /// The simulated acquisition with the ground truth.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mcam evaluate`.
pub fn run(args: &EvaluateArgs) -> anyhow::Result<()> {
    let Some(truth) = &args.truth else {
        bail!("give --truth RUN.zarr (evaluation without ground truth is not built yet)");
    };
    let reports = host::recon_run::evaluate(&args.recon, truth)
        .with_context(|| format!("evaluation of {}", args.recon.display()))?;
    let Some(first) = reports.first() else {
        bail!("{} holds no frames", args.recon.display());
    };
    let n = reports.len() as f64;
    let mean_accuracy = reports.iter().map(|r| r.mean_accuracy_um).sum::<f64>() / n;
    let mean_precision = reports.iter().map(|r| r.mean_precision_um).sum::<f64>() / n;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "mean_accuracy_um": mean_accuracy,
                "mean_precision_um": mean_precision,
                "gauge_blocks": first.gauge_blocks,
                "frames": reports,
            }))?
        );
        return Ok(());
    }
    println!(
        "{:>10} {:>14} {:>14}",
        "block mm", "accuracy um", "precision um"
    );
    for b in &first.gauge_blocks {
        println!(
            "{:>10.3} {:>14.1} {:>14.1}",
            b.nominal_mm, b.accuracy_um, b.precision_um
        );
    }
    println!(
        "mean over {} frame(s): accuracy {mean_accuracy:.1} um, precision {mean_precision:.1} um",
        reports.len()
    );
    Ok(())
}
