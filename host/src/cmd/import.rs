//! `mcam import`: a recording made by other software (netCDF or Zarr) into an acquisition
//! store, with an instrument description for its geometry.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use host::import::instrument_file::InstrumentDescription;
use host::import::{DEFAULT_VARIABLE, ImportConfig};

/// Options of `mcam import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The recording: a netCDF file, or a Zarr array or group directory.
    source: PathBuf,
    /// The instrument description (TOML; see examples/instrument.toml).
    #[arg(long)]
    instrument: PathBuf,
    /// The store to write.
    #[arg(long)]
    out: PathBuf,
    /// The variable holding the frames (frame, image_y, image_x, y, x).
    #[arg(long, default_value = DEFAULT_VARIABLE)]
    variable: String,
    /// Frames to take, `A..B` (half open; default: all).
    #[arg(long)]
    frames: Option<String>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Replace the output if it exists (only a store or an empty directory is replaced).
    #[arg(long)]
    force: bool,
}

/// `A..B`, half open and not empty.
fn parse_range(s: &str) -> anyhow::Result<std::ops::Range<u64>> {
    let Some((a, b)) = s.split_once("..") else {
        bail!("--frames {s:?} is not A..B");
    };
    let num = |t: &str| -> anyhow::Result<u64> {
        t.trim()
            .parse()
            .with_context(|| format!("`{t}` in --frames is not a frame number"))
    };
    let (a, b) = (num(a)?, num(b)?);
    if b <= a {
        bail!("--frames {s} is empty");
    }
    Ok(a..b)
}

/// Run `mcam import`.
pub fn run(args: &ImportArgs) -> anyhow::Result<()> {
    let frames = args.frames.as_deref().map(parse_range).transpose()?;
    let instrument = InstrumentDescription::load(&args.instrument)?;
    let bar = super::out::progress_bar(args.json, "importing", "snapshots");
    let r = host::import::import_observed(
        &ImportConfig {
            source: args.source.clone(),
            variable: args.variable.clone(),
            frames,
            instrument,
            out: args.out.clone(),
            overwrite: host::store::output::Overwrite::from_force(args.force),
        },
        &mut |done, total| super::out::advance(&bar, done, total),
    );
    bar.finish_and_clear();
    let r = r.with_context(|| format!("import of {}", args.source.display()))?;
    if args.json {
        outln!("{}", super::out::json_with_out(&r, &args.out)?);
    } else {
        outln!(
            "{} frame(s) of {} x {} cameras ({}, shape {:?}) -> {} ({:.1} MB; no timestamps)",
            r.frames.end - r.frames.start,
            r.shape[1],
            r.shape[2],
            r.format,
            r.shape,
            r.out.display(),
            r.bytes as f64 / 1e6
        );
    }
    Ok(())
}
