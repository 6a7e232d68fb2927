//! `cargo bench -p sensor-sim --bench array_timing`: the full 54-sensor array in timing-only mode
//! (no pixels), programmed to the 1x mode (4096 x 1536, 15 fps) and started together, run for one
//! second of simulated time in 1 ms steps. The time per iteration is wall time per simulated
//! second: real-time factor = 1 s / that. `rows` does the same with an event per row.

#![allow(clippy::unwrap_used, missing_docs)]

use std::hint::black_box;
use std::time::Duration;

use ccs::reg;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sensor_sim::{Sensor, SensorConfig, SimTime, modes};

fn array(emit_rows: bool) -> (Vec<Sensor>, SimTime) {
    let mut sensors = Vec::new();
    let mut start = SimTime::ZERO;
    for _ in 0..54 {
        let mut s = Sensor::new(SensorConfig {
            emit_rows,
            ..SensorConfig::default()
        });
        let t = modes::program(&mut s, SimTime::ZERO, &modes::preset("15fps").unwrap()).unwrap();
        s.write_registers(t, reg::MODE_SELECT.addr, &[1]).unwrap();
        start = t;
        sensors.push(s);
    }
    (sensors, start)
}

fn run_one_second(sensors: &mut [Sensor], from: SimTime) -> usize {
    let mut events = 0;
    for ms in 1..=1000 {
        let t = from + SimTime::from_ms(ms);
        for s in sensors.iter_mut() {
            events += s.run_until(t).len();
        }
    }
    events
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("array_timing");
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(5));
    for (name, rows) in [("frames_only", false), ("rows", true)] {
        // Rows read per simulated second: 54 cameras x 1536 rows x 15 fps.
        group.throughput(Throughput::Elements(54 * 1536 * 15));
        group.bench_function(name, |b| {
            b.iter_batched(
                || array(rows),
                |(mut sensors, from)| black_box(run_one_second(&mut sensors, from)),
                criterion::BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
