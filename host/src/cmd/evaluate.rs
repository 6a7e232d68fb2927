//! `mcam evaluate`: gauge-block accuracy and precision of a reconstruction (Table S1), against
//! the simulator's ground truth (`--truth`) or, for real recordings, at the blocks' positions
//! from a layout file (`--gauge-layout`), or from their nominal heights alone
//! (`--gauge-heights`: the blocks are found in the height map and matched by rank). Given
//! tracks (`mcam track`'s folder, or its `tracks.csv` / `tracks.parquet`) instead of a
//! reconstruction, it scores them against the simulated run's organisms (detection precision
//! and recall, MOTA, IDF1, identity switches, position, head-height, heading, elevation and
//! vergence errors: [`host::track::evaluate`]). The work is [`host::evaluation`]'s, shared
//! with Python; this file prints it.

use std::path::PathBuf;

use clap::Args;
use host::evaluation::{EvaluateOptions, Gauges, Outcome};
use recon::evaluate::GaugeReport;

/// Options of `mcam evaluate`.
///
/// Table S1's definition: the one global height offset minimizing the mean squared error over
/// every evaluated pixel (blocks and background, nominal 0) is removed; then for the background
/// and each block, accuracy is |mean error| and precision the standard deviation of its heights,
/// over every pixel of its footprint eroded by `--margin-mm` (flat interiors only); the figures
/// printed are means over the background and the blocks. Beside it, the robust precision is
/// 1.4826 x the median absolute deviation (the standard deviation for Gaussian errors, blind to
/// outliers), and `missing` counts footprint pixels the reconstruction left without a height.
#[derive(Debug, Args)]
#[command(
    after_help = "Table S1: accuracy = |mean error| after removing the global offset \
    that minimizes the MSE over all evaluated pixels; precision = standard deviation within \
    each block's eroded footprint; means over the background and the blocks. Robust precision \
    = 1.4826 x median absolute deviation."
)]
pub struct EvaluateArgs {
    /// The reconstruction (from `mcam reconstruct`), or tracks (`mcam track`'s folder, or a
    /// `tracks.csv` / `tracks.parquet` in its columns).
    recon: PathBuf,
    #[command(flatten)]
    options: EvaluateOptions,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mcam evaluate`.
pub fn run(args: &EvaluateArgs) -> anyhow::Result<()> {
    let outcome = host::evaluation::evaluate(&args.recon, &args.options, &mut |w| {
        eprintln!("warning: {w}");
    })?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&outcome.to_json())?);
        return Ok(());
    }
    match &outcome {
        Outcome::Tracks {
            table,
            two_camera_field,
            scores,
            ..
        } => print_tracks(table, *two_camera_field, scores),
        Outcome::Truth {
            gauges,
            evaluation,
            height_rmse_um,
            organism_rmse_um,
            organism_frames,
            figure,
        } => {
            if let Some(p) = figure {
                outln!("figure: {}", p.display());
            }
            if let Some(g) = gauges {
                print_table(g);
            }
            outln!("height RMSE {height_rmse_um:.1} um over points two cameras see");
            if let Some(r) = organism_rmse_um {
                outln!(
                    "height RMSE {r:.1} um on the organisms ({organism_frames} of {} frames show one)",
                    evaluation.frames.len()
                );
            }
            if let Some(r) = evaluation.registration_rms_px {
                outln!("calibration registration error {r:.3} px RMS in overlaps");
            }
        }
        Outcome::Blocks {
            gauges,
            segmentation,
            figure,
            ..
        } => {
            if let Some(p) = figure {
                outln!("figure: {}", p.display());
            }
            print_table(gauges);
            if let Some((threshold_mm, ignored, png)) = segmentation {
                outln!(
                    "blocks found above {threshold_mm:.3} mm; {ignored} other raised region(s) left out"
                );
                if let Some(p) = png {
                    outln!("segmentation preview: {}", p.display());
                }
            }
        }
    }
    Ok(())
}

fn print_tracks(
    table: &std::path::Path,
    two_camera_field: bool,
    s: &host::track::evaluate::Scores,
) {
    outln!(
        "{} ({}): {} snapshots, {} organisms in view ({} in all), {} tracks",
        table.display(),
        s.kinds.join(", "),
        s.snapshots,
        s.ground_truth,
        s.organisms,
        s.tracks
    );
    if two_camera_field {
        outln!("the field: where two cameras see (the tracks were cut out of the height map)");
    }
    outln!(
        "frame offset removed: ({:+.1}, {:+.1}) um",
        s.offset_mm[0] * 1e3,
        s.offset_mm[1] * 1e3
    );
    outln!(
        "precision {:.4}  recall {:.4}  MOTA {:.4}  IDF1 {:.4}  id switches {}  misses {}  false positives {}",
        s.precision,
        s.recall,
        s.mota,
        s.idf1,
        s.id_switches,
        s.misses,
        s.false_positives
    );
    let mut t = super::out::table(["error", "n", "mean", "rmse", "median |e|", "p95 |e|"]);
    for (name, e) in [
        ("position um", &s.position_um),
        ("head height um", &s.head_height_um),
        ("heading deg", &s.heading_deg),
        ("elevation deg", &s.elevation_deg),
        ("vergence deg", &s.vergence_deg),
    ] {
        t.add_row([
            name.to_string(),
            e.n.to_string(),
            format!("{:.2}", e.mean),
            format!("{:.2}", e.rmse),
            format!("{:.2}", e.median_abs),
            format!("{:.2}", e.p95_abs),
        ]);
    }
    outln!("{t}");
    if s.heads_covered > 0 {
        outln!(
            "{} matched heads lay under another organism: their height is the other's, not scored",
            s.heads_covered
        );
    }
}

fn print_table(g: &Gauges) {
    let first: &GaugeReport = &g.first;
    let mut t = super::out::table([
        "nominal mm",
        "accuracy um",
        "precision um",
        "robust um",
        "pixels",
        "missing",
    ]);
    for b in &first.gauge_blocks {
        let nominal = if b.nominal_mm == 0.0 {
            format!("{:.3} (background)", b.nominal_mm)
        } else {
            format!("{:.3}", b.nominal_mm)
        };
        t.add_row([
            nominal,
            format!("{:.1}", b.accuracy_um),
            format!("{:.1}", b.precision_um),
            format!("{:.1}", b.robust_precision_um),
            b.pixels.to_string(),
            b.missing.to_string(),
        ]);
    }
    outln!("{t}");
    outln!(
        "gauge blocks and background, mean over {} frame(s): accuracy {:.1} um, precision \
         {:.1} um (robust {:.1} um, first frame), {:.1} % of the footprints with a height",
        g.frames,
        g.mean_accuracy_um,
        g.mean_precision_um,
        first.mean_robust_precision_um,
        first.coverage * 100.0
    );
}
