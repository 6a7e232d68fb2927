//! `cargo bench -p sensor-sim --bench render`: rendering throughput of the pixel pipeline, one
//! core. One 230fps frame (1024 x 384 output pixels, 2x2 binned and 2x skipped) of camera 4,2
//! of the full array, per scene. Throughput is in output pixels per second.

#![allow(clippy::unwrap_used, missing_docs)]

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sensor_sim::modes;
use sensor_sim::optics::{Array, ArrayConfig};
use sensor_sim::pixels::{PixelModel, Renderer};
use sensor_sim::scene::Scene;
use sensor_sim::{Event, Sensor, SensorConfig, SimTime};

fn bench(c: &mut Criterion) {
    let array = Array::new(ArrayConfig::default());
    let cam = array.camera(4, 2).unwrap();
    // One frame's timing from the real engine.
    let mut sensor = Sensor::new(SensorConfig::default());
    let t = modes::program(
        &mut sensor,
        SimTime::ZERO,
        &modes::preset("230fps").unwrap(),
    )
    .unwrap();
    sensor
        .write_registers(t, ccs::reg::MODE_SELECT.addr, &[1])
        .unwrap();
    let frame = sensor
        .run_until(t + SimTime::from_ms(20))
        .into_iter()
        .find_map(|e| match e {
            Event::FrameStart(f) if f.index == 1 => Some(f),
            _ => None,
        })
        .unwrap();
    let (w, h) = (
        usize::from(frame.timing.readout.width),
        usize::from(frame.timing.readout.height),
    );
    let mut group = c.benchmark_group("render");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(6));
    group.throughput(Throughput::Elements((w * h) as u64));
    for name in ["calibration-target", "gauge-blocks", "ants", "zebrafish"] {
        let scene = Scene::load(name).unwrap();
        let renderer = Renderer {
            scene: &scene,
            camera: cam,
            model: PixelModel::default(),
            camera_index: 14,
        };
        let mut out = vec![0u16; w * h];
        group.bench_function(name, |b| {
            b.iter(|| {
                for (r, row) in out.chunks_mut(w).enumerate() {
                    renderer.render_row(&frame, &frame.row(r as u16), row);
                }
                std::hint::black_box(&out);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
