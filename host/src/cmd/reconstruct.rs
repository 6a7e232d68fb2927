//! `mcam reconstruct`: height maps and composites of every frame of a run (its options:
//! [`host::reconstruction::options::ReconstructOptions`], shared with the Python package).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use host::reconstruction::options::{ReconstructOptions, Resolved};

/// Options of `mcam reconstruct`.
#[derive(Debug, Args)]
pub struct ReconstructArgs {
    /// The acquisition to reconstruct.
    pub(crate) run: PathBuf,
    /// Calibration from `mcam calibrate`.
    #[arg(long)]
    pub(crate) calibration: PathBuf,
    /// Output store (a new directory).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// The method and everything else.
    #[command(flatten)]
    pub(crate) options: ReconstructOptions,
    /// Print the report as JSON.
    #[arg(long)]
    pub(crate) json: bool,
}

/// Run `mcam reconstruct`.
pub fn run(args: &ReconstructArgs) -> anyhow::Result<()> {
    let Resolved {
        stage,
        method,
        calibration: cal,
        previews,
    } = args.options.resolve(&args.calibration)?;
    // Progress on the terminal (indicatif draws nothing where stderr is not one), none with
    // --json. One bar per stage (the training steps, then the frames), each with its own rate and
    // time left: a new bar rather than a restyled one, which drew the last stage's count
    // against the next one's length for a moment ("60/2").
    let mut current: Option<(&str, indicatif::ProgressBar)> = None;
    let r = host::reconstruction::reconstruct_stage(
        &args.run,
        &cal,
        &args.out,
        &stage,
        &method,
        previews.as_ref(),
        &mut |p| {
            use host::reconstruction::Progress;
            let (name, unit, pos, len) = match p {
                Progress::Training { step, steps } => {
                    ("training", "steps", step as u64, steps as u64)
                }
                Progress::Frame { done, total } => ("frames  ", "frames", done, total),
            };
            if current.as_ref().map(|c| c.0) != Some(name) {
                if let Some((_, old)) = current.take() {
                    old.finish_and_clear();
                }
                current = Some((name, super::out::progress_bar(args.json, name, unit)));
            }
            if let Some((_, bar)) = &current {
                super::out::advance(bar, pos, len);
            }
        },
    );
    if let Some((_, bar)) = current {
        bar.finish_and_clear();
    }
    let r = r.with_context(|| format!("reconstruction of {}", args.run.display()))?;
    if args.json {
        outln!("{}", super::out::json_with_out(&r, &args.out)?);
    } else {
        if let Some(t) = &r.training {
            outln!(
                "trained {} steps on {} frames in {:.1} s ({:.3} s per step)",
                t.steps,
                t.frames.len(),
                t.seconds,
                t.seconds_per_step
            );
        }
        outln!(
            "{} frames ({}), composite {}x{} at {:.1} um, {:.2} s per frame ({:.2} MP/s; heights {:.2} s) -> {}",
            r.frames,
            r.method,
            r.composite.0,
            r.composite.1,
            r.pixel_um,
            r.seconds_per_frame,
            r.megapixels_per_s,
            r.height_seconds_per_frame,
            args.out.display()
        );
        for p in &r.previews {
            outln!("  preview {}", p.display());
        }
        if r.skipped > 0 {
            outln!("  {} frames skipped: marked done before", r.skipped);
        }
        if !r.finished {
            outln!(
                "  {} of {} frames done in {}",
                r.frames_done,
                r.store_frames,
                args.out.display()
            );
        }
    }
    Ok(())
}
