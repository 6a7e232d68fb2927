//! The CNN height method on simulated gauge blocks at 4x (the 230 fps preset), with the
//! simulator's geometry, trained for a few steps on 2 CPU cores.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{blocks_of, capture_ideal, oracle_cameras};
use recon::canvas::Canvas;
use recon::cnn::train::{self, TrainConfig};
use recon::cnn::{self, Model};
use recon::evaluate;

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

#[test]
fn cnn_heights_of_gauge_blocks_at_4x() {
    // Experiments: MODE (another preset; the bounds below are for 230fps), SEED, SMOOTH, CAP,
    // PATCHES, PATCH, DEPTH, WIDTH, LR, NORM, INPUT, REG, BLURS (a blur per round),
    // STEPS, DIAG (the network on crops at the blocks).
    let mode = std::env::var("MODE").unwrap_or_else(|_| "230fps".into());
    // The ideal model, whose truth the oracle geometry represents exactly: this is the
    // network's training against a known geometry. On the realistic simulator (its lens
    // errors and specular light, which no calibration of this model represents) the same
    // training gave 18.8 / 49.9 um; `mcam demo` measures that case, calibrated.
    let c = capture_ideal(&mode, 2, 3, "gauge-blocks", 1);
    let cams = oracle_cameras(&c);
    let canvas = Canvas::covering(&cams);
    let device = cnn::device(false).unwrap();
    // The defaults a user gets (`mcam reconstruct`), unless overridden for experiments.
    let mut config = TrainConfig::default();
    config.patches = env("PATCHES", config.patches);
    config.patch = env("PATCH", config.patch);
    config.net.depth = env("DEPTH", config.net.depth);
    config.net.width = env("WIDTH", config.net.width);
    if let Ok(s) = std::env::var("LR") {
        config.learning_rate = s.parse().unwrap();
    }
    if let Ok(s) = std::env::var("NORM") {
        config.net.norm = serde_json::from_value(serde_json::Value::String(s)).unwrap();
    }
    if let Ok(s) = std::env::var("REG") {
        let reg = serde_json::from_value(serde_json::Value::String(s)).unwrap();
        for r in &mut config.rounds {
            r.registration = reg;
        }
    }
    if let Ok(s) = std::env::var("INPUT") {
        config.net.input = serde_json::from_value(serde_json::Value::String(s)).unwrap();
    }
    if let Ok(list) = std::env::var("BLURS") {
        // Coarse rounds share half the steps; the last (sharp) round gets the other half.
        let blurs: Vec<usize> = list.split(',').map(|b| b.parse().unwrap()).collect();
        let template = config.rounds[0];
        let k = blurs.len();
        config.rounds = blurs
            .iter()
            .enumerate()
            .map(|(i, &blur)| train::Round {
                steps: if i + 1 == k { 150 } else { 150 / (k - 1) },
                blur,
                ..template
            })
            .collect();
    }
    if let Ok(s) = std::env::var("SMOOTH") {
        for r in &mut config.rounds {
            r.weights.lambda_smooth = s.parse().unwrap();
        }
    }
    if let Ok(s) = std::env::var("CAP") {
        for r in &mut config.rounds {
            r.weights.smooth_cap_mm = s.parse().unwrap();
        }
    }
    if let Ok(s) = std::env::var("SEED") {
        config.seed = s.parse().unwrap();
    }
    if let Ok(s) = std::env::var("STEPS") {
        config = config.with_steps(s.parse().unwrap());
    }
    let t = std::time::Instant::now();
    let model = train::train(
        std::slice::from_ref(&c.rgb),
        &cams,
        &config,
        &device,
        &mut |r| {
            if r.step % 10 == 0 {
                eprintln!(
                    "step {} reg {:.4} h {:.5} views {} {:.2}s",
                    r.step, r.registration, r.height, r.views, r.seconds
                );
            }
        },
    )
    .unwrap();
    eprintln!("training: {:?}", t.elapsed());
    if std::env::var("DIAG").is_ok() {
        // The network on fixed crops at the blocks, against the truth and the loss there.
        let p = common::patches(&c, &cams, &canvas, 0, config.net.input);
        let input: Vec<f32> = p
            .crops
            .iter()
            .flat_map(|k| k.input.iter().copied())
            .collect();
        let x = burn::tensor::Tensor::<4>::from_data(
            burn::tensor::TensorData::new(
                input,
                [
                    p.crops.len(),
                    config.net.input.channels(),
                    common::SIZE,
                    common::SIZE,
                ],
            ),
            &device,
        );
        let out: Vec<f32> = model.net.forward(x).into_data().try_into_vec().unwrap();
        eprintln!(
            "network on block crops: {:?}",
            common::block_means(&p, &out)
        );
        eprintln!(
            "loss there: network {:.5}, truth {:.5}",
            common::loss_of(&p, &out),
            common::loss_of(&p, &p.truth)
        );
    }
    let t = std::time::Instant::now();
    let hm = model.infer(&c.rgb, &cams, &canvas, &device);
    eprintln!(
        "inference: {:?} for {}x{}",
        t.elapsed(),
        canvas.width,
        canvas.height
    );
    if let Ok(path) = std::env::var("DUMP") {
        let bytes: Vec<u8> = hm
            .height
            .data
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(path, bytes).unwrap();
    }
    let blocks = blocks_of(&c.scene);
    let r = evaluate::gauge_blocks(&canvas, &hm.height, &|k| hm.views[k] >= 2, &blocks, 1.0);
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    // Measured 10.2 / 24.1 um (background and blocks, Table S1; the paper at 4x: 37.1 / 74.3).
    // The bounds sit between that and the untrained network (the plane sweep's soft minimum
    // alone: 27.8 / 38.3 um, 98 um on the background), so that training that does nothing,
    // or harm, fails them; the paper's 9-channel input (`INPUT=rgb`) reached 30.8 / 144.6.
    assert!(r.mean_accuracy_um < 20.0, "{r:?}");
    assert!(r.mean_precision_um < 35.0, "{r:?}");
    assert!(r.offset_um.abs() < 100.0, "{r:?}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.bpk");
    model.save(&path).unwrap();
    let back = Model::load(&path, &device).unwrap();
    let again = back.infer(&c.rgb, &cams, &canvas, &device);
    // Bit for bit, unseen points (NaN) included.
    let bits = |g: &recon::image::Gray| g.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&again.height), bits(&hm.height));
}
