//! The self-supervised loss, in burn tensors: the views' pixels (RGBH: registration channels and
//! height) are backprojected through their predicted heights onto one small canvas per patch,
//! splatting each to its 4 nearest canvas pixels with bilinear weights and averaging; the
//! composite of the *other* views (leave-one-out: the view's own splat subtracted) is
//! reprojected into every pixel at the same place, so that a pixel is compared only with what
//! other cameras saw there, and pixels no other camera covers do not count. The composite is a
//! constant (as in the reference implementation): gradients reach the heights through the
//! position-dependent interpolation weights and the height channel. Terms: registration MSE,
//! height consistency (`lambda_height`: each pixel's height against the other views' heights
//! there, weighted by their share of the confidence, so that a view near its vanishing point,
//! whose registration says little, follows its neighbours and does not drag them toward its
//! guess), background support (`lambda_support`, heights pulled to 0 where the input's green
//! exceeds a threshold), and optionally smoothness (`lambda_smooth`, default 0: the total
//! variation of each crop's heights with every step capped, see [`capped_variation`]; the
//! paper's loss has no smoothness term for the network). The reference weighs the consistency
//! plainly.

use burn::prelude::*;
use burn::tensor::{IndexingUpdateOp, TensorData};

use super::views::Crop;

/// How much a pixel's registration says about its height, from its shift (composite pixels
/// per millimetre of height): the squared shift plus a floor. Pixels near their camera's
/// vanishing point barely move with height, so their heights are guesses that other views must
/// outvote, in the composite of heights and in the consistency target.
pub fn confidence(shift_x: f32, shift_y: f32) -> f32 {
    shift_x * shift_x + shift_y * shift_y + CONFIDENCE_FLOOR
}

/// The floor of [`confidence`].
const CONFIDENCE_FLOOR: f32 = 0.05;

/// The total variation of heights `h` (`[views, 1, rows, columns]`, at least 2 x 2): the mean
/// absolute difference between vertical neighbours plus that between horizontal ones, each
/// difference capped at `cap` mm.
pub fn capped_variation(h: Tensor<4>, cap: f64) -> Tensor<1> {
    let [_, _, hh, ww] = h.dims();
    let dy = h.clone().narrow(2, 1, hh - 1) - h.clone().narrow(2, 0, hh - 1);
    let dx = h.clone().narrow(3, 1, ww - 1) - h.narrow(3, 0, ww - 1);
    dy.abs().clamp_max(cap).mean() + dx.abs().clamp_max(cap).mean()
}

/// Weights of the loss terms.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossWeights {
    /// Height consistency between views (mm^-2 relative to the registration MSE).
    pub lambda_height: f64,
    /// Background support.
    pub lambda_support: f64,
    /// Green level (0..1) above which a pixel is background.
    pub support_threshold: f32,
    /// Total variation of each crop's heights (mean absolute difference between neighbouring
    /// pixels, mm), each difference capped at `smooth_cap_mm`: a piecewise-constant prior
    /// (files written before this field existed used 0).
    #[serde(default)]
    pub lambda_smooth: f64,
    /// The most one difference between neighbouring pixels costs the smoothness, mm: steps
    /// (a block's edge) cost no more than this and are not pulled flat, which plain total
    /// variation does, in proportion to the step's height.
    #[serde(default = "default_smooth_cap")]
    pub smooth_cap_mm: f64,
}

fn default_smooth_cap() -> f64 {
    0.1
}

impl Default for LossWeights {
    /// Height consistency 1, no background support.
    fn default() -> Self {
        Self {
            lambda_height: 1.0,
            lambda_support: 0.0,
            support_threshold: 0.73,
            lambda_smooth: 0.0,
            smooth_cap_mm: default_smooth_cap(),
        }
    }
}

/// One training batch: the crops of several patches, each patch with its own canvas.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Network input `[views, channels, size, size]`.
    pub input: Tensor<4>,
    reg: Tensor<2>,
    flat_x: Tensor<1>,
    flat_y: Tensor<1>,
    shift_x: Tensor<1>,
    shift_y: Tensor<1>,
    base: Tensor<1, Int>,
    own: Tensor<1, Int>,
    support: Tensor<1>,
    side: usize,
    patches: usize,
    channels: usize,
}

/// The loss and its parts (plain numbers for logs).
#[derive(Debug, Clone)]
pub struct Loss {
    /// The total, with gradients.
    pub total: Tensor<1>,
    /// Registration MSE.
    pub registration: f64,
    /// Height consistency, mm^2.
    pub height: f64,
    /// Fraction of pixels that reprojected onto covered composite pixels.
    pub covered: f64,
}

impl Batch {
    /// A batch from `crops` (all `size x size`), `patch[k]` the patch (`0..patches`) crop `k`
    /// belongs to, on canvases of `side x side` whose origin each crop's flat positions are
    /// already relative to.
    pub fn new(
        crops: &[Crop],
        patch: &[usize],
        patches: usize,
        side: usize,
        weights: &LossWeights,
        device: &Device,
    ) -> Self {
        let size = crops.first().map_or(0, |c| c.width);
        let channels = crops
            .first()
            .map_or(1, |c| c.reg.len() / (size * size).max(1));
        let n = size * size;
        let inputs = crops.first().map_or(0, |c| c.input.len() / n.max(1));
        let cat = |f: &dyn Fn(&Crop) -> &[f32]| -> Vec<f32> {
            crops.iter().flat_map(|c| f(c).iter().copied()).collect()
        };
        let v = crops.len();
        let t1 = |data: Vec<f32>| Tensor::<1>::from_data(TensorData::new(data, [v * n]), device);
        let base: Vec<i64> = patch
            .iter()
            .flat_map(|&p| std::iter::repeat_n((p * side * side) as i64, n))
            .collect();
        let own: Vec<i64> = (0..v)
            .flat_map(|k| std::iter::repeat_n((k * side * side) as i64, n))
            .collect();
        let support: Vec<f32> = crops
            .iter()
            .flat_map(|c| {
                c.green.iter().map(|&g| {
                    if g > weights.support_threshold {
                        1.0
                    } else {
                        0.0
                    }
                })
            })
            .collect();
        Self {
            input: Tensor::<4>::from_data(
                TensorData::new(cat(&|c| &c.input), [v, inputs, size, size]),
                device,
            ),
            reg: Tensor::<2>::from_data(
                TensorData::new(cat(&|c| &c.reg), [v * n, channels]),
                device,
            ),
            flat_x: t1(cat(&|c| &c.flat_x)),
            flat_y: t1(cat(&|c| &c.flat_y)),
            shift_x: t1(cat(&|c| &c.shift_x)),
            shift_y: t1(cat(&|c| &c.shift_y)),
            base: Tensor::<1, Int>::from_data(TensorData::new(base, [v * n]), device),
            own: Tensor::<1, Int>::from_data(TensorData::new(own, [v * n]), device),
            support: t1(support),
            side,
            patches,
            channels,
        }
    }

    /// The loss of heights `h` (mm, `[views, 1, size, size]`, with gradients).
    pub fn loss(&self, h: Tensor<4>, weights: &LossWeights) -> Loss {
        let [v, _, hh, ww] = h.dims();
        let n = v * hh * ww;
        let variation = (weights.lambda_smooth > 0.0 && hh > 1 && ww > 1)
            .then(|| capped_variation(h.clone(), weights.smooth_cap_mm));
        let h = h.reshape([n]);
        let side = self.side as f64;
        // Positions on the patch canvases (pixel centres at +0.5), with gradients.
        let x = self.flat_x.clone() + self.shift_x.clone() * h.clone() - 0.5;
        let y = self.flat_y.clone() + self.shift_y.clone() * h.clone() - 0.5;
        // The splat, without gradients: the 4 neighbours and their weights.
        let (xd, yd) = (x.clone().detach().inner(), y.clone().detach().inner());
        let inside = xd
            .clone()
            .greater_equal_elem(0.0)
            .bool_and(xd.clone().lower_elem(side - 1.0))
            .bool_and(yd.clone().greater_equal_elem(0.0))
            .bool_and(yd.clone().lower_elem(side - 1.0))
            .float();
        let x0 = xd.clone().floor().clamp(0.0, side - 2.0);
        let y0 = yd.clone().floor().clamp(0.0, side - 2.0);
        let local = (y0.clone() * side + x0.clone()).int();
        let s = self.side as i64;
        let corners = |base: Tensor<1, Int>| {
            let i = base + local.clone();
            [i.clone(), i.clone() + 1, i.clone() + s, i + s + 1]
        };
        // Cells of the patch canvases, and of one canvas per view (its own contribution).
        let shared = corners(self.base.clone().inner());
        let own = corners(self.own.clone().inner());
        let bilinear = |fx: Tensor<1>, fy: Tensor<1>| {
            let (gx, gy) = (fx.clone().neg() + 1.0, fy.clone().neg() + 1.0);
            [
                gx.clone() * gy.clone(),
                fx.clone() * gy,
                gx * fy.clone(),
                fx * fy,
            ]
        };
        let wd = bilinear(xd - x0.clone(), yd - y0.clone());
        let c = self.channels;
        let device = x0.device();
        // Channels: registration, confidence x height, confidence, 1.
        let conf = (self.shift_x.clone().inner().powi_scalar(2)
            + self.shift_y.clone().inner().powi_scalar(2)
            + CONFIDENCE_FLOOR)
            .reshape([n, 1]);
        let own_confidence = conf.clone();
        let values = Tensor::cat(
            vec![
                self.reg.clone().inner(),
                h.clone().detach().inner().reshape([n, 1]) * conf.clone(),
                conf,
                Tensor::<2>::ones([n, 1], &device),
            ],
            1,
        ) * inside.clone().reshape([n, 1]);
        let splat = |cells: usize, idx: &[Tensor<1, Int>; 4]| {
            let mut acc = Tensor::<2>::zeros([cells, c + 3], &device);
            for k in 0..4 {
                let index = idx[k].clone().reshape([n, 1]).repeat_dim(1, c + 3);
                acc = acc.scatter(
                    0,
                    index,
                    values.clone() * wd[k].clone().reshape([n, 1]),
                    IndexingUpdateOp::Add,
                );
            }
            acc
        };
        let all = splat(self.patches * self.side * self.side, &shared);
        let mine = splat(v * self.side * self.side, &own);
        // The reprojection of the other views' composite (leave-one-out), with gradients
        // through the weights.
        let w = bilinear(x - x0.clone(), y - y0.clone());
        let mut num = Tensor::<2>::zeros([n, c + 2], &device);
        let mut den = Tensor::<1>::zeros([n], &device);
        for k in 0..4 {
            let others =
                all.clone().select(0, shared[k].clone()) - mine.clone().select(0, own[k].clone());
            let weight = others.clone().narrow(1, c + 2, 1);
            let valid = weight.clone().greater_elem(0.05).float();
            let weight = weight.clamp_min(1e-6);
            let reg = others.clone().narrow(1, 0, c) / weight.clone();
            let confidence_sum = others.clone().narrow(1, c + 1, 1);
            let height = others.narrow(1, c, 1) / confidence_sum.clone().clamp_min(1e-6);
            let confidence = confidence_sum / weight;
            let cell = Tensor::cat(vec![reg, height, confidence], 1);
            let wk = w[k].clone() * valid.reshape([n]);
            num = num + cell * wk.clone().reshape([n, 1]);
            den = den + wk;
        }
        let covered = den
            .clone()
            .detach()
            .inner()
            .greater_elem(0.5)
            .float()
            .mul(inside);
        let count = covered.clone().sum().into_scalar::<f32>().max(1.0);
        let pred = num / den.clamp_min(1e-6).reshape([n, 1]);
        let mask = covered.reshape([n, 1]);
        let d_reg = pred.clone().narrow(1, 0, c) - self.reg.clone();
        let registration = (d_reg.powi_scalar(2) * mask.clone()).sum() / (count * c as f32);
        // Consistency pulls the less certain toward the more certain: each pixel's squared
        // difference from the others' heights is weighted by their share of the confidence.
        let theirs = pred.clone().narrow(1, c + 1, 1).detach().inner();
        let share = theirs.clone() / (theirs + own_confidence).clamp_min(1e-6);
        let d_h = pred.narrow(1, c, 1) - h.clone().reshape([n, 1]);
        let height = (d_h.powi_scalar(2) * share * mask).sum() / count;
        let mut total = registration.clone() + height.clone() * weights.lambda_height;
        if let Some(tv) = variation {
            total = total + tv * weights.lambda_smooth;
        }
        if weights.lambda_support > 0.0 {
            let support = (h.powi_scalar(2) * self.support.clone()).mean();
            total = total + support * weights.lambda_support;
        }
        Loss {
            registration: f64::from(registration.into_scalar::<f32>()),
            height: f64::from(height.into_scalar::<f32>()),
            covered: f64::from(count) / n as f64,
            total,
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn heights(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f32) -> Tensor<4> {
        let data: Vec<f32> = (0..rows * cols).map(|k| f(k / cols, k % cols)).collect();
        Tensor::<4>::from_data(TensorData::new(data, [1, 1, rows, cols]), &Device::flex())
    }

    fn value(t: Tensor<1>) -> f32 {
        t.into_scalar::<f32>()
    }

    #[test]
    fn variation_is_zero_on_flat_heights_and_caps_steps() {
        assert!(value(capped_variation(heights(4, 5, |_, _| 1.3), 0.1)).abs() < 1e-7);
        // A ramp of 0.02 mm per column: every horizontal difference is 0.02, vertical 0.
        let ramp = value(capped_variation(heights(4, 5, |_, c| 0.02 * c as f32), 0.1));
        assert!((ramp - 0.02).abs() < 1e-6, "{ramp}");
        // A 1 mm step between columns 1 and 2 costs the cap, 0.1, in one of the 4 differences
        // per row: 0.025 on average, as a 0.1 mm step would.
        let step = |s: f32| {
            value(capped_variation(
                heights(3, 5, |_, c| if c >= 2 { s } else { 0.0 }),
                0.1,
            ))
        };
        assert!((step(1.0) - 0.025).abs() < 1e-6, "{}", step(1.0));
        assert!((step(1.0) - step(0.1)).abs() < 1e-6);
        // Below the cap a step costs its height.
        assert!((step(0.04) - 0.01).abs() < 1e-6, "{}", step(0.04));
    }
}
