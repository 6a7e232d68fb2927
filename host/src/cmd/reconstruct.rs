//! `mcam reconstruct`: height maps and composites of every frame of a run.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use recon::calibrate::Calibration;
use recon::direct::DirectConfig;

/// Options of `mcam reconstruct`.
#[derive(Debug, Args)]
pub struct ReconstructArgs {
    /// The acquisition to reconstruct.
    run: PathBuf,
    /// Calibration from `mcam calibrate`.
    #[arg(long)]
    calibration: PathBuf,
    /// Output store (a new directory).
    #[arg(long)]
    out: PathBuf,
    /// Method: `direct` (per-frame height search). The CNN is not built yet.
    #[arg(long, default_value = "direct")]
    method: String,
    /// Write PNG previews (composite, height with a scale bar) here.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Lowest and highest height searched, mm.
    #[arg(long, default_value_t = -0.4, allow_hyphen_values = true)]
    h_min: f64,
    /// Highest height searched, mm.
    #[arg(long, default_value_t = 2.0)]
    h_max: f64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mcam reconstruct`.
pub fn run(args: &ReconstructArgs) -> anyhow::Result<()> {
    match args.method.as_str() {
        "direct" => {}
        "cnn" => bail!("--method cnn is not built yet; use --method direct"),
        m => bail!("--method must be direct or cnn, got `{m}`"),
    }
    if !(args.h_min.is_finite() && args.h_max.is_finite() && args.h_max > args.h_min) {
        bail!("--h-min must be below --h-max");
    }
    let text = std::fs::read_to_string(&args.calibration)
        .with_context(|| format!("cannot read {}", args.calibration.display()))?;
    let cal: Calibration = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a calibration", args.calibration.display()))?;
    let config = DirectConfig {
        h_min: args.h_min,
        h_max: args.h_max,
        ..DirectConfig::default()
    };
    let r = host::recon_run::reconstruct(&args.run, &cal, &args.out, &config, args.png.as_deref())
        .with_context(|| format!("reconstruction of {}", args.run.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "{} frames, composite {}x{} at {:.1} um, {:.2} s per frame ({:.2} MP/s) -> {}",
            r.frames,
            r.composite.0,
            r.composite.1,
            r.pixel_um,
            r.seconds_per_frame,
            r.megapixels_per_s,
            args.out.display()
        );
        for p in &r.previews {
            println!("  preview {}", p.display());
        }
    }
    Ok(())
}
