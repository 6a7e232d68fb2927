//! The control path never waits behind pixels. At the full 9 x 6 array in the 15fps preset the
//! simulator renders scene pixels far slower than real time (54 sensors read 340 MB of pixels
//! every 67 ms), and a host that stops reading the stream fills it: status requests, register
//! reads and the stream stop must still be answered within the host's first timeout (500 ms),
//! with no resend.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

use host::device::Mcam;
use host::plan::ModeRequest;

/// Start streaming `mode`, leave the stream unread (with `fill`, until the instrument can send
/// no more), and ask it things while it streams: every answer must come at the first try.
fn answered_at_once(uri: &str, mode: &str, fill: bool) -> Load {
    let mut mcam = Mcam::open(uri).unwrap();
    let plan = mcam.plan_for(&ModeRequest::preset(mode).unwrap()).unwrap();
    mcam.apply(&plan).unwrap();
    // Nobody reads the stream while the questions are asked.
    let stream = mcam.take_stream().unwrap();
    mcam.start().unwrap();
    let before = mcam.control_stats();
    let present = mcam.present();
    // Where asked to, let the unread stream fill first: until the instrument can send no more
    // (neither what it has sent nor its clock moves for a second).
    let filling = Instant::now();
    let (mut was, mut still) = ((0, 0), 0);
    while fill && still < 3 {
        std::thread::sleep(Duration::from_millis(300));
        let st = mcam.status().unwrap();
        let now = (st.bytes_sent, st.uptime_cycles);
        still = if now.0 > 0 && now == was {
            still + 1
        } else {
            0
        };
        was = now;
        assert!(
            filling.elapsed() < Duration::from_secs(120),
            "{uri} {mode}: the stream never filled ({} bytes sent)",
            now.0
        );
    }
    let first = mcam.status().unwrap();
    let wall = Instant::now();
    let mut sent = 0;
    let mut last = first;
    for _ in 0..4 {
        std::thread::sleep(Duration::from_millis(150));
        let status = mcam.status().unwrap();
        assert_eq!(status.streaming, present, "{uri} {mode}: {status:?}");
        sent = status.bytes_sent;
        last = status;
        let modes = mcam.read_register(ccs::reg::MODE_SELECT).unwrap();
        assert_eq!(modes.len(), present.count_ones() as usize, "{uri} {mode}");
        assert!(
            modes.iter().all(|&(_, v)| v == 1),
            "{uri} {mode}: {modes:?}"
        );
    }
    // Where the instrument was: its own clock against the host's.
    let simulated = (last.uptime_cycles - first.uptime_cycles) as f64 / 230.4e6;
    let load = Load {
        sent,
        simulated_s: simulated,
        wall_s: wall.elapsed().as_secs_f64(),
    };
    mcam.return_stream(stream);
    mcam.stop().unwrap();
    let status = mcam.status().unwrap();
    assert_eq!(
        status.streaming, 0,
        "{uri} {mode}: still streaming after the stop"
    );
    let after = mcam.control_stats();
    assert_eq!(
        after.retries - before.retries,
        0,
        "{uri} {mode}: a request waited past its 500 ms timeout ({after:?}); {sent} bytes sent"
    );
    assert!(after.requests - before.requests >= 10, "{after:?}");
    load
}

/// What the instrument did while it was asked: bytes it sent, seconds it simulated, seconds
/// the host waited.
#[derive(Debug)]
struct Load {
    sent: u64,
    simulated_s: f64,
    wall_s: f64,
}

#[test]
fn control_is_answered_while_the_renderer_is_behind_at_the_full_array() {
    // One 500 us step of this mode is 29 Mpix to render, seconds of work on two cores.
    let load = answered_at_once("sim?cameras=9x6&scene=zebrafish", "15fps", false);
    // The renderer was far behind real time, and pixels were flowing.
    assert!(load.simulated_s * 10.0 < load.wall_s, "{load:?}");
    assert!(load.sent > 0, "{load:?}");
}

#[test]
fn control_is_answered_while_the_stream_is_saturated_at_the_full_array() {
    // Pattern pixels: the unread stream fills at once, and the simulator waits on it.
    let load = answered_at_once("sim?cameras=9x6&pixels=pattern", "15fps", true);
    // Nothing more went out while the questions were asked: the stream stayed full.
    assert!(load.sent > 0 && load.simulated_s < 1e-3, "{load:?}");
}
