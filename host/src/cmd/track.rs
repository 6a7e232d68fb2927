//! `mcam track`: the organisms of a reconstruction found in every snapshot, linked into
//! tracks and measured (position, head height, heading, elevation, eye vergence), written as
//! a table (CSV and Parquet) with every detection before linking and a JSON summary.

use std::path::PathBuf;

use clap::Args;
use host::track::options::TrackFlags;

/// Options of `mcam track`.
#[derive(Debug, Args)]
#[command(
    after_help = "Writes into --out: tracks.csv and tracks.parquet (one row per \
    organism per snapshot: frame, time_s, track, x_mm, y_mm, head_x_mm, head_y_mm, \
    head_height_mm, heading_deg, elevation_deg, vergence_deg, area_mm2, length_mm, \
    confidence, at_edge, coasting), detections.csv (every region found, before linking) and \
    summary.json. Score them against a simulated run with `mcam evaluate TRACKS --truth RUN`."
)]
pub struct TrackArgs {
    /// The reconstruction (from `mcam reconstruct`).
    recon: PathBuf,
    /// Output folder (new, unless --force).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    flags: TrackFlags,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mcam track`.
pub fn run(args: &TrackArgs) -> anyhow::Result<()> {
    let report = host::track::options::track(&args.recon, &args.out, &args.flags, &mut |w| {
        eprintln!("warning: {w}");
    })?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report.json)?);
        return Ok(());
    }
    let wall_s = report.json["wall_s"].as_f64().unwrap_or(f64::NAN);
    let s = &report.summary;
    outln!(
        "{} snapshots, {} detections, {} tracks ({:?}, threshold {:.3} / {:.3} on {:?} from {}), {:.1} s -> {}",
        s.snapshots,
        s.detections,
        s.tracks,
        s.method,
        s.threshold,
        s.low_threshold,
        s.channel,
        s.threshold_from,
        wall_s,
        args.out.display()
    );
    let mut t = super::out::table([
        "track", "frames", "detected", "coasting", "head mm", "elev deg", "verg deg", "path mm",
    ]);
    for tr in &s.per_track {
        t.add_row([
            tr.track.to_string(),
            format!("{}-{}", tr.frames[0], tr.frames[1]),
            tr.detected.to_string(),
            tr.coasting.to_string(),
            format!("{:.3}", tr.mean_head_height_mm),
            format!("{:.1}", tr.mean_elevation_deg),
            format!("{:.1}", tr.mean_vergence_deg),
            format!("{:.1}", tr.path_mm),
        ]);
    }
    outln!("{t}");
    Ok(())
}
