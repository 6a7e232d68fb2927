//! A whole simulated instrument: the firmware (command server, packetizer) driving a simulated
//! array of sensors that render a scene, stepped in simulated time. The `firmware-shim` binary
//! runs one in its own process; tests can run one in-process.
//!
//! One file, long: the simulated instrument is one loop (sensors, FIFOs, packetizer, command server) whose parts share its simulated clock.

use std::time::Duration;

use fpga_proto::control_codec::{ControlDecoder, ControlItem};
use fpga_proto::link::{LinkError, LinkRx, LinkTx};
use sensor_sim::optics::{Array, ArrayConfig};
use sensor_sim::pixels::{PixelModel, Renderer};
use sensor_sim::scene::Scene;
use std::sync::Arc;

use rayon::prelude::*;
use sensor_sim::{Event, Frame, RowTiming, SensorConfig, SimTime, modes};

use crate::bringup::{ArrayController, BringUpError, CameraFault, FaultPolicy};
use crate::packetizer::{Packetizer, PacketizerConfig};
use crate::parallel::first;
use crate::server::CommandServer;
use crate::sim::SimArray;

/// Where pixels come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pixels {
    /// The scene through the optics and pixel pipeline (slow: a few Mpix/s).
    Scene,
    /// A cheap deterministic pattern (camera, row, column), for link and timing tests.
    Pattern,
}

/// How to build the instrument.
#[derive(Debug, Clone)]
pub struct InstrumentConfig {
    /// Camera grid rows.
    pub rows: usize,
    /// Camera grid columns.
    pub cols: usize,
    /// Scene.
    pub scene: Scene,
    /// Sensor mode programmed at bring-up (the host may change registers after).
    pub mode: String,
    /// Pixel source.
    pub pixels: Pixels,
    /// Instrument seed (geometry, noise).
    pub seed: u64,
    /// The FIFOs, the frame buffer and the link.
    pub buffering: crate::buffering::Buffering,
    /// What a camera failing at bring-up does: stop everything, or leave it out.
    pub on_fault: FaultPolicy,
    /// Fault injection: no sensor on this bus.
    pub missing: Option<usize>,
    /// How the I2C masters' starts spread, and faults that delay one bus.
    pub buses: BusTiming,
}

/// How the FPGA's I2C masters start a lockstep transaction: each within a stated jitter of
/// the common start, and (fault injection) some buses late by a fixed delay.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusTiming {
    /// Largest lag of a master behind the common start ([`DEFAULT_START_JITTER`]).
    pub start_jitter: SimTime,
    /// `(camera, delay)`: that camera's bus starts every transaction this much late.
    pub start_delays: Vec<(usize, SimTime)>,
    /// `(camera, delay)`: the trigger edge reaches that camera this much late (a long or
    /// damaged trace; fault injection for the trigger mode).
    pub trigger_delays: Vec<(usize, SimTime)>,
    /// `(camera, n)`: that camera's sensor does not acknowledge its next `n` register writes
    /// (a transient I2C fault; bring-up retries each write [`crate::bringup::NACK_RETRIES`]
    /// times, so more than that loses the camera).
    pub nacks: Vec<(usize, u32)>,
}

/// How far apart the sensors' EXTCLK edges lie (one oscillator, a clock tree): the
/// simulator's assumption, 1 ns.
pub const CLOCK_TREE_SKEW: SimTime = SimTime::from_ns(1);

/// How far apart the trigger edge reaches the sensors' XVS inputs (board traces): the
/// simulator's assumption, 2 ns.
pub const TRIGGER_TRACE_SKEW: SimTime = SimTime::from_ns(2);

/// The masters' start jitter the simulator assumes: 1 us, a tenth of the 10 us start-skew
/// budget.
pub const DEFAULT_START_JITTER: SimTime = SimTime::from_us(1);

impl Default for BusTiming {
    fn default() -> Self {
        Self {
            start_jitter: DEFAULT_START_JITTER,
            start_delays: Vec::new(),
            trigger_delays: Vec::new(),
            nacks: Vec::new(),
        }
    }
}

impl BusTiming {
    /// Parse start delays written `CAMERA:MICROSECONDS[,CAMERA:MICROSECONDS...]`
    /// (`7:50` delays camera 7 by 50 us).
    pub fn parse_delays(text: &str) -> Result<Vec<(usize, SimTime)>, String> {
        parse_delays(text, "MICROSECONDS", "microseconds", SimTime::from_us)
    }

    /// Parse transient NACKs written `CAMERA:WRITES[,...]` (`3:2`: camera 3 refuses its next
    /// two register writes).
    pub fn parse_nacks(text: &str) -> Result<Vec<(usize, u32)>, String> {
        let pairs = parse_pairs(text, "WRITES", "writes")?;
        Ok(pairs.into_iter().map(|(c, n)| (c, n as u32)).collect())
    }

    /// Parse trigger delays written `CAMERA:NANOSECONDS[,...]` (`7:100`: the edge reaches
    /// camera 7 100 ns late).
    pub fn parse_trigger_delays(text: &str) -> Result<Vec<(usize, SimTime)>, String> {
        parse_delays(text, "NANOSECONDS", "nanoseconds", SimTime::from_ns)
    }

    /// Parse the spread of I2C transaction starts, written in whole microseconds from 0 to
    /// 1000 (`25`: each start up to 25 us late).
    pub fn parse_start_jitter(text: &str) -> Result<SimTime, String> {
        text.trim()
            .parse::<u64>()
            .ok()
            .filter(|us| *us <= 1000)
            .map(SimTime::from_us)
            .ok_or_else(|| format!("`{text}` is not 0 to 1000 microseconds"))
    }
}

fn parse_delays(
    text: &str,
    unit: &str,
    units: &str,
    to_time: fn(u64) -> SimTime,
) -> Result<Vec<(usize, SimTime)>, String> {
    let pairs = parse_pairs(text, unit, units)?;
    Ok(pairs.into_iter().map(|(c, n)| (c, to_time(n))).collect())
}

/// `CAMERA:N[,CAMERA:N...]`, each N 0 to 1000000 `units`.
fn parse_pairs(text: &str, unit: &str, units: &str) -> Result<Vec<(usize, u64)>, String> {
    text.split(',')
        .map(|item| {
            let (cam, v) = item
                .split_once(':')
                .ok_or_else(|| format!("`{item}` is not CAMERA:{unit} (as 7:50)"))?;
            let cam: usize = cam
                .trim()
                .parse()
                .ok()
                .filter(|c| *c < 64)
                .ok_or_else(|| format!("`{item}`: `{cam}` is not a camera index 0 to 63"))?;
            let n: u64 = v
                .trim()
                .parse()
                .ok()
                .filter(|u| *u <= 1_000_000)
                .ok_or_else(|| format!("`{item}`: `{v}` is not 0 to 1000000 {units}"))?;
            Ok((cam, n))
        })
        .collect()
}

/// What one sensor used for one frame: the simulator's truth, taken at the frame's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSettings {
    /// Integration time of the frame's rows, seconds.
    pub exposure_s: f64,
    /// Analogue gain (from the gain code).
    pub analogue_gain: f64,
    /// When the frame's rows saw the scene (`None` where only the plan is known).
    pub rows: Option<RowSpan>,
}

/// When a frame's rows saw the scene: the array rows its first and last output rows start
/// at, and their mid-exposure instants (simulated time, seconds), and the array columns of
/// its first and last output column. The rolling shutter is linear between them, so the
/// instant at which any array row was exposed follows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowSpan {
    /// Array rows of the first and the last output row.
    pub array_rows: [f64; 2],
    /// Array columns of the first and the last output column.
    pub array_cols: [f64; 2],
    /// Mid-exposure times of the first and the last output row, seconds.
    pub mid_exposure_s: [f64; 2],
}

impl RowSpan {
    /// The span of frame `f`.
    pub fn of(f: &sensor_sim::sensor::Frame) -> Self {
        let ro = &f.timing.readout;
        let last = ro.height.saturating_sub(1);
        let mid = |r: sensor_sim::sensor::RowTiming| {
            (r.exposure_start.as_secs_f64() + r.readout.as_secs_f64()) / 2.0
        };
        let (a, b) = (f.row(0), f.row(last));
        Self {
            array_rows: [f64::from(a.array_row), f64::from(b.array_row)],
            array_cols: [
                f64::from(ro.array_col(0)),
                f64::from(ro.array_col(ro.width.saturating_sub(1))),
            ],
            mid_exposure_s: [mid(a), mid(b)],
        }
    }

    /// Whether array column `col` (fractional) is among the frame's columns.
    pub fn has_col(&self, col: f64) -> bool {
        let [a, b] = self.array_cols;
        (a.min(b) - 0.5..=a.max(b) + 0.5).contains(&col)
    }

    /// The instant array row `row` (fractional) was exposed, `None` outside the frame's rows.
    pub fn time_of_row(&self, row: f64) -> Option<f64> {
        let [a, b] = self.array_rows;
        let [ta, tb] = self.mid_exposure_s;
        if (b - a).abs() < 1e-9 {
            return ((row - a).abs() <= 1.0).then_some(ta);
        }
        let u = (row - a) / (b - a);
        (-1e-6..=1.0 + 1e-6)
            .contains(&u)
            .then_some(ta + u * (tb - ta))
    }

    /// The mid-exposure instant of the frame's middle row.
    pub fn middle_s(&self) -> f64 {
        (self.mid_exposure_s[0] + self.mid_exposure_s[1]) / 2.0
    }
}

/// Frames kept per camera in the [`SettingsLog`].
pub const SETTINGS_KEPT: usize = 4096;

/// The settings of each camera's most recent frames ([`SETTINGS_KEPT`] per camera; a new
/// stream, whose frames count from 0 again, starts a camera's list afresh).
#[derive(Debug, Default)]
pub struct SettingsLog {
    cameras: Vec<std::collections::VecDeque<(u64, FrameSettings)>>,
}

impl SettingsLog {
    /// What `camera` used for its frame `frame` (the stream's 32-bit frame id), if still kept.
    pub fn get(&self, camera: usize, frame: u32) -> Option<FrameSettings> {
        let list = self.cameras.get(camera)?;
        list.iter()
            .rev()
            .find(|(f, _)| *f as u32 == frame)
            .map(|(_, s)| *s)
    }

    fn push(&mut self, camera: usize, frame: u64, settings: FrameSettings) {
        if self.cameras.len() <= camera {
            self.cameras.resize_with(camera + 1, Default::default);
        }
        let list = &mut self.cameras[camera];
        if frame == 0 {
            list.clear();
        }
        if list.len() == SETTINGS_KEPT {
            list.pop_front();
        }
        list.push_back((frame, settings));
    }
}

/// Why the instrument could not start.
#[derive(Debug, thiserror::Error)]
pub enum InstrumentError {
    /// Unknown mode name.
    #[error("unknown mode `{0}` (modes: 15fps, 60fps, 230fps, full)")]
    Mode(String),
    /// Grid too large for the 64-camera protocol masks or the 9 x 6 array.
    #[error("a {0} x {1} array does not fit the 9 x 6 MCAM")]
    Grid(usize, usize),
    /// Bring-up failed.
    #[error("bring-up")]
    BringUp(#[from] BringUpError),
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// The simulated instrument.
#[derive(Debug)]
pub struct Instrument {
    server: CommandServer<SimArray>,
    packetizer: Packetizer,
    geometry: Array,
    scene: Scene,
    pixels: Pixels,
    seed: u64,
    control: ControlDecoder,
    /// Simulated time up to which the sensors have been run.
    now: SimTime,
    /// The frame each camera is reading out, from the event stream.
    frames: Vec<Option<Arc<Frame>>>,
    /// What each sensor used for its recent frames (shared with whoever asks).
    settings: Arc<std::sync::Mutex<SettingsLog>>,
    /// Rendered rows of the batch being packetized (reused: no allocation per row).
    rows: Vec<Vec<u8>>,
    faults: Vec<(u8, CameraFault)>,
}

impl Instrument {
    /// Build the array, bring it up in `config.mode` (identify, reset, the mode's table), and
    /// wait for the host to start streaming.
    pub fn new(config: InstrumentConfig) -> Result<Self, InstrumentError> {
        if config.rows == 0 || config.cols == 0 || config.rows > 9 || config.cols > 6 {
            return Err(InstrumentError::Grid(config.rows, config.cols));
        }
        let table = modes::preset(&config.mode)
            .ok_or_else(|| InstrumentError::Mode(config.mode.clone()))?;
        let n = config.rows * config.cols;
        let mut sensors = SimArray::from_configs((0..n).map(|i| {
            let draw = |k: u64, range: SimTime| {
                let h = sensor_sim::optics::mix(config.seed ^ (i as u64) << 32 ^ k);
                SimTime(h % (range.as_ps() + 1))
            };
            let injected = config
                .buses
                .trigger_delays
                .iter()
                .find(|(c, _)| *c == i)
                .map_or(SimTime::ZERO, |(_, d)| *d);
            SensorConfig {
                emit_rows: true,
                extclk_phase: draw(1, CLOCK_TREE_SKEW),
                trigger_delay: draw(2, TRIGGER_TRACE_SKEW) + injected,
                ..SensorConfig::default()
            }
        }));
        if let Some(slot) = config.missing.and_then(|m| sensors.slot_mut(m)) {
            slot.sensor = None;
        }
        sensors.set_start_jitter(config.buses.start_jitter, config.seed);
        for &(cam, delay) in &config.buses.start_delays {
            if let Some(slot) = sensors.slot_mut(cam) {
                slot.start_delay = delay;
            }
        }
        for &(cam, n) in &config.buses.nacks {
            if let Some(slot) = sensors.slot_mut(cam) {
                slot.nack_next = n;
            }
        }
        let mut c =
            ArrayController::new(sensors, first(n), ccs::DEFAULT_I2C_ADDRESS, config.on_fault);
        c.identify()?;
        c.software_reset()?;
        c.write_table(&table)?;
        let present = c.active();
        let failed = first(n) & !present;
        let faults = c.faults().to_vec();
        let mut bus = c.destroy();
        let now = bus.now();
        bus.run_until(now);
        let geometry = Array::new(ArrayConfig {
            rows: config.rows,
            cols: config.cols,
            seed: config.seed,
            ..ArrayConfig::default()
        });
        let server = CommandServer::new(bus, ccs::DEFAULT_I2C_ADDRESS, present, failed);
        let packetizer = Packetizer::new(PacketizerConfig {
            cameras: n as u8,
            rows_per_packet: server.stream_config().rows_per_packet,
            buffering: config.buffering,
            clock_hz: FPGA_CLOCK_HZ as u32,
        });
        Ok(Self {
            server,
            packetizer,
            geometry,
            scene: config.scene,
            pixels: config.pixels,
            seed: config.seed,
            control: ControlDecoder::new(),
            now,
            frames: vec![None; n],
            rows: Vec::new(),
            settings: Arc::default(),
            faults,
        })
    }

    /// The command server (and through it the simulated buses).
    pub fn server(&mut self) -> &mut CommandServer<SimArray> {
        &mut self.server
    }

    /// Cameras that failed at bring-up and were left out.
    pub fn failed(&self) -> u64 {
        self.faults.iter().fold(0, |m, (c, _)| m | 1 << c)
    }

    /// The bring-up faults, per camera.
    pub fn faults(&self) -> &[(u8, CameraFault)] {
        &self.faults
    }

    /// The sensors' per-frame exposure and gain, as they used them (the simulator's truth),
    /// shared: it keeps filling while the instrument runs.
    pub fn settings_log(&self) -> Arc<std::sync::Mutex<SettingsLog>> {
        self.settings.clone()
    }

    /// Simulated time.
    pub fn now(&self) -> SimTime {
        self.now
    }

    /// Answer whatever control bytes arrived; replies go to `tx`.
    pub fn control(&mut self, bytes: &[u8], tx: &mut impl LinkTx) -> Result<(), LinkError> {
        self.control.push(bytes);
        while let Some(item) = self.control.next_item() {
            let reply = match item {
                ControlItem::Frame(f) => self.server.handle(&f),
                ControlItem::BadBody(h) => self.server.crc_error(&h),
            };
            if let Some(r) = reply {
                tx.send(&r, Duration::from_secs(1))?;
            }
        }
        Ok(())
    }

    /// Answer whatever arrives on `rx` within `wait` (replies on `tx`). `Ok(false)` once the
    /// host has closed the link.
    pub fn serve(
        &mut self,
        rx: &mut impl LinkRx,
        tx: &mut impl LinkTx,
        wait: Duration,
    ) -> Result<bool, LinkError> {
        match rx.recv(wait) {
            Ok(b) => self.control(&b, tx)?,
            Err(LinkError::Timeout { .. }) => {}
            Err(LinkError::Closed) => return Ok(false),
            Err(e) => return Err(e),
        }
        Ok(true)
    }

    /// Run the sensors `step` further, render their rows and packetize them; returns the bytes
    /// for the stream link.
    pub fn step(&mut self, step: SimTime) -> Vec<u8> {
        self.run_step(step, &mut |_| {})
    }

    /// [`Instrument::step`], answering whatever control arrives on `rx` (replies on `tx`)
    /// between batches of rendered rows, so a request waits for at most one batch
    /// ([`RENDER_BATCH_PIXELS`]) and never for the whole step: the control path does not wait
    /// behind pixels. Returns the stream bytes and whether the host is still there (`false` once
    /// it closed the control link; the step is finished either way).
    pub fn step_serving(
        &mut self,
        step: SimTime,
        rx: &mut impl LinkRx,
        tx: &mut impl LinkTx,
    ) -> Result<(Vec<u8>, bool), LinkError> {
        let mut open = true;
        let mut failed = None;
        let bytes = self.run_step(step, &mut |inst| {
            if open && failed.is_none() {
                match inst.serve(rx, tx, Duration::ZERO) {
                    Ok(o) => open = o,
                    Err(e) => failed = Some(e),
                }
            }
        });
        match failed {
            Some(e) => Err(e),
            None => Ok((bytes, open)),
        }
    }

    /// The step itself: the sensors' events up to the step's end, then batches of rows
    /// rendered in parallel across cores and packetized in event order, `between` called after
    /// each batch.
    fn run_step(&mut self, step: SimTime, between: &mut dyn FnMut(&mut Self)) -> Vec<u8> {
        // The host may have changed the packetizer settings (only while not streaming).
        let rows = self.server.stream_config().rows_per_packet;
        self.packetizer.set_rows_per_packet(rows);
        // Register writes from the server have moved the bus clock on; never run behind it.
        let bus_now = self.server.bus().now();
        let t = (self.now + step).max(bus_now);
        let mut events = self.server.bus().run_until(t);
        events.sort_by_key(|(_, e)| e.time());
        // Each row with the frame it belongs to (a camera's next frame may start within the
        // step while rows of its last one are still to be rendered).
        let mut items = Vec::with_capacity(events.len());
        let mut log = self.settings.lock().unwrap_or_else(|p| p.into_inner());
        for (cam, event) in events {
            match event {
                Event::FrameStart(f) => {
                    log.push(
                        cam,
                        f.index,
                        FrameSettings {
                            exposure_s: f.clock.seconds(f.exposure_cycles),
                            analogue_gain: sensor_sim::pixels::analogue_gain(
                                f.timing.analogue_gain,
                            ),
                            rows: Some(RowSpan::of(&f)),
                        },
                    );
                    self.frames[cam] = Some(f.clone());
                    items.push(Item::Start(cam, f));
                }
                Event::Row(r) => {
                    if let Some(f) = self.frames[cam].clone() {
                        items.push(Item::Row(cam, f, r));
                    }
                }
                Event::FrameEnd { frame, at } => {
                    if let Some(f) = self.frames[cam].clone() {
                        items.push(Item::End(cam, f, frame, at));
                    }
                }
                Event::Stopped { .. } => {}
            }
        }
        drop(log);
        // Everything up to `t` is known: commands served between batches take effect at `t`.
        let mut rest = &items[..];
        while !rest.is_empty() {
            let mut pixels = 0usize;
            let mut n = 0;
            while n < rest.len() && pixels < RENDER_BATCH_PIXELS {
                if let Item::Row(_, f, _) = &rest[n] {
                    pixels += usize::from(f.timing.readout.width);
                }
                n += 1;
            }
            let (batch, later) = rest.split_at(n);
            rest = later;
            self.render(batch);
            self.packetize(batch);
            between(self);
        }
        self.packetizer.advance(t.as_ps());
        self.now = t;
        self.server.set_uptime_cycles(fpga_cycles(t));
        let stats = self.packetizer.stats();
        self.server.link.packets_sent = stats.packets;
        self.server.link.bytes_sent = stats.bytes;
        self.server.link.rows_dropped = stats.rows_dropped;
        self.server.link.fifo_overflows = stats.overflows;
        self.packetizer.take_output()
    }

    /// Render the batch's rows into `self.rows` (one buffer per item, in order), in parallel.
    fn render(&mut self, batch: &[Item]) {
        if self.rows.len() < batch.len() {
            self.rows.resize_with(batch.len(), Vec::new);
        }
        let (scene, geometry, pixels, seed) = (&self.scene, &self.geometry, self.pixels, self.seed);
        self.rows[..batch.len()]
            .par_iter_mut()
            .zip(batch.par_iter())
            .for_each_init(Vec::new, |raw: &mut Vec<u16>, (out, item)| {
                let Item::Row(cam, frame, r) = item else {
                    return;
                };
                let (cam, width) = (*cam, usize::from(frame.timing.readout.width));
                out.clear();
                match pixels {
                    Pixels::Pattern => out
                        .extend((0..width).map(|x| (cam * 31 + usize::from(r.row) * 7 + x) as u8)),
                    Pixels::Scene => {
                        raw.clear();
                        raw.resize(width, 0);
                        let renderer = Renderer {
                            scene,
                            camera: &geometry.cameras[cam],
                            model: PixelModel {
                                seed,
                                ..PixelModel::default()
                            },
                            camera_index: cam as u64,
                        };
                        renderer.render_row(frame, r, raw);
                        let shift = if frame.timing.link_bits == 8 { 0 } else { 2 };
                        out.extend(raw.iter().map(|&v| (v >> shift) as u8));
                    }
                }
            });
    }

    /// Hand the batch to the packetizer in event order (rows from `self.rows`).
    fn packetize(&mut self, batch: &[Item]) {
        for (item, pixels) in batch.iter().zip(&self.rows) {
            match item {
                // Every record is stamped with the FPGA's own free-running counter when the
                // FPGA sees it (one clock for all sensors, [`FPGA_CLOCK_HZ`]), not with the
                // sensor's count since its own stream-on: starts that differ between sensors
                // show as they happened.
                Item::Start(cam, f) => {
                    let ro = f.timing.readout;
                    let at = f.start();
                    self.packetizer.frame_start(
                        at.as_ps(),
                        *cam as u8,
                        f.index as u32,
                        ro.height,
                        ro.width,
                        fpga_cycles(at),
                    );
                }
                Item::Row(cam, _, r) => self.packetizer.row(
                    r.readout.as_ps(),
                    *cam as u8,
                    r.frame as u32,
                    r.row,
                    fpga_cycles(r.readout),
                    pixels,
                ),
                Item::End(cam, f, frame, at) => {
                    let ro = f.timing.readout;
                    self.packetizer.frame_end(
                        at.as_ps(),
                        *cam as u8,
                        *frame as u32,
                        ro.height,
                        ro.width,
                        fpga_cycles(*at),
                    );
                }
            }
        }
    }
}

/// The FPGA's clock: it counts at the sensors' pixel rate, 230.4 MHz.
pub const FPGA_CLOCK_HZ: u64 = 230_400_000;

/// The FPGA's free-running counter at simulated time `t` (from power-up).
pub fn fpga_cycles(t: SimTime) -> u64 {
    (u128::from(t.as_ps()) * u128::from(FPGA_CLOCK_HZ) / 1_000_000_000_000) as u64
}

/// Output pixels rendered between two looks at the control link: about 10 ms of rendering
/// on two cores (a few tens of ms unoptimized), far inside the host's 500 ms control timeout.
pub const RENDER_BATCH_PIXELS: usize = 1 << 16;

/// One sensor event of a step, with the frame it belongs to.
#[derive(Debug)]
enum Item {
    /// A frame started on a camera.
    Start(usize, Arc<Frame>),
    /// A row was read out.
    Row(usize, Arc<Frame>, RowTiming),
    /// A frame ended: its index and when.
    End(usize, Arc<Frame>, u64, SimTime),
}
