//! The CNN height method on simulated gauge blocks at 4x (the 230 fps preset), with the
//! simulator's geometry, trained for a few steps on 2 CPU cores.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::common;

use common::{blocks_of, capture_ideal, oracle_cameras};
use recon::canvas::Canvas;
use recon::cnn::train::{self, TrainConfig};
use recon::cnn::{self, Model};
use recon::direct::{self, DirectConfig};
use recon::evaluate;

#[test]
fn cnn_heights_of_gauge_blocks_at_4x() {
    // The ideal model, whose truth the oracle geometry represents exactly: this is the
    // network's training against a known geometry. On the realistic simulator (its lens
    // errors and specular light, which no calibration of this model represents) the same
    // training gave 18.8 / 49.9 um; `mcam demo` measures that case, calibrated. Experiments
    // with the training (other inputs, norms, rounds) are `mcam reconstruct`'s flags.
    let c = capture_ideal("230fps", 2, 3, "gauge-blocks", 1);
    let cams = oracle_cameras(&c);
    let canvas = Canvas::covering(&cams);
    let device = cnn::device(false).unwrap();
    // The defaults a user gets (`mcam reconstruct`).
    let config = TrainConfig::default();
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
    let t = std::time::Instant::now();
    let hm = model.infer(&c.rgb, &cams, &canvas, &device);
    eprintln!(
        "inference: {:?} for {}x{}",
        t.elapsed(),
        canvas.width,
        canvas.height
    );
    let blocks = blocks_of(&c.scene);
    let r = evaluate::gauge_blocks(&canvas, &hm.height, &|k| hm.views[k] >= 2, &blocks, 1.0);
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    // Measured 8.7 / 23.9 um (background and blocks, Table S1; the paper at 4x: 37.1 / 74.3).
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

    // The network's heights registered to the views (what `mcam reconstruct --method cnn`
    // reports by default): the refinement must sharpen them, not merely keep them.
    let refined = direct::refine_heights(
        &c.images,
        &cams,
        &canvas,
        &DirectConfig::for_readout(c.instrument.downsample),
        &hm.height,
        0.3,
    );
    let rr = evaluate::gauge_blocks(
        &canvas,
        &refined.height,
        &|k| refined.views[k] >= 2,
        &blocks,
        1.0,
    );
    eprintln!(
        "refined: accuracy {:.1} um, precision {:.1} um (network {:.1} / {:.1})",
        rr.mean_accuracy_um, rr.mean_precision_um, r.mean_accuracy_um, r.mean_precision_um
    );
    // Measured 4.5 / 18.7 um, from the network's 8.7 / 23.9.
    assert!(
        rr.mean_precision_um < 21.0 && rr.mean_precision_um < r.mean_precision_um,
        "refined {rr:?}, network {r:?}"
    );
    assert!(rr.mean_accuracy_um < 8.0, "{rr:?}");
}
