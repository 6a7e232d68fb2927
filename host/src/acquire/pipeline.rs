//! The acquisition pipeline on tokio: link reader -> decoder -> frame and snapshot assembly
//! -> sink, with bounded queues between the stages.
//!
//! Queue policy: both queues (received buffers, 64 deep; snapshots, 8 deep) apply
//! backpressure. A slow sink slows the decoder, which slows the reader, which leaves data in
//! the link: the in-process ring and the sockets hold it, and a board's DMA ring overflows
//! and says so in its own counters (`fifo_overflows`, `rows_dropped`) and in the frames it
//! marks. Nothing is dropped silently on the host.
//!
//! The pipeline ends when the requested number of snapshots has been released, when the link
//! closes (a replayed file ends), after the link has been quiet for the idle timeout (counted
//! on the instrument's clock, [`super::quiet`]; an error before the count asked for), when the
//! instrument does not answer the status request a quiet stream sends it (the watchdog), or
//! when the stop flag (Ctrl-C) is raised; then whatever is still open is released, marked, and
//! the sink is finished.
//!
//! One file, long: the pipeline's tasks (reader, decoder, assembler, sink) share one account and one shutdown path.

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bytes::Bytes;
use firmware_shim::instrument::FrameSettings;
use fpga_proto::decoder::{Decoder, DecoderStats};
use fpga_proto::link::clock::Clock;
use fpga_proto::link::{LinkError, LinkRx};
use serde::Serialize;
use tokio::sync::mpsc;

use super::frame::{Assembler, AssemblyStats, Snapshot};
use super::quiet::{Quiet, QuietWatch, Verdict};
use crate::plan::PIXEL_RATE_HZ;

/// Where snapshots go.
pub trait SnapshotSink: Send {
    /// Take one snapshot (its index in this acquisition is `index`).
    fn write(&mut self, index: u64, snapshot: &Snapshot) -> Result<(), SinkError>;
    /// The acquisition is over; `stats` is its final account.
    fn finish(&mut self, stats: &AcquireStats) -> Result<(), SinkError>;
}

/// A sink failed: its own error, sources kept.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct SinkError(pub Box<dyn std::error::Error + Send + Sync>);

impl SinkError {
    /// A sink error that is only a message.
    pub fn msg(message: impl Into<String>) -> Self {
        Self(message.into().into())
    }
}

/// A sink that keeps nothing (benchmarks, link tests).
#[derive(Debug, Default)]
pub struct NullSink;

impl SnapshotSink for NullSink {
    fn write(&mut self, _: u64, _: &Snapshot) -> Result<(), SinkError> {
        Ok(())
    }
    fn finish(&mut self, _: &AcquireStats) -> Result<(), SinkError> {
        Ok(())
    }
}

/// A sink that keeps every snapshot in memory (tests, scripts on small arrays); clone it to
/// keep a handle on what it collects.
#[derive(Debug, Default, Clone)]
pub struct MemorySink {
    /// The snapshots, in order.
    pub snapshots: Arc<std::sync::Mutex<Vec<Snapshot>>>,
}

impl MemorySink {
    /// The snapshots collected so far.
    pub fn take(&self) -> Vec<Snapshot> {
        std::mem::take(&mut *self.snapshots.lock().unwrap_or_else(|p| p.into_inner()))
    }
}

impl SnapshotSink for MemorySink {
    fn write(&mut self, _: u64, s: &Snapshot) -> Result<(), SinkError> {
        self.snapshots
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(s.clone());
        Ok(())
    }
    fn finish(&mut self, _: &AcquireStats) -> Result<(), SinkError> {
        Ok(())
    }
}

/// How to run.
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    /// Camera slots.
    pub cameras: usize,
    /// Cameras expected to stream (bit per camera).
    pub expected: u64,
    /// Planned frame size `(width, height)`.
    pub size: Option<(u16, u16)>,
    /// Stop after this many snapshots.
    pub snapshots: Option<u64>,
    /// End when the link has been quiet this long (`None`: wait for it to close), counted on
    /// the instrument's clock where the probe reports it (see [`super::quiet`]). Ending so
    /// before the snapshots asked for is an error ([`AcquireError::Quiet`]).
    pub idle_timeout: Option<Duration>,
    /// When the stream has been quiet this long, ask the instrument (the probe given to
    /// [`run`]) whether it is still there, and fail at once if it does not answer; ask again
    /// each time this passes. A slow simulator answers and is waited for while its clock
    /// stands still; a stalled or hung board does not answer, and is reported in seconds.
    pub watchdog: Option<Duration>,
    /// Write every byte fed to the decoder here.
    pub record_raw: Option<std::path::PathBuf>,
    /// Show a progress bar on the terminal.
    pub progress: bool,
    /// Stop cleanly, finalizing the store, on SIGINT (Ctrl-C), SIGTERM or SIGHUP.
    pub ctrl_c: bool,
    /// Where each frame's exposure and gain come from (none: not recorded).
    pub settings: Option<SettingsSource>,
}

/// The first of SIGINT (Ctrl-C), SIGTERM (a scheduler or `kill`) and SIGHUP (the terminal
/// closed) to arrive, by name; `None` if none can be listened for.
async fn stop_signal() -> Option<&'static str> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        if let (Ok(mut term), Ok(mut hup)) = (
            signal(SignalKind::terminate()),
            signal(SignalKind::hangup()),
        ) {
            return tokio::select! {
                r = tokio::signal::ctrl_c() => r.ok().map(|()| "SIGINT"),
                _ = term.recv() => Some("SIGTERM"),
                _ = hup.recv() => Some("SIGHUP"),
            };
        }
    }
    tokio::signal::ctrl_c().await.ok().map(|()| "SIGINT")
}

/// What each camera used for a frame: `(camera, frame id)` to its exposure and gain. The
/// simulator answers from its sensors' truth; a real instrument from the plan in effect.
#[derive(Clone)]
pub struct SettingsSource {
    /// Where the answers come from (`"simulator"`, `"plan"`), as the stats report it.
    pub origin: &'static str,
    /// The lookup.
    pub lookup: Arc<dyn Fn(u8, u32) -> Option<FrameSettings> + Send + Sync>,
    /// The organisms' ground truth from the snapshot's settings (the simulator's).
    pub truth: Option<crate::device::TruthLookup>,
}

impl std::fmt::Debug for SettingsSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SettingsSource")
            .field("origin", &self.origin)
            .finish_non_exhaustive()
    }
}

/// The exposure and gain of one snapshot's frames, over its cameras.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SnapshotSettings {
    /// Sensor frame counter.
    pub frame_id: u32,
    /// Shortest and longest integration time of the cameras' frames, seconds.
    pub exposure_s: [f64; 2],
    /// Lowest and highest analogue gain.
    pub analogue_gain: [f64; 2],
    /// Cameras whose settings are known.
    pub cameras: u32,
}

impl SnapshotSettings {
    fn of(s: &Snapshot) -> Option<Self> {
        let known: Vec<_> = s.settings.iter().flatten().collect();
        if known.is_empty() {
            return None;
        }
        let range = |f: fn(&FrameSettings) -> f64| {
            known
                .iter()
                .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], k| {
                    [lo.min(f(k)), hi.max(f(k))]
                })
        };
        Some(Self {
            frame_id: s.frame_id,
            exposure_s: range(|k| k.exposure_s),
            analogue_gain: range(|k| k.analogue_gain),
            cameras: known.len() as u32,
        })
    }
}

/// Fill in each camera's settings for the snapshot.
fn annotate(s: &mut Snapshot, source: Option<&SettingsSource>) {
    if let Some(src) = source {
        s.settings = (0..s.frames.len())
            .map(|c| (src.lookup)(c as u8, s.frame_id))
            .collect();
        if let Some(truth) = &src.truth {
            s.truth = truth(&s.settings);
        }
    }
}

/// The account of an acquisition.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct AcquireStats {
    /// Camera frames that arrived whole and verified.
    pub frames_complete: u64,
    /// Camera frames delivered marked incomplete.
    pub frames_incomplete: u64,
    /// Camera frames that never arrived (expected camera absent from a snapshot).
    pub frames_dropped: u64,
    /// Snapshots released.
    pub snapshots: u64,
    /// Snapshots with every camera complete.
    pub snapshots_complete: u64,
    /// Bytes received from the link.
    pub bytes: u64,
    /// Pixels of complete frames per second of acquisition, in billions.
    pub gigapixels_per_s: f64,
    /// Largest spread of the cameras' frame starts within one snapshot, seconds, measured on
    /// the FPGA's clock (one counter for all sensors).
    pub start_skew_s: f64,
    /// The camera that started last in the snapshot of the largest skew.
    pub latest_camera: Option<u8>,
    /// Each camera's frame period, seconds, from its consecutive frame starts (`None`: fewer
    /// than two frames).
    pub camera_period_s: Vec<Option<f64>>,
    /// Largest deviation of one frame-to-frame interval from its camera's mean period, seconds.
    pub frame_jitter_s: f64,
    /// What the acquisition should not have done (a start skew over the budget), or could
    /// not be sure of (a stream that does not state its clock).
    pub warnings: Vec<String>,
    /// Cameras of the grid that did not stream (absent, or lost at bring-up): none of their
    /// frames is in the store.
    pub cameras_absent: Vec<usize>,
    /// The clock the stream's timestamps count, Hz, as its frame ends state it (0: no frame
    /// end said; the skew and periods then assume the MCAM's 230.4 MHz, with a warning).
    pub timestamp_hz: f64,
    /// Host seconds from start to finish.
    pub elapsed_s: f64,
    /// Stopped by the stop flag (Ctrl-C) rather than by count or end of stream.
    pub interrupted: bool,
    /// Rows missing from incomplete frames.
    pub rows_missing: u64,
    /// Where the per-snapshot settings come from (`"simulator"`, `"plan"`; empty: none).
    pub settings_origin: &'static str,
    /// How the sensors were started together (`"free-run"`, `"trigger"`; empty: not known,
    /// as in a replay).
    pub sync: &'static str,
    /// The exposure and gain of each released snapshot's frames.
    pub settings: Vec<SnapshotSettings>,
    /// Decoder counters.
    pub decoder: DecoderStats,
    /// Assembly counters.
    pub assembly: AssemblyStats,
}

/// Why the pipeline failed (what was captured up to then is in the sink).
#[derive(Debug, thiserror::Error)]
pub enum AcquireError {
    /// The link failed.
    #[error("stream link: {0}")]
    Link(LinkError),
    /// The sink failed.
    #[error(transparent)]
    Sink(#[from] SinkError),
    /// The raw recording could not be written.
    #[error("raw recording {}", path.display())]
    Record {
        /// File.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The pipeline's runtime could not start.
    #[error("pipeline: cannot start its runtime")]
    Runtime(#[source] std::io::Error),
    /// The stream was quiet for the idle timeout before the snapshots asked for had come, while
    /// the instrument answered: what came is in the sink.
    #[error(
        "the stream was quiet for {:.1} s of the instrument's time ({:.1} s here) after {released} of the {wanted} snapshots asked for: the instrument answers but sends nothing (are its cameras streaming?)",
        quiet.instrument.as_secs_f64(),
        quiet.wall.as_secs_f64()
    )]
    Quiet {
        /// How long, by which clock.
        quiet: Quiet,
        /// Snapshots released before it.
        released: u64,
        /// Snapshots asked for.
        wanted: u64,
    },
    /// The stream went quiet and the instrument did not answer on its control link either.
    #[error(
        "the instrument stopped responding: no stream data for {:.1} s and no answer to a status request",
        quiet.as_secs_f64()
    )]
    Stalled {
        /// How long the stream had been quiet when the instrument was asked.
        quiet: Duration,
        /// What the status request got.
        #[source]
        cause: ProbeError,
    },
}

/// Asks the instrument, over its control link, whether it is still there (a status request);
/// called when the stream has been quiet for [`PipelineConfig::watchdog`]. Its answer is the
/// instrument's clock (time since power-up), where it reports one.
pub type Probe<'a> = &'a mut dyn FnMut() -> Result<Option<Duration>, ProbeError>;

/// Why a [`Probe`] got no answer (the control link's error).
pub type ProbeError = Box<dyn std::error::Error + Send + Sync>;

/// What a pipeline run gives back, whatever happened: its account, the link, and how it ended
/// (what was captured before an error is in the sink, which has been finished).
pub struct Outcome {
    /// The account.
    pub stats: AcquireStats,
    /// The link, for the next acquisition.
    pub link: Box<dyn LinkRx>,
    /// `Err` if a stage failed.
    pub result: Result<(), AcquireError>,
}

/// The timestamps' clock: what the stream stated, else the MCAM's.
fn clock_of(stats: &AcquireStats) -> f64 {
    if stats.timestamp_hz > 0.0 {
        stats.timestamp_hz
    } else {
        PIXEL_RATE_HZ
    }
}

fn account(stats: &mut AcquireStats, s: &Snapshot, width_height: &mut u64) {
    stats.snapshots += 1;
    for end in s.frames.iter().flatten().filter_map(|f| f.end) {
        let hz = f64::from(end.clock_hz);
        if hz > 0.0 && stats.timestamp_hz == 0.0 {
            stats.timestamp_hz = hz;
        } else if hz > 0.0 && hz != stats.timestamp_hz && stats.warnings.len() < 16 {
            stats.warnings.push(format!(
                "the stream's clock changed from {} Hz to {hz} Hz (timings use the first)",
                stats.timestamp_hz
            ));
        }
    }
    stats.frames_dropped += s.missing_cameras.len() as u64;
    for f in s.frames.iter().flatten() {
        if f.is_complete() {
            stats.frames_complete += 1;
            *width_height += u64::from(f.width) * u64::from(f.height);
        } else {
            stats.frames_incomplete += 1;
            stats.rows_missing += f
                .defects()
                .missing_rows
                .iter()
                .map(|r| u64::from(r.end - r.start))
                .sum::<u64>();
        }
    }
    if s.is_complete() {
        stats.snapshots_complete += 1;
    }
    stats.settings.extend(SnapshotSettings::of(s));
    let spread = s.start_spread_cycles() as f64 / clock_of(stats);
    if spread > stats.start_skew_s {
        stats.start_skew_s = spread;
        stats.latest_camera = s
            .frames
            .iter()
            .flatten()
            .filter_map(|f| Some((f.start_cycle?, f.camera)))
            .max()
            .map(|(_, c)| c);
    }
}

/// The start skew the exposure overlap of every plan allows for (the design's 10 us).
pub const START_SKEW_BUDGET_S: f64 = 10e-6;

/// Each camera's frame period and its variation, from consecutive frame starts on the FPGA's
/// clock.
#[derive(Debug, Default)]
struct Periods {
    /// Per camera: the last frame start seen, `(frame id, FPGA cycle)`.
    last: Vec<Option<(u32, u64)>>,
    /// Per camera: sum, count, least and largest of the periods seen, cycles.
    seen: Vec<(f64, u64, f64, f64)>,
}

impl Periods {
    fn push(&mut self, s: &Snapshot) {
        for f in s.frames.iter().flatten() {
            let (c, Some(start)) = (usize::from(f.camera), f.start_cycle) else {
                continue;
            };
            if self.last.len() <= c {
                self.last.resize(c + 1, None);
                self.seen
                    .resize(c + 1, (0.0, 0, f64::INFINITY, f64::NEG_INFINITY));
            }
            if let Some((id, at)) = self.last[c]
                && f.frame_id > id
                && start > at
            {
                let period = (start - at) as f64 / f64::from(f.frame_id - id);
                let e = &mut self.seen[c];
                *e = (e.0 + period, e.1 + 1, e.2.min(period), e.3.max(period));
            }
            self.last[c] = Some((f.frame_id, start));
        }
    }

    /// Fill in the stats' periods, jitter and warnings.
    fn finish(&self, stats: &mut AcquireStats) {
        let hz = clock_of(stats);
        if stats.timestamp_hz == 0.0 && stats.snapshots > 0 {
            stats.warnings.push(format!(
                "the stream did not state its timestamps' clock; skew and periods assume {} MHz",
                PIXEL_RATE_HZ / 1e6
            ));
        }
        stats.camera_period_s = self
            .seen
            .iter()
            .map(|&(sum, n, _, _)| (n > 0).then(|| sum / n as f64 / hz))
            .collect();
        stats.frame_jitter_s = self
            .seen
            .iter()
            .filter(|e| e.1 > 0)
            .map(|&(sum, n, lo, hi)| {
                let mean = sum / n as f64;
                (hi - mean).max(mean - lo) / hz
            })
            .fold(0.0, f64::max);
        if stats.start_skew_s > START_SKEW_BUDGET_S {
            let who = stats
                .latest_camera
                .map_or(String::new(), |c| format!(" (camera {c} started last)"));
            stats.warnings.push(format!(
                "start skew {:.1} us exceeds the {:.0} us the exposure overlap allows for{who}",
                stats.start_skew_s * 1e6,
                START_SKEW_BUDGET_S * 1e6
            ));
        }
    }
}

/// Run the pipeline on `link` into `sink` until it ends (see the module docs). `probe`, if
/// given, is asked whether the instrument is alive when the stream goes quiet (see
/// [`PipelineConfig::watchdog`]).
pub fn run(
    link: Box<dyn LinkRx>,
    sink: Box<dyn SnapshotSink>,
    config: PipelineConfig,
    stop: Arc<AtomicBool>,
    clock: Arc<dyn Clock>,
    probe: Option<Probe<'_>>,
) -> Outcome {
    match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt.block_on(pipeline(link, sink, config, stop, clock, probe)),
        Err(e) => Outcome {
            stats: AcquireStats::default(),
            link,
            result: Err(AcquireError::Runtime(e)),
        },
    }
}

async fn pipeline(
    mut link: Box<dyn LinkRx>,
    mut sink: Box<dyn SnapshotSink>,
    config: PipelineConfig,
    stop: Arc<AtomicBool>,
    clock: Arc<dyn Clock>,
    mut probe: Option<Probe<'_>>,
) -> Outcome {
    let mut recorder = match &config.record_raw {
        Some(path) => match std::fs::File::create(path) {
            Ok(f) => Some((path.clone(), std::io::BufWriter::new(f))),
            Err(e) => {
                return Outcome {
                    stats: AcquireStats::default(),
                    link,
                    result: Err(AcquireError::Record {
                        path: path.clone(),
                        source: e,
                    }),
                };
            }
        },
        None => None,
    };
    let t0 = clock.now();
    let ns = {
        let clock = clock.clone();
        move || clock.now().saturating_sub(t0).as_nanos() as u64
    };
    let (raw_tx, mut raw_rx) = mpsc::channel::<Bytes>(64);
    let (snap_tx, mut snap_rx) = mpsc::channel::<(u64, Snapshot)>(8);
    if config.ctrl_c {
        let flag = stop.clone();
        tokio::spawn(async move {
            if let Some(signal) = stop_signal().await {
                tracing::warn!(signal, "interrupted: stopping and finalizing the store");
                flag.store(true, Ordering::Relaxed);
            }
        });
    }
    // Stage 1: the link (blocking reads) into the buffer queue. With a watchdog the quiet is
    // judged in stage 2, on the instrument's clock; without one, here, on the host's.
    let watchdog = config.watchdog.filter(|_| probe.is_some());
    let reader_stop = stop.clone();
    let idle = config.idle_timeout.filter(|_| watchdog.is_none());
    let reader = tokio::task::spawn_blocking(move || {
        let poll = Duration::from_millis(20);
        let mut quiet = Duration::ZERO;
        let mut gave_up = None;
        let result = loop {
            // Stopped, or the decoder has all it wants (a quiet link never sees a send fail).
            if reader_stop.load(Ordering::Relaxed) || raw_tx.is_closed() {
                break Ok(());
            }
            match link.recv(poll) {
                Ok(b) => {
                    quiet = Duration::ZERO;
                    if raw_tx.blocking_send(b).is_err() {
                        break Ok(()); // the decoder has all it wants
                    }
                }
                Err(LinkError::Timeout { .. }) => {
                    quiet += poll;
                    if idle.is_some_and(|i| quiet >= i) {
                        gave_up = Some(quiet);
                        break Ok(());
                    }
                }
                Err(LinkError::Closed) => break Ok(()),
                Err(e) => break Err(e),
            }
        };
        (link, result, gave_up)
    });
    // Stage 3: the sink (blocking writes), with the progress bar.
    let progress = if config.progress {
        let bar = indicatif::ProgressBar::new(config.snapshots.unwrap_or(0));
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} snapshots [{elapsed_precise}, {eta} left] {per_sec} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    } else {
        indicatif::ProgressBar::hidden()
    };
    let bar = progress.clone();
    let writer = tokio::task::spawn_blocking(move || {
        let mut result = Ok(());
        let mut incomplete = 0u64;
        while let Some((i, s)) = snap_rx.blocking_recv() {
            if !s.is_complete() {
                incomplete += 1;
            }
            if result.is_ok() {
                result = sink.write(i, &s);
            }
            bar.inc(1);
            bar.set_message(format!("{incomplete} incomplete"));
        }
        (sink, result)
    });
    // Stage 2 (here): decode and assemble.
    let mut decoder = Decoder::new();
    let mut assembler = Assembler::new(config.cameras, config.expected, config.size);
    let mut stats = AcquireStats::default();
    let settings = config.settings.clone();
    let mut periods = Periods::default();
    stats.settings_origin = settings.as_ref().map_or("", |s| s.origin);
    let mut pixels = 0u64;
    let mut released = 0u64;
    let want = config.snapshots.unwrap_or(u64::MAX);
    let mut record_error = None;
    let mut stalled = None;
    let mut quiet = None;
    let mut watch = QuietWatch::new(config.idle_timeout, clock.now());
    'feed: loop {
        let next = match watchdog {
            Some(after) => match tokio::time::timeout(after, raw_rx.recv()).await {
                Ok(next) => next,
                Err(_quiet) => {
                    let Some(p) = probe.as_mut() else {
                        continue 'feed;
                    };
                    match tokio::task::block_in_place(p) {
                        Err(cause) => {
                            stalled = Some(AcquireError::Stalled {
                                quiet: watch.quiet_for(clock.now()),
                                cause,
                            });
                            break 'feed;
                        }
                        Ok(uptime) => match watch.answered(clock.now(), uptime) {
                            Verdict::Wait => {}
                            Verdict::Warn(q) => tracing::warn!(
                                "no stream data for {:.0} s, but the instrument answers and its clock moved only {:.3} s meanwhile: waiting for it (a simulator rendering slowly), at most {} s",
                                q.wall.as_secs_f64(),
                                q.clock_moved.unwrap_or_default().as_secs_f64(),
                                config.idle_timeout.unwrap_or_default().as_secs()
                                    * u64::from(super::quiet::STILL_CLOCK_LIMIT)
                            ),
                            Verdict::GiveUp(q) => {
                                quiet = Some(q);
                                break 'feed;
                            }
                        },
                    }
                    continue 'feed;
                }
            },
            None => raw_rx.recv().await,
        };
        let Some(b) = next else { break };
        watch.data(clock.now());
        stats.bytes += b.len() as u64;
        if let Some((path, w)) = recorder.as_mut()
            && let Err(e) = tokio::task::block_in_place(|| w.write_all(&b))
        {
            record_error = Some(AcquireError::Record {
                path: path.clone(),
                source: e,
            });
            break;
        }
        decoder.feed(b, &mut |p| assembler.push(p, ns()));
        while let Some(mut s) = assembler.pop() {
            annotate(&mut s, settings.as_ref());
            periods.push(&s);
            account(&mut stats, &s, &mut pixels);
            if snap_tx.send((released, s)).await.is_err() {
                break 'feed;
            }
            released += 1;
            if released >= want {
                break 'feed;
            }
        }
    }
    // Stop the reader (it sees the closed queue or the flag) before finishing.
    drop(raw_rx);
    stats.interrupted = stop.load(Ordering::Relaxed);
    if released < want {
        decoder.finish(&mut |p| assembler.push(p, ns()));
        assembler.finish();
        while let Some(mut s) = assembler.pop() {
            if released >= want {
                break;
            }
            annotate(&mut s, settings.as_ref());
            periods.push(&s);
            account(&mut stats, &s, &mut pixels);
            if snap_tx.send((released, s)).await.is_err() {
                break;
            }
            released += 1;
        }
    }
    drop(snap_tx);
    if let Some((path, mut w)) = recorder
        && let Err(e) = w.flush()
        && record_error.is_none()
    {
        record_error = Some(AcquireError::Record { path, source: e });
    }
    periods.finish(&mut stats);
    for w in &stats.warnings {
        tracing::warn!("{w}");
    }
    stats.decoder = *decoder.stats();
    stats.assembly = assembler.stats();
    let elapsed = clock.now().saturating_sub(t0).as_secs_f64();
    stats.elapsed_s = elapsed;
    stats.gigapixels_per_s = if elapsed > 0.0 {
        pixels as f64 / elapsed / 1e9
    } else {
        0.0
    };
    // Neither stage can panic on data; a join error means a bug, and loses the link.
    let (link, read, reader_gave_up) = match reader.await {
        Ok(r) => r,
        Err(e) => panic!("the link reader failed: {e}"),
    };
    let quiet = quiet.or(reader_gave_up.map(|wall| Quiet {
        wall,
        instrument: wall,
        clock_moved: None,
    }));
    // Quiet before the count asked for is an error; with no count it is how the run ends.
    let short =
        quiet.filter(|_| config.snapshots.is_some() && released < want && !stats.interrupted);
    let (mut sink, wrote) = match writer.await {
        Ok(r) => r,
        Err(e) => panic!("the sink stage failed: {e}"),
    };
    progress.finish_and_clear();
    // The sink is finished whatever went wrong, so the store is consistent.
    let finished = sink.finish(&stats);
    let result = stalled
        .or(short.map(|quiet| AcquireError::Quiet {
            quiet,
            released,
            wanted: want,
        }))
        .map_or(Ok(()), Err)
        .and(wrote.and(finished).map_err(AcquireError::from))
        .and(record_error.map_or(Ok(()), Err))
        .and(read.map_err(AcquireError::Link));
    Outcome {
        stats,
        link,
        result,
    }
}
