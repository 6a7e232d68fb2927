//! The reconstruction on simulated gauge blocks: the camera model against the simulator's,
//! and the direct height method with the simulator's own geometry (an oracle calibration:
//! what calibration has to reach), evaluated as the paper's Table S1 does.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::common;

use common::{blocks_of, capture, capture_with, oracle_cameras, params_of};
use recon::camera::{Camera, CameraParams};
use recon::canvas::Canvas;
use recon::direct::{self, DirectConfig};
use recon::evaluate;
use recon::image::Gray;
use recon::instrument::Instrument;
use sensor_sim::optics::{Array, ArrayConfig};

#[test]
fn the_camera_model_agrees_with_the_simulator() {
    let truth = Array::new(ArrayConfig {
        rows: 2,
        cols: 3,
        seed: 5,
        ..ArrayConfig::default()
    });
    let ins = Instrument::mcam(2, 3, (56, 792), 4, (1024, 384));
    for t in &truth.cameras {
        let cam = Camera::new(ins, t.row, t.col, params_of(t));
        for (u, v) in [(0.5, 0.5), (512.0, 192.0), (1000.0, 380.0)] {
            for h in [0.0, 1.2] {
                let p = cam.unproject(u, v, h);
                let (px, py) = ins.array_coords(u, v);
                // The simulator's ideal model plus its decentering, which the reconstruction
                // models too (its sensor tilt and k3 it does not: tests/realism.rs).
                let fx = sensor_sim::optics::Effects {
                    tangential: true,
                    ..sensor_sim::optics::Effects::NONE
                };
                let s = t.pixel_to_object_with(px, py, &|_, _| h, &fx);
                assert!(
                    (p[0] - s[0]).abs() < 1e-6 && (p[1] - s[1]).abs() < 1e-6,
                    "{p:?} {s:?}"
                );
                let back = cam.project(p[0], p[1], h);
                assert!((back.0 - u).abs() < 1e-6 && (back.1 - v).abs() < 1e-6);
            }
        }
    }
}

#[test]
fn direct_heights_of_gauge_blocks_at_4x_with_the_true_geometry() {
    let c = capture("230fps", 2, 3, "gauge-blocks", 1);
    let cams = oracle_cameras(&c);
    let canvas = Canvas::covering(&cams);
    let t = std::time::Instant::now();
    let hm = direct::reconstruct(&c.images, &cams, &canvas, &DirectConfig::default());
    eprintln!(
        "direct: {:?} for {}x{}",
        t.elapsed(),
        canvas.width,
        canvas.height
    );
    let blocks = blocks_of(&c.scene);
    let r = evaluate::gauge_blocks(&canvas, &hm.height, &|k| hm.views[k] >= 2, &blocks, 1.0);
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    // The paper at 4x: 37.1 um accuracy, 74.3 um precision.
    assert!(r.mean_accuracy_um < 37.1, "{r:?}");
    assert!(r.mean_precision_um < 74.3, "{r:?}");
}

/// The oracle's Table S1 on the gauge blocks of `seed`'s instrument at 4x (the bound the
/// calibrated reconstructions are held to).
fn oracle_accuracy(c: &common::Capture) -> f64 {
    let cams = oracle_cameras(c);
    let canvas = Canvas::covering(&cams);
    let hm = direct::reconstruct(&c.images, &cams, &canvas, &DirectConfig::default());
    evaluate::gauge_blocks(
        &canvas,
        &hm.height,
        &|k| hm.views[k] >= 2,
        &blocks_of(&c.scene),
        1.0,
    )
    .mean_accuracy_um
}

#[test]
fn calibration_then_direct_heights_at_4x() {
    let target = capture("230fps", 2, 3, "calibration-target", 1);
    let images: Vec<Gray> = target.images.iter().flatten().cloned().collect();
    let t = std::time::Instant::now();
    let cal = recon::calibrate::calibrate(&target.instrument, &images, &Default::default());
    eprintln!(
        "calibration: {:?}, loss {} -> {}",
        t.elapsed(),
        cal.loss_before,
        cal.loss_after
    );
    let est = cal.cameras();
    let truth = oracle_cameras(&target);
    let nominal: Vec<Camera> = truth
        .iter()
        .map(|c| Camera::new(c.instrument, c.row, c.col, CameraParams::default()))
        .collect();
    let before = evaluate::registration_rms(&nominal, &truth);
    let after = evaluate::registration_rms(&est, &truth);
    eprintln!("registration rms: nominal {before:.3} px, calibrated {after:.3} px");
    // The same instrument (seed) looking at the gauge blocks.
    let c = capture("230fps", 2, 3, "gauge-blocks", 1);
    let canvas = Canvas::covering(&est);
    let hm = direct::reconstruct(&c.images, &est, &canvas, &DirectConfig::default());
    let blocks = blocks_of(&c.scene);
    let r = evaluate::gauge_blocks(&canvas, &hm.height, &|k| hm.views[k] >= 2, &blocks, 1.0);
    let oracle = oracle_accuracy(&c);
    eprintln!(
        "{} (oracle accuracy {oracle:.1} um)",
        serde_json::to_string(&r).unwrap()
    );
    // Calibration registers the views to a tenth of a pixel of where the simulator's geometry
    // puts them, as far as the reconstruction's model can say (15 px before; measured 0.108,
    // the sensor tilts and k3 it does not model included).
    assert!(after < 0.15, "{after}");
    assert!(cal.loss_after < cal.loss_before / 10.0);
    // One flat snapshot cannot tell a tilt from a lateral lens offset, nor the lens height
    // from the image scale: the instrument's tolerances settle them (without the priors the
    // calibration took tilts for lens offsets of up to 1.4 mm here, and read the blocks 38 um
    // off on average). Within 1.5 x what the true geometry gives, or 3 um.
    assert!(
        r.mean_accuracy_um < (1.5 * oracle).max(oracle + 3.0),
        "{r:?}, oracle {oracle}"
    );
    assert!(r.mean_precision_um < 74.3, "{r:?}");
    // The report says so: the lens heights are the priors', the rotations the data's.
    let report = cal.report.as_ref().unwrap();
    for c in &report.cameras {
        let source = |name: &str| c.parameters.iter().find(|p| p.name == name).unwrap().source;
        assert_eq!(source("dz"), recon::calibrate::Source::Prior, "{c:?}");
        assert_eq!(source("roll"), recon::calibrate::Source::Data, "{c:?}");
        for p in &c.parameters {
            if let Some(t) = p.tolerance {
                assert!((p.value - p.nominal).abs() <= t * 1.0001, "{p:?}");
            }
        }
    }
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.starts_with("dz of 6 of 6 cameras")),
        "{:?}",
        report.warnings
    );
}

/// A camera mounted outside the tolerances (tilted 0.4 deg where 0.15 is allowed) is named.
#[test]
fn a_camera_outside_its_tolerance_is_named() {
    let mut target = capture_with("230fps", 1, 3, "calibration-target", 1, &|cams| {
        cams[1].pose.pitch = 0.4f64.to_radians();
    });
    let images: Vec<Gray> = target.images.drain(..).flatten().collect();
    let cal = recon::calibrate::calibrate(&target.instrument, &images, &Default::default());
    let report = cal.report.unwrap();
    eprintln!("{:?}", report.warnings);
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.starts_with("camera (0, 1): pitch at its tolerance bound")),
        "{:?}",
        report.warnings
    );
}

/// With a second snapshot of the target raised 3 mm (as on the paper's stage), calibration
/// finds where each lens is: the height map reaches the accuracy of the true geometry.
#[test]
fn raised_target_calibration_then_direct_heights_at_4x() {
    let target = capture("230fps", 2, 3, "calibration-target", 1);
    let raised = capture("230fps", 2, 3, "calibration-target-raised", 1);
    let images: Vec<Gray> = target.images.iter().flatten().cloned().collect();
    let height_mm = raised.scene.surface.height_mm;
    assert_eq!(height_mm, 3.0);
    let raised = [recon::calibrate::RaisedTarget {
        images: raised.images.iter().flatten().cloned().collect(),
        height_mm,
    }];
    let nominal = vec![CameraParams::default(); images.len()];
    let cal = recon::calibrate::calibrate_with(
        &target.instrument,
        &images,
        &raised,
        &Default::default(),
        &nominal,
    );
    assert_eq!(cal.raised_mm, [3.0]);
    let est = cal.cameras();
    let truth = oracle_cameras(&target);
    let rms = evaluate::registration_rms(&est, &truth);
    let c = capture("230fps", 2, 3, "gauge-blocks", 1);
    let canvas = Canvas::covering(&est);
    let hm = direct::reconstruct(&c.images, &est, &canvas, &DirectConfig::default());
    let r = evaluate::gauge_blocks(
        &canvas,
        &hm.height,
        &|k| hm.views[k] >= 2,
        &blocks_of(&c.scene),
        1.0,
    );
    eprintln!(
        "registration {rms:.3} px; {}",
        serde_json::to_string(&r).unwrap()
    );
    // Measured 0.108 px with the renderer's ziggurat noise; a calibration that misplaces a
    // lens by a tolerance is several tenths off.
    assert!(rms < 0.12, "{rms}");
    let oracle = oracle_accuracy(&c);
    eprintln!("oracle accuracy {oracle:.1} um");
    assert!(
        r.mean_accuracy_um < (1.5 * oracle).max(oracle + 3.0),
        "{r:?}, oracle {oracle}"
    );
    // The raised snapshot measures what the flat one leaves to the priors: where each lens
    // sits laterally.
    let report = cal.report.as_ref().unwrap();
    for c in &report.cameras {
        let dx = c.parameters.iter().find(|p| p.name == "dx").unwrap();
        assert_eq!(dx.source, recon::calibrate::Source::Data, "{c:?}");
    }
    assert!(r.mean_precision_um < 74.3, "{r:?}");
}
