//! The whole instrument at its full size: 9 x 6 simulated sensors behind the simulated FPGA, in
//! every preset and a custom mode at the link's limit (test-pattern pixels, so the renderer
//! does not set the pace). All 54 sensors
//! read out at once, faster than the link sends (11 GB/s against 5.25 GB/s at 1x): the FPGA's
//! frame buffer holds the burst, and a plan the planner accepts loses no row. With the frame
//! buffer taken away the planner refuses the same modes, naming the numbers, and offers a line
//! length that fits; planned with that line length, the FIFOs alone carry the mode.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use host::acquire::{self, AcquireOptions, MemorySink};
use host::device::Mcam;
use host::plan::{Crop, Limit, ModeRequest, PRESETS, PlanError, Rate};

/// Acquire two snapshots with the applied plan, into memory, and check that every one of the
/// 54 cameras' frames arrived whole, with no row missing and nothing wrong on the link.
fn acquire_whole(mcam: &mut Mcam, what: &str) {
    let stats = acquire::acquire(
        mcam,
        2,
        Box::new(MemorySink::default()),
        &AcquireOptions::default(),
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    assert_eq!(
        (
            stats.snapshots,
            stats.frames_complete,
            stats.frames_incomplete,
            stats.rows_missing,
            stats.decoder.problems()
        ),
        (2, 108, 0, 0, 0),
        "{what}: {stats:?}"
    );
}

#[test]
fn every_preset_streams_whole_frames_at_the_full_array() {
    let mut mcam = Mcam::open("sim?cameras=9x6&pixels=pattern").unwrap();
    for name in PRESETS {
        let plan = mcam.plan_for(&ModeRequest::preset(name).unwrap()).unwrap();
        mcam.apply(&plan).unwrap();
        acquire_whole(&mut mcam, name);
    }
    // A custom mode as fast as the link allows: 4096 x 2048 at 1x, 11.6 fps.
    let custom = ModeRequest {
        crop: Crop::centred(4096, 2048),
        rate: Rate::Max,
        ..ModeRequest::default()
    };
    let plan = mcam.plan_for(&custom).unwrap();
    assert_eq!(plan.limited_by, Limit::Link, "{plan:?}");
    mcam.apply(&plan).unwrap();
    acquire_whole(&mut mcam, "custom");
}

#[test]
fn without_a_frame_buffer_the_planner_refuses_and_its_offer_streams() {
    let mut mcam = Mcam::open("sim?cameras=9x6&pixels=pattern&frame_buffer_mib=0").unwrap();
    let request = ModeRequest::preset("60fps").unwrap();
    let Err(host::device::DeviceError::Plan(PlanError::BufferOverflow {
        hold_mb,
        capacity_mb,
        line_length_pck,
        ..
    })) = mcam.plan_for(&request)
    else {
        panic!("the 60fps burst does not fit 256-row FIFOs, and the planner must say so");
    };
    // 85.0 MB arrive in 7.68 ms (54 x 24 packets of 32 rows of 2048 pixels, with their
    // headers), 38.6 MB of it leave meanwhile (the link starts a packet's rows, 0.32 ms, after
    // the readout); the FIFOs hold 54 x (256 - 32) rows of 2048 pixels, 24.8 MB.
    assert!((hold_mb - 46.4).abs() < 0.3, "{hold_mb}");
    assert!((capacity_mb - 24.8).abs() < 0.2, "{capacity_mb}");
    // The offer: the shortest line that the FIFOs alone keep up with. Planned with it, the
    // same array streams every row.
    let slower = ModeRequest {
        line_length_pck: Some(line_length_pck),
        rate: Rate::Max,
        ..request
    };
    let plan = mcam.plan_for(&slower).unwrap();
    assert!(plan.readout_hold_bytes <= plan.buffer_capacity_bytes);
    mcam.apply(&plan).unwrap();
    acquire_whole(&mut mcam, "the offered line");
}
