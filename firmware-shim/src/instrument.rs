//! A whole simulated instrument: the firmware (command server, packetizer) driving a simulated
//! array of sensors that render a scene, stepped in simulated time. The `firmware-shim` binary
//! runs one in its own process; tests can run one in-process.

use std::time::Duration;

use fpga_proto::control_codec::{ControlDecoder, ControlItem};
use fpga_proto::link::{LinkError, LinkRx, LinkTx};
use sensor_sim::optics::{Array, ArrayConfig};
use sensor_sim::pixels::{PixelModel, Renderer};
use sensor_sim::scene::Scene;
use std::sync::Arc;

use sensor_sim::{Event, Frame, SensorConfig, SimTime, modes};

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
        let mut sensors = SimArray::new(
            n,
            SensorConfig {
                emit_rows: true,
                ..SensorConfig::default()
            },
        );
        if let Some(slot) = config.missing.and_then(|m| sensors.slot_mut(m)) {
            slot.sensor = None;
        }
        let mut c =
            ArrayController::new(sensors, first(n), ccs::DEFAULT_I2C_ADDRESS, config.on_fault);
        c.identify()?;
        c.write(ccs::reg::SOFTWARE_RESET, 1)?;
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
        // The host may have changed the packetizer settings (only while not streaming).
        let rows = self.server.stream_config().rows_per_packet;
        self.packetizer.set_rows_per_packet(rows);
        // Register writes from the server have moved the bus clock on; never run behind it.
        let bus_now = self.server.bus().now();
        let t = (self.now + step).max(bus_now);
        let mut events = self.server.bus().run_until(t);
        events.sort_by_key(|(_, e)| e.time());
        // Reused across rows: no allocation per row on the streaming path.
        let mut row_buf = Vec::new();
        let mut raw: Vec<u16> = Vec::new();
        for (cam, event) in events {
            let c = cam as u8;
            match event {
                Event::FrameStart(f) => {
                    let ro = f.timing.readout;
                    self.packetizer.frame_start(
                        f.start().as_ps(),
                        c,
                        f.index as u32,
                        ro.height,
                        ro.width,
                        f.start_cycle,
                    );
                    self.frames[cam] = Some(f);
                }
                Event::Row(r) => {
                    let Some(frame) = self.frames[cam].clone() else {
                        continue;
                    };
                    let width = usize::from(frame.timing.readout.width);
                    row_buf.clear();
                    match self.pixels {
                        Pixels::Pattern => row_buf.extend(
                            (0..width).map(|x| (cam * 31 + usize::from(r.row) * 7 + x) as u8),
                        ),
                        Pixels::Scene => {
                            raw.clear();
                            raw.resize(width, 0);
                            let renderer = Renderer {
                                scene: &self.scene,
                                camera: &self.geometry.cameras[cam],
                                model: PixelModel {
                                    seed: self.seed,
                                    ..PixelModel::default()
                                },
                                camera_index: cam as u64,
                            };
                            renderer.render_row(&frame, &r, &mut raw);
                            let shift = if frame.timing.link_bits == 8 { 0 } else { 2 };
                            row_buf.extend(raw.iter().map(|&v| (v >> shift) as u8));
                        }
                    }
                    self.packetizer.row(
                        r.readout.as_ps(),
                        c,
                        r.frame as u32,
                        r.row,
                        r.readout_cycle,
                        &row_buf,
                    );
                }
                Event::FrameEnd { frame, at } => {
                    let Some(f) = self.frames[cam].clone() else {
                        continue;
                    };
                    let ro = f.timing.readout;
                    self.packetizer.frame_end(
                        at.as_ps(),
                        c,
                        frame as u32,
                        ro.height,
                        ro.width,
                        f.end_cycle(),
                    );
                }
                Event::Stopped { .. } => {}
            }
        }
        self.packetizer.advance(t.as_ps());
        self.now = t;
        let stats = self.packetizer.stats();
        self.server.link.packets_sent = stats.packets;
        self.server.link.bytes_sent = stats.bytes;
        self.server.link.rows_dropped = stats.rows_dropped;
        self.server.link.fifo_overflows = stats.overflows;
        self.packetizer.take_output()
    }
}
