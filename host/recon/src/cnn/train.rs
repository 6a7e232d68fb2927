//! Training on random patches: a patch is a point of the composite that at least two cameras
//! see (drawn from the visitation log of the training frames); every camera seeing it
//! contributes the crop of its pixels around it; the crops of a few patches form one batch.
//! Adam with global-norm gradient clipping; optionally two rounds (the reference's two-step training for
//! reflection-lit scenes: intensity registration with strong height consistency, then the
//! normalized high-pass).

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::loss::{Batch, LossWeights};
use super::net::{Input, Net, NetConfig};
use super::views::{Crop, FrameViews, Registration};
use super::{CnnError, Model};
use crate::camera::Camera;
use crate::canvas::Canvas;
use crate::image::Gray;

/// One round of training.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Round {
    /// Adam steps.
    pub steps: usize,
    /// What the registration compares.
    pub registration: Registration,
    /// Box-blur radius of the registration channels, in pixels of the 4x readout (scaled to
    /// the readout trained on: a wider basin of convergence for the first round, where
    /// disparities are several pixels; 0 for full detail).
    pub blur: usize,
    /// Loss weights.
    pub weights: LossWeights,
}

/// How to train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The network.
    pub net: NetConfig,
    /// Crop side, camera pixels (a multiple of `2^depth`).
    pub patch: usize,
    /// Patches per batch.
    pub patches: usize,
    /// Learning rate at the start.
    pub learning_rate: f64,
    /// Learning rate at the end (cosine annealing in between).
    pub final_learning_rate: f64,
    /// Gradient clipping: the largest L2 norm of all gradients together (the reference's
    /// global-norm clipping, [`super::clip`]).
    pub clip_norm: f32,
    /// Rounds, in order.
    pub rounds: Vec<Round>,
    /// Seed of the patch sampling and the initialization.
    pub seed: u64,
    /// Keep only patches with enough dark pixels (the reference's patch rejection for sparse
    /// organisms on a bright background); `None` keeps every patch.
    #[serde(default)]
    pub rejection: Option<Rejection>,
}

/// Patch rejection: a drawn patch is kept only if at least `min_fraction` of its first crop's
/// pixels have a green level (0..1) below `dark_below`; after [`Rejection::TRIES`] misses the
/// last draw is kept, so that training goes on where no organism is in view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rejection {
    /// Green level below which a pixel counts as organism.
    pub dark_below: f32,
    /// Least fraction of such pixels.
    pub min_fraction: f32,
}

impl Rejection {
    /// Draws per patch before one is kept regardless.
    pub const TRIES: usize = 64;

    /// The reference's setting: 10 % of the patch darker than 130 / 255.
    pub fn reference() -> Self {
        Self {
            dark_below: 130.0 / 255.0,
            min_fraction: 0.1,
        }
    }

    /// Whether the crops of a patch pass.
    pub fn keeps(&self, crops: &[Crop]) -> bool {
        crops.first().is_some_and(|c| {
            let dark = c.green.iter().filter(|&&g| g < self.dark_below).count();
            dark as f32 >= self.min_fraction * c.green.len() as f32
        })
    }
}

impl Default for TrainConfig {
    /// 64-pixel crops, 4 patches per batch, Adam from 1e-3 to 1e-4 clipped at 10; 100
    /// high-pass steps on registration channels blurred over 5 x 5 pixels, then 200 sharp.
    fn default() -> Self {
        Self {
            net: NetConfig::default(),
            patch: 64,
            patches: 4,
            learning_rate: 1e-3,
            final_learning_rate: 1e-4,
            clip_norm: 10.0,
            rejection: None,
            rounds: vec![
                Round {
                    steps: 100,
                    registration: Registration::HighPass,
                    blur: 2,
                    weights: LossWeights::default(),
                },
                Round {
                    steps: 200,
                    registration: Registration::HighPass,
                    blur: 0,
                    weights: LossWeights::default(),
                },
            ],
            seed: 1,
        }
    }
}

/// How the sample is lit, which decides what the registration compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Light {
    /// Reflection (epi-illumination): gauge blocks, ants, flies. Two rounds on the normalized
    /// high-pass (blurred, then sharp).
    Reflection,
    /// Transmission (back-lit): zebrafish on a diffuser. The reflection rounds, with the
    /// network shown high-pass planes ([`Input::HighPass`]) and trained only on patches with
    /// organisms in them ([`Rejection::reference`]). The paper's recipe for this light
    /// (intensity registration, bright background pinned to 0) left the network at height 0
    /// on the simulator's fish in 300 steps; it stays available through the round settings
    /// ([`Registration::Intensity`], `lambda_support`). The plane-sweep input, the reflection
    /// default, read the fish lower (150 steps: fish mean 0.58 mm against the truth's 0.83,
    /// RMSE 404 um, against 0.63 mm and 341 um with the high-pass planes).
    Transmission,
}

impl TrainConfig {
    /// The default training for `light`.
    pub fn for_light(light: Light) -> Self {
        let mut c = Self::default();
        if light == Light::Transmission {
            c.net.input = Input::HighPass;
            c.rejection = Some(Rejection::reference());
        }
        c
    }

    /// The same training with `steps` in all, spread over the rounds in their proportions.
    #[must_use]
    pub fn with_steps(mut self, steps: usize) -> Self {
        let total = self.rounds.iter().map(|r| r.steps).sum::<usize>().max(1);
        let mut left = steps;
        let n = self.rounds.len();
        for (k, r) in self.rounds.iter_mut().enumerate() {
            r.steps = if k + 1 == n {
                left
            } else {
                (steps * r.steps / total).min(left)
            };
            left -= r.steps;
        }
        self
    }
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// Step number (over all rounds).
    pub step: usize,
    /// Registration MSE.
    pub registration: f64,
    /// Height consistency, mm^2.
    pub height: f64,
    /// Views in the batch.
    pub views: usize,
    /// Seconds the step took.
    pub seconds: f64,
    /// Global L2 norm of the gradients before clipping.
    pub gradient_norm: f64,
}

/// Points of the composite seen by at least two cameras, on a grid of `stride` pixels.
pub fn visitation(frame: &FrameViews, canvas: &Canvas, stride: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let stride = stride.max(1);
    for j in (stride / 2..canvas.height).step_by(stride) {
        for i in (stride / 2..canvas.width).step_by(stride) {
            let (x, y) = canvas.center(i, j);
            if frame.seeing(x, y).len() >= 2 {
                out.push((x, y));
            }
        }
    }
    out
}

/// The crops of one patch centred on object point `(x, y)`: one per view that sees it, the
/// crop window moved inside the frame where the point is near an edge. Positions are relative
/// to a `side x side` canvas centred on the point (shifted by `dither` composite pixels).
pub fn patch_crops(
    frame: &FrameViews,
    canvas: &Canvas,
    point: (f64, f64),
    size: usize,
    side: usize,
    dither: (f64, f64),
) -> Vec<Crop> {
    patch_views(frame, canvas, point, size, side, dither).collect()
}

/// [`patch_crops`], each crop made only when asked for (patch rejection looks at the first).
fn patch_views<'a>(
    frame: &'a FrameViews,
    canvas: &Canvas,
    (x, y): (f64, f64),
    size: usize,
    side: usize,
    dither: (f64, f64),
) -> impl Iterator<Item = Crop> + 'a {
    let local = Canvas {
        x0: x - (side as f64 / 2.0 + dither.0) * canvas.pixel_mm,
        y0: y - (side as f64 / 2.0 + dither.1) * canvas.pixel_mm,
        width: side,
        height: side,
        ..*canvas
    };
    frame.seeing(x, y).into_iter().filter_map(move |k| {
        let v = &frame.views[k];
        if v.width() < size || v.height() < size {
            return None;
        }
        let (u, w) = v.camera.project(x, y, 0.0);
        let place = |c: f64, n: usize| {
            (c - size as f64 / 2.0)
                .round()
                .clamp(0.0, (n - size) as f64) as usize
        };
        let origin = (place(u, v.width()), place(w, v.height()));
        Some(frame.crop(k, origin, (size, size), &local))
    })
}

/// Train a network on `frames` (each the demosaiced planes of every camera, `None` where
/// missing) of an instrument calibrated as `cameras`, calling `progress` after every step.
pub fn train(
    frames: &[Vec<Option<[Gray; 3]>>],
    cameras: &[Camera],
    config: &TrainConfig,
    device: &Device,
    progress: &mut dyn FnMut(&StepReport),
) -> Result<Model, CnnError> {
    let m = 1usize << config.net.depth;
    if config.patch == 0 || !config.patch.is_multiple_of(m) {
        return Err(CnnError::Config(format!(
            "the crop side {} is not a multiple of 2^depth = {m}",
            config.patch
        )));
    }
    if frames.is_empty() {
        return Err(CnnError::Config("no frames to train on".into()));
    }
    let canvas = Canvas::covering(cameras);
    let downsample = cameras
        .first()
        .map_or(4, |c| c.instrument.downsample.clamp(1, 4) as usize);
    let device = device.clone().autodiff();
    device.seed(config.seed);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut net = Net::new(&config.net, &device);
    let mut optim = AdamConfig::new().init();
    let side = 2 * config.patch + 16;
    let total: usize = config.rounds.iter().map(|r| r.steps).sum();
    let rate = |step: usize| {
        let t = step as f64 / total.max(1) as f64;
        config.final_learning_rate
            + 0.5
                * (config.learning_rate - config.final_learning_rate)
                * (1.0 + (std::f64::consts::PI * t).cos())
    };
    let mut step = 0;
    for round in &config.rounds {
        let prepared: Vec<FrameViews> = frames
            .iter()
            .map(|f| {
                FrameViews::new(
                    f,
                    cameras,
                    round.registration,
                    round.blur * 4 / downsample,
                    config.net.input,
                )
            })
            .collect();
        let visits: Vec<Vec<(f64, f64)>> =
            prepared.iter().map(|f| visitation(f, &canvas, 8)).collect();
        if visits.iter().all(Vec::is_empty) {
            return Err(CnnError::Config(
                "no point of the composite is seen by two cameras".into(),
            ));
        }
        for s in 0..round.steps {
            let started = std::time::Instant::now();
            let f = (step + s) % prepared.len();
            let f = if visits[f].is_empty() {
                visits.iter().position(|v| !v.is_empty()).unwrap_or(0)
            } else {
                f
            };
            let mut crops = Vec::new();
            let mut owner = Vec::new();
            for p in 0..config.patches {
                let tries = config.rejection.map_or(1, |_| Rejection::TRIES);
                let mut c = Vec::new();
                for t in 0..tries {
                    let centre = visits[f][rng.random_range(0..visits[f].len())];
                    let dither = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                    let mut views =
                        patch_views(&prepared[f], &canvas, centre, config.patch, side, dither)
                            .peekable();
                    // Rejection judges the first crop; the others are made only for a kept draw.
                    let kept = config.rejection.is_none_or(|r| {
                        views
                            .peek()
                            .is_some_and(|first| r.keeps(std::slice::from_ref(first)))
                    });
                    if kept || t + 1 == tries {
                        c = views.collect();
                        break;
                    }
                }
                owner.extend(std::iter::repeat_n(p, c.len()));
                crops.extend(c);
            }
            if crops.len() < 2 {
                continue;
            }
            let batch = Batch::new(
                &crops,
                &owner,
                config.patches,
                side,
                &round.weights,
                &device,
            );
            let h = net.forward(batch.input.clone());
            let loss = batch.loss(h, &round.weights);
            let mut grads = GradientsParams::from_grads(loss.total.backward(), &net);
            let gradient_norm = super::clip::clip_global_norm(&net, &mut grads, config.clip_norm);
            net = optim.step(rate(step + s), net, grads);
            progress(&StepReport {
                step: step + s,
                registration: loss.registration,
                height: loss.height,
                views: crops.len(),
                seconds: started.elapsed().as_secs_f64(),
                gradient_norm,
            });
        }
        step += round.steps;
    }
    Ok(Model {
        net: net.valid(),
        config: config.net,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crop_with_green(green: Vec<f32>) -> Crop {
        let n = green.len();
        Crop {
            width: n,
            height: 1,
            input: vec![0.0; 9 * n],
            reg: vec![0.0; n],
            flat_x: vec![0.0; n],
            flat_y: vec![0.0; n],
            shift_x: vec![0.0; n],
            shift_y: vec![0.0; n],
            green,
        }
    }

    #[test]
    fn rejection_keeps_patches_with_enough_dark_pixels() {
        let r = Rejection::reference();
        // 1 dark pixel in 10 is exactly the reference's 10 %; none is too few.
        let mut g = vec![0.9; 10];
        assert!(!r.keeps(&[crop_with_green(g.clone())]));
        g[3] = 0.2;
        assert!(r.keeps(&[crop_with_green(g.clone())]));
        // Only the first crop (the patch's own view) counts; an empty patch is never kept.
        assert!(!r.keeps(&[crop_with_green(vec![0.9; 10]), crop_with_green(g)]));
        assert!(!r.keeps(&[]));
    }
}
