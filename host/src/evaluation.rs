//! `mcam evaluate`'s options and work, shared by the command and the Python package
//! (`mcam.evaluate(path, **options)` passes its keywords through the same clap parser).
//!
//! A reconstruction is scored against the simulator's ground truth (`--truth`), or for real
//! recordings at the gauge blocks' positions from a layout file (`--gauge-layout`) or from
//! their nominal heights alone (`--gauge-heights`, matched by rank); tracks (a `mcam track`
//! folder or its table) are scored against the simulated run's organisms. [`Outcome::to_json`]
//! is what `--json` prints and what Python returns.

use std::path::{Path, PathBuf};

use clap::Args;
use recon::evaluate::GaugeReport;

use crate::reconstruction::GaugeOptions;

/// The options of `mcam evaluate` besides its input and `--json`.
#[derive(Debug, Clone, Args)]
pub struct EvaluateOptions {
    /// The simulated acquisition with the ground truth.
    #[arg(long, conflicts_with_all = ["gauge_heights", "gauge_layout"])]
    pub truth: Option<PathBuf>,
    /// Without ground truth: where the gauge blocks stand and their nominal heights (TOML,
    /// `[[blocks]]` with `center_mm`, `size_mm`, `height_mm`); blocks are matched by position.
    /// The simulator's: `sensor-sim/scenes/gauge-blocks.layout.toml`.
    #[arg(long, conflicts_with = "gauge_heights")]
    pub gauge_layout: Option<PathBuf>,
    /// Without ground truth or layout: the gauge blocks' nominal heights in mm, comma
    /// separated (e.g. `1,1.02,1.05,1.1,1.2,1.4`); blocks are found in the height map and
    /// matched by rank, which can swap blocks the map does not separate (refused when two
    /// are closer than their spread).
    #[arg(long, value_delimiter = ',')]
    pub gauge_heights: Option<Vec<f64>>,
    /// Edge erosion of blocks and background, mm.
    #[arg(long, default_value_t = 1.0)]
    pub margin_mm: f64,
    /// Write the figures here: `gauge-blocks.png` (each block's accuracy and precision beside
    /// the paper's Table S1 for the readout) and, with `--gauge-heights`, the segmentation
    /// previews (`segmentation-FFFF.png`).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Tracks: how near a track's row must be to an organism to count as it, mm.
    #[arg(long, default_value_t = 1.0)]
    pub match_mm: f64,
    /// Tracks: compare positions as they are, without first removing the one offset between
    /// the calibration's frame and the simulator's (a flat target leaves the array's position
    /// free).
    #[arg(long)]
    pub no_align: bool,
}

/// Why an evaluation did not happen.
#[derive(Debug, thiserror::Error)]
pub enum EvaluateError {
    /// The options, or what they ask of the input, cannot be used (the message names them).
    #[error("{0}")]
    Options(String),
    /// A step failed: reading a store or a table, the evaluation itself, a figure.
    #[error("{what}")]
    Failed {
        /// What was being done.
        what: String,
        /// Why it failed.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

fn failed<E: std::error::Error + Send + Sync + 'static>(
    what: impl Into<String>,
) -> impl FnOnce(E) -> EvaluateError {
    let what = what.into();
    move |e| EvaluateError::Failed {
        what,
        source: Box::new(e),
    }
}

fn refuse<T>(message: impl Into<String>) -> Result<T, EvaluateError> {
    Err(EvaluateError::Options(message.into()))
}

impl EvaluateOptions {
    /// The options from command-line words (`["--truth", "run.zarr", "--margin-mm", "0.5"]`),
    /// through the command's own parser.
    pub fn from_words<I, S>(words: I) -> Result<Self, EvaluateError>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<str>,
    {
        crate::words::parse("evaluate", words).map_err(EvaluateError::Options)
    }

    fn check_margin(&self) -> Result<(), EvaluateError> {
        if !(self.margin_mm.is_finite() && (0.0..=100.0).contains(&self.margin_mm)) {
            return refuse(format!(
                "--margin-mm {} is not a distance from 0 to 100 mm",
                self.margin_mm
            ));
        }
        Ok(())
    }
}

/// The tracks table `path` names: a `mcam track` folder's `tracks.csv` (or its
/// `tracks.parquet`), or a CSV or Parquet file; `None` for anything else (a reconstruction).
pub fn tracks_table(path: &Path) -> Option<PathBuf> {
    if path.is_dir() {
        return ["tracks.csv", "tracks.parquet"]
            .into_iter()
            .map(|name| path.join(name))
            .find(|t| t.is_file());
    }
    let ext = path.extension()?.to_str()?;
    matches!(ext, "csv" | "parquet").then(|| path.to_path_buf())
}

/// Gauge blocks evaluated: the means over frames and the first frame's blocks.
#[derive(Debug, Clone)]
pub struct Gauges {
    /// Table S1 of the first evaluated frame.
    pub first: GaugeReport,
    /// How many frames were evaluated.
    pub frames: usize,
    /// Mean accuracy over frames, um.
    pub mean_accuracy_um: f64,
    /// Mean precision over frames, um.
    pub mean_precision_um: f64,
}

impl Gauges {
    fn of(reports: &[&GaugeReport]) -> Option<Self> {
        let first = (*reports.first()?).clone();
        let n = reports.len() as f64;
        Some(Self {
            first,
            frames: reports.len(),
            mean_accuracy_um: reports.iter().map(|r| r.mean_accuracy_um).sum::<f64>() / n,
            mean_precision_um: reports.iter().map(|r| r.mean_precision_um).sum::<f64>() / n,
        })
    }
}

/// What an evaluation found.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// Tracks against the simulated organisms.
    Tracks {
        /// The table scored.
        table: PathBuf,
        /// The simulated run.
        truth: PathBuf,
        /// The match distance, mm.
        match_mm: f64,
        /// Whether the organisms were restricted to where two cameras see.
        two_camera_field: bool,
        /// The scores.
        scores: crate::track::evaluate::Scores,
    },
    /// A reconstruction against the simulator's ground truth.
    Truth {
        /// The gauge blocks, where the scene has them.
        gauges: Option<Gauges>,
        /// The evaluation per frame.
        evaluation: crate::reconstruction::Evaluation,
        /// Height RMSE over points two cameras see, mean over frames, um.
        height_rmse_um: f64,
        /// Height RMSE on the organisms, mean over the frames that show one, um.
        organism_rmse_um: Option<f64>,
        /// How many frames show an organism.
        organism_frames: usize,
        /// The figure written, if asked for.
        figure: Option<PathBuf>,
    },
    /// A reconstruction's gauge blocks without ground truth.
    Blocks {
        /// How the blocks were matched: `position` (a layout) or `rank` (heights alone).
        matched_by: &'static str,
        /// The gauge blocks.
        gauges: Gauges,
        /// Per frame: the reports (by layout) or what segmentation found (by rank).
        frames: serde_json::Value,
        /// By rank: the first frame's separating height and the raised regions left out.
        segmentation: Option<(f64, usize, Option<PathBuf>)>,
        /// The frames not marked done.
        frames_not_done: Vec<u64>,
        /// The figure written, if asked for.
        figure: Option<PathBuf>,
    },
}

impl Outcome {
    /// What `mcam evaluate --json` prints.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::json;
        match self {
            Self::Tracks {
                table,
                truth,
                match_mm,
                two_camera_field,
                scores,
            } => {
                let mut v = serde_json::to_value(scores).unwrap_or_default();
                v["table"] = json!(table.display().to_string());
                v["truth"] = json!(truth.display().to_string());
                v["match_mm"] = json!(match_mm);
                v["field"] = json!(if *two_camera_field {
                    "where two cameras see (the height map's)"
                } else {
                    "every camera's"
                });
                v
            }
            Self::Truth {
                gauges,
                evaluation,
                height_rmse_um,
                organism_rmse_um,
                figure,
                ..
            } => json!({
                "mean_accuracy_um": gauges.as_ref().map(|g| g.mean_accuracy_um),
                "mean_precision_um": gauges.as_ref().map(|g| g.mean_precision_um),
                "gauge_blocks": gauges.as_ref().map(|g| &g.first.gauge_blocks),
                "ground_truth": true,
                "registration_rms_px": evaluation.registration_rms_px,
                "height_rmse_um": height_rmse_um,
                "organism_rmse_um": organism_rmse_um,
                "frames": evaluation.frames,
                "frames_not_done": evaluation.frames_not_done,
                "figure": figure.as_ref().map(|p| p.display().to_string()),
            }),
            Self::Blocks {
                matched_by,
                gauges,
                frames,
                frames_not_done,
                figure,
                ..
            } => json!({
                "mean_accuracy_um": gauges.mean_accuracy_um,
                "mean_precision_um": gauges.mean_precision_um,
                "gauge_blocks": gauges.first.gauge_blocks,
                "ground_truth": false,
                "matched_by": matched_by,
                "frames": frames,
                "frames_not_done": frames_not_done,
                "figure": figure.as_ref().map(|p| p.display().to_string()),
            }),
        }
    }
}

/// Evaluate `path` (a reconstruction, or tracks) as `options` say; `warn` hears what the
/// evaluation leaves out (frames not done, blocks matched by rank).
pub fn evaluate(
    path: &Path,
    options: &EvaluateOptions,
    warn: &mut dyn FnMut(String),
) -> Result<Outcome, EvaluateError> {
    if let Some(table) = tracks_table(path) {
        return tracks(&table, options);
    }
    options.check_margin()?;
    if let Some(layout) = &options.gauge_layout {
        let blocks = crate::reconstruction::gauge_layout::load(layout)
            .map_err(failed(format!("the gauge layout {}", layout.display())))?;
        let reports = crate::reconstruction::evaluate_layout(path, &blocks, options.margin_mm)
            .map_err(failed(format!("gauge evaluation of {}", path.display())))?;
        let frames_not_done = not_done(path, warn)?;
        let reports: Vec<GaugeReport> = reports.into_iter().map(|(_, g)| g).collect();
        let refs: Vec<&GaugeReport> = reports.iter().collect();
        let Some(gauges) = Gauges::of(&refs) else {
            return refuse(format!("no frame of {} to evaluate", path.display()));
        };
        let figure = chart(path, options, &gauges)?;
        return Ok(Outcome::Blocks {
            matched_by: "position",
            frames: serde_json::to_value(&reports).unwrap_or_default(),
            gauges,
            segmentation: None,
            frames_not_done,
            figure,
        });
    }
    if let Some(heights) = &options.gauge_heights {
        let found = crate::reconstruction::evaluate_gauges(
            path,
            &GaugeOptions {
                heights_mm: heights.clone(),
                margin_mm: options.margin_mm,
                min_area_mm2: 1.0,
                png_dir: options.png.clone(),
            },
        )
        .map_err(failed(format!("gauge evaluation of {}", path.display())))?;
        let frames_not_done = not_done(path, warn)?;
        warn(
            "--gauge-heights matches blocks by rank, which can swap blocks the height map does \
             not separate; --gauge-layout matches them by position"
                .into(),
        );
        let refs: Vec<&GaugeReport> = found.iter().map(|f| &f.gauge).collect();
        let Some(gauges) = Gauges::of(&refs) else {
            return refuse(format!("no frame of {} to evaluate", path.display()));
        };
        let figure = chart(path, options, &gauges)?;
        let segmentation = found
            .first()
            .map(|f| (f.threshold_mm, f.ignored_regions.len(), f.png.clone()));
        return Ok(Outcome::Blocks {
            matched_by: "rank",
            frames: serde_json::to_value(&found).unwrap_or_default(),
            gauges,
            segmentation,
            frames_not_done,
            figure,
        });
    }
    let Some(truth) = &options.truth else {
        return refuse(
            "give --truth RUN.zarr (a simulated acquisition), --gauge-layout FILE or \
             --gauge-heights H1,H2,... (real gauge blocks)",
        );
    };
    let evaluation = crate::reconstruction::evaluate(path, truth, options.margin_mm)
        .map_err(failed(format!("evaluation of {}", path.display())))?;
    said_not_done(
        path,
        &evaluation.frames_not_done,
        evaluation.frames.len(),
        warn,
    )?;
    let reports: Vec<&GaugeReport> = evaluation
        .frames
        .iter()
        .filter_map(|f| f.gauge.as_ref())
        .collect();
    let gauges = Gauges::of(&reports);
    let figure = match &gauges {
        Some(g) => chart(path, options, g)?,
        None => None,
    };
    // Over the frames where any point was compared (a frame without one has no figure).
    let measured: Vec<f64> = evaluation
        .frames
        .iter()
        .filter(|f| f.points > 0)
        .map(|f| f.height_rmse_um)
        .collect();
    if measured.is_empty() {
        return refuse(format!(
            "no point of {} is seen by two cameras: nothing to evaluate",
            path.display()
        ));
    }
    let height_rmse_um = measured.iter().sum::<f64>() / measured.len() as f64;
    let organisms: Vec<f64> = evaluation
        .frames
        .iter()
        .filter_map(|f| f.organism_rmse_um)
        .collect();
    let organism_rmse_um =
        (!organisms.is_empty()).then(|| organisms.iter().sum::<f64>() / organisms.len() as f64);
    Ok(Outcome::Truth {
        gauges,
        height_rmse_um,
        organism_rmse_um,
        organism_frames: organisms.len(),
        evaluation,
        figure,
    })
}

/// `evaluate TRACKS --truth RUN`.
fn tracks(table: &Path, options: &EvaluateOptions) -> Result<Outcome, EvaluateError> {
    let Some(truth) = &options.truth else {
        return refuse("scoring tracks needs the simulated run they came from: --truth RUN.zarr");
    };
    if !(options.match_mm > 0.0 && options.match_mm.is_finite()) {
        return refuse(format!(
            "--match-mm must be a positive length, got {}",
            options.match_mm
        ));
    }
    use crate::track::table as t;
    let rows = if table.extension().is_some_and(|e| e == "parquet") {
        t::read_parquet(table)
    } else {
        t::read_csv(table)
    }
    .map_err(failed(format!("reading {}", table.display())))?;
    let run = crate::store::reader::RunReader::open(truth)
        .map_err(failed(format!("opening {}", truth.display())))?;
    let record = run
        .organisms()
        .map_err(failed(format!("the organisms of {}", truth.display())))?;
    let Some(mut record) = record else {
        return refuse(format!(
            "{} has no organisms' ground truth (only simulated acquisitions of scenes with \
             organisms do)",
            truth.display()
        ));
    };
    // Tracks cut out of the height map can only be where two cameras see: the organisms
    // elsewhere are not asked for.
    let field = crate::track::evaluate::restrict_to_tracked_field(&mut record, table).map_err(
        failed(format!("the field of the tracks in {}", table.display())),
    )?;
    let scores = crate::track::evaluate::score(&rows, &record, options.match_mm, !options.no_align);
    Ok(Outcome::Tracks {
        table: table.to_path_buf(),
        truth: truth.clone(),
        match_mm: options.match_mm,
        two_camera_field: field.is_some(),
        scores,
    })
}

/// The frames of the reconstruction not marked done, said through `warn`; an error if no
/// frame is.
fn not_done(path: &Path, warn: &mut dyn FnMut(String)) -> Result<Vec<u64>, EvaluateError> {
    let store = crate::reconstruction::store::ReconStore::open(path)
        .map_err(failed(format!("opening {}", path.display())))?;
    let not_done = store.not_done();
    said_not_done(path, &not_done, store.done.len(), warn)?;
    Ok(not_done)
}

/// Say which frames were not evaluated for not being marked done; fail if `done` is 0.
fn said_not_done(
    path: &Path,
    not_done: &[u64],
    done: usize,
    warn: &mut dyn FnMut(String),
) -> Result<(), EvaluateError> {
    if done == 0 {
        return refuse(format!(
            "no frame of {} is marked done (the reconstruction finished none of its {} frames)",
            path.display(),
            not_done.len()
        ));
    }
    if !not_done.is_empty() {
        warn(format!(
            "{} of {} frames of {} are not marked done (the reconstruction did not finish \
             them) and are not evaluated: {not_done:?}",
            not_done.len(),
            not_done.len() + done,
            path.display()
        ));
    }
    Ok(())
}

/// `gauge-blocks.png` of the first evaluated frame into `--png`, where asked for.
fn chart(
    path: &Path,
    options: &EvaluateOptions,
    gauges: &Gauges,
) -> Result<Option<PathBuf>, EvaluateError> {
    let Some(dir) = &options.png else {
        return Ok(None);
    };
    std::fs::create_dir_all(dir).map_err(failed(format!("cannot make {}", dir.display())))?;
    let store = crate::reconstruction::store::ReconStore::open(path)
        .map_err(failed(format!("opening {}", path.display())))?;
    let downsample = store.attributes.calibration.instrument.downsample;
    let out = dir.join("gauge-blocks.png");
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let subtitle = format!(
        "{name}, {} method, {downsample}x readout, first of {} frames",
        store.attributes.method, gauges.frames
    );
    crate::charts::gauge_chart(
        &out,
        &gauges.first,
        recon::evaluate::paper_table_s1(downsample),
        &subtitle,
    )
    .map_err(failed(format!("drawing {}", out.display())))?;
    Ok(Some(out))
}
