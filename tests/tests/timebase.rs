//! One timebase: the FPGA stamps every frame start with its own counter, so the host measures
//! the sensors' start skew, each sensor's frame period and the frame-to-frame jitter instead
//! of reading zeros off per-sensor clocks. The simulated I2C masters start within their stated
//! jitter (1 us); a camera whose bus is delayed (`start_delay_us=7:50`) shows as a 50 us skew,
//! named, with a warning over the 10 us budget.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use host::acquire::{self, AcquireOptions, AcquireStats, NullSink};
use host::device::Mcam;
use host::plan::{ModeRequest, Sync};

fn acquire(uri: &str) -> (AcquireStats, f64) {
    acquire_with(uri, Sync::FreeRun)
}

fn acquire_with(uri: &str, sync: Sync) -> (AcquireStats, f64) {
    let mut mcam = Mcam::open(uri).unwrap();
    let plan = mcam
        .plan_for(&ModeRequest {
            sync,
            ..ModeRequest::preset("230fps").unwrap()
        })
        .unwrap();
    mcam.apply(&plan).unwrap();
    let stats = acquire::acquire(
        &mut mcam,
        5,
        Box::new(NullSink),
        &AcquireOptions::default(),
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    assert_eq!(stats.frames_complete, 5 * 9, "{stats:?}");
    (stats, 1.0 / plan.fps)
}

#[test]
fn the_array_starts_within_the_bus_jitter_and_frames_keep_their_period() {
    let (stats, period) = acquire("sim?cameras=3x3&pixels=pattern");
    // Measured, not zero: the nine masters lag the common start by up to 1 us each.
    assert!(
        stats.start_skew_s > 0.0 && stats.start_skew_s <= 1.01e-6,
        "{}",
        stats.start_skew_s
    );
    assert!(stats.warnings.is_empty(), "{:?}", stats.warnings);
    // The stream states its clock in every frame end; the timings use it.
    assert_eq!(stats.timestamp_hz, 230.4e6);
    // Every camera's period is the plan's; intervals vary by at most a cycle of rounding.
    assert_eq!(stats.camera_period_s.len(), 9);
    for p in &stats.camera_period_s {
        let p = p.expect("each camera saw several frames");
        assert!((p - period).abs() < 1e-8, "{p} against {period}");
    }
    assert!(stats.frame_jitter_s < 10e-9, "{}", stats.frame_jitter_s);
}

#[test]
fn a_camera_started_50_us_late_shows_as_skew_with_a_warning() {
    // With the masters' own 1 us jitter on every bus, the delayed one's included: 50 +- 1 us.
    // With lockstep masters: the delay itself, to the FPGA's cycle.
    for (uri, least, most) in [
        (
            "sim?cameras=3x3&pixels=pattern&start_delay_us=7:50",
            49e-6,
            51.01e-6,
        ),
        (
            "sim?cameras=3x3&pixels=pattern&start_delay_us=7:50&i2c_jitter_us=0",
            50e-6,
            50.01e-6,
        ),
    ] {
        let (stats, _) = acquire(uri);
        assert!(
            stats.start_skew_s >= least && stats.start_skew_s <= most,
            "{uri}: {}",
            stats.start_skew_s
        );
        assert_eq!(stats.latest_camera, Some(7), "{uri}");
        assert!(
            stats
                .warnings
                .iter()
                .any(|w| w.contains("start skew") && w.contains("camera 7")),
            "{uri}: {:?}",
            stats.warnings
        );
    }
}

#[test]
fn with_the_jitter_off_the_buses_start_on_one_edge() {
    let (stats, _) = acquire("sim?cameras=3x3&pixels=pattern&i2c_jitter_us=0");
    // Lockstep masters: the starts differ by less than one FPGA cycle of rounding.
    assert!(
        stats.start_skew_s <= 1.0 / 230.4e6,
        "{}",
        stats.start_skew_s
    );
}

#[test]
fn the_trigger_starts_every_sensor_within_an_extclk_period_late_bus_or_not() {
    // Free-run: the stream-on write starts each sensor, so a bus 50 us late is a 50 us skew.
    // Trigger: the writes only arm the sensors; one edge of the FPGA's trigger line starts
    // them all, each on its next 24 MHz EXTCLK edge (41.7 ns), whatever its bus did.
    let uri = "sim?cameras=3x3&pixels=pattern&start_delay_us=7:50";
    let (free, _) = acquire_with(uri, Sync::FreeRun);
    let (triggered, period) = acquire_with(uri, Sync::Trigger);
    assert_eq!((free.sync, triggered.sync), ("free-run", "trigger"));
    assert!(free.start_skew_s >= 49e-6, "{}", free.start_skew_s);
    assert!(
        triggered.start_skew_s <= 1.0 / 24e6 + 2.0 / 230.4e6,
        "{}",
        triggered.start_skew_s
    );
    assert!(triggered.warnings.is_empty(), "{:?}", triggered.warnings);
    // Triggered sensors then free-run at the plan's period.
    for p in &triggered.camera_period_s {
        assert!((p.unwrap() - period).abs() < 1e-8);
    }
}

#[test]
fn a_trigger_edge_that_reaches_one_camera_late_shows_in_the_triggered_skew() {
    // Undelayed, the sensors take the edge on the same EXTCLK edge (their traces and clock
    // tree differ by a few ns), or, when the edge lands within those few ns of an EXTCLK edge,
    // some take the next one: at most one EXTCLK period. The measurement is not blind below
    // that: an edge 100 ns late at camera 4 is taken two or three EXTCLK periods later
    // (83-125 ns, read to the FPGA cycle of 4.34 ns), and shows.
    let (plain, _) = acquire_with("sim?cameras=3x3&pixels=pattern", Sync::Trigger);
    assert!(
        plain.start_skew_s <= 1.0 / 24e6 + 2.0 / 230.4e6,
        "{}",
        plain.start_skew_s
    );
    let (late, _) = acquire_with(
        "sim?cameras=3x3&pixels=pattern&trigger_delay_ns=4:100",
        Sync::Trigger,
    );
    assert!(
        (78e-9..=130e-9).contains(&late.start_skew_s),
        "{}",
        late.start_skew_s
    );
    assert_eq!(late.latest_camera, Some(4));
    assert!(late.warnings.is_empty(), "well inside the 10 us budget");
}
