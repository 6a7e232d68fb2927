//! The height network: a fully convolutional encoder-decoder without skip connections, as the
//! paper's reference implementation builds it. Encoder block: conv 3x3 -> BN -> LeakyReLU ->
//! conv 1x1 -> BN -> LeakyReLU -> max-pool 2. Decoder block: nearest upsampling x2 -> conv 3x3
//! -> BN -> LeakyReLU -> conv 1x1 -> BN -> LeakyReLU. The last decoder block ends in a plain
//! 1x1 convolution (bias, no BN) instead: a batch norm there would pin every batch's mean
//! height to one learned constant. [`Norm`] chooses where batch norms are: by default only in
//! the encoder, for the same reason (see [`NetConfig::default`]). Heights (mm) are the mean of its output channels times
//! [`NetConfig::height_scale_mm`].

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::interpolate::{Interpolate2d, Interpolate2dConfig, InterpolateMode};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, LeakyRelu, LeakyReluConfig, PaddingConfig2d};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Channels of the network's input: the camera's RGB and its two row neighbours' RGB.
pub const INPUT_CHANNELS: usize = 9;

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
    /// (4x gauge blocks, 300 steps: 96 um accuracy with them, 46 um without).
    fn default() -> Self {
        Self {
            depth: 3,
            width: 32,
            height_scale_mm: 1.0,
            norm: Norm::Encoder,
            input: Input::Rgb,
        }
    }
}

impl NetConfig {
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
        Self {
            spatial: Conv2dConfig::new([inputs, outputs], [3, 3])
                .with_padding(PaddingConfig2d::Same)
                .init(device),
            spatial_norm: norm.then(|| BatchNormConfig::new(outputs).init(device)),
            mix: Conv2dConfig::new([outputs, outputs], [1, 1]).init(device),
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
}

impl Net {
    /// A freshly initialized network on `device`.
    pub fn new(config: &NetConfig, device: &Device) -> Self {
        let w = config.width.max(1);
        let depth = config.depth.max(1);
        Self {
            encoder: (0..depth)
                .map(|k| {
                    let inputs = if k == 0 { INPUT_CHANNELS } else { w };
                    Block::new(inputs, w, config.norm != Norm::None, false, device)
                })
                .collect(),
            decoder: (0..depth)
                .map(|k| Block::new(w, w, config.norm == Norm::Batch, k + 1 == depth, device))
                .collect(),
            pool: MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init(),
            up: Interpolate2dConfig::new()
                .with_scale_factor(Some([2.0, 2.0]))
                .with_mode(InterpolateMode::Nearest)
                .init(),
            scale: config.height_scale_mm,
        }
    }

    /// Heights (mm), `[batch, 1, h, w]`, of inputs `[batch, 9, h, w]` (`h`, `w` multiples of
    /// `2^depth`).
    pub fn forward(&self, input: Tensor<4>) -> Tensor<4> {
        let mut x = input;
        for b in &self.encoder {
            x = self.pool.forward(b.forward(x));
        }
        for b in &self.decoder {
            x = b.forward(self.up.forward(x));
        }
        x.mean_dim(1).mul_scalar(self.scale)
    }
}
