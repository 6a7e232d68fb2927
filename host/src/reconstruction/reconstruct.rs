//! `mcam reconstruct`: heights and composites of every frame of a run into `RECON.zarr`
//! (with PNG previews), by the direct method or the CNN (trained here or loaded).

use super::part::{self, FrameSet, Stage};
use super::*;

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
    /// The device the CNN ran on (none for `direct`).
    pub device: Option<recon::cnn::DeviceInfo>,
    /// Frames asked for but skipped, marked done before (`--resume`).
    pub skipped: u64,
    /// Frames the store marks done now (by this process and any other).
    pub frames_done: u64,
    /// Frames the store has room for (the run's).
    pub store_frames: u64,
    /// Whether every frame of the store is marked done now.
    pub finished: bool,
}

/// How heights are found.
#[derive(Debug, Clone)]
pub enum Method {
    /// The per-frame height search.
    Direct(DirectConfig),
    /// The CNN.
    Cnn(CnnOptions),
}

impl Method {
    /// Its name, as `--method` gives it.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Direct(_) => "direct",
            Self::Cnn(_) => "cnn",
        }
    }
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
    /// With `gpu`, accept a software adapter (a renderer on the CPU) where no GPU is.
    pub gpu_allow_software: bool,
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
            gpu_allow_software: false,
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

/// Where a reconstruction is, for a progress display ([`reconstruct_into`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Training step `step` of `steps` is done (0: training starts).
    Training {
        /// Steps done.
        step: usize,
        /// Steps in all.
        steps: usize,
    },
    /// Frame `done` of `total` is written and marked done (0: the first frame starts).
    Frame {
        /// Frames written.
        done: u64,
        /// Frames in all.
        total: u64,
    },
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
    progress: &mut dyn FnMut(Progress),
) -> Result<
    (
        Model,
        burn::prelude::Device,
        Option<TrainingReport>,
        recon::cnn::DeviceInfo,
    ),
    ReconError,
> {
    let (device, info) = recon::cnn::open_device(recon::cnn::DeviceRequest {
        gpu: options.gpu,
        allow_software: options.gpu_allow_software,
    })?;
    tracing::info!(backend = %info.backend, adapter = %info.adapter, kind = %info.kind, "cnn device");
    if let Some(path) = &options.model {
        let model = Model::load(path, &device)?;
        return Ok((model, device, None, info));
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
    progress(Progress::Training { step: 0, steps });
    tracing::info!(steps, frames = data.len(), "training the height network");
    let model = recon::cnn::train::train(&data, cameras, &options.train, &device, &mut |r| {
        if r.step + steps / 10 + 1 > steps {
            recent.push(r.registration);
        }
        progress(Progress::Training {
            step: r.step + 1,
            steps,
        });
        tracing::debug!(
            step = r.step,
            registration = r.registration,
            gradient_norm = r.gradient_norm,
            height = r.height,
            "train"
        );
    })?;
    let seconds = started.elapsed().as_secs_f64();
    tracing::info!(steps, seconds, "trained");
    if let Some(path) = &options.save_model {
        model.save(path)?;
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
        info,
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
    reconstruct_into(
        run_path,
        calibration,
        out,
        Overwrite::Refuse,
        method,
        png,
        &mut |_| (),
    )
}

/// [`reconstruct()`], replacing an existing `out` where `overwrite` says so, and telling
/// `progress` of every training step and every frame written. The output is claimed before
/// any work (a second writer, or an existing output, fails at once).
pub fn reconstruct_into(
    run_path: &Path,
    calibration: &Calibration,
    out: &Path,
    overwrite: Overwrite,
    method: &Method,
    png: Option<&Path>,
    progress: &mut dyn FnMut(Progress),
) -> Result<ReconReport, ReconError> {
    reconstruct_stage(
        run_path,
        calibration,
        out,
        &Stage::Whole(overwrite.into()),
        method,
        png.map(super::preview::Previews::new).as_ref(),
        progress,
    )
}

/// Each frame's start, seconds from the first frame's (NaN for a frame, or a store, without
/// timestamps).
fn frame_times(run: &RunReader) -> Result<Vec<f64>, ReconError> {
    let mut starts = Vec::with_capacity(run.frames as usize);
    for f in 0..run.frames {
        starts.push(run.start_s(f)?.unwrap_or(f64::NAN));
    }
    let first = starts
        .iter()
        .copied()
        .find(|s| s.is_finite())
        .unwrap_or(0.0);
    Ok(starts.into_iter().map(|s| s - first).collect())
}

/// The CRC-32C of a saved network's file, as the store records it ([`part::MODEL_CRC`]).
fn model_crc(path: &Path) -> Result<String, ReconError> {
    let bytes = std::fs::read(path).map_err(|e| file_err(path, e))?;
    let crc = fpga_proto::crc::crc32c(&bytes);
    Ok(format!("{crc:08x}"))
}

/// Reconstruct as `stage` says: the whole run into a new store, only the store with room for
/// every frame (training and saving the CNN where it needs one), or some frames into a store
/// made before ([`part`]).
pub fn reconstruct_stage(
    run_path: &Path,
    calibration: &Calibration,
    out: &Path,
    stage: &Stage,
    method: &Method,
    png: Option<&super::preview::Previews>,
    progress: &mut dyn FnMut(Progress),
) -> Result<ReconReport, ReconError> {
    let _span = tracing::info_span!(
        "reconstruct",
        run = %run_path.display(),
        out = %out.display(),
        method = method.name()
    )
    .entered();
    calibration
        .validate()
        .map_err(|e| crate::reconstruction::unusable("the calibration is not usable", e))?;
    let run = RunReader::open(run_path)?;
    let ins = run.instrument()?;
    // A calibration of another binning of the same sensor region serves this one.
    let carried;
    let calibration = match readout_mismatch(&calibration.instrument, &ins) {
        None => calibration,
        Some((cal, run)) => match calibration.for_readout(&ins) {
            Some(c) => {
                tracing::info!(calibration = %cal, run = %run, "calibration carried to the run's readout");
                carried = c;
                &carried
            }
            None => {
                return Err(ReconError::Input(format!(
                    "the calibration is for a {cal}, the run is a {run} (another instrument \
                     or sensor region: calibrate this one)"
                )));
            }
        },
    };
    if let Method::Cnn(o) = method {
        match stage {
            Stage::Frames { .. } if o.model.is_none() => {
                return Err(ReconError::Input(
                    "reconstructing part of a run applies a saved network: give --model (the \
                     file --prepare --save-model wrote)"
                        .into(),
                ));
            }
            Stage::Prepare(_) if o.model.is_none() && o.save_model.is_none() => {
                return Err(ReconError::Input(
                    "--prepare trains the network for the parts that follow, which apply it: \
                     give --save-model FILE (or --model to apply one trained before)"
                        .into(),
                ));
            }
            _ => {}
        }
    }
    // Claimed before any work: the whole store, or (for a part) checked to exist first.
    let claim = match stage {
        Stage::Whole(c) | Stage::Prepare(c) => Some((
            crate::reconstruction::store::claim(out, c.overwrite)?,
            c.layout,
        )),
        Stage::Frames { .. } => None,
    };
    let cameras = calibration.cameras();
    let canvas = Canvas::covering(&cameras);
    let (heights, training, device_info) = match method {
        Method::Cnn(o) => {
            // Making the store for a network trained before needs only its shape, read on
            // the CPU (a login node has no GPU).
            let cpu_only;
            let o = match stage {
                Stage::Prepare(_) if o.model.is_some() => {
                    cpu_only = CnnOptions {
                        gpu: false,
                        ..o.clone()
                    };
                    &cpu_only
                }
                _ => o,
            };
            let (model, device, report, info) = prepare_cnn(&run, &cameras, o, progress)?;
            (Heights::Cnn(Box::new(model), device), report, Some(info))
        }
        Method::Direct(c) => (Heights::Direct(*c), None, None),
    };
    let (direct, cnn) = match method {
        Method::Direct(config) => (serde_json::to_value(config).ok(), None),
        Method::Cnn(o) => {
            let saved = o.model.as_ref().or(o.save_model.as_ref());
            let crc = saved.map(|p| model_crc(p)).transpose()?;
            (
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
                    part::MODEL_CRC: crc,
                })),
            )
        }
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
    let (writer, todo, skipped) = match (stage, claim) {
        (Stage::Whole(_), Some((claim, layout))) => (
            ReconWriter::create(claim, attributes, run.frames, layout, &frame_times(&run)?)?,
            (0..run.frames).collect::<Vec<u64>>(),
            0,
        ),
        (Stage::Prepare(_), Some((claim, layout))) => (
            ReconWriter::create(claim, attributes, run.frames, layout, &frame_times(&run)?)?,
            Vec::new(),
            0,
        ),
        (Stage::Frames { set, resume }, _) => {
            let tag = match set {
                FrameSet::All => "frames-all".to_string(),
                FrameSet::Range(r) => format!("frames-{}-{}", r.start, r.end),
                FrameSet::Shard { index, count } => format!("shard-{index}-of-{count}"),
            };
            let (mut writer, theirs) = ReconWriter::join(out, &tag)?;
            part::same_work(&theirs, &attributes).map_err(|why| {
                ReconError::Input(format!(
                    "{} was not made by this reconstruction: {why}",
                    out.display()
                ))
            })?;
            if writer.frames() != run.frames {
                return Err(ReconError::Input(format!(
                    "{} has room for {} frames, the run has {}",
                    out.display(),
                    writer.frames(),
                    run.frames
                )));
            }
            let wanted = set.frames(run.frames)?;
            let marked = writer.marked_done()?;
            let is_done = |f: &u64| marked.binary_search(f).is_ok();
            let (done_before, todo): (Vec<u64>, Vec<u64>) =
                wanted.into_iter().partition(|f| *resume && is_done(f));
            if todo.iter().any(is_done) {
                writer.reopen()?;
            }
            for f in todo.iter().filter(|f| is_done(f)) {
                writer.unmark(*f)?;
            }
            (writer, todo, done_before.len() as u64)
        }
        _ => unreachable!("a whole store is claimed before any work"),
    };
    let reach = match method {
        Method::Cnn(o) => o.refine_mm.filter(|r| *r > 0.0),
        Method::Direct(_) => None,
    };
    let refine_config = DirectConfig::for_readout(calibration.instrument.downsample);
    let find = |planes: Option<&[Option<[Gray; 3]>]>, gray: Option<&[Option<Gray>]>| match &heights
    {
        Heights::Cnn(model, device) => {
            let hm = model.infer(planes.unwrap_or_default(), &cameras, &canvas, device);
            match (reach, gray) {
                (Some(reach), Some(gray)) => recon::direct::refine_heights(
                    gray,
                    &cameras,
                    &canvas,
                    &refine_config,
                    &hm.height,
                    reach,
                ),
                _ => hm,
            }
        }
        Heights::Direct(config) => {
            recon::direct::reconstruct(gray.unwrap_or_default(), &cameras, &canvas, config)
        }
    };
    let job = super::frames::Job {
        run: &run,
        cameras: &cameras,
        canvas: &canvas,
        needs_rgb: matches!(heights, Heights::Cnn(..)),
        needs_gray: matches!(heights, Heights::Direct(_)) || reach.is_some(),
        png,
        clim: std::sync::OnceLock::new(),
    };
    let started = std::time::Instant::now();
    let super::frames::Done {
        writer,
        frames: done,
        height_seconds,
        previews,
    } = super::frames::run(&job, writer, &todo, &find, progress)?;
    let frames_done = writer.marked_done()?.len() as u64;
    let store_frames = writer.frames();
    let (_, finished) = writer.finish()?;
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
        device: device_info,
        skipped,
        frames_done,
        store_frames,
        finished,
    })
}
