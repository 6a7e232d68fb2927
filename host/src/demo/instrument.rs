//! The end-to-end demonstration on the simulated instrument, through the same stack a user's
//! acquisition takes: open `sim` (firmware-shim bring-up of a sensor-sim array looking at a
//! scene), identify the sensors, plan and apply a preset over the control link, acquire
//! snapshots through the tokio pipeline into a Zarr store, and write a debayered PNG preview
//! of every camera's last frame. Then (unless turned off) acquire the calibration target with
//! the same instrument, calibrate, reconstruct heights and composites of the run (training the
//! height CNN on it, or with the direct search), write their previews, and evaluate the gauge
//! blocks against the simulator's truth.
//!
//! This is what `mcam demo` runs.
//!
//! One file, long: the demo is one sequence (acquire, calibrate, reconstruct, compare with the peer) whose steps share its configuration and its report.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use recon::image::BayerPattern;
use serde::Serialize;

use crate::acquire::{
    self, AcquireOptions, AcquireStats, CameraFrame, RunError, SinkError, Snapshot, SnapshotSink,
};
use crate::device::{DeviceError, Mcam};
use crate::plan::{ModeRequest, PlanError};
use crate::store::{StoreConfig, StoreError, ZarrSink};

/// What to run.
#[derive(Debug, Clone)]
pub struct SimDemoConfig {
    /// Camera grid rows.
    pub rows: usize,
    /// Camera grid columns.
    pub cols: usize,
    /// Scene preset name or TOML path.
    pub scene: String,
    /// Preset mode.
    pub mode: String,
    /// Snapshots to acquire.
    pub snapshots: u64,
    /// Where to write the store and the PNG previews (nothing written if `None`).
    pub out: Option<PathBuf>,
    /// Instrument seed.
    pub seed: u64,
    /// Show a progress bar.
    pub progress: bool,
    /// Also calibrate (from an acquisition of the calibration target), reconstruct and
    /// evaluate the gauge blocks (needs `out`).
    pub reconstruct: bool,
    /// How the reconstruction finds heights (the direct method's windows are sized for the
    /// readout, [`recon::direct::DirectConfig::for_readout`]).
    pub method: crate::reconstruction::Method,
    /// Calibrate from the one flat snapshot of the target only (no raised snapshot): the
    /// lens heights and the tilt-against-offset split come from the tolerances.
    pub flat_only: bool,
    /// Also run the OpenCV peer (this script, [`crate::reconstruction::peer`]) on the last gauge snapshot with
    /// the simulator's true geometry, and evaluate it the same way.
    pub peer: Option<PathBuf>,
}

/// What happened.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimDemoReport {
    /// Cameras streaming.
    pub cameras: usize,
    /// Mode.
    pub mode: String,
    /// Frames per second of the mode.
    pub fps: f64,
    /// Camera frames that arrived whole and verified.
    pub frames_complete: u64,
    /// Camera frames delivered marked incomplete.
    pub frames_incomplete: u64,
    /// Largest spread of the cameras' frame-start timestamps within one snapshot, seconds.
    pub start_skew_s: f64,
    /// Bytes received.
    pub bytes: u64,
    /// The Zarr store written.
    pub store: Option<PathBuf>,
    /// PNG previews written.
    pub previews: Vec<PathBuf>,
    /// Everything the acquisition counted.
    pub stats: AcquireStats,
    /// The reconstruction, when it ran.
    pub reconstruction: Option<DemoReconstruction>,
}

/// What the reconstruction part of the demo did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoReconstruction {
    /// The readout's binning (1, 2 or 4): which of the paper's Table S1 columns applies.
    pub downsample: u32,
    /// The calibration file.
    pub calibration: PathBuf,
    /// Stitching loss before and after calibration.
    pub calibration_loss: (f64, f64),
    /// The reconstruction store.
    pub store: PathBuf,
    /// Its previews.
    pub previews: Vec<PathBuf>,
    /// Seconds per reconstructed frame, everything included.
    pub seconds_per_frame: f64,
    /// Seconds per frame of the height method alone (what the peer's clock measures).
    pub height_seconds_per_frame: f64,
    /// With the CNN: the trained network's own heights (no registration refinement) on the
    /// same last frame, and their seconds per frame.
    pub network_alone: Option<(recon::evaluate::GaugeReport, f64)>,
    /// `cnn` or `direct`.
    pub method: String,
    /// The CNN's training, when it ran.
    pub training: Option<crate::reconstruction::TrainingReport>,
    /// Gauge-block evaluation of the last frame against the simulator's truth.
    pub gauge: Option<recon::evaluate::GaugeReport>,
    /// Seconds the calibration took.
    pub calibration_seconds: f64,
    /// Which calibration parameters came from the data and which from the tolerances.
    pub calibration_summary: Option<String>,
    /// The calibration's warnings.
    pub calibration_warnings: Vec<String>,
    /// The OpenCV peer on the same frame with the true geometry, when asked for.
    pub peers: Vec<PeerRun>,
}

/// The OpenCV peer's result on the demo's last gauge snapshot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeerRun {
    /// `sgbm` or `sgbm+lk`.
    pub method: String,
    /// Seconds of estimation for the frame (its own clock, loading excluded).
    pub seconds_per_frame: f64,
    /// Composite megapixels per second.
    pub megapixels_per_s: f64,
    /// Table S1 against the simulator's truth.
    pub gauge: recon::evaluate::GaugeReport,
}

/// Why the demonstration failed.
#[derive(Debug, thiserror::Error)]
pub enum SimDemoError {
    /// The instrument failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The mode could not be planned.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The acquisition failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// Calibration or reconstruction failed.
    #[error(transparent)]
    Recon(#[from] crate::reconstruction::ReconError),
    /// The store could not be created.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A bad option.
    #[error("{0}")]
    Config(String),
    /// The OpenCV peer could not run.
    #[error(transparent)]
    Peer(#[from] crate::reconstruction::peer::PeerError),
    /// A file could not be written or removed.
    #[error("cannot write {}", path.display())]
    Write {
        /// File.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// Forwards to a store (if any) and keeps the last snapshot for the previews.
struct KeepLast {
    inner: Option<ZarrSink>,
    last: Arc<Mutex<Option<Snapshot>>>,
}

impl SnapshotSink for KeepLast {
    fn write(&mut self, index: u64, s: &Snapshot) -> Result<(), SinkError> {
        if let Some(z) = self.inner.as_mut() {
            z.write(index, s)?;
        }
        *self.last.lock().unwrap_or_else(|p| p.into_inner()) = Some(s.clone());
        Ok(())
    }
    fn finish(&mut self, stats: &AcquireStats) -> Result<(), SinkError> {
        self.inner.as_mut().map_or(Ok(()), |z| z.finish(stats))
    }
}

/// Open the simulated instrument (this grid and seed) looking at `scene`, identify it, and
/// apply the demo's preset over the control link.
fn open_in_mode(
    config: &SimDemoConfig,
    scene: &str,
) -> Result<(Mcam, crate::device::Identity, crate::plan::Plan), SimDemoError> {
    let uri = format!(
        "sim?cameras={}x{}&scene={}&seed={}",
        config.rows,
        config.cols,
        crate::device::uri::encode_value(scene),
        config.seed
    );
    let mut mcam = Mcam::open(&uri)?;
    let identity = mcam.identify()?;
    let request = ModeRequest::preset(&config.mode)
        .ok_or_else(|| PlanError::UnknownMode(config.mode.clone()))?;
    let plan = mcam.plan_for(&request)?;
    mcam.apply(&plan)?;
    Ok((mcam, identity, plan))
}

/// Run the demonstration.
pub fn run(config: &SimDemoConfig) -> Result<SimDemoReport, SimDemoError> {
    if config.scene.contains(['&', '?', '=']) {
        return Err(SimDemoError::Config(format!(
            "scene `{}`: names and paths with & ? = are not supported",
            config.scene
        )));
    }
    if config.snapshots == 0 {
        return Err(SimDemoError::Config(
            "at least one snapshot is needed".into(),
        ));
    }
    let (mut mcam, identity, plan) = open_in_mode(config, &config.scene)?;
    let store = match &config.out {
        Some(dir) => {
            let path = dir.join("demo.zarr");
            remove_previous_demo(&path)?;
            Some(ZarrSink::create(StoreConfig::for_acquisition(
                path.clone(),
                &mcam,
                &identity,
                &plan,
            ))?)
            .map(|z| (z, path))
        }
        None => None,
    };
    let (inner, store_path) = match store {
        Some((z, p)) => (Some(z), Some(p)),
        None => (None, None),
    };
    let last = Arc::new(Mutex::new(None));
    let stats = acquire::acquire(
        &mut mcam,
        config.snapshots,
        Box::new(KeepLast {
            inner,
            last: last.clone(),
        }),
        &AcquireOptions {
            progress: config.progress,
            ctrl_c: true,
            ..AcquireOptions::default()
        },
        Arc::new(AtomicBool::new(false)),
    )?;
    let mut previews = Vec::new();
    let last = last.lock().unwrap_or_else(|p| p.into_inner()).take();
    if let (Some(dir), Some(snapshot)) = (&config.out, last) {
        for f in snapshot.frames.iter().flatten() {
            let c = usize::from(f.camera);
            let path = dir.join(format!(
                "camera-{}-{}.png",
                c / config.cols,
                c % config.cols
            ));
            write_preview(&path, f, plan.bayer_pattern())?;
            previews.push(path);
        }
    }
    let reconstruction = match (&config.out, &store_path, config.reconstruct) {
        (Some(dir), Some(run), true) => Some(reconstruct(config, dir, run)?),
        _ => None,
    };
    Ok(SimDemoReport {
        reconstruction,
        cameras: config.rows * config.cols,
        mode: plan.name.clone(),
        fps: plan.fps,
        frames_complete: stats.frames_complete,
        frames_incomplete: stats.frames_incomplete,
        start_skew_s: stats.start_skew_s,
        bytes: stats.bytes,
        store: store_path,
        previews,
        stats,
    })
}

/// Acquire the calibration target with the same instrument, calibrate, reconstruct the run,
/// evaluate its gauge blocks.
fn reconstruct(
    config: &SimDemoConfig,
    dir: &Path,
    run: &Path,
) -> Result<DemoReconstruction, SimDemoError> {
    // The flat target on the focal plane, and raised on the stage: the second height fixes
    // where each lens is, which the first alone leaves to the priors.
    let target = dir.join("target.zarr");
    acquire_target(config, "calibration-target", &target)?;
    let mut raised = Vec::new();
    if !config.flat_only {
        let path = dir.join("target-raised.zarr");
        acquire_target(config, RAISED_SCENE, &path)?;
        let height = crate::reconstruction::truth::scene(RAISED_SCENE)?
            .surface
            .height_mm;
        raised.push((path, height));
    }
    let started = std::time::Instant::now();
    let cal = crate::reconstruction::calibrate(&target, None, &raised)?;
    let calibration_seconds = started.elapsed().as_secs_f64();
    let calibration = dir.join("calib.json");
    std::fs::write(
        &calibration,
        serde_json::to_string_pretty(&cal).unwrap_or_default(),
    )
    .map_err(|e| SimDemoError::Write {
        path: calibration.clone(),
        source: e.into(),
    })?;
    let store = dir.join("recon.zarr");
    if store.exists() {
        std::fs::remove_dir_all(&store).map_err(|e| SimDemoError::Write {
            path: store.clone(),
            source: e.into(),
        })?;
    }
    // The direct method's windows follow the readout, as `mcam reconstruct` sizes them.
    let method = match &config.method {
        crate::reconstruction::Method::Direct(c) => {
            let d = recon::direct::DirectConfig::for_readout(cal.instrument.downsample);
            crate::reconstruction::Method::Direct(recon::direct::DirectConfig {
                window: d.window,
                high_pass: d.high_pass,
                ..*c
            })
        }
        // The trained network is kept, to show it without the refinement too.
        crate::reconstruction::Method::Cnn(o) => {
            crate::reconstruction::Method::Cnn(crate::reconstruction::CnnOptions {
                save_model: o.save_model.clone().or_else(|| Some(dir.join("net.bpk"))),
                ..o.clone()
            })
        }
    };
    let r = crate::reconstruction::reconstruct(run, &cal, &store, &method, Some(dir))?;
    // The scene's truth is in the run; a scene without gauge blocks has no gauge figures.
    let last_gauge = |store: &Path| -> Result<_, SimDemoError> {
        Ok(crate::reconstruction::evaluate(store, run, 1.0)?
            .frames
            .pop()
            .and_then(|f| f.gauge))
    };
    let gauge = last_gauge(&store)?;
    // The network's own heights, before they are registered to the views.
    let network_alone = match &method {
        crate::reconstruction::Method::Cnn(o) if o.refine_mm.is_some() => {
            let alone = dir.join("recon-network.zarr");
            if alone.exists() {
                std::fs::remove_dir_all(&alone).map_err(|e| SimDemoError::Write {
                    path: alone.clone(),
                    source: e.into(),
                })?;
            }
            let options = crate::reconstruction::CnnOptions {
                model: o.save_model.clone(),
                save_model: None,
                refine_mm: None,
                ..o.clone()
            };
            let a = crate::reconstruction::reconstruct(
                run,
                &cal,
                &alone,
                &crate::reconstruction::Method::Cnn(options),
                None,
            )?;
            last_gauge(&alone)?.map(|g| (g, a.height_seconds_per_frame))
        }
        _ => None,
    };
    let peers = match &config.peer {
        Some(script) => run_peer(config, script, dir, run, &cal)?,
        None => Vec::new(),
    };
    Ok(DemoReconstruction {
        downsample: cal.instrument.downsample,
        calibration,
        calibration_loss: (cal.loss_before, cal.loss_after),
        store,
        previews: r.previews,
        seconds_per_frame: r.seconds_per_frame,
        height_seconds_per_frame: r.height_seconds_per_frame,
        network_alone,
        method: r.method,
        training: r.training,
        gauge,
        calibration_seconds,
        calibration_summary: cal.report.as_ref().map(|r| r.summary()),
        calibration_warnings: cal
            .report
            .as_ref()
            .map(|r| r.warnings.clone())
            .unwrap_or_default(),
        peers,
    })
}

/// The OpenCV peer on the run's last snapshot, given the simulator's true geometry, on the
/// reconstruction's grid and evaluated as it is.
fn run_peer(
    config: &SimDemoConfig,
    script: &Path,
    dir: &Path,
    run: &Path,
    cal: &recon::calibration::Calibration,
) -> Result<Vec<PeerRun>, SimDemoError> {
    let reader = crate::store::reader::RunReader::open(run)?;
    let frame = reader.frames.saturating_sub(1);
    let images = reader.gray(frame)?;
    let truth = crate::reconstruction::truth::true_array(config.rows, config.cols, config.seed);
    let ins = cal.instrument;
    let canvas = recon::canvas::Canvas::covering(&cal.cameras());
    let cameras: Vec<crate::reconstruction::peer::PeerCamera> = truth
        .cameras
        .iter()
        .zip(images)
        .map(|(c, image)| crate::reconstruction::peer::PeerCamera {
            row: c.row,
            col: c.col,
            lens_mm: c.lens_position(),
            image,
        })
        .collect();
    // The simulator's true projection: every lens error the scene switches on.
    let effects = crate::reconstruction::truth::scene(&config.scene)?
        .optics
        .effects();
    let project = |i: usize, x: f64, y: f64| {
        let [px, py] = truth
            .cameras
            .get(i)?
            .object_to_pixel_with([x, y, 0.0], &effects);
        Some(ins.frame_coords(px, py))
    };
    let peer_dir = dir.join("peer");
    crate::reconstruction::peer::export(&peer_dir, &canvas, &cameras, (-0.4, 2.0), &project)?;
    let blocks = crate::reconstruction::truth_scene(&reader, run)?
        .map(|s| crate::reconstruction::truth_blocks(&s))
        .unwrap_or_default();
    // The same points as the reconstruction's evaluation: those two cameras see.
    let views = crate::reconstruction::views(&dir.join("recon.zarr"))?;
    let mut out = Vec::new();
    for refine in ["none", "lk"] {
        let r = crate::reconstruction::peer::run(script, &peer_dir, refine, &canvas)?;
        let gauge =
            recon::evaluate::gauge_blocks(&canvas, &r.height, &|k| views[k] >= 2, &blocks, 1.0);
        out.push(PeerRun {
            method: r.method,
            seconds_per_frame: r.seconds,
            megapixels_per_s: (canvas.width * canvas.height) as f64 / 1e6 / r.seconds.max(1e-9),
            gauge,
        });
    }
    Ok(out)
}

/// The demo's own previous store is replaced; anything else at that path is left alone.
fn remove_previous_demo(path: &Path) -> Result<(), SimDemoError> {
    if !path.exists() {
        return Ok(());
    }
    let ours = crate::schema::acquisition::Attributes::read(path).is_ok();
    if !ours {
        return Err(SimDemoError::Config(format!(
            "{} exists and is not a store the demo wrote; move it away",
            path.display()
        )));
    }
    std::fs::remove_dir_all(path).map_err(|e| SimDemoError::Write {
        path: path.to_path_buf(),
        source: e.into(),
    })
}

fn write_preview(path: &Path, f: &CameraFrame, bayer: BayerPattern) -> Result<(), SimDemoError> {
    let err = |e: Box<dyn std::error::Error + Send + Sync>| SimDemoError::Write {
        path: path.to_path_buf(),
        source: e,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(e.into()))?;
    }
    let (w, h) = (usize::from(f.width), usize::from(f.height));
    let mut pixels = vec![0u8; w * h];
    f.copy_into(&mut pixels);
    crate::reconstruction::preview::raw_png(path, &pixels, w, h, bayer).map_err(|e| err(e.into()))
}

/// The scene of the raised calibration target.
const RAISED_SCENE: &str = "calibration-target-raised";

/// Two snapshots of a calibration `scene` into `path` (the first began integrating before the
/// stream started; calibration uses the last).
fn acquire_target(config: &SimDemoConfig, scene: &str, path: &Path) -> Result<(), SimDemoError> {
    remove_previous_demo(path)?;
    let (mut mcam, identity, plan) = open_in_mode(config, scene)?;
    let sink = ZarrSink::create(StoreConfig::for_acquisition(
        path.to_path_buf(),
        &mcam,
        &identity,
        &plan,
    ))?;
    acquire::acquire(
        &mut mcam,
        2,
        Box::new(sink),
        &AcquireOptions::default(),
        Arc::new(AtomicBool::new(false)),
    )?;
    Ok(())
}
