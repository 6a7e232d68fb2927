//! `mcam reconstruct`: height maps and composites of every frame of a run.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use host::recon_run::{CnnOptions, Method};
use recon::calibrate::Calibration;
use recon::cnn::net::Norm;
use recon::cnn::train::{Light, TrainConfig};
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
    /// Method: `cnn` (train the height network on the run, or apply `--model`, then infer every
    /// frame) or `direct` (per-frame height search).
    #[arg(long, default_value = "cnn")]
    method: String,
    /// Apply this trained network (from `--save-model`) instead of training one.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Save the trained network here (burnpack), for later runs' `--model`.
    #[arg(long)]
    save_model: Option<PathBuf>,
    /// Frames to train on: `A..B` or a comma list (default: up to 16 spread over the run).
    #[arg(long)]
    train_frames: Option<String>,
    /// Training steps.
    #[arg(long, default_value_t = 300)]
    steps: usize,
    /// How the sample was lit: `reflection` (high-pass registration) or `transmission`
    /// (intensity registration, bright background pinned to height 0).
    #[arg(long, default_value = "reflection")]
    light: String,
    /// Where the network normalizes over the batch: `encoder` (default), `batch` (every block,
    /// the reference's layout; compresses heights with small batches) or `none`.
    #[arg(long, default_value = "encoder")]
    norm: String,
    /// Training crop side, camera pixels (a multiple of 8).
    #[arg(long, default_value_t = 64)]
    patch: usize,
    /// Run the network on the GPU (a build with `--features wgpu`).
    #[arg(long)]
    gpu: bool,
    /// Write PNG previews (composite, height with a scale bar) here.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Lowest height searched by `direct`, mm.
    #[arg(long, default_value_t = -0.4, allow_hyphen_values = true)]
    h_min: f64,
    /// Highest height searched by `direct`, mm.
    #[arg(long, default_value_t = 2.0)]
    h_max: f64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// `A..B` (half open) or `a,b,c`.
fn parse_frames(s: &str) -> anyhow::Result<Vec<u64>> {
    if let Some((a, b)) = s.split_once("..") {
        let a: u64 = a
            .trim()
            .parse()
            .with_context(|| format!("`{a}` in --train-frames is not a frame number"))?;
        let b: u64 = b
            .trim()
            .parse()
            .with_context(|| format!("`{b}` in --train-frames is not a frame number"))?;
        if b <= a {
            bail!("--train-frames {s} is empty");
        }
        return Ok((a..b).collect());
    }
    s.split(',')
        .map(|f| {
            f.trim()
                .parse()
                .with_context(|| format!("`{f}` in --train-frames is not a frame number"))
        })
        .collect()
}

/// Run `mcam reconstruct`.
pub fn run(args: &ReconstructArgs) -> anyhow::Result<()> {
    let method = match args.method.as_str() {
        "direct" => {
            if !(args.h_min.is_finite() && args.h_max.is_finite() && args.h_max > args.h_min) {
                bail!("--h-min must be below --h-max");
            }
            Method::Direct(DirectConfig {
                h_min: args.h_min,
                h_max: args.h_max,
                ..DirectConfig::default()
            })
        }
        "cnn" => {
            if args.steps == 0 {
                bail!("--steps must be at least 1");
            }
            let light = match args.light.as_str() {
                "reflection" => Light::Reflection,
                "transmission" => Light::Transmission,
                l => bail!("--light must be reflection or transmission, got `{l}`"),
            };
            let norm = match args.norm.as_str() {
                "encoder" => Norm::Encoder,
                "batch" => Norm::Batch,
                "none" => Norm::None,
                n => bail!("--norm must be encoder, batch or none, got `{n}`"),
            };
            let mut train = TrainConfig {
                patch: args.patch,
                ..TrainConfig::for_light(light)
            }
            .with_steps(args.steps);
            train.net.norm = norm;
            Method::Cnn(CnnOptions {
                model: args.model.clone(),
                save_model: args.save_model.clone(),
                train,
                train_frames: args.train_frames.as_deref().map(parse_frames).transpose()?,
                gpu: args.gpu,
            })
        }
        m => bail!("--method must be cnn or direct, got `{m}`"),
    };
    let text = std::fs::read_to_string(&args.calibration)
        .with_context(|| format!("cannot read {}", args.calibration.display()))?;
    let cal: Calibration = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a calibration", args.calibration.display()))?;
    let r = host::recon_run::reconstruct(&args.run, &cal, &args.out, &method, args.png.as_deref())
        .with_context(|| format!("reconstruction of {}", args.run.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        if let Some(t) = &r.training {
            println!(
                "trained {} steps on {} frames in {:.1} s ({:.3} s per step)",
                t.steps,
                t.frames.len(),
                t.seconds,
                t.seconds_per_step
            );
        }
        println!(
            "{} frames ({}), composite {}x{} at {:.1} um, {:.2} s per frame ({:.2} MP/s) -> {}",
            r.frames,
            r.method,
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
