//! `mcam export`: an acquisition store as a netCDF file in the reference code's layout
//! (variable `mcam_data`, dims `frame_number, image_y, image_x, y, x`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

/// Options of `mcam export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The acquisition store.
    run: PathBuf,
    /// The netCDF file to write.
    #[arg(long)]
    netcdf: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Replace the output if it exists.
    #[arg(long)]
    force: bool,
}

/// Run `mcam export`.
pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    // Progress on the terminal (none where stderr is not one, or with --json).
    let bar = if args.json {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(0)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "snapshots {bar:30} {pos}/{len} [{elapsed_precise}, {eta} left] {per_sec}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let r = host::export::netcdf(&args.run, &args.netcdf, args.force, &mut |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    });
    bar.finish_and_clear();
    let r = r.with_context(|| format!("export of {}", args.run.display()))?;
    if args.json {
        outln!("{}", super::out::json_with_out(&r, &args.netcdf)?);
    } else {
        outln!(
            "{} snapshot(s) of {} x {} cameras of {} x {} -> {} ({:.1} MB, {} attributes)",
            r.frames,
            r.grid.0,
            r.grid.1,
            r.size.0,
            r.size.1,
            r.out.display(),
            r.bytes as f64 / 1e6,
            r.attributes
        );
    }
    Ok(())
}
