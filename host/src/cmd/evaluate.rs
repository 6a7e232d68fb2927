//! `mcam evaluate`: gauge-block accuracy and precision of a reconstruction (Table S1), against
//! the simulator's ground truth (`--truth`) or, for real recordings, at the blocks' positions
//! from a layout file (`--gauge-layout`), or from their nominal heights alone
//! (`--gauge-heights`: the blocks are found in the height map and matched by rank). Given
//! tracks (`mcam track`'s folder, or its `tracks.csv` / `tracks.parquet`) instead of a
//! reconstruction, it scores them against the simulated run's organisms (detection precision
//! and recall, MOTA, IDF1, identity switches, position, head-height, heading, elevation and
//! vergence errors: [`host::track::evaluate`]).

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use host::reconstruction::GaugeOptions;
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
    /// The simulated acquisition with the ground truth.
    #[arg(long, conflicts_with_all = ["gauge_heights", "gauge_layout"])]
    truth: Option<PathBuf>,
    /// Without ground truth: where the gauge blocks stand and their nominal heights (TOML,
    /// `[[blocks]]` with `center_mm`, `size_mm`, `height_mm`); blocks are matched by position.
    /// The simulator's: `sensor-sim/scenes/gauge-blocks.layout.toml`.
    #[arg(long, conflicts_with = "gauge_heights")]
    gauge_layout: Option<PathBuf>,
    /// Without ground truth or layout: the gauge blocks' nominal heights in mm, comma
    /// separated (e.g. `1,1.02,1.05,1.1,1.2,1.4`); blocks are found in the height map and
    /// matched by rank, which can swap blocks the map does not separate (refused when two
    /// are closer than their spread).
    #[arg(long, value_delimiter = ',')]
    gauge_heights: Option<Vec<f64>>,
    /// Edge erosion of blocks and background, mm.
    #[arg(long, default_value_t = 1.0)]
    margin_mm: f64,
    /// Write the figures here: `gauge-blocks.png` (each block's accuracy and precision beside
    /// the paper's Table S1 for the readout) and, with `--gauge-heights`, the segmentation
    /// previews (`segmentation-FFFF.png`).
    #[arg(long)]
    png: Option<PathBuf>,
    /// Tracks: how near a track's row must be to an organism to count as it, mm.
    #[arg(long, default_value_t = 1.0)]
    match_mm: f64,
    /// Tracks: compare positions as they are, without first removing the one offset between
    /// the calibration's frame and the simulator's (a flat target leaves the array's position
    /// free).
    #[arg(long)]
    no_align: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// The tracks table `path` names: a `mcam track` folder's `tracks.csv`, or a CSV or
/// Parquet file; `None` for anything else (a reconstruction).
fn tracks_table(path: &std::path::Path) -> Option<PathBuf> {
    if path.is_dir() {
        let csv = path.join("tracks.csv");
        return csv.is_file().then_some(csv);
    }
    let ext = path.extension()?.to_str()?;
    matches!(ext, "csv" | "parquet").then(|| path.to_path_buf())
}

/// `mcam evaluate TRACKS --truth RUN`.
fn with_tracks(args: &EvaluateArgs, table: &std::path::Path) -> anyhow::Result<()> {
    let Some(truth) = &args.truth else {
        bail!("scoring tracks needs the simulated run they came from: --truth RUN.zarr");
    };
    if !(args.match_mm > 0.0 && args.match_mm.is_finite()) {
        bail!(
            "--match-mm must be a positive length, got {}",
            args.match_mm
        );
    }
    use host::track::table;
    let rows = if table.extension().is_some_and(|e| e == "parquet") {
        table::read_parquet(table)?
    } else {
        table::read_csv(table)?
    };
    let run = host::store::reader::RunReader::open(truth)
        .with_context(|| format!("opening {}", truth.display()))?;
    let Some(mut record) = run.organisms()? else {
        bail!(
            "{} has no organisms' ground truth (only simulated acquisitions of scenes with organisms do)",
            truth.display()
        );
    };
    // Tracks cut out of the height map can only be where two cameras see: the organisms
    // elsewhere are not asked for.
    let field = host::track::evaluate::restrict_to_tracked_field(&mut record, table)
        .with_context(|| format!("the field of the tracks in {}", table.display()))?;
    let s = host::track::evaluate::score(&rows, &record, args.match_mm, !args.no_align);
    if args.json {
        let mut v = serde_json::to_value(&s)?;
        v["table"] = serde_json::json!(table.display().to_string());
        v["truth"] = serde_json::json!(truth.display().to_string());
        v["match_mm"] = serde_json::json!(args.match_mm);
        v["field"] = serde_json::json!(if field.is_some() {
            "where two cameras see (the height map's)"
        } else {
            "every camera's"
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    outln!(
        "{} ({}): {} snapshots, {} organisms in view ({} in all), {} tracks",
        table.display(),
        s.kinds.join(", "),
        s.snapshots,
        s.ground_truth,
        s.organisms,
        s.tracks
    );
    if field.is_some() {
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
    Ok(())
}

/// Run `mcam evaluate`.
pub fn run(args: &EvaluateArgs) -> anyhow::Result<()> {
    if let Some(table) = tracks_table(&args.recon) {
        return with_tracks(args, &table);
    }
    if let Some(layout) = &args.gauge_layout {
        return with_layout(args, layout);
    }
    if let Some(heights) = &args.gauge_heights {
        return without_truth(args, heights);
    }
    let Some(truth) = &args.truth else {
        bail!(
            "give --truth RUN.zarr (a simulated acquisition), --gauge-layout FILE or --gauge-heights H1,H2,... (real gauge blocks)"
        );
    };
    check_margin(args)?;
    let e = host::reconstruction::evaluate(&args.recon, truth, args.margin_mm)
        .with_context(|| format!("evaluation of {}", args.recon.display()))?;
    warn_not_done(args, &e.frames_not_done, e.frames.len())?;
    let gauges: Vec<&GaugeReport> = e.frames.iter().filter_map(|f| f.gauge.as_ref()).collect();
    let (mean_accuracy, mean_precision) = means(&gauges);
    if let Some(first) = gauges.first() {
        chart(args, first, gauges.len())?;
    }
    // Over the frames where any point was compared (a frame without one has no figure).
    let measured: Vec<f64> = e
        .frames
        .iter()
        .filter(|f| f.points > 0)
        .map(|f| f.height_rmse_um)
        .collect();
    if measured.is_empty() {
        bail!(
            "no point of {} is seen by two cameras: nothing to evaluate",
            args.recon.display()
        );
    }
    let rmse = measured.iter().sum::<f64>() / measured.len() as f64;
    let organisms: Vec<f64> = e.frames.iter().filter_map(|f| f.organism_rmse_um).collect();
    let organism_rmse =
        (!organisms.is_empty()).then(|| organisms.iter().sum::<f64>() / organisms.len() as f64);
    if args.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "mean_accuracy_um": gauges.first().map(|_| mean_accuracy),
                "mean_precision_um": gauges.first().map(|_| mean_precision),
                "gauge_blocks": gauges.first().map(|g| &g.gauge_blocks),
                "registration_rms_px": e.registration_rms_px,
                "height_rmse_um": rmse,
                "organism_rmse_um": organism_rmse,
                "frames": e.frames,
                "frames_not_done": e.frames_not_done,
            }))?
        );
        return Ok(());
    }
    if let Some(first) = gauges.first() {
        print_table(first, gauges.len(), mean_accuracy, mean_precision);
    }
    outln!("height RMSE {rmse:.1} um over points two cameras see");
    if let Some(r) = organism_rmse {
        outln!(
            "height RMSE {r:.1} um on the organisms ({} of {} frames show one)",
            organisms.len(),
            e.frames.len()
        );
    }
    if let Some(r) = e.registration_rms_px {
        outln!("calibration registration error {r:.3} px RMS in overlaps");
    }
    Ok(())
}

/// The frames of the reconstruction not marked done, said on stderr; an error if no frame is.
fn frames_not_done(args: &EvaluateArgs) -> anyhow::Result<Vec<u64>> {
    let store = host::reconstruction::store::ReconStore::open(&args.recon)?;
    let not_done = store.not_done();
    warn_not_done(args, &not_done, store.done.len())?;
    Ok(not_done)
}

/// Say which frames were not evaluated for not being marked done; fail if `done` is 0.
fn warn_not_done(args: &EvaluateArgs, not_done: &[u64], done: usize) -> anyhow::Result<()> {
    if done == 0 {
        bail!(
            "no frame of {} is marked done (the reconstruction finished none of its {} frames)",
            args.recon.display(),
            not_done.len()
        );
    }
    if !not_done.is_empty() {
        eprintln!(
            "warning: {} of {} frames of {} are not marked done (the reconstruction did not \
             finish them) and are not evaluated: {not_done:?}",
            not_done.len(),
            not_done.len() + done,
            args.recon.display()
        );
    }
    Ok(())
}

fn check_margin(args: &EvaluateArgs) -> anyhow::Result<()> {
    if !(args.margin_mm.is_finite() && (0.0..=100.0).contains(&args.margin_mm)) {
        bail!(
            "--margin-mm {} is not a distance from 0 to 100 mm",
            args.margin_mm
        );
    }
    Ok(())
}

fn with_layout(args: &EvaluateArgs, layout: &std::path::Path) -> anyhow::Result<()> {
    check_margin(args)?;
    let blocks = host::reconstruction::gauge_layout::load(layout)?;
    let gauges = host::reconstruction::evaluate_layout(&args.recon, &blocks, args.margin_mm)
        .with_context(|| format!("gauge evaluation of {}", args.recon.display()))?;
    let not_done = frames_not_done(args)?;
    let (_, gauges): (Vec<u64>, Vec<GaugeReport>) = gauges.into_iter().unzip();
    let refs: Vec<&GaugeReport> = gauges.iter().collect();
    let (mean_accuracy, mean_precision) = means(&refs);
    chart(args, &gauges[0], gauges.len())?;
    if args.json {
        return print_json(&refs, "position", serde_json::to_value(&gauges)?, &not_done);
    }
    print_table(&gauges[0], gauges.len(), mean_accuracy, mean_precision);
    Ok(())
}

fn without_truth(args: &EvaluateArgs, heights: &[f64]) -> anyhow::Result<()> {
    check_margin(args)?;
    let frames = host::reconstruction::evaluate_gauges(
        &args.recon,
        &GaugeOptions {
            heights_mm: heights.to_vec(),
            margin_mm: args.margin_mm,
            min_area_mm2: 1.0,
            png_dir: args.png.clone(),
        },
    )
    .with_context(|| format!("gauge evaluation of {}", args.recon.display()))?;
    let not_done = frames_not_done(args)?;
    eprintln!(
        "warning: --gauge-heights matches blocks by rank, which can swap blocks the height map \
         does not separate; --gauge-layout matches them by position"
    );
    let gauges: Vec<&GaugeReport> = frames.iter().map(|f| &f.gauge).collect();
    let (mean_accuracy, mean_precision) = means(&gauges);
    chart(args, gauges[0], gauges.len())?;
    if args.json {
        return print_json(&gauges, "rank", serde_json::to_value(&frames)?, &not_done);
    }
    print_table(gauges[0], gauges.len(), mean_accuracy, mean_precision);
    let f = &frames[0];
    outln!(
        "blocks found above {:.3} mm; {} other raised region(s) left out",
        f.threshold_mm,
        f.ignored_regions.len()
    );
    for p in frames.iter().filter_map(|f| f.png.as_ref()).take(1) {
        outln!("segmentation preview: {}", p.display());
    }
    Ok(())
}

/// The evaluation without ground truth as JSON: the means over frames, the first frame's
/// blocks, how blocks were matched (`position` or `rank`) and every frame's `frames`.
fn print_json(
    gauges: &[&GaugeReport],
    matched_by: &str,
    frames: serde_json::Value,
    not_done: &[u64],
) -> anyhow::Result<()> {
    let (mean_accuracy, mean_precision) = means(gauges);
    outln!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "mean_accuracy_um": mean_accuracy,
            "mean_precision_um": mean_precision,
            "gauge_blocks": gauges.first().map(|g| &g.gauge_blocks),
            "ground_truth": false,
            "matched_by": matched_by,
            "frames": frames,
            "frames_not_done": not_done,
        }))?
    );
    Ok(())
}

/// `gauge-blocks.png` of the first evaluated frame into `--png`, where asked for.
fn chart(args: &EvaluateArgs, first: &GaugeReport, frames: usize) -> anyhow::Result<()> {
    let Some(dir) = &args.png else {
        return Ok(());
    };
    std::fs::create_dir_all(dir).with_context(|| format!("cannot make {}", dir.display()))?;
    let store = host::reconstruction::store::ReconStore::open(&args.recon)?;
    let downsample = store.attributes.calibration.instrument.downsample;
    let path = dir.join("gauge-blocks.png");
    let name = args.recon.file_name().map_or_else(
        || args.recon.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let subtitle = format!(
        "{name}, {} method, {downsample}x readout, first of {frames} frames",
        store.attributes.method
    );
    host::charts::gauge_chart(
        &path,
        first,
        recon::evaluate::paper_table_s1(downsample),
        &subtitle,
    )?;
    if !args.json {
        outln!("figure: {}", path.display());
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
        "gauge blocks and background, mean over {frames} frame(s): accuracy {accuracy:.1} um, \
         precision {precision:.1} um (robust {:.1} um, first frame), {:.1} % of the footprints \
         with a height",
        first.mean_robust_precision_um,
        first.coverage * 100.0
    );
}
