//! `mcam bench cnn`: the CNN height method's speed on this machine's CPU (burn's flex
//! backend) or GPU: seconds per training step (a batch of crops through the network, the
//! backproject/reproject loss, backward, Adam), and inference throughput in composite
//! megapixels per second, against the direct height search on the same frame, measured in the
//! same run (the baseline the CNN must match).
//!
//! The frame: a 2 x 3 sub-array of nominal cameras at the 230 fps readout (1024 x 384, 4x)
//! looking at a random texture. Speed does not depend on what the pixels show.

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

/// What to measure.
#[derive(Debug, Clone, Copy)]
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
    /// CNN inference, composite megapixels per second.
    pub inference_megapixels_per_s: f64,
    /// The direct method on the same frame, composite megapixels per second.
    pub direct_megapixels_per_s: f64,
    /// `inference / direct`.
    pub inference_vs_direct: f64,
    /// Composite size, columns x rows.
    pub composite: (usize, usize),
    /// Whether this was an optimized build of the host (burn itself is always optimized).
    pub optimized: bool,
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
    let frame: Vec<Option<[Gray; 3]>> = cameras
        .iter()
        .map(|_| {
            let mut plane = || Gray {
                width: w,
                height: h,
                data: (0..w * h).map(|_| rng.random_range(0.2..0.8)).collect(),
            };
            Some([plane(), plane(), plane()])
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
    let started = Instant::now();
    let _ = model.infer(&frame, &cameras, &canvas, &device);
    let inference = mp / started.elapsed().as_secs_f64().max(1e-9);
    let gray: Vec<Option<Gray>> = frame
        .iter()
        .map(|f| f.as_ref().map(recon::cnn::views::gray_of))
        .collect();
    let started = Instant::now();
    let _ = recon::direct::reconstruct(&gray, &cameras, &canvas, &DirectConfig::default());
    let direct = mp / started.elapsed().as_secs_f64().max(1e-9);
    let n = times.len().max(1) as f64;
    Ok(CnnBenchReport {
        device: info,
        input: config.input,
        training_step_s: times.iter().sum::<f64>() / n,
        patch: config.patch,
        crops_per_step: crops as f64 / n,
        inference_megapixels_per_s: inference,
        direct_megapixels_per_s: direct,
        inference_vs_direct: inference / direct.max(1e-12),
        composite: (canvas.width, canvas.height),
        optimized: !cfg!(debug_assertions),
    })
}
