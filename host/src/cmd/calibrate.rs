//! `mcam calibrate`: poses, distortion and photometry from one snapshot of a flat target (and
//! optionally one of the same target raised to a known height); or,
//! with `--photometric-only`, the photometry alone refitted on a transmission-lit video's
//! background (its maximum over time), keeping an earlier calibration's geometry.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use recon::calibrate::{Calibration, CalibrationReport, Source};

/// Options of `mcam calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Acquisition of the flat calibration target (or, with `--photometric-only`, the video).
    target: PathBuf,
    /// Where to write the calibration (JSON).
    #[arg(long)]
    out: PathBuf,
    /// Snapshot to use (default: the last).
    #[arg(long)]
    frame: Option<u64>,
    /// Refit only the photometric terms of `--calibration` on the video's background (the
    /// per-pixel maximum over `--frames`), for transmission-lit videos.
    #[arg(long, requires = "calibration", conflicts_with = "frame")]
    photometric_only: bool,
    /// The calibration whose geometry `--photometric-only` keeps.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// An acquisition of the same target raised to `--raised-mm` above the focal plane (on a
    /// stage): fixes where each lens is, which sets the height scale between neighbours.
    #[arg(long, requires = "raised_mm", conflicts_with = "photometric_only")]
    raised: Option<PathBuf>,
    /// The raised target's height above the focal plane, mm.
    #[arg(long, requires = "raised", allow_hyphen_values = true)]
    raised_mm: Option<f64>,
    /// Snapshots of the maximum projection: `A..B` or a comma list (default: all).
    #[arg(long, requires = "photometric_only")]
    frames: Option<String>,
    /// Write the residual map (`residuals.png`: every camera's grey levels minus the other
    /// cameras' composite in their overlaps, on the target) into this folder.
    #[arg(long, conflicts_with = "photometric_only")]
    png: Option<PathBuf>,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
}

/// Run `mcam calibrate`.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let t = std::time::Instant::now();
    // The output's place is checked before any work (and the file written whole at the end).
    let out = host::store::output::FileClaim::new(
        &args.out,
        host::store::output::Overwrite::from_force(args.force),
    )?;
    let cal = if args.photometric_only {
        let Some(path) = &args.calibration else {
            bail!("--photometric-only needs --calibration");
        };
        let frames = args
            .frames
            .as_deref()
            .map(|s| super::frames_arg::parse_frames(s, "--frames"))
            .transpose()?;
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let geometry =
            Calibration::parse(&text).with_context(|| format!("calibration {}", path.display()))?;
        let bar = super::out::progress_bar(args.json, "background", "snapshots");
        let cal = host::reconstruction::calibrate_photometric_observed(
            &args.target,
            &geometry,
            frames.as_deref(),
            &mut |done, total| super::out::advance(&bar, done as u64, total as u64),
        );
        bar.finish_and_clear();
        cal.with_context(|| format!("photometric calibration from {}", args.target.display()))?
    } else {
        let raised: Vec<(PathBuf, f64)> = args
            .raised
            .iter()
            .zip(args.raised_mm)
            .map(|(p, h)| (p.clone(), h))
            .collect();
        // Progress on the terminal (none where stderr is not one, or with --json).
        let bar = super::out::progress_bar(args.json, "fitting", "iterations");
        let cal = host::reconstruction::calibrate_observed(
            &args.target,
            args.frame,
            &raised,
            &mut |done, total| super::out::advance(&bar, done as u64, total as u64),
        );
        bar.finish_and_clear();
        cal.with_context(|| format!("calibration from {}", args.target.display()))?
    };
    let text = serde_json::to_string_pretty(&cal)?;
    out.publish(text.as_bytes())?;
    let figure = match &args.png {
        Some(dir) => Some(
            host::reconstruction::calibrate::residual_png(&args.target, args.frame, &cal, dir)?
                .line(),
        ),
        None => None,
    };
    if args.json {
        outln!("{}", super::out::json_with_out(&cal, &args.out)?);
    } else if let Some(p) = &cal.photometric_pass {
        outln!(
            "{} cameras' photometry refitted on the maximum of {} snapshots in {:.1} s: \
             background non-uniformity {:.2} % -> {:.2} %, stitching loss {:.3e} -> {:.3e}; {}",
            cal.cameras.len(),
            p.frames,
            t.elapsed().as_secs_f64(),
            p.nonuniformity_before_pct,
            p.nonuniformity_after_pct,
            p.loss_before,
            p.loss_after,
            args.out.display()
        );
    } else {
        outln!(
            "{} cameras calibrated in {:.1} s: stitching loss {:.3e} -> {:.3e}; {}",
            cal.cameras.len(),
            t.elapsed().as_secs_f64(),
            cal.loss_before,
            cal.loss_after,
            args.out.display()
        );
        if let Some(r) = &cal.report {
            out!("{}", report_table(r));
        }
    }
    if let (Some(line), false) = (&figure, args.json) {
        outln!("{line}");
    }
    if let Some(r) = &cal.report {
        for w in &r.warnings {
            eprintln!("warning: {w}");
        }
    }
    Ok(())
}

/// Per camera, each geometric parameter's offset from nominal with its uncertainty, and where
/// it came from (`D` the data, `P` the prior, `~` both; `!` at its tolerance bound).
fn report_table(r: &CalibrationReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "offsets from nominal +- 1 sigma (D: from the data, P: the prior, ~: both; ! at the \
         tolerance bound); principal point from the sensor centre, array px"
    );
    for c in &r.cameras {
        let _ = write!(out, "  ({}, {})", c.row, c.col);
        for p in &c.parameters {
            let mark = match p.source {
                Source::Data => "D",
                Source::Both => "~",
                Source::Prior => "P",
            };
            let bound = if p.at_bound { "!" } else { "" };
            let _ = write!(
                out,
                "  {} {:+.4}+-{:.4}{}{}{}",
                p.name,
                p.value - p.nominal,
                p.std,
                p.unit,
                mark,
                bound
            );
        }
        let _ = writeln!(
            out,
            "  pp {:+.0},{:+.0}",
            c.principal_point_px[0], c.principal_point_px[1]
        );
    }
    let _ = writeln!(out, "{}", r.summary());
    out
}
