//! Acquisition: a running instrument (or a raw link recording) through the pipeline into a
//! sink, with the account of what arrived.
//!
//! - [`frame`]: camera-frame and snapshot assembly, completeness and defects.
//! - [`pipeline`]: the tokio stages and their queues, sinks, counters.
//! - [`acquire`] and [`replay`] here: the two ways in.

pub mod frame;
pub mod pipeline;
pub mod quiet;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use bytes::Bytes;
use fpga_proto::link::clock::{Clock, SystemClock};
use fpga_proto::link::{LinkError, LinkRx};

use crate::device::{DeviceError, Mcam};
use crate::plan::PIXEL_RATE_HZ;
pub use firmware_shim::instrument::FrameSettings;
pub use frame::{CameraFrame, Defects, Snapshot};
pub use pipeline::{
    AcquireError, AcquireStats, MemorySink, NullSink, Outcome, PipelineConfig, SettingsSource,
    SinkError, SnapshotSettings, SnapshotSink,
};

/// Options of an acquisition.
#[derive(Debug, Clone, Default)]
pub struct AcquireOptions {
    /// Write the raw link bytes here.
    pub record_raw: Option<PathBuf>,
    /// Show a progress bar.
    pub progress: bool,
    /// Stop cleanly on Ctrl-C.
    pub ctrl_c: bool,
    /// The host clock for frame timestamps (`None`: the system clock from now).
    pub clock: Option<Arc<dyn Clock>>,
}

fn clock_or_now(c: &Option<Arc<dyn Clock>>) -> Arc<dyn Clock> {
    c.clone()
        .unwrap_or_else(|| Arc::new(SystemClock::new(std::time::Instant::now())))
}

/// Why an acquisition failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Device control failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The pipeline failed (the store holds what arrived before).
    #[error(transparent)]
    Acquire(#[from] AcquireError),
    /// The acquisition ran and then failed: the error, and its account up to then (the store
    /// holds and says what arrived before).
    #[error("{error} (after {} snapshots)", stats.snapshots)]
    Partial {
        /// What failed.
        error: Box<RunError>,
        /// The account of what arrived.
        stats: Box<AcquireStats>,
    },
    /// A raw recording could not be read.
    #[error("cannot read {}", path.display())]
    Read {
        /// File.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Link silence after which a running acquisition gives up, counted on the instrument's clock
/// (see [`quiet`]: a simulator whose clock stands still in a long step is waited for longer).
const IDLE_TIMEOUT: Duration = Duration::from_secs(30);

/// Seconds of link silence after which the instrument is asked, on its control link, whether
/// it is still there: a stalled board is reported in a few seconds, not after the idle timeout.
const WATCHDOG: Duration = Duration::from_secs(2);

/// Where the frames' exposure and gain come from: the simulator's sensors, or else the plan
/// in effect (changes made during the acquisition are then not seen).
pub fn settings_source(mcam: &Mcam, plan: &crate::plan::Plan) -> SettingsSource {
    match &mcam.provenance().settings {
        Some(lookup) => SettingsSource {
            origin: "simulator",
            lookup: lookup.clone(),
            truth: mcam.provenance().organisms.clone(),
        },
        None => {
            let used = FrameSettings {
                exposure_s: plan.exposure_s,
                analogue_gain: plan.gain,
                rows: None,
            };
            SettingsSource {
                origin: "plan",
                lookup: Arc::new(move |_, _| Some(used)),
                truth: None,
            }
        }
    }
}

/// Acquire `snapshots` snapshots in the applied mode into `sink`; the stop flag ends it early
/// (the sink is finished either way).
pub fn acquire(
    mcam: &mut Mcam,
    snapshots: u64,
    sink: Box<dyn SnapshotSink>,
    options: &AcquireOptions,
    stop: Arc<AtomicBool>,
) -> Result<AcquireStats, RunError> {
    let plan = mcam.plan().cloned().ok_or(DeviceError::NoPlan)?;
    let link = mcam.take_stream()?;
    let config_expected = mcam.present();
    let config = PipelineConfig {
        cameras: plan.cameras,
        expected: config_expected,
        size: Some((plan.width as u16, plan.height as u16)),
        snapshots: Some(snapshots),
        idle_timeout: Some(IDLE_TIMEOUT),
        watchdog: Some(WATCHDOG),
        record_raw: options.record_raw.clone(),
        progress: options.progress,
        ctrl_c: options.ctrl_c,
        settings: Some(settings_source(mcam, &plan)),
    };
    if let Err(e) = mcam.start() {
        mcam.return_stream(link);
        return Err(e.into());
    }
    tracing::info!(mode = %plan.name, snapshots, "acquiring");
    let clock = clock_or_now(&options.clock);
    let mut probe = || {
        mcam.status()
            .map(|s| {
                Some(Duration::from_secs_f64(
                    s.uptime_cycles as f64 / PIXEL_RATE_HZ,
                ))
            })
            .map_err(pipeline::ProbeError::from)
    };
    let out = pipeline::run(link, sink, config, stop, clock, Some(&mut probe));
    mcam.return_stream(out.link);
    let stopped = mcam.stop();
    let failed = match (out.result, stopped) {
        (Err(e), _) => Some(RunError::from(e)),
        (Ok(()), Err(e)) => Some(RunError::from(e)),
        (Ok(()), Ok(())) => None,
    };
    if let Some(error) = failed {
        return Err(RunError::Partial {
            error: Box::new(error),
            stats: Box::new(out.stats),
        });
    }
    let mut stats = out.stats;
    stats.sync = plan.sync.name();
    stats.cameras_absent = (0..plan.cameras)
        .filter(|&c| config_expected & (1 << c) == 0)
        .collect();
    if !stats.cameras_absent.is_empty() {
        stats.warnings.push(format!(
            "cameras {:?} of the {}x{} grid are not streaming (absent, or lost at bring-up): \
             none of their frames is in the store",
            stats.cameras_absent, plan.grid.0, plan.grid.1
        ));
    }
    tracing::info!(
        complete = stats.frames_complete,
        incomplete = stats.frames_incomplete,
        sync = stats.sync,
        "acquired"
    );
    Ok(stats)
}

/// A raw link recording read as a link: chunks of the file, then `Closed`.
#[derive(Debug)]
pub struct FileRx {
    file: std::fs::File,
    chunk: usize,
}

impl FileRx {
    /// Open `path`, reading `chunk` bytes at a time.
    pub fn open(path: &Path, chunk: usize) -> std::io::Result<Self> {
        Ok(Self {
            file: std::fs::File::open(path)?,
            chunk: chunk.max(1),
        })
    }
}

impl LinkRx for FileRx {
    fn recv(&mut self, _timeout: Duration) -> Result<Bytes, LinkError> {
        let mut buf = vec![0u8; self.chunk];
        let n = self.file.read(&mut buf).map_err(|source| LinkError::Io {
            op: "read recording",
            source,
        })?;
        if n == 0 {
            return Err(LinkError::Closed);
        }
        buf.truncate(n);
        Ok(Bytes::from(buf))
    }
}

/// What a replay needs to know about the recording.
#[derive(Debug, Clone)]
pub struct ReplayConfig {
    /// Camera slots.
    pub cameras: usize,
    /// Cameras expected (bit per camera); `None`: all slots.
    pub expected: Option<u64>,
    /// Frame size, if known (used for frames whose start record was lost).
    pub size: Option<(u16, u16)>,
    /// Stop after this many snapshots.
    pub snapshots: Option<u64>,
}

/// Rebuild the frames of a raw link recording offline into `sink`.
pub fn replay(
    path: &Path,
    config: &ReplayConfig,
    sink: Box<dyn SnapshotSink>,
    clock: Arc<dyn Clock>,
) -> Result<AcquireStats, RunError> {
    let link = FileRx::open(path, 1 << 20).map_err(|e| RunError::Read {
        path: path.to_path_buf(),
        source: e,
    })?;
    let expected = config.expected.unwrap_or(if config.cameras >= 64 {
        u64::MAX
    } else {
        (1u64 << config.cameras) - 1
    });
    let out = pipeline::run(
        Box::new(link),
        sink,
        PipelineConfig {
            cameras: config.cameras,
            expected,
            size: config.size,
            snapshots: config.snapshots,
            idle_timeout: None,
            watchdog: None,
            record_raw: None,
            progress: false,
            ctrl_c: false,
            settings: None,
        },
        Arc::new(AtomicBool::new(false)),
        clock,
        None,
    );
    out.result?;
    Ok(out.stats)
}
