//! The CNN on a transmission-lit zebrafish snapshot (2x3 cameras at 4x, the simulator's
//! geometry), trained 150 steps: the network must raise the fish off the diffuser. A network that reads 0
//! everywhere (what the paper's intensity recipe gave in this many steps) fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::common;

use common::{capture, oracle_cameras};
use recon::canvas::Canvas;
use recon::cnn::train::{self, Light, TrainConfig};

#[test]
fn transmission_training_raises_the_fish() {
    let c = capture("230fps", 2, 3, "zebrafish", 1);
    let cams = oracle_cameras(&c);
    let canvas = Canvas::covering(&cams);
    let device = recon::cnn::device(false).unwrap();
    let config = TrainConfig::for_light(Light::Transmission).with_steps(150);
    let model = train::train(
        std::slice::from_ref(&c.rgb),
        &cams,
        &config,
        &device,
        &mut |_| {},
    )
    .unwrap();
    let hm = model.infer(&c.rgb, &cams, &canvas, &device);
    // Heights on the fish (where the scene stands above the diffuser) and off them.
    let (mut fish, mut background) = (Vec::new(), Vec::new());
    for j in 0..canvas.height {
        for i in 0..canvas.width {
            let k = j * canvas.width + i;
            if hm.views[k] < 2 {
                continue;
            }
            let (x, y) = canvas.center(i, j);
            let truth = c.scene.height(x, y, 0.0);
            let h = f64::from(hm.height.data[k]);
            if truth > 1e-6 {
                fish.push((h, truth));
            } else {
                background.push(h);
            }
        }
    }
    assert!(fish.len() > 1000, "{} fish points in view", fish.len());
    let n = fish.len() as f64;
    let mean_h = fish.iter().map(|p| p.0).sum::<f64>() / n;
    let mean_truth = fish.iter().map(|p| p.1).sum::<f64>() / n;
    let rmse = (fish.iter().map(|p| (p.0 - p.1).powi(2)).sum::<f64>() / n).sqrt();
    let bg = background.iter().sum::<f64>() / background.len().max(1) as f64;
    eprintln!(
        "fish: mean {mean_h:.3} mm (truth {mean_truth:.3}), rmse {:.0} um; background {bg:.3} mm",
        rmse * 1e3
    );
    // Measured at 150 steps: fish mean 0.634 mm against 0.832, RMSE 341 um, background
    // -0.001 mm (300 steps: 0.729 mm, 323 um). The paper's intensity recipe read under 0.1 mm
    // everywhere, so its fish mean was about 0 and its RMSE about the truth's mean.
    assert!(
        mean_h > 0.5 * mean_truth,
        "fish mean {mean_h} of {mean_truth}"
    );
    assert!(rmse < 0.6 * mean_truth, "fish rmse {rmse} of {mean_truth}");
    assert!(bg.abs() < 0.1, "background {bg}");
}
