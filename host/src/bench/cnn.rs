//! `mcam bench cnn`: the CNN height method's speed on this machine's CPU (burn's flex
//! backend) or GPU: seconds per training step (a batch of crops through the network, the
//! backproject/reproject loss, backward, Adam), and inference throughput in composite
//! megapixels per second, against the direct height search on the same frame, measured in the
//! same run (the baseline the CNN must match), and against the independent peer, OpenCV's
//! StereoSGBM with and without Lucas-Kanade refinement ([`crate::reconstruction::peer`]), on the
//! same grey images with the same (nominal) geometry, where python3 with OpenCV is installed.
//! Each timing is the best of [`CnnBenchConfig::repeats`] runs.
//!
//! The frame: a 2 x 3 sub-array of nominal cameras at the 230 fps readout (1024 x 384, 4x)
//! looking at a flat, randomly textured object 0.6 mm above the focal plane, which every camera
//! sees as it is (so that the peer's Lucas-Kanade iterations, whose number depends on the
//! content, converge as on a real sample; the other methods' time does not depend on it).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recon::camera::{Camera, CameraParams};
use recon::canvas::Canvas;
use recon::cnn::net::Input;
use recon::cnn::train::{self, TrainConfig};
use recon::direct::DirectConfig;
use recon::image::Gray;
use recon::instrument::Instrument;
use serde::Serialize;

/// The bench object's height above the focal plane, mm.
const OBJECT_MM: f64 = 0.6;

/// What to measure.
#[derive(Debug, Clone)]
pub struct CnnBenchConfig {
    /// Training steps timed (after one warm-up step).
    pub steps: usize,
    /// Crop side of the training batches.
    pub patch: usize,
    /// Use the GPU backend.
    pub gpu: bool,
    /// Accept a software GPU adapter (a renderer on the CPU) where no GPU is.
    pub allow_software: bool,
    /// The network's input (the plane sweep by default; the paper's is [`Input::Rgb`]).
    pub input: Input,
    /// Runs of each inference timed (the best counts).
    pub repeats: usize,
    /// The peer script to run on the same frame (`None`: no peer).
    pub peer: Option<std::path::PathBuf>,
}

impl Default for CnnBenchConfig {
    /// 10 steps on 64-pixel crops, CPU, the default input.
    fn default() -> Self {
        Self {
            steps: 10,
            patch: 64,
            gpu: false,
            allow_software: false,
            input: recon::cnn::net::NetConfig::default().input,
            repeats: 2,
            peer: None,
        }
    }
}

/// The measurements.
#[derive(Debug, Clone, Serialize)]
pub struct CnnBenchReport {
    /// The device the network ran on: backend, adapter name and type, driver.
    pub device: recon::cnn::DeviceInfo,
    /// The network's input.
    pub input: Input,
    /// Seconds per training step.
    pub training_step_s: f64,
    /// Crop side and crops per step (mean).
    pub patch: usize,
    /// Crops per step (mean).
    pub crops_per_step: f64,
    /// CNN inference (the network's heights), composite megapixels per second.
    pub inference_megapixels_per_s: f64,
    /// CNN inference with the registration refinement `mcam reconstruct` adds by default
    /// (within [`crate::reconstruction::CNN_REFINE_MM`] of the network's heights), composite
    /// megapixels per second.
    pub refined_megapixels_per_s: f64,
    /// The direct method on the same frame, composite megapixels per second.
    pub direct_megapixels_per_s: f64,
    /// `inference / direct`.
    pub inference_vs_direct: f64,
    /// Seconds per frame: the network's heights, with the refinement, the direct method.
    pub seconds_per_frame: FrameSeconds,
    /// The peer on the same grey images (empty without one).
    pub peer: Vec<PeerTiming>,
    /// Why the peer did not run, where it was asked for and could not.
    pub peer_error: Option<String>,
    /// The object's true height, mm.
    pub object_mm: f64,
    /// The direct method's median height, mm (a check that the frame is what the timings
    /// claim: a textured object every camera sees at [`CnnBenchReport::object_mm`]).
    pub direct_median_mm: f64,
    /// Composite size, columns x rows.
    pub composite: (usize, usize),
    /// Whether this was an optimized build of the host (burn itself is always optimized).
    pub optimized: bool,
}

/// Seconds per frame of each height method.
#[derive(Debug, Clone, Serialize)]
pub struct FrameSeconds {
    /// The CNN's heights.
    pub cnn: f64,
    /// The CNN's heights registered to the views (as `mcam reconstruct` runs it).
    pub cnn_refined: f64,
    /// The direct method.
    pub direct: f64,
}

/// The peer's time on the frame.
#[derive(Debug, Clone, Serialize)]
pub struct PeerTiming {
    /// `sgbm` or `sgbm+lk`.
    pub method: String,
    /// Seconds of estimation (its own clock; loading the files excluded).
    pub seconds: f64,
    /// Composite megapixels per second.
    pub megapixels_per_s: f64,
    /// The direct method's speed over this one's (above 1: direct is faster).
    pub direct_vs_this: f64,
    /// Its median height, mm (the object is at [`CnnBenchReport::object_mm`]).
    pub median_mm: f64,
}

/// The median of the finite values, NaN if none.
fn median(g: &Gray) -> f64 {
    let mut v: Vec<f32> = g.data.iter().copied().filter(|h| h.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    let mid = v.len() / 2;
    f64::from(*v.select_nth_unstable_by(mid, f32::total_cmp).1)
}

/// The best of `repeats` timings of `run`, seconds, and its last result.
fn best<T>(repeats: usize, mut run: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::MAX;
    let mut last = None;
    for _ in 0..repeats.max(1) {
        let started = Instant::now();
        last = Some(run());
        best = best.min(started.elapsed().as_secs_f64());
    }
    match last {
        Some(last) => (best, last),
        None => (best, run()),
    }
}

/// Run the benchmark.
pub fn cnn(config: &CnnBenchConfig) -> Result<CnnBenchReport, recon::cnn::CnnError> {
    let ins = Instrument::mcam(2, 3, (56, 792), 4, (1024, 384));
    let cameras: Vec<Camera> = (0..2)
        .flat_map(|r| (0..3).map(move |c| (r, c)))
        .map(|(r, c)| Camera::new(ins, r, c, CameraParams::default()))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (w, h) = (ins.frame.0 as usize, ins.frame.1 as usize);
    // The texture: twelve sinusoids of random direction, wavelength (0.05-0.3 mm) and phase,
    // weighted differently in each colour.
    let waves: Vec<([f64; 2], f64, [f64; 3])> = (0..12)
        .map(|_| {
            let angle = rng.random_range(0.0..std::f64::consts::TAU);
            let k = std::f64::consts::TAU / rng.random_range(0.05..0.3);
            let weights = [
                rng.random_range(0.5..1.0),
                rng.random_range(0.5..1.0),
                rng.random_range(0.5..1.0),
            ];
            (
                [k * angle.cos(), k * angle.sin()],
                rng.random_range(0.0..6.3),
                weights,
            )
        })
        .collect();
    let texture = |x: f64, y: f64, ch: usize| {
        let v: f64 = waves
            .iter()
            .map(|(k, phase, w)| w[ch] * (k[0] * x + k[1] * y + phase).sin())
            .sum();
        (0.5 + 0.35 * v / (waves.len() as f64).sqrt()).clamp(0.05, 0.95) as f32
    };
    let frame: Vec<Option<[Gray; 3]>> = cameras
        .iter()
        .map(|cam| {
            let plane = |ch: usize| {
                let mut g = Gray::new(w, h);
                for (p, v) in g.data.iter_mut().enumerate() {
                    let (u, row) = ((p % w) as f64 + 0.5, (p / w) as f64 + 0.5);
                    let q = cam.unproject(u, row, OBJECT_MM);
                    *v = texture(q[0], q[1], ch);
                }
                g
            };
            Some([plane(0), plane(1), plane(2)])
        })
        .collect();
    let canvas = Canvas::covering(&cameras);
    let (device, info) = recon::cnn::open_device(recon::cnn::DeviceRequest {
        gpu: config.gpu,
        allow_software: config.allow_software,
    })?;
    let mut train_config = TrainConfig {
        patch: config.patch,
        ..TrainConfig::default()
    };
    train_config.net.input = config.input;
    train_config.rounds.truncate(1);
    if let Some(r) = train_config.rounds.first_mut() {
        r.steps = config.steps.max(1) + 1;
        r.blur = 0;
    }
    let mut times = Vec::new();
    let mut crops = 0usize;
    let model = train::train(
        std::slice::from_ref(&frame),
        &cameras,
        &train_config,
        &device,
        &mut |r| {
            if r.step > 0 {
                times.push(r.seconds);
                crops += r.views;
            }
        },
    )?;
    let mp = (canvas.width * canvas.height) as f64 / 1e6;
    let (cnn_s, hm) = best(config.repeats, || {
        model.infer(&frame, &cameras, &canvas, &device)
    });
    let gray: Vec<Option<Gray>> = frame
        .iter()
        .map(|f| f.as_ref().map(recon::cnn::views::gray_of))
        .collect();
    let refine = DirectConfig::for_readout(ins.downsample);
    let (refine_s, _) = best(config.repeats, || {
        recon::direct::refine_heights(
            &gray,
            &cameras,
            &canvas,
            &refine,
            &hm.height,
            crate::reconstruction::CNN_REFINE_MM,
        )
    });
    let (direct_s, direct_hm) = best(config.repeats, || {
        recon::direct::reconstruct(&gray, &cameras, &canvas, &DirectConfig::default())
    });
    let (peer, peer_error) = match &config.peer {
        None => (Vec::new(), None),
        Some(script) => match run_peer(script, &canvas, &cameras, &gray) {
            Ok(runs) => (
                runs.into_iter()
                    .map(|(method, seconds, height)| PeerTiming {
                        method,
                        seconds,
                        megapixels_per_s: mp / seconds.max(1e-9),
                        direct_vs_this: seconds / direct_s.max(1e-9),
                        median_mm: median(&height),
                    })
                    .collect(),
                None,
            ),
            Err(e) => (Vec::new(), Some(e.to_string())),
        },
    };
    let (inference, direct) = (mp / cnn_s.max(1e-9), mp / direct_s.max(1e-9));
    let n = times.len().max(1) as f64;
    Ok(CnnBenchReport {
        device: info,
        input: config.input,
        training_step_s: times.iter().sum::<f64>() / n,
        patch: config.patch,
        crops_per_step: crops as f64 / n,
        inference_megapixels_per_s: inference,
        refined_megapixels_per_s: mp / (cnn_s + refine_s).max(1e-9),
        direct_megapixels_per_s: direct,
        inference_vs_direct: inference / direct.max(1e-12),
        seconds_per_frame: FrameSeconds {
            cnn: cnn_s,
            cnn_refined: cnn_s + refine_s,
            direct: direct_s,
        },
        peer,
        peer_error,
        object_mm: OBJECT_MM,
        direct_median_mm: median(&direct_hm.height),
        composite: (canvas.width, canvas.height),
        optimized: !cfg!(debug_assertions),
    })
}

/// The peer (StereoSGBM, then with Lucas-Kanade) on the bench frame's grey images, with the
/// cameras' own projection as its rectification: each method, its seconds and its heights.
fn run_peer(
    script: &std::path::Path,
    canvas: &Canvas,
    cameras: &[Camera],
    gray: &[Option<Gray>],
) -> Result<Vec<(String, f64, Gray)>, crate::reconstruction::peer::PeerError> {
    use crate::reconstruction::peer;
    // A folder of this process's own for the exported frame, removed after.
    let dir = std::env::temp_dir().join(format!("mcam-bench-peer-{}", std::process::id()));
    let peers: Vec<peer::PeerCamera> = cameras
        .iter()
        .zip(gray)
        .map(|(c, g)| peer::PeerCamera {
            row: c.row,
            col: c.col,
            lens_mm: c.lens(),
            image: g.clone(),
        })
        .collect();
    let project = |i: usize, x: f64, y: f64| cameras.get(i).map(|c| c.project(x, y, 0.0));
    let range = (DirectConfig::default().h_min, DirectConfig::default().h_max);
    let runs = peer::export(&dir, canvas, &peers, range, &project).and_then(|()| {
        ["none", "lk"]
            .into_iter()
            .map(|refine| {
                peer::run(script, &dir, refine, canvas).map(|r| (r.method, r.seconds, r.height))
            })
            .collect()
    });
    let _ = std::fs::remove_dir_all(&dir);
    runs
}
