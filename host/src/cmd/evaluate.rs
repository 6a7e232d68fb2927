//! `mcam evaluate`: gauge-block accuracy and precision of a reconstruction (Table S1), against
//! the simulator's ground truth (`--truth`) or, for real recordings, from the blocks' nominal
//! heights alone (`--gauge-heights`: the blocks are found in the height map).

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use host::recon_run::GaugeOptions;
use recon::evaluate::GaugeReport;

/// Options of `mcam evaluate`.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The reconstruction (from `mcam reconstruct`).
    recon: PathBuf,
    /// The simulated acquisition with the ground truth.
    #[arg(long, conflicts_with = "gauge_heights")]
    truth: Option<PathBuf>,
    /// Without ground truth: the gauge blocks' nominal heights in mm, comma separated (e.g.
    /// `1,1.02,1.05,1.1,1.2,1.4`); blocks are found in the height map and matched by rank.
    #[arg(long, value_delimiter = ',')]
    gauge_heights: Option<Vec<f64>>,
    /// Edge erosion of blocks and background, mm.
    #[arg(long, default_value_t = 1.0)]
    margin_mm: f64,
    /// Write the segmentation previews (`segmentation-FFFF.png`) here (with
    /// `--gauge-heights`).
    #[arg(long)]
    png: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mcam evaluate`.
pub fn run(args: &EvaluateArgs) -> anyhow::Result<()> {
    if let Some(heights) = &args.gauge_heights {
        return without_truth(args, heights);
    }
    let Some(truth) = &args.truth else {
        bail!(
            "give --truth RUN.zarr (a simulated acquisition) or --gauge-heights H1,H2,... (real gauge blocks)"
        );
    };
    if !(args.margin_mm.is_finite() && (0.0..=100.0).contains(&args.margin_mm)) {
        bail!(
            "--margin-mm {} is not a distance from 0 to 100 mm",
            args.margin_mm
        );
    }
    let e = host::recon_run::evaluate(&args.recon, truth, args.margin_mm)
        .with_context(|| format!("evaluation of {}", args.recon.display()))?;
    if e.frames.is_empty() {
        bail!("{} holds no frames", args.recon.display());
    }
    let gauges: Vec<&GaugeReport> = e.frames.iter().filter_map(|f| f.gauge.as_ref()).collect();
    let (mean_accuracy, mean_precision) = means(&gauges);
    let rmse = e.frames.iter().map(|f| f.height_rmse_um).sum::<f64>() / e.frames.len() as f64;
    let organisms: Vec<f64> = e.frames.iter().filter_map(|f| f.organism_rmse_um).collect();
    let organism_rmse =
        (!organisms.is_empty()).then(|| organisms.iter().sum::<f64>() / organisms.len() as f64);
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "mean_accuracy_um": gauges.first().map(|_| mean_accuracy),
                "mean_precision_um": gauges.first().map(|_| mean_precision),
                "gauge_blocks": gauges.first().map(|g| &g.gauge_blocks),
                "registration_rms_px": e.registration_rms_px,
                "height_rmse_um": rmse,
                "organism_rmse_um": organism_rmse,
                "frames": e.frames,
            }))?
        );
        return Ok(());
    }
    if let Some(first) = gauges.first() {
        print_table(first, gauges.len(), mean_accuracy, mean_precision);
    }
    println!("height RMSE {rmse:.1} um over points two cameras see");
    if let Some(r) = organism_rmse {
        println!(
            "height RMSE {r:.1} um on the organisms ({} of {} frames show one)",
            organisms.len(),
            e.frames.len()
        );
    }
    if let Some(r) = e.registration_rms_px {
        println!("calibration registration error {r:.3} px RMS in overlaps");
    }
    Ok(())
}

fn without_truth(args: &EvaluateArgs, heights: &[f64]) -> anyhow::Result<()> {
    if !(args.margin_mm.is_finite() && (0.0..=100.0).contains(&args.margin_mm)) {
        bail!(
            "--margin-mm {} is not a distance from 0 to 100 mm",
            args.margin_mm
        );
    }
    let frames = host::recon_run::evaluate_gauges(
        &args.recon,
        &GaugeOptions {
            heights_mm: heights.to_vec(),
            margin_mm: args.margin_mm,
            min_area_mm2: 1.0,
            png_dir: args.png.clone(),
        },
    )
    .with_context(|| format!("gauge evaluation of {}", args.recon.display()))?;
    if frames.is_empty() {
        bail!("{} holds no frames", args.recon.display());
    }
    let gauges: Vec<&GaugeReport> = frames.iter().map(|f| &f.gauge).collect();
    let (mean_accuracy, mean_precision) = means(&gauges);
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "mean_accuracy_um": mean_accuracy,
                "mean_precision_um": mean_precision,
                "gauge_blocks": gauges[0].gauge_blocks,
                "ground_truth": false,
                "frames": frames,
            }))?
        );
        return Ok(());
    }
    print_table(gauges[0], gauges.len(), mean_accuracy, mean_precision);
    let f = &frames[0];
    println!(
        "blocks found above {:.3} mm; {} other raised region(s) left out",
        f.threshold_mm,
        f.ignored_regions.len()
    );
    for p in frames.iter().filter_map(|f| f.png.as_ref()).take(1) {
        println!("segmentation preview: {}", p.display());
    }
    Ok(())
}

/// Mean accuracy and precision over frames.
fn means(gauges: &[&GaugeReport]) -> (f64, f64) {
    let n = gauges.len().max(1) as f64;
    (
        gauges.iter().map(|r| r.mean_accuracy_um).sum::<f64>() / n,
        gauges.iter().map(|r| r.mean_precision_um).sum::<f64>() / n,
    )
}

fn print_table(first: &GaugeReport, frames: usize, accuracy: f64, precision: f64) {
    println!(
        "{:>10} {:>14} {:>14}",
        "nominal mm", "accuracy um", "precision um"
    );
    for b in &first.gauge_blocks {
        println!(
            "{:>10.3} {:>14.1} {:>14.1}{}",
            b.nominal_mm,
            b.accuracy_um,
            b.precision_um,
            if b.nominal_mm == 0.0 {
                "  (background)"
            } else {
                ""
            }
        );
    }
    println!(
        "gauge blocks and background, mean over {frames} frame(s): accuracy {accuracy:.1} um, precision {precision:.1} um"
    );
}
