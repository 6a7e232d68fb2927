//! Gradient clipping by the global norm (the reference's `tf.clip_by_global_norm`): every
//! gradient is scaled by the same factor when the L2 norm of all of them together exceeds the
//! limit, so the direction of the step is kept. burn's own clipping works per tensor, which
//! changes the direction whenever one layer's gradient is clipped and another's is not.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;

/// Sums the squared gradients of a module's float parameters.
struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    sum: f64,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.sum += f64::from(g.square().sum().into_scalar::<f32>());
        }
    }
}

/// Scales a module's gradients by one factor.
struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// The global L2 norm of `module`'s gradients in `grads`.
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f64 {
    let mut v = SquaredNorm { grads, sum: 0.0 };
    module.visit(&mut v);
    v.sum.sqrt()
}

/// Scale `grads` so that their global norm is at most `max_norm`; returns the norm before.
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f32) -> f64 {
    let norm = global_norm(module, grads);
    if norm.is_finite() && norm > f64::from(max_norm) && max_norm > 0.0 {
        let mut s = Scale {
            grads,
            factor: (f64::from(max_norm) / norm) as f32,
        };
        module.visit(&mut s);
    }
    norm
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use burn::nn::LinearConfig;

    #[test]
    fn clipping_scales_every_gradient_alike_and_only_above_the_limit() {
        let device = Device::flex().autodiff();
        let layer = LinearConfig::new(3, 2).init(&device);
        let x = Tensor::<2>::from_floats([[1.0, -2.0, 3.0], [0.5, 4.0, -1.0]], &device);
        let grads_of = || {
            GradientsParams::from_grads(
                layer.forward(x.clone()).powi_scalar(2).sum().backward(),
                &layer,
            )
        };
        let grads = grads_of();
        let norm = global_norm(&layer, &grads);
        let weight = |g: &GradientsParams| {
            g.get::<2>(layer.weight.id)
                .unwrap()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        let bias_id = layer.bias.as_ref().unwrap().id;
        let bias = |g: &GradientsParams| {
            g.get::<1>(bias_id)
                .unwrap()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        assert!(norm > 1.0, "{norm}");
        // Below the limit nothing changes.
        let mut same = grads_of();
        assert_eq!(
            clip_global_norm(&layer, &mut same, (norm * 2.0) as f32),
            norm
        );
        assert_eq!(weight(&same), weight(&grads));
        // Above it, every tensor is scaled by limit / norm.
        let mut clipped = grads_of();
        let limit = (norm / 4.0) as f32;
        clip_global_norm(&layer, &mut clipped, limit);
        assert!((global_norm(&layer, &clipped) - f64::from(limit)).abs() < 1e-4 * norm);
        for (a, b) in weight(&clipped)
            .iter()
            .zip(weight(&grads))
            .chain(bias(&clipped).iter().zip(bias(&grads)))
        {
            assert!((a * 4.0 - b).abs() < 1e-4 * b.abs().max(1.0), "{a} {b}");
        }
    }
}
