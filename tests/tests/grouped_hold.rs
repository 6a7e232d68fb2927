//! Exposure and gain changed together while streaming land in one frame on every sensor:
//! the host writes them under grouped parameter hold, and the simulated sensors' own record of
//! what each frame used (their truth, not the plan) shows the change in a single frame, the
//! same on all cameras, with both old values before it and both new values from it on.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use fpga_proto::link::clock::SystemClock;
use host::acquire::{self, NullSink, PipelineConfig, pipeline};
use host::device::Mcam;
use host::plan::ModeRequest;

#[test]
fn an_exposure_and_gain_change_lands_in_one_frame_on_every_sensor() {
    let mut mcam = Mcam::open("sim?cameras=2x3&pixels=pattern").unwrap();
    let plan = mcam
        .plan_for(&ModeRequest::preset("230fps").unwrap())
        .unwrap();
    mcam.apply(&plan).unwrap();
    let (old_exposure, old_gain) = (plan.exposure_s, plan.gain);
    let config = PipelineConfig {
        cameras: plan.cameras,
        expected: mcam.present(),
        size: Some((plan.width as u16, plan.height as u16)),
        snapshots: Some(60),
        idle_timeout: Some(Duration::from_secs(20)),
        watchdog: None,
        record_raw: None,
        progress: false,
        ctrl_c: false,
        settings: Some(acquire::settings_source(&mcam, &plan)),
    };
    let link = mcam.take_stream().unwrap();
    mcam.start().unwrap();
    let clock = Arc::new(SystemClock::new(std::time::Instant::now()));
    let (out, new) = std::thread::scope(|s| {
        let run = s.spawn(|| {
            pipeline::run(
                link,
                Box::new(NullSink),
                config,
                Arc::new(AtomicBool::new(false)),
                clock,
                None,
            )
        });
        std::thread::sleep(Duration::from_millis(40));
        let new = mcam
            .set_exposure_and_gain(old_exposure * 1.4, old_gain * 2.0)
            .unwrap();
        (run.join().unwrap(), new)
    });
    assert!(
        new.gain != old_gain && new.exposure_s != old_exposure,
        "{new:?}"
    );
    mcam.return_stream(out.link);
    mcam.stop().unwrap();
    out.result.unwrap();
    let stats = out.stats;
    assert_eq!(stats.settings_origin, "simulator");
    assert_eq!(stats.settings.len(), 60, "{stats:?}");
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1e-9);
    // Every snapshot: all six sensors used the same exposure and the same gain.
    for s in &stats.settings {
        assert_eq!(s.cameras, 6, "{s:?}");
        assert!(close(s.exposure_s[0], s.exposure_s[1]), "{s:?}");
        assert!(close(s.analogue_gain[0], s.analogue_gain[1]), "{s:?}");
    }
    let old = |s: &acquire::SnapshotSettings| {
        (
            close(s.exposure_s[0], old_exposure),
            close(s.analogue_gain[0], old_gain),
        )
    };
    let landed = stats
        .settings
        .iter()
        .position(|s| old(s) != (true, true))
        .expect("the change never landed");
    assert!(landed > 0, "the change landed before it was made");
    // From the frame it landed in on: both new, never one without the other.
    for s in &stats.settings[landed..] {
        assert!(close(s.exposure_s[0], new.exposure_s), "{s:?} {new:?}");
        assert!(close(s.analogue_gain[0], new.gain), "{s:?}");
    }
    assert!(
        stats.settings[..landed]
            .iter()
            .all(|s| old(s) == (true, true))
    );
}
