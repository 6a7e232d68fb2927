//! The host's view of the link: synthetic snapshots over the PCIe model, with and without
//! faults, never give a damaged camera frame as complete.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use fpga_proto::link::fault::FaultConfig;
use fpga_proto::synth::SynthConfig;
use host::demo::link::{DemoConfig, run};

fn config(faults: Option<FaultConfig>) -> DemoConfig {
    DemoConfig {
        stream: SynthConfig {
            cameras: 12,
            width: 512,
            height: 96,
            rows_per_packet: 8,
            frames: 3,
            line_cycles: 2400,
            seed: 5,
        },
        faults,
        link_bytes_per_s: 5.25e9,
        dma_buffer: 16 * 1024,
    }
}

#[test]
fn clean_link_delivers_every_frame() {
    let r = run(&config(None)).unwrap();
    assert_eq!((r.frames_complete, r.frames_incomplete), (36, 0));
    assert_eq!(r.decoder.problems(), 0);
    assert_eq!(r.decoder.bytes_delivered, r.bytes);
}

#[test]
fn dropped_buffers_cost_frames_and_are_never_hidden() {
    let faults = FaultConfig {
        drop: 0.05,
        ..FaultConfig::seeded(3)
    };
    let r = run(&config(Some(faults))).unwrap();
    let f = r.faults.unwrap();
    assert!(f.dropped > 0);
    assert!(r.frames_incomplete > 0);
    assert_eq!(r.frames_complete + r.frames_incomplete, 36);
    assert_eq!(r.decoder.bytes_in, r.bytes - f.dropped_bytes);
}
