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
    let e = host::recon_run::evaluate(&args.recon, truth)
        .with_context(|| format!("evaluation of {}", args.recon.display()))?;
    if e.frames.is_empty() {
        bail!("{} holds no frames", args.recon.display());
    }
    let gauges: Vec<&recon::evaluate::GaugeReport> =
        e.frames.iter().filter_map(|f| f.gauge.as_ref()).collect();
    let n = gauges.len().max(1) as f64;
    let mean_accuracy = gauges.iter().map(|r| r.mean_accuracy_um).sum::<f64>() / n;
    let mean_precision = gauges.iter().map(|r| r.mean_precision_um).sum::<f64>() / n;
    let rmse = e.frames.iter().map(|f| f.height_rmse_um).sum::<f64>() / e.frames.len() as f64;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "mean_accuracy_um": gauges.first().map(|_| mean_accuracy),
                "mean_precision_um": gauges.first().map(|_| mean_precision),
                "gauge_blocks": gauges.first().map(|g| &g.gauge_blocks),
                "registration_rms_px": e.registration_rms_px,
                "height_rmse_um": rmse,
                "frames": e.frames,
            }))?
        );
        return Ok(());
    }
    if let Some(first) = gauges.first() {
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
            "gauge blocks, mean over {} frame(s): accuracy {mean_accuracy:.1} um, precision {mean_precision:.1} um",
            gauges.len()
        );
    }
    println!("height RMSE {rmse:.1} um over points two cameras see");
    if let Some(r) = e.registration_rms_px {
        println!("calibration registration error {r:.3} px RMS in overlaps");
    }
    Ok(())
}
