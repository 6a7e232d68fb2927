//! The height network: a fully convolutional encoder-decoder without skip connections, as the
//! paper's reference implementation builds it. Encoder block: conv 3x3 -> BN -> LeakyReLU ->
//! conv 1x1 -> BN -> LeakyReLU -> max-pool 2. Decoder block: nearest upsampling x2 -> conv 3x3
//! -> BN -> LeakyReLU -> conv 1x1 -> BN -> LeakyReLU. The last decoder block ends in a plain
//! 1x1 convolution (bias, no BN) instead: a batch norm there would pin every batch's mean
//! height to one learned constant. [`Norm`] chooses where batch norms are: by default only in
//! the encoder, for the same reason (see [`NetConfig::default`]). With the paper's inputs
//! ([`Input::Rgb`], [`Input::HighPass`]) heights (mm) are the mean of its output channels
//! times [`NetConfig::height_scale_mm`]. With the plane-sweep input ([`Input::Sweep`], the
//! default) the last block gives one output per candidate height, a correction to that
//! height's cost, and the height is the soft minimum over them: the heights weighted by
//! `softmax(correction - SWEEP_SHARPNESS * cost)` (the corrections start at zero, so that the
//! untrained network gives the sweep's own estimate, and training refines it).

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::interpolate::{Interpolate2d, Interpolate2dConfig, InterpolateMode};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{
    BatchNorm, BatchNormConfig, Initializer, LeakyRelu, LeakyReluConfig, PaddingConfig2d,
};
use burn::prelude::*;
use burn::tensor::TensorData;
use burn::tensor::activation::softmax;
use serde::{Deserialize, Serialize};

/// Channels of the paper's network input: the camera's RGB and its two row neighbours' RGB.
pub const INPUT_CHANNELS: usize = 9;

/// Candidate heights of the plane-sweep input ([`Input::Sweep`]): from this, mm ...
pub const SWEEP_MIN_MM: f64 = -0.4;
/// ... to this, mm ...
pub const SWEEP_MAX_MM: f64 = 2.0;
/// ... in this many equal steps (0.1 mm apart).
pub const SWEEP_LEVELS: usize = 25;
/// How sharply the soft minimum over the sweep's heights picks the best registered one: before
/// the network's correction a candidate height weighs `exp(-SWEEP_SHARPNESS * cost)`, so that
/// one whose normalized cost is 1/8 above another's has 1/e of its weight.
pub const SWEEP_SHARPNESS: f64 = 8.0;

/// Candidate height `d` of the sweep, mm.
pub fn sweep_height(d: usize) -> f64 {
    SWEEP_MIN_MM + (SWEEP_MAX_MM - SWEEP_MIN_MM) * d as f64 / (SWEEP_LEVELS - 1) as f64
}

/// The network's shape.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Encoder (and decoder) blocks; inputs must be multiples of `2^depth` pixels.
    pub depth: usize,
    /// Filters per layer.
    pub width: usize,
    /// Height of a unit mean output, mm.
    pub height_scale_mm: f64,
    /// Which blocks normalize their activations over the batch (files written before this
    /// field existed used [`Norm::Batch`]).
    #[serde(default)]
    pub norm: Norm,
    /// What each camera contributes to the input (files written before this field existed
    /// used [`Input::Rgb`]).
    #[serde(default)]
    pub input: Input,
}

/// What the network sees of each of the three cameras.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Input {
    /// The demosaiced RGB, 0..1 (the paper's input).
    #[default]
    Rgb,
    /// Each colour plane normalized by its local mean and contrast (the registration's
    /// normalized high-pass, per plane): free of the cameras' gains, vignetting and
    /// illumination, so that the channels differ only by parallax.
    HighPass,
    /// Beyond the paper: the camera's RGB and a plane-sweep cost volume, the disagreement
    /// with its row neighbours at each of [`SWEEP_LEVELS`] candidate heights (see
    /// [`super::views`]); the network's last block then gives a correction per candidate
    /// height, and the height is the soft minimum of cost minus correction over them. On 2 CPU
    /// cores the paper's 9-channel network does not learn to resolve heights a fraction of a
    /// pixel of parallax apart in the few hundred steps that fit (not even with the direct
    /// method's heights as targets); the sweep hands it that parallax explicitly.
    Sweep,
}

impl Input {
    /// Input channels of the network.
    pub fn channels(self) -> usize {
        match self {
            Self::Rgb | Self::HighPass => INPUT_CHANNELS,
            Self::Sweep => 3 + SWEEP_LEVELS,
        }
    }
}

/// Where the network uses batch normalization.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Norm {
    /// Every convolution but the last (the reference's layout).
    #[default]
    Batch,
    /// Encoder blocks only: decoder activations keep their absolute level.
    Encoder,
    /// No normalization: convolutions with biases.
    None,
}

impl Default for NetConfig {
    /// Depth 3 and 32 filters (the reference's 4x settings), 1 mm per unit output, batch
    /// norms in the encoder only: with a few small patches per batch (what 2 CPU cores
    /// train), decoder batch norms pin every batch's mean height and compress the height range
    /// (4x gauge blocks, 300 steps: 96 um accuracy with them, 46 um without); the plane-sweep
    /// input (4x gauge blocks, 300 steps: 10.6 / 25.6 um accuracy / precision, against 30.8 /
    /// 144.6 with the paper's 9 channels).
    fn default() -> Self {
        Self {
            depth: 3,
            width: 32,
            height_scale_mm: 1.0,
            norm: Norm::Encoder,
            input: Input::Sweep,
        }
    }
}

/// Deepest network accepted (inputs must be multiples of `2^depth` pixels).
pub const MAX_DEPTH: usize = 7;
/// Most filters per layer accepted.
pub const MAX_WIDTH: usize = 512;

impl NetConfig {
    /// Check a network shape read from a file before anything is built from it: a depth of 1
    /// to [`MAX_DEPTH`], 1 to [`MAX_WIDTH`] filters, a positive finite height scale.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=MAX_DEPTH).contains(&self.depth) {
            return Err(format!("depth {} is not 1 to {MAX_DEPTH}", self.depth));
        }
        if !(1..=MAX_WIDTH).contains(&self.width) {
            return Err(format!(
                "width {} is not 1 to {MAX_WIDTH} filters",
                self.width
            ));
        }
        if !(self.height_scale_mm.is_finite() && self.height_scale_mm > 0.0) {
            return Err(format!(
                "height scale {} mm is not a positive number",
                self.height_scale_mm
            ));
        }
        Ok(())
    }

    /// The input size a `w x h` image is padded to: the next multiples of `2^depth`.
    pub fn padded(&self, w: usize, h: usize) -> (usize, usize) {
        let m = 1usize << self.depth;
        (w.div_ceil(m) * m, h.div_ceil(m) * m)
    }
}

/// Conv 3x3 -> BN -> LeakyReLU -> conv 1x1 -> BN (or bias only) -> LeakyReLU (or linear).
#[derive(Module, Debug)]
pub struct Block {
    spatial: Conv2d,
    spatial_norm: Option<BatchNorm>,
    mix: Conv2d,
    mix_norm: Option<BatchNorm>,
    act: LeakyRelu,
    linear_out: bool,
}

impl Block {
    fn new(inputs: usize, outputs: usize, norm: bool, linear_out: bool, device: &Device) -> Self {
        Self::with_mix(inputs, outputs, norm, linear_out, None, device)
    }

    /// A block whose last convolution starts from `mix_init` (burn's default where `None`).
    fn with_mix(
        inputs: usize,
        outputs: usize,
        norm: bool,
        linear_out: bool,
        mix_init: Option<Initializer>,
        device: &Device,
    ) -> Self {
        let mut mix = Conv2dConfig::new([outputs, outputs], [1, 1]);
        if let Some(init) = mix_init {
            mix = mix.with_initializer(init);
        }
        Self {
            spatial: Conv2dConfig::new([inputs, outputs], [3, 3])
                .with_padding(PaddingConfig2d::Same)
                .init(device),
            spatial_norm: norm.then(|| BatchNormConfig::new(outputs).init(device)),
            mix: mix.init(device),
            mix_norm: (norm && !linear_out).then(|| BatchNormConfig::new(outputs).init(device)),
            act: LeakyReluConfig::new().with_negative_slope(0.1).init(),
            linear_out,
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = self.spatial.forward(x);
        let x = match &self.spatial_norm {
            Some(bn) => bn.forward(x),
            None => x,
        };
        let x = self.mix.forward(self.act.forward(x));
        match (&self.mix_norm, self.linear_out) {
            (_, true) => x,
            (Some(bn), false) => self.act.forward(bn.forward(x)),
            (None, false) => self.act.forward(x),
        }
    }
}

/// The encoder-decoder.
#[derive(Module, Debug)]
pub struct Net {
    encoder: Vec<Block>,
    decoder: Vec<Block>,
    pool: MaxPool2d,
    up: Interpolate2d,
    scale: f64,
    /// Candidate heights of a plane-sweep input (0 for the paper's input).
    sweep: usize,
}

impl Net {
    /// A freshly initialized network on `device`.
    pub fn new(config: &NetConfig, device: &Device) -> Self {
        let w = config.width.max(1);
        let depth = config.depth.max(1);
        let sweep = if config.input == Input::Sweep {
            SWEEP_LEVELS
        } else {
            0
        };
        let channels = config.input.channels();
        Self {
            encoder: (0..depth)
                .map(|k| {
                    let inputs = if k == 0 { channels } else { w };
                    Block::new(inputs, w, config.norm != Norm::None, false, device)
                })
                .collect(),
            decoder: (0..depth)
                .map(|k| {
                    let norm = config.norm == Norm::Batch;
                    if k + 1 < depth {
                        Block::new(w, w, norm, false, device)
                    } else if sweep > 0 {
                        // Corrections start at zero: the untrained network is the sweep's
                        // soft minimum.
                        Block::with_mix(w, sweep, norm, true, Some(Initializer::Zeros), device)
                    } else {
                        Block::new(w, w, norm, true, device)
                    }
                })
                .collect(),
            pool: MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init(),
            up: Interpolate2dConfig::new()
                .with_scale_factor(Some([2.0, 2.0]))
                .with_mode(InterpolateMode::Nearest)
                .init(),
            scale: config.height_scale_mm,
            sweep,
        }
    }

    /// Heights (mm), `[batch, 1, h, w]`, of inputs `[batch, channels, h, w]` (`h`, `w`
    /// multiples of `2^depth`; channels as [`Input::channels`]).
    pub fn forward(&self, input: Tensor<4>) -> Tensor<4> {
        let cost = (self.sweep > 0).then(|| input.clone().narrow(1, 3, self.sweep));
        let x = self.trunk(input);
        match cost {
            None => x.mean_dim(1).mul_scalar(self.scale),
            Some(cost) => {
                let weights = softmax(x - cost.mul_scalar(SWEEP_SHARPNESS), 1);
                let heights: Vec<f32> = (0..self.sweep).map(|d| sweep_height(d) as f32).collect();
                let heights = Tensor::<4>::from_data(
                    TensorData::new(heights, [1, self.sweep, 1, 1]),
                    &weights.device(),
                );
                (weights * heights).sum_dim(1)
            }
        }
    }

    /// The encoder and decoder: the last block's output channels, before the height.
    fn trunk(&self, input: Tensor<4>) -> Tensor<4> {
        let mut x = input;
        for b in &self.encoder {
            x = self.pool.forward(b.forward(x));
        }
        for b in &self.decoder {
            x = b.forward(self.up.forward(x));
        }
        x
    }

    /// [`Net::forward`] for inference on one input, `[channels, h, w]` channel-major in
    /// `input` (as [`Net::forward`] takes it): the heights, row-major. The network runs on
    /// its device; the plane-sweep head (each pixel's soft minimum over the candidate heights)
    /// runs here on the CPU, one pass over each pixel's levels: as tensor operations over
    /// `[levels, h, w]` it took a quarter of a 4x view's inference (the strided softmax alone
    /// 0.25 s per 1024 x 384 view on this project's 2-core machine).
    pub fn infer(&self, input: Vec<f32>, (h, w): (usize, usize), device: &Device) -> Vec<f32> {
        let channels = input.len() / (h * w).max(1);
        if self.sweep == 0 || channels < 3 + self.sweep {
            let x = Tensor::<4>::from_data(TensorData::new(input, [1, channels, h, w]), device);
            return self
                .forward(x)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_default();
        }
        let n = h * w;
        let cost = input[3 * n..(3 + self.sweep) * n].to_vec();
        let x = Tensor::<4>::from_data(TensorData::new(input, [1, channels, h, w]), device);
        let corrections: Vec<f32> = self
            .trunk(x)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        if corrections.len() != self.sweep * n {
            return Vec::new();
        }
        soft_min_heights(&corrections, &cost, self.sweep, n)
    }
}

/// Each pixel's height from its `levels` corrections and costs (channel-major, `n` pixels
/// each): the candidate heights weighted by `softmax(correction - SWEEP_SHARPNESS * cost)`, as
/// [`Net::forward`]'s head computes it.
fn soft_min_heights(corrections: &[f32], cost: &[f32], levels: usize, n: usize) -> Vec<f32> {
    use rayon::prelude::*;
    let heights: Vec<f32> = (0..levels).map(|d| sweep_height(d) as f32).collect();
    let sharpness = SWEEP_SHARPNESS as f32;
    let mut out = vec![0f32; n];
    const BLOCK: usize = 1024;
    out.par_chunks_mut(BLOCK).enumerate().for_each(|(b, out)| {
        let p0 = b * BLOCK;
        let m = out.len();
        // Level by level over a block of pixels: contiguous reads of every plane.
        let mut best = vec![f32::NEG_INFINITY; m];
        for d in 0..levels {
            let (c, k) = (&corrections[d * n + p0..][..m], &cost[d * n + p0..][..m]);
            for ((b, c), k) in best.iter_mut().zip(c).zip(k) {
                *b = b.max(c - sharpness * k);
            }
        }
        let mut total = vec![0f32; m];
        out.fill(0.0);
        for (d, height) in heights.iter().enumerate() {
            let (c, k) = (&corrections[d * n + p0..][..m], &cost[d * n + p0..][..m]);
            for i in 0..m {
                let e = (c[i] - sharpness * k[i] - best[i]).exp();
                total[i] += e;
                out[i] += e * height;
            }
        }
        for (o, t) in out.iter_mut().zip(&total) {
            *o /= t.max(f32::MIN_POSITIVE);
        }
    });
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn the_inference_head_is_the_training_head() {
        // Random corrections and costs through the tensor head (as training computes it) and
        // through the CPU one inference uses: the same heights.
        let device = Device::default();
        let (h, w) = (8, 16);
        let n = h * w;
        let corrections = Tensor::<4>::random(
            [1, SWEEP_LEVELS, h, w],
            Distribution::Normal(0.0, 2.0),
            &device,
        );
        let cost = Tensor::<4>::random([1, SWEEP_LEVELS, h, w], Distribution::Default, &device);
        let weights = softmax(
            corrections.clone() - cost.clone().mul_scalar(SWEEP_SHARPNESS),
            1,
        );
        let heights: Vec<f32> = (0..SWEEP_LEVELS).map(|d| sweep_height(d) as f32).collect();
        let heights =
            Tensor::<4>::from_data(TensorData::new(heights, [1, SWEEP_LEVELS, 1, 1]), &device);
        let expected: Vec<f32> = (weights * heights)
            .sum_dim(1)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let c: Vec<f32> = corrections.into_data().try_to_vec::<f32>().unwrap();
        let k: Vec<f32> = cost.into_data().try_to_vec::<f32>().unwrap();
        let got = soft_min_heights(&c, &k, SWEEP_LEVELS, n);
        assert_eq!(got.len(), n);
        for (g, e) in got.iter().zip(&expected) {
            assert!((g - e).abs() < 1e-5, "{g} vs {e}");
        }
        // And it is not a constant: the costs move the heights.
        let spread = got.iter().fold(f32::MIN, |a, b| a.max(*b))
            - got.iter().fold(f32::MAX, |a, b| a.min(*b));
        assert!(spread > 0.1, "{spread}");
    }

    #[test]
    fn inference_equals_forward() {
        // A whole (untrained) sweep network: `infer` and `forward` give the same heights.
        let device = Device::default();
        let config = NetConfig::default();
        let net = Net::new(&config, &device);
        let (h, w) = (16, 24);
        let channels = config.input.channels();
        let x = Tensor::<4>::random([1, channels, h, w], Distribution::Default, &device);
        let input: Vec<f32> = x.clone().into_data().try_to_vec::<f32>().unwrap();
        let expected: Vec<f32> = net.forward(x).into_data().try_to_vec::<f32>().unwrap();
        let got = net.infer(input, (h, w), &device);
        assert_eq!(got.len(), h * w);
        for (g, e) in got.iter().zip(&expected) {
            assert!((g - e).abs() < 1e-5, "{g} vs {e}");
        }
    }
}
