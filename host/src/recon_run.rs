//! The reconstruction verbs on stores: calibrate from a target acquisition, reconstruct
//! heights and composites of every frame of a run into `RECON.zarr` (with PNG previews), and
//! evaluate a reconstruction against the simulator's ground truth.
//!
//! `RECON.zarr`'s layout and write protocol are [`crate::recon_store`]'s.

use std::path::{Path, PathBuf};

use recon::calibrate::{CalibrateConfig, Calibration};
use recon::canvas::Canvas;
use recon::cnn::Model;
use recon::cnn::train::TrainConfig;
use recon::direct::{DirectConfig, HeightMap};
use recon::evaluate::GaugeReport;
use recon::image::Gray;
use serde::Serialize;
use serde_json::json;

use crate::output::Overwrite;
use crate::recon_store::{ReconStore, ReconWriter};
use crate::run_reader::RunReader;
use crate::store::StoreError;

/// Why a reconstruction verb failed.
#[derive(Debug, thiserror::Error)]
pub enum ReconError {
    /// A store could not be read or written.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The input does not allow it.
    #[error("{0}")]
    Input(String),
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> ReconError {
    ReconError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Calibrate from snapshot `frame` (default: the last) of the target acquisition at `path`,
/// and from the last snapshot of each `raised` acquisition (the same target raised to a known
/// height in mm, e.g. on a stage), if any.
pub fn calibrate(
    path: &Path,
    frame: Option<u64>,
    raised: &[(PathBuf, f64)],
) -> Result<Calibration, ReconError> {
    let run = RunReader::open(path)?;
    let f = frame.unwrap_or(run.frames.saturating_sub(1));
    let images = whole_snapshot(&run, path, f)?;
    let instrument = run.instrument()?;
    let mut targets = Vec::with_capacity(raised.len());
    for (p, h) in raised {
        if !(h.is_finite() && *h != 0.0 && h.abs() <= 20.0) {
            return Err(ReconError::Input(format!(
                "the raised target's height must be non-zero and within 20 mm, got {h}"
            )));
        }
        let r = RunReader::open(p)?;
        if let Some((theirs, ours)) = readout_mismatch(&r.instrument()?, &instrument) {
            return Err(ReconError::Input(format!(
                "{} is a {theirs}, the target a {ours}",
                p.display()
            )));
        }
        let raised_images = whole_snapshot(&r, p, r.frames.saturating_sub(1))?;
        // The flat target given again (the same store or a copy) would fit lenses far off.
        if raised_images
            .iter()
            .zip(&images)
            .all(|(a, b)| a.data == b.data)
        {
            return Err(ReconError::Input(format!(
                "{} holds the same pixels as the flat target {}: a raised target must be the \
                 target raised by {h} mm",
                p.display(),
                path.display()
            )));
        }
        targets.push(recon::calibrate::RaisedTarget {
            images: raised_images,
            height_mm: *h,
        });
    }
    Ok(recon::calibrate::calibrate_with(
        &instrument,
        &images,
        &targets,
        &CalibrateConfig::default(),
        &run.initial_cameras()?,
    ))
}

/// Snapshot `f` of `run` with every camera whole, for calibration.
fn whole_snapshot(run: &RunReader, path: &Path, f: u64) -> Result<Vec<Gray>, ReconError> {
    if run.frames == 0 {
        return Err(ReconError::Input(format!(
            "{} holds no snapshots",
            path.display()
        )));
    }
    if f >= run.frames {
        return Err(ReconError::Input(format!(
            "snapshot {f} does not exist ({} in {})",
            run.frames,
            path.display()
        )));
    }
    let images = run.gray(f)?;
    if let Some(c) = images.iter().position(Option::is_none) {
        return Err(ReconError::Input(format!(
            "camera {c} of snapshot {f} of {} is incomplete: calibration needs every camera whole",
            path.display()
        )));
    }
    Ok(images.into_iter().flatten().collect())
}

/// The photometric-only pass: refit the photometry of `calibration` on the maximum projection
/// over `frames` (default: every snapshot) of the transmission-lit video at `path`, keeping
/// its geometry. Incomplete cameras of a snapshot are left out of that snapshot.
pub fn calibrate_photometric(
    path: &Path,
    calibration: &Calibration,
    frames: Option<&[u64]>,
) -> Result<Calibration, ReconError> {
    calibration
        .validate()
        .map_err(|e| ReconError::Input(format!("the calibration is not usable: {e}")))?;
    let run = RunReader::open(path)?;
    let ins = run.instrument()?;
    if let Some((cal, video)) = readout_mismatch(&calibration.instrument, &ins) {
        return Err(ReconError::Input(format!(
            "the calibration is for a {cal}, {} is a {video}",
            path.display()
        )));
    }
    let all: Vec<u64> = (0..run.frames).collect();
    let frames = frames.unwrap_or(&all);
    if frames.is_empty() {
        return Err(ReconError::Input(format!(
            "{} holds no snapshots",
            path.display()
        )));
    }
    let mut max = recon::photometric::MaxProjection::new();
    for &f in frames {
        if f >= run.frames {
            return Err(ReconError::Input(format!(
                "snapshot {f} does not exist ({} in {})",
                run.frames,
                path.display()
            )));
        }
        max.add(&run.gray(f)?)
            .map_err(|e| ReconError::Input(format!("snapshot {f}: {e}")))?;
    }
    let count = max.frames();
    let background = max.finish(ins.rows * ins.cols).map_err(|c| {
        ReconError::Input(format!(
            "camera {c} is incomplete in every snapshot used: the background needs each camera whole at least once"
        ))
    })?;
    Ok(recon::photometric::photometric(
        calibration,
        &background,
        count,
        &recon::photometric::PhotometricConfig::default(),
    ))
}

/// `None` when `a` and `b` read the same cameras the same way (grid, frame size, binning,
/// crop); otherwise each described as "RxC grid of WxH frames at Nx".
fn readout_mismatch(a: &recon::Instrument, b: &recon::Instrument) -> Option<(String, String)> {
    let key = |i: &recon::Instrument| (i.rows, i.cols, i.frame, i.downsample, i.crop_origin);
    let describe = |i: &recon::Instrument| {
        format!(
            "{}x{} grid of {}x{} frames at {}x",
            i.rows, i.cols, i.frame.0, i.frame.1, i.downsample
        )
    };
    (key(a) != key(b)).then(|| (describe(a), describe(b)))
}

/// What a reconstruction did.
#[derive(Debug, Clone, Serialize)]
pub struct ReconReport {
    /// Frames reconstructed.
    pub frames: u64,
    /// Composite size, columns x rows.
    pub composite: (usize, usize),
    /// Composite pixel, micrometres.
    pub pixel_um: f64,
    /// Seconds per frame, everything included: reading and demosaicing the frame, the
    /// heights, the RGB composite, writing them (and the previews, when asked for).
    pub seconds_per_frame: f64,
    /// Seconds per frame of the height method alone (its grey images in, its height map out:
    /// what a peer's own clock measures).
    pub height_seconds_per_frame: f64,
    /// Composite megapixels per second (of `seconds_per_frame`).
    pub megapixels_per_s: f64,
    /// PNG previews written.
    pub previews: Vec<PathBuf>,
    /// `direct` or `cnn`.
    pub method: String,
    /// The CNN's training, when it was trained here.
    pub training: Option<TrainingReport>,
}

/// How heights are found.
#[derive(Debug, Clone)]
pub enum Method {
    /// The per-frame height search.
    Direct(DirectConfig),
    /// The CNN.
    Cnn(CnnOptions),
}

/// How far from the network's heights the registration refinement searches by default, mm
/// (see [`CnnOptions::refine_mm`]).
pub const CNN_REFINE_MM: f64 = 0.3;

/// The CNN's options.
#[derive(Debug, Clone)]
pub struct CnnOptions {
    /// Apply this trained model instead of training one.
    pub model: Option<PathBuf>,
    /// Save the trained model here.
    pub save_model: Option<PathBuf>,
    /// How to train.
    pub train: TrainConfig,
    /// Frames to train on (default: up to 16 complete snapshots evenly spread).
    pub train_frames: Option<Vec<u64>>,
    /// Run on the GPU (needs the `wgpu` feature).
    pub gpu: bool,
    /// Register the network's heights to the views within this many mm of them
    /// ([`recon::direct::refine_heights`]: a local sweep of the registration cost, its
    /// parabola, confidence and Lucas-Kanade steps); `None` keeps the network's heights as
    /// they are.
    pub refine_mm: Option<f64>,
}

impl Default for CnnOptions {
    fn default() -> Self {
        Self {
            model: None,
            save_model: None,
            train: TrainConfig::default(),
            train_frames: None,
            gpu: false,
            refine_mm: Some(CNN_REFINE_MM),
        }
    }
}

/// What training did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainingReport {
    /// Frames trained on.
    pub frames: Vec<u64>,
    /// Adam steps.
    pub steps: usize,
    /// Seconds of training.
    pub seconds: f64,
    /// Seconds per step.
    pub seconds_per_step: f64,
    /// Registration MSE averaged over the last tenth of the steps.
    pub final_registration: f64,
    /// Where the model was saved.
    pub model: Option<PathBuf>,
}

/// The height method, ready to run.
enum Heights {
    Direct(DirectConfig),
    Cnn(Box<Model>, burn::prelude::Device),
}

/// Up to `n` frames of `0..frames`, evenly spread.
fn spread(frames: u64, n: u64) -> Vec<u64> {
    let n = n.min(frames).max(1);
    (0..n).map(|k| k * frames / n).collect()
}

/// Train (or load) the CNN for a run.
fn prepare_cnn(
    run: &RunReader,
    cameras: &[recon::Camera],
    options: &CnnOptions,
) -> Result<(Model, burn::prelude::Device, Option<TrainingReport>), ReconError> {
    let device = recon::cnn::device(options.gpu).map_err(|e| ReconError::Input(e.to_string()))?;
    if let Some(path) = &options.model {
        let model = Model::load(path, &device).map_err(|e| ReconError::Input(e.to_string()))?;
        return Ok((model, device, None));
    }
    let frames = match &options.train_frames {
        Some(f) => f.clone(),
        None => spread(run.frames, 16),
    };
    let mut data = Vec::with_capacity(frames.len());
    for &f in &frames {
        if f >= run.frames {
            return Err(ReconError::Input(format!(
                "training frame {f} does not exist (the run holds {})",
                run.frames
            )));
        }
        data.push(run.rgb(f)?);
    }
    let started = std::time::Instant::now();
    let mut recent = Vec::new();
    let steps: usize = options.train.rounds.iter().map(|r| r.steps).sum();
    let model = recon::cnn::train::train(&data, cameras, &options.train, &device, &mut |r| {
        if r.step + steps / 10 + 1 > steps {
            recent.push(r.registration);
        }
        tracing::debug!(
            step = r.step,
            registration = r.registration,
            gradient_norm = r.gradient_norm,
            height = r.height,
            "train"
        );
    })
    .map_err(|e| ReconError::Input(e.to_string()))?;
    let seconds = started.elapsed().as_secs_f64();
    if let Some(path) = &options.save_model {
        model
            .save(path)
            .map_err(|e| ReconError::Input(e.to_string()))?;
    }
    Ok((
        model,
        device,
        Some(TrainingReport {
            frames,
            steps,
            seconds,
            seconds_per_step: seconds / steps.max(1) as f64,
            final_registration: recent.iter().sum::<f64>() / recent.len().max(1) as f64,
            model: options.save_model.clone(),
        }),
    ))
}

/// Reconstruct every complete snapshot of `run_path` with `calibration` into `out`.
pub fn reconstruct(
    run_path: &Path,
    calibration: &Calibration,
    out: &Path,
    method: &Method,
    png: Option<&Path>,
) -> Result<ReconReport, ReconError> {
    reconstruct_into(run_path, calibration, out, Overwrite::Refuse, method, png)
}

/// [`reconstruct`], replacing an existing `out` where `overwrite` says so. The output is claimed
/// before any work (a second writer, or an existing output, fails at once).
pub fn reconstruct_into(
    run_path: &Path,
    calibration: &Calibration,
    out: &Path,
    overwrite: Overwrite,
    method: &Method,
    png: Option<&Path>,
) -> Result<ReconReport, ReconError> {
    calibration
        .validate()
        .map_err(|e| ReconError::Input(format!("the calibration is not usable: {e}")))?;
    let run = RunReader::open(run_path)?;
    let ins = run.instrument()?;
    if let Some((cal, run)) = readout_mismatch(&calibration.instrument, &ins) {
        return Err(ReconError::Input(format!(
            "the calibration is for a {cal}, the run is a {run}"
        )));
    }
    let claim = crate::recon_store::claim(out, overwrite)?;
    let cameras = calibration.cameras();
    let canvas = Canvas::covering(&cameras);
    let (heights, training) = match method {
        Method::Cnn(o) => {
            let (model, device, report) = prepare_cnn(&run, &cameras, o)?;
            (Heights::Cnn(Box::new(model), device), report)
        }
        Method::Direct(c) => (Heights::Direct(*c), None),
    };
    let (direct, cnn) = match method {
        Method::Direct(config) => (serde_json::to_value(config).ok(), None),
        Method::Cnn(o) => (
            None,
            Some(json!({
                "model": o.model.as_ref().map(|p| p.display().to_string()),
                "net": match &heights {
                    Heights::Cnn(m, _) => Some(m.config),
                    Heights::Direct(_) => None,
                },
                "train": o.model.is_none().then_some(&o.train),
                "refine_mm": o.refine_mm,
                "training": training,
            })),
        ),
    };
    let attributes = crate::schema::reconstruction::Attributes {
        format: None,
        source: run_path.display().to_string(),
        method: match method {
            Method::Direct(_) => "direct",
            Method::Cnn(_) => "cnn",
        }
        .into(),
        direct,
        cnn,
        canvas,
        calibration: calibration.clone(),
        finished: false,
        frames_done: 0,
    };
    let mut writer = ReconWriter::create(claim, attributes, run.frames)?;
    let started = std::time::Instant::now();
    let mut previews = Vec::new();
    let mut done = 0u32;
    let mut height_seconds = 0f64;
    for f in 0..run.frames {
        let planes = run.rgb(f)?;
        let (hm, seconds): (HeightMap, f64) = match &heights {
            Heights::Cnn(model, device) => {
                let reach = match method {
                    Method::Cnn(o) => o.refine_mm.filter(|r| *r > 0.0),
                    Method::Direct(_) => None,
                };
                let gray = reach.map(|_| run.gray(f)).transpose()?;
                let clock = std::time::Instant::now();
                let mut hm = model.infer(&planes, &cameras, &canvas, device);
                if let (Some(reach), Some(gray)) = (reach, gray) {
                    let config = DirectConfig::for_readout(calibration.instrument.downsample);
                    hm = recon::direct::refine_heights(
                        &gray, &cameras, &canvas, &config, &hm.height, reach,
                    );
                }
                (hm, clock.elapsed().as_secs_f64())
            }
            Heights::Direct(config) => {
                let gray = run.gray(f)?;
                let clock = std::time::Instant::now();
                let hm = recon::direct::reconstruct(&gray, &cameras, &canvas, config);
                (hm, clock.elapsed().as_secs_f64())
            }
        };
        height_seconds += seconds;
        // The RGB composite: each colour plane backprojected through the height map (at the
        // focal plane where it has no height).
        let filled = hm.filled(0.0);
        let comp = recon::stitch::composite_rgb(&planes, &cameras, &canvas, Some(&filled));
        if f == 0 {
            writer.views(&hm.views)?;
        }
        writer.frame(f, &hm.height, &hm.confidence, &comp)?;
        if let Some(dir) = png {
            std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
            let c = dir.join(format!("composite-{f:04}.png"));
            crate::preview::rgb_png(&c, &comp).map_err(|e| file_err(&c, e))?;
            let h = dir.join(format!("height-{f:04}.png"));
            crate::preview::height_png(&h, &hm.height, &hm.views).map_err(|e| file_err(&h, e))?;
            previews.extend([c, h]);
        }
        done += 1;
    }
    writer.finish()?;
    let secs = started.elapsed().as_secs_f64() / f64::from(done.max(1));
    Ok(ReconReport {
        frames: u64::from(done),
        composite: (canvas.width, canvas.height),
        pixel_um: canvas.pixel_mm * 1e3,
        seconds_per_frame: secs,
        height_seconds_per_frame: height_seconds / f64::from(done.max(1)),
        megapixels_per_s: (canvas.width * canvas.height) as f64 / 1e6 / secs.max(1e-9),
        previews,
        method: match method {
            Method::Direct(_) => "direct".into(),
            Method::Cnn(_) => "cnn".into(),
        },
        training,
    })
}

/// One frame's evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct FrameEvaluation {
    /// The frame of the reconstruction.
    pub frame: u64,
    /// Gauge blocks (Table S1), when the scene has them.
    pub gauge: Option<GaugeReport>,
    /// Height RMSE against the scene's true heights, micrometres.
    pub height_rmse_um: f64,
    /// The same after removing the one global offset, micrometres.
    pub height_rmse_offset_removed_um: f64,
    /// Points compared (seen by at least two cameras).
    pub points: usize,
    /// Height RMSE over the points where an organism is (the scene's height above its
    /// surface and blocks there), micrometres; `None` when the frame shows none.
    pub organism_rmse_um: Option<f64>,
    /// Mean error (estimated - true) over those points, micrometres: a map that misses the
    /// organisms reads strongly negative.
    pub organism_mean_error_um: Option<f64>,
    /// Organism points compared.
    pub organism_points: usize,
}

/// The evaluation of a reconstruction against a simulated run's ground truth.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// Calibration registration error against the true geometry, pixels RMS in overlaps.
    pub registration_rms_px: Option<f64>,
    /// Per frame marked done.
    pub frames: Vec<FrameEvaluation>,
    /// The frames not marked done (not evaluated: the reconstruction did not finish them).
    pub frames_not_done: Vec<u64>,
}

/// The simulated scene of a store with ground truth, in the simulator's scene format; `None`
/// for a store without (a real instrument's).
pub fn truth_scene(
    run: &RunReader,
    path: &Path,
) -> Result<Option<sensor_sim::scene::Scene>, ReconError> {
    let Some(scene) = run.truth_scene() else {
        return Ok(None);
    };
    crate::schema::parse(
        scene.clone(),
        &path.join("zarr.json"),
        "mcam.ground_truth.scene",
    )
    .map(Some)
    .map_err(|e| ReconError::Input(e.to_string()))
}

/// The gauge blocks of a simulated scene, as the evaluation takes them.
pub fn truth_blocks(scene: &sensor_sim::scene::Scene) -> Vec<recon::evaluate::Block> {
    scene
        .blocks
        .iter()
        .map(|b| recon::evaluate::Block {
            center_mm: b.center_mm,
            size_mm: b.size_mm,
            nominal_mm: b.height_mm,
        })
        .collect()
}

fn truth_cameras(run: &RunReader, ins: recon::Instrument) -> Option<Vec<recon::Camera>> {
    let cams = run.attributes.geometry.as_ref()?.cameras.as_ref()?;
    cams.iter()
        .map(|c| {
            let p = c.pose;
            Some(recon::Camera::new(
                ins,
                c.row,
                c.col,
                recon::CameraParams {
                    dx: p.dx,
                    dy: p.dy,
                    dz: p.dz,
                    roll: p.roll,
                    pitch: p.pitch,
                    yaw: p.yaw,
                    k1: c.k1,
                    k2: c.k2,
                    p1: 0.0,
                    p2: 0.0,
                    scale: 0.0,
                    photometric: [0.0; 6],
                },
            ))
        })
        .collect()
}

/// Evaluate the reconstruction at `recon_path` against the ground truth of the simulated run
/// at `truth_path`: gauge blocks and background (edges eroded by `margin_mm`), height RMSE
/// over every point two cameras see and over the organisms, and the calibration's
/// registration error.
pub fn evaluate(
    recon_path: &Path,
    truth_path: &Path,
    margin_mm: f64,
) -> Result<Evaluation, ReconError> {
    let truth = RunReader::open(truth_path)?;
    let scene = truth_scene(&truth, truth_path)?.ok_or_else(|| {
        ReconError::Input(format!(
            "{} has no simulator ground truth (for real gauge blocks use --gauge-heights)",
            truth_path.display()
        ))
    })?;
    let blocks = Some(truth_blocks(&scene)).filter(|b| !b.is_empty());
    let store = ReconStore::open(recon_path)?;
    let (canvas, views) = (&store.canvas, &store.views);
    let calibration = Some(&store.attributes.calibration);
    // The truth must be of the instrument and the scene that were reconstructed.
    if let Some(cal) = calibration
        && let Some((ours, theirs)) = readout_mismatch(&cal.instrument, &truth.instrument()?)
    {
        return Err(ReconError::Input(format!(
            "{} is a {theirs}, the reconstruction's calibration a {ours}",
            truth_path.display()
        )));
    }
    // The run reconstructed, where it still is (a moved run cannot be compared, only its
    // readout, above).
    let source_path = Path::new(&store.attributes.source);
    let source = source_path
        .exists()
        .then(|| RunReader::open(source_path))
        .transpose()?;
    if let Some(source) = source {
        let truth_of = |r: &RunReader| r.attributes.ground_truth.clone();
        if truth_of(&source) != truth_of(&truth) {
            return Err(ReconError::Input(format!(
                "{} is the truth of another scene or instrument than the run reconstructed ({})",
                truth_path.display(),
                store.attributes.source
            )));
        }
    }
    let registration_rms_px = calibration.as_ref().and_then(|cal| {
        let t = truth_cameras(&truth, cal.instrument)?;
        Some(recon::evaluate::registration_rms(&cal.cameras(), &t))
    });
    let valid = |k: usize| views.get(k).is_some_and(|v| *v >= 2);
    let mut out = Vec::new();
    for &f in &store.done {
        let hm = store.height(f)?;
        // The frame's time on the sensors' clock (mid-frame is close enough for the organisms'
        // speeds; static scenes do not care).
        let t = truth
            .start_cycles(f)
            .ok()
            .and_then(|s| s.into_iter().find(|c| *c > 0))
            .map_or(0.0, |c| c as f64 / crate::plan::PIXEL_RATE_HZ);
        let mut true_h = canvas.image();
        let mut organism = vec![false; canvas.width * canvas.height];
        for j in 0..canvas.height {
            for i in 0..canvas.width {
                let (x, y) = canvas.center(i, j);
                let k = j * canvas.width + i;
                let h = scene.height(x, y, t);
                true_h.data[k] = h as f32;
                organism[k] = h > scene.block_height(x, y) + 1e-6;
            }
        }
        let (rmse, centred, points) = recon::evaluate::height_rmse(&hm, &true_h, &valid);
        let on_organism = |k: usize| valid(k) && organism[k];
        let (organism_rmse, _, organism_points) =
            recon::evaluate::height_rmse(&hm, &true_h, &on_organism);
        let organism_mean = (0..hm.data.len().min(true_h.data.len()))
            .filter(|&k| on_organism(k))
            .map(|k| f64::from(hm.data[k] - true_h.data[k]))
            .sum::<f64>()
            * 1e3
            / organism_points.max(1) as f64;
        out.push(FrameEvaluation {
            frame: f,
            gauge: blocks
                .as_ref()
                .map(|b| recon::evaluate::gauge_blocks(canvas, &hm, &valid, b, margin_mm)),
            height_rmse_um: rmse,
            height_rmse_offset_removed_um: centred,
            points,
            organism_rmse_um: (organism_points > 0).then_some(organism_rmse),
            organism_mean_error_um: (organism_points > 0).then_some(organism_mean),
            organism_points,
        });
    }
    Ok(Evaluation {
        registration_rms_px,
        frames: out,
        frames_not_done: store.not_done(),
    })
}

/// The gauge blocks of one reconstructed frame, found without ground truth.
#[derive(Debug, Clone, Serialize)]
pub struct FrameGauges {
    /// Frame of the reconstruction.
    pub frame: u64,
    /// The height separating background from blocks, mm.
    pub threshold_mm: f64,
    /// Raised regions that were not taken as blocks, pixels each.
    pub ignored_regions: Vec<usize>,
    /// Table S1.
    pub gauge: GaugeReport,
    /// The segmentation preview, when asked for.
    pub png: Option<PathBuf>,
}

/// How blocks are found without ground truth.
#[derive(Debug, Clone)]
pub struct GaugeOptions {
    /// The blocks' nominal heights, mm (any order; assigned by rank).
    pub heights_mm: Vec<f64>,
    /// Edge erosion, mm (the ground-truth evaluation's margin).
    pub margin_mm: f64,
    /// Smallest block interior kept, mm^2.
    pub min_area_mm2: f64,
    /// Write `segmentation-FFFF.png` previews here.
    pub png_dir: Option<PathBuf>,
}

/// Evaluate the gauge blocks of every frame marked done of the reconstruction at `recon_path`
/// without ground truth: segment each height map ([`recon::segment`]) and report Table S1.
pub fn evaluate_gauges(
    recon_path: &Path,
    options: &GaugeOptions,
) -> Result<Vec<FrameGauges>, ReconError> {
    let store = ReconStore::open(recon_path)?;
    let (canvas, views) = (&store.canvas, &store.views);
    let valid = |k: usize| views.get(k).is_some_and(|v| *v >= 2);
    let erode_px = (options.margin_mm / canvas.pixel_mm).round().max(0.0) as usize; // saturates
    let min_area_px = (options.min_area_mm2 / (canvas.pixel_mm * canvas.pixel_mm)).ceil() as usize;
    if let Some(d) = &options.png_dir {
        std::fs::create_dir_all(d).map_err(|e| file_err(d, e))?;
    }
    let mut out = Vec::new();
    for &f in &store.done {
        let hm = store.height(f)?;
        let seg = recon::segment::gauge_blocks(
            &hm,
            &valid,
            &options.heights_mm,
            erode_px,
            min_area_px.max(1),
        )
        .map_err(|e| ReconError::Input(format!("frame {f}: {e}")))?;
        let png = match &options.png_dir {
            Some(d) => {
                let p = d.join(format!("segmentation-{f:04}.png"));
                crate::preview::segmentation_png(&p, &hm, &seg).map_err(|e| file_err(&p, e))?;
                Some(p)
            }
            None => None,
        };
        out.push(FrameGauges {
            frame: f,
            threshold_mm: seg.threshold_mm,
            ignored_regions: seg.ignored_regions,
            gauge: seg.report,
            png,
        });
    }
    Ok(out)
}

/// Evaluate the gauge blocks of every frame marked done of the reconstruction at `recon_path`
/// at the positions of `blocks` (a layout file's), edges eroded by `margin_mm`: each frame with
/// its report.
pub fn evaluate_layout(
    recon_path: &Path,
    blocks: &[recon::evaluate::Block],
    margin_mm: f64,
) -> Result<Vec<(u64, GaugeReport)>, ReconError> {
    let store = ReconStore::open(recon_path)?;
    let valid = |k: usize| store.views.get(k).is_some_and(|v| *v >= 2);
    store
        .done
        .iter()
        .map(|&f| {
            let hm = store.height(f)?;
            Ok((
                f,
                recon::evaluate::gauge_blocks(&store.canvas, &hm, &valid, blocks, margin_mm),
            ))
        })
        .collect()
}

/// How many cameras see each point of the reconstruction at `recon_path` (its `views`).
pub fn views(recon_path: &Path) -> Result<Vec<u8>, ReconError> {
    Ok(ReconStore::open(recon_path)?.views)
}
