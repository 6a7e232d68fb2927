//! Shared test fixtures: simulated captures of the sensor-sim scenes through a sub-array.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use recon::camera::{Camera, CameraParams};
use recon::evaluate::Block;
use recon::image::{Gray, bayer_to_gray, bayer_to_rgb};
use recon::instrument::Instrument;
use sensor_sim::optics::{Array, ArrayConfig};
use sensor_sim::pixels::{PixelModel, Renderer};
use sensor_sim::scene::Scene;
use sensor_sim::{Sensor, SensorConfig, modes};

/// One snapshot of a scene.
pub struct Capture {
    /// The nominal instrument.
    pub instrument: Instrument,
    /// The simulator's true geometry.
    pub truth: Array,
    /// Grey images by camera.
    pub images: Vec<Option<Gray>>,
    /// Demosaiced planes by camera.
    pub rgb: Vec<Option<[Gray; 3]>>,
    /// The scene.
    pub scene: Scene,
}

pub fn capture(mode: &str, rows: usize, cols: usize, scene: &str, seed: u64) -> Capture {
    let scene = Scene::load(scene).unwrap();
    let truth = Array::new(ArrayConfig {
        rows,
        cols,
        seed,
        ..ArrayConfig::default()
    });
    let table = modes::preset(mode).unwrap();
    let get = |r: ccs::Register| table.iter().find(|(x, _)| *x == r).unwrap().1;
    let ds = match mode {
        "60fps" => 2,
        "230fps" => 4,
        _ => 1,
    };
    let instrument = Instrument::mcam(
        rows,
        cols,
        (get(ccs::reg::X_ADDR_START), get(ccs::reg::Y_ADDR_START)),
        ds,
        (get(ccs::reg::X_OUTPUT_SIZE), get(ccs::reg::Y_OUTPUT_SIZE)),
    );
    let (images, rgb) = truth
        .cameras
        .iter()
        .enumerate()
        .map(|(i, cam)| {
            let mut sensor = Sensor::new(SensorConfig::default());
            let renderer = Renderer {
                scene: &scene,
                camera: cam,
                model: PixelModel {
                    seed,
                    ..PixelModel::default()
                },
                camera_index: i as u64,
            };
            let f = modes::capture(&mut sensor, &table, 1, &renderer).unwrap();
            let raw: Vec<u8> = f.data.iter().map(|&v| v.min(255) as u8).collect();
            (
                Some(bayer_to_gray(&raw, f.width, f.height)),
                Some(bayer_to_rgb(&raw, f.width, f.height)),
            )
        })
        .unzip();
    Capture {
        instrument,
        truth,
        images,
        rgb,
        scene,
    }
}

/// The scene's gauge blocks, for the evaluation.
pub fn blocks_of(scene: &Scene) -> Vec<Block> {
    scene
        .blocks
        .iter()
        .map(|b| Block {
            center_mm: b.center_mm,
            size_mm: b.size_mm,
            nominal_mm: b.height_mm,
        })
        .collect()
}

/// The simulator's pose and distortion of a camera as reconstruction parameters.
pub fn params_of(t: &sensor_sim::optics::Camera) -> CameraParams {
    CameraParams {
        dx: t.pose.dx,
        dy: t.pose.dy,
        dz: t.pose.dz,
        roll: t.pose.roll,
        pitch: t.pose.pitch,
        yaw: t.pose.yaw,
        k1: t.k1,
        k2: t.k2,
        photometric: [0.0; 6],
    }
}

pub fn oracle_cameras(c: &Capture) -> Vec<Camera> {
    c.truth
        .cameras
        .iter()
        .map(|t| Camera::new(c.instrument, t.row, t.col, params_of(t)))
        .collect()
}
