//! A quiet stream during an acquisition: waited for while the instrument's clock stands still
//! (a simulator rendering one long step), given up on by name when its clock runs and nothing
//! comes, with what arrived before kept. At the full 9x6 array in the 15fps preset the first
//! case ended an acquisition after 1 of 3 snapshots, with no error and no warning.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use bytes::Bytes;
use fpga_proto::link::clock::{Clock, SystemClock};
use fpga_proto::link::{LinkError, LinkRx};
use host::acquire::pipeline::{self, AcquireError, ProbeError};
use host::acquire::{self, MemorySink, PipelineConfig};
use host::device::Mcam;
use host::plan::{ModeRequest, PIXEL_RATE_HZ};

/// The stream link with a fault injected: after `pass` bytes, nothing for `hold` (`None`:
/// ever again), then the rest.
struct Withheld {
    inner: Box<dyn LinkRx>,
    pass: usize,
    passed: usize,
    hold: Option<Duration>,
    held_since: Option<Instant>,
}

impl LinkRx for Withheld {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        if self.passed >= self.pass {
            let since = *self.held_since.get_or_insert_with(Instant::now);
            if self.hold.is_none_or(|h| since.elapsed() < h) {
                std::thread::sleep(timeout);
                return Err(LinkError::Timeout {
                    after: timeout,
                    done: 0,
                });
            }
        }
        let b = self.inner.recv(timeout)?;
        self.passed += b.len();
        Ok(b)
    }
}

struct Setup {
    mcam: Mcam,
    config: PipelineConfig,
    link: Box<dyn LinkRx>,
    snapshot_bytes: usize,
}

fn setup(snapshots: u64, idle: Duration, watchdog: Option<Duration>) -> Setup {
    let mut mcam = Mcam::open("sim?cameras=1x2&pixels=pattern").unwrap();
    let plan = mcam
        .plan_for(&ModeRequest::preset("230fps").unwrap())
        .unwrap();
    mcam.apply(&plan).unwrap();
    let config = PipelineConfig {
        cameras: plan.cameras,
        expected: mcam.present(),
        size: Some((plan.width as u16, plan.height as u16)),
        snapshots: Some(snapshots),
        idle_timeout: Some(idle),
        watchdog,
        record_raw: None,
        progress: false,
        ctrl_c: false,
        settings: Some(acquire::settings_source(&mcam, &plan)),
    };
    let link = mcam.take_stream().unwrap();
    mcam.start().unwrap();
    Setup {
        snapshot_bytes: plan.width as usize * plan.height as usize * plan.cameras,
        mcam,
        config,
        link,
    }
}

/// A stop flag raised after `limit`, so that a pipeline that never ends fails the test instead
/// of hanging it; check [`Deadline::passed`] after the run.
struct Deadline {
    stop: Arc<AtomicBool>,
    fired: Arc<AtomicBool>,
}

impl Deadline {
    fn after(limit: Duration) -> Self {
        let (stop, fired) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicBool::new(false)),
        );
        let (s, f) = (stop.clone(), fired.clone());
        std::thread::spawn(move || {
            std::thread::sleep(limit);
            f.store(true, Ordering::SeqCst);
            s.store(true, Ordering::SeqCst);
        });
        Self { stop, fired }
    }

    fn passed(&self) -> bool {
        self.fired.load(Ordering::SeqCst)
    }
}

fn withheld(link: Box<dyn LinkRx>, pass: usize, hold: Option<Duration>) -> Box<dyn LinkRx> {
    Box::new(Withheld {
        inner: link,
        pass,
        passed: 0,
        hold,
        held_since: None,
    })
}

#[test]
fn a_stream_quiet_while_the_instruments_clock_stands_still_is_waited_for() {
    // The stream is withheld for 3 s, longer than the 1 s idle timeout; the simulator, its
    // stream unread, stops at a full ring and its clock with it, as one long step does.
    let mut s = setup(6, Duration::from_secs(1), Some(Duration::from_millis(100)));
    let link = withheld(s.link, 0, Some(Duration::from_secs(3)));
    let sink = MemorySink::default();
    let clock = Arc::new(SystemClock::new(Instant::now()));
    let mut clocks = Vec::new();
    let mcam = &mut s.mcam;
    let mut probe = || {
        let status = mcam.status().map_err(ProbeError::from)?;
        let uptime = Duration::from_secs_f64(status.uptime_cycles as f64 / PIXEL_RATE_HZ);
        clocks.push(uptime);
        Ok(Some(uptime))
    };
    let started = clock.now();
    let deadline = Deadline::after(Duration::from_secs(60));
    let out = pipeline::run(
        link,
        Box::new(sink.clone()),
        s.config,
        deadline.stop.clone(),
        clock.clone(),
        Some(&mut probe),
    );
    let took = clock.now() - started;
    assert!(!deadline.passed(), "the acquisition never ended");
    s.mcam.return_stream(out.link);
    s.mcam.stop().unwrap();
    out.result.unwrap();
    assert_eq!(out.stats.snapshots, 6, "{:?}", out.stats);
    assert_eq!(sink.take().len(), 6);
    assert!(took >= Duration::from_secs(3), "{took:?}");
    // The instrument was asked all along, and its clock moved less than the timeout.
    assert!(clocks.len() >= 10, "{clocks:?}");
    let moved = clocks[clocks.len() - 1] - clocks[0];
    assert!(moved < Duration::from_secs(1), "{clocks:?}");
}

#[test]
fn a_stream_quiet_while_the_instruments_clock_runs_is_an_error_and_keeps_what_came() {
    // A board that answers, its clock in step with ours, and sends nothing after about two
    // snapshots (its 2.5 s timeout leaves time for a loaded machine's first snapshots).
    let s = setup(
        20,
        Duration::from_millis(2500),
        Some(Duration::from_millis(100)),
    );
    let mut mcam = s.mcam;
    let link = withheld(s.link, s.snapshot_bytes * 5 / 2, None);
    let sink = MemorySink::default();
    let clock = Arc::new(SystemClock::new(Instant::now()));
    let board = clock.clone();
    let mut probe = || Ok(Some(Duration::from_secs(1000) + board.now()));
    let deadline = Deadline::after(Duration::from_secs(60));
    let out = pipeline::run(
        link,
        Box::new(sink.clone()),
        s.config,
        deadline.stop.clone(),
        clock,
        Some(&mut probe),
    );
    assert!(!deadline.passed(), "the acquisition never gave up");
    mcam.return_stream(out.link);
    mcam.stop().unwrap();
    let err = out.result.unwrap_err();
    let AcquireError::Quiet {
        quiet,
        released,
        wanted,
    } = &err
    else {
        panic!("{err}");
    };
    assert_eq!(*wanted, 20);
    assert!((1..20).contains(released), "{err}");
    assert!(quiet.instrument >= Duration::from_millis(2500), "{err}");
    assert!(quiet.clock_moved.is_some(), "{err}");
    assert_eq!(out.stats.snapshots, *released);
    assert_eq!(sink.take().len() as u64, *released);
    let text = err.to_string();
    assert!(
        text.contains(&format!("after {released} of the 20 snapshots")),
        "{text}"
    );
}

#[test]
fn without_a_watchdog_a_short_quiet_end_is_an_error_too() {
    let s = setup(20, Duration::from_millis(2500), None);
    let mut mcam = s.mcam;
    let link = withheld(s.link, s.snapshot_bytes * 5 / 2, None);
    let deadline = Deadline::after(Duration::from_secs(60));
    let out = pipeline::run(
        link,
        Box::new(MemorySink::default()),
        s.config,
        deadline.stop.clone(),
        Arc::new(SystemClock::new(Instant::now())),
        None,
    );
    assert!(!deadline.passed(), "the acquisition never gave up");
    mcam.return_stream(out.link);
    mcam.stop().unwrap();
    let err = out.result.unwrap_err();
    assert!(
        matches!(err, AcquireError::Quiet { wanted: 20, .. }),
        "{err}"
    );
}
