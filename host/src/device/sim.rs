//! The in-process simulated instrument behind the same links a real one has: a thread runs
//! the firmware ([`Instrument`]) in simulated time, answers control frames from one ring and
//! writes the packet stream into another. The host cannot tell it from a board except by the
//! address it opened.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use firmware_shim::bringup::FaultPolicy;
use firmware_shim::instrument::{
    FrameSettings, Instrument, InstrumentConfig, Pixels, RowSpan, SettingsLog,
};
use fpga_proto::link::ring::{self, Overflow, RingConfig, RingRx, RingTx};
use fpga_proto::link::{LinkError, LinkTx};
use sensor_sim::SimTime;
use sensor_sim::optics::{Array, ArrayConfig};
use sensor_sim::scene::Scene;
use serde_json::Value;

use super::uri::SimSpec;
use super::{DeviceError, Provenance};
use crate::schema::acquisition::{CameraTruth, GroundTruth, PoseRecord};
use crate::store::truth::{OrganismTruth, Visibility};

/// Simulated time run per loop turn.
const STEP: SimTime = SimTime::from_us(500);

/// The running simulated instrument: its thread and the host's ends of its links.
#[derive(Debug)]
pub struct SimInstrument {
    settings: Arc<Mutex<SettingsLog>>,
    scene: Scene,
    geometry: Array,
    seed: u64,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// The host's ends of the simulated instrument's links.
pub struct SimLinks {
    /// Control requests out.
    pub control_tx: RingTx,
    /// Control responses in.
    pub control_rx: RingRx,
    /// Packet stream in.
    pub stream_rx: RingRx,
}

fn small_ring() -> RingConfig {
    RingConfig {
        buffers: 64,
        buffer_size: 64 << 10,
        overflow: Overflow::Backpressure,
    }
}

impl SimInstrument {
    /// Build the instrument `spec` describes (bring-up included) and start its thread.
    pub fn start(spec: &SimSpec) -> Result<(Self, SimLinks), DeviceError> {
        let scene = Scene::load(&spec.scene).map_err(|e| DeviceError::sim("its scene", e))?;
        let inst = Instrument::new(InstrumentConfig {
            rows: spec.grid.0,
            cols: spec.grid.1,
            scene: scene.clone(),
            mode: "230fps".into(),
            pixels: if spec.render {
                Pixels::Scene
            } else {
                Pixels::Pattern
            },
            seed: spec.seed,
            buffering: firmware_shim::buffering::Buffering {
                frame_buffer_bytes: spec.frame_buffer_bytes,
                ..Default::default()
            },
            on_fault: FaultPolicy::MaskOut,
            missing: spec.missing,
            buses: spec.buses.clone(),
        })
        .map_err(|e| DeviceError::sim("its firmware", e))?;
        let settings = inst.settings_log();
        let (control_tx, fw_rx) = ring::channel(small_ring())?;
        let (fw_tx, control_rx) = ring::channel(small_ring())?;
        // The stream ring holds what the DMA engine would: backpressure, so a slow host
        // slows the simulation instead of losing data it did not choose to lose.
        let (stream_tx, stream_rx) = ring::channel(RingConfig {
            buffers: 32,
            buffer_size: 4 << 20,
            overflow: Overflow::Backpressure,
        })?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("mcam-sim".into())
            .spawn(move || run(inst, fw_rx, fw_tx, stream_tx, &flag))
            .map_err(|e| DeviceError::sim("cannot start its thread", e))?;
        let geometry = Array::new(ArrayConfig {
            rows: spec.grid.0,
            cols: spec.grid.1,
            seed: spec.seed,
            ..ArrayConfig::default()
        });
        Ok((
            Self {
                settings,
                scene,
                geometry,
                seed: spec.seed,
                stop,
                thread: Some(thread),
            },
            SimLinks {
                control_tx,
                control_rx,
                stream_rx,
            },
        ))
    }
}

impl SimInstrument {
    /// What the simulator knows and a board could not report: the scene, the seed, the
    /// cameras' true geometry, and the exposure and gain each sensor used for its recent
    /// frames. The store keeps it as the run's ground truth.
    pub fn provenance(&self) -> Provenance {
        let cameras = self
            .geometry
            .cameras
            .iter()
            .map(|c| CameraTruth {
                row: c.row,
                col: c.col,
                center_mm: c.center,
                pose: PoseRecord {
                    dx: c.pose.dx,
                    dy: c.pose.dy,
                    dz: c.pose.dz,
                    roll: c.pose.roll,
                    pitch: c.pose.pitch,
                    yaw: c.pose.yaw,
                },
                k1: c.k1,
                k2: c.k2,
                gain: c.gain,
            })
            .collect();
        let log = self.settings.clone();
        let (scene, geometry) = (self.scene.clone(), self.geometry.clone());
        Provenance {
            ground_truth: Some(GroundTruth {
                simulated: true,
                seed: self.seed,
                scene: serde_json::to_value(&self.scene).unwrap_or(Value::Null),
            }),
            cameras: Some(cameras),
            settings: Some(Arc::new(move |camera, frame| {
                log.lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .get(usize::from(camera), frame)
            })),
            organisms: Some(Arc::new(move |settings| {
                organism_truth(&scene, &geometry, settings)
            })),
        }
    }
}

/// Every organism of `scene` in one snapshot whose cameras (`geometry`) ran with `settings`:
/// as the camera that saw its centre nearest its own centre saw it, at the instant that
/// camera's rolling shutter exposed it; whole when both ends of the body are in some camera's
/// view, partly when its centre or an end is.
fn organism_truth(
    scene: &Scene,
    geometry: &Array,
    settings: &[Option<FrameSettings>],
) -> Vec<OrganismTruth> {
    let spans: Vec<(usize, RowSpan)> = settings
        .iter()
        .enumerate()
        .filter_map(|(c, s)| Some((c, (*s)?.rows?)))
        .collect();
    let Some(middle) = spans.first().map(|(_, s)| s.middle_s()) else {
        return Vec::new();
    };
    // The instant camera `c` exposed the point `p`, where it saw it.
    let exposed = |c: usize, span: &RowSpan, p: [f64; 3]| -> Option<f64> {
        let px = geometry.cameras.get(c)?.object_to_pixel(p);
        if span.has_col(px[0]) {
            span.time_of_row(px[1])
        } else {
            None
        }
    };
    // How far from the centre of camera `c`'s frame the point `p` is imaged (0 at the
    // centre, 1 at an edge).
    let off_centre = |c: usize, span: &RowSpan, p: [f64; 3]| -> f64 {
        let Some(cam) = geometry.cameras.get(c) else {
            return f64::INFINITY;
        };
        let px = cam.object_to_pixel(p);
        let half =
            |[a, b]: [f64; 2], v: f64| (v - (a + b) / 2.0).abs() / ((b - a).abs() / 2.0).max(1.0);
        half(span.array_cols, px[0]).max(half(span.array_rows, px[1]))
    };
    (0..scene.organisms.len())
        .filter_map(|i| {
            let o = &scene.organisms[i];
            let best = spans
                .iter()
                .filter_map(|(c, span)| {
                    let (t, st) =
                        scene.organism_seen(i, span.middle_s(), |p| exposed(*c, span, p))?;
                    let mid = [st.position_mm[0], st.position_mm[1], st.height_mm];
                    Some((off_centre(*c, span, mid), *c, t, st))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let (camera, t, st) = match best {
                Some((_, c, t, st)) => (Some(c as u16), t, st),
                None => (None, middle, scene.organism_at(i, middle)?),
            };
            // The body's ends on the focal plane.
            let reach = o.length_mm / 2.0 * st.elevation_rad.cos();
            let (s, c) = st.heading_rad.sin_cos();
            let end = |k: f64| {
                [
                    st.position_mm[0] + k * reach * c,
                    st.position_mm[1] + k * reach * s,
                    st.height_mm,
                ]
            };
            // Cameras seeing a point (two or more give it a height as well as a colour).
            let seen = |p: [f64; 3]| {
                spans
                    .iter()
                    .filter(|(c, span)| exposed(*c, span, p).is_some())
                    .count()
            };
            let (head, tail) = (seen(end(1.0)), seen(end(-1.0)));
            let visible = if head >= 1 && tail >= 1 {
                Visibility::Whole
            } else if head > 0 || tail > 0 || camera.is_some() {
                Visibility::Partly
            } else {
                Visibility::Out
            };
            Some(OrganismTruth {
                time_s: t,
                visible,
                camera,
                position_mm: st.position_mm,
                heading_rad: st.heading_rad,
                elevation_rad: st.elevation_rad,
                height_mm: st.height_mm,
                head_mm: [st.head_mm[0], st.head_mm[1]],
                head_height_mm: st.head_mm[2],
                eyes_rad: st.eyes_rad,
                vergence_rad: st.vergence_rad,
                // Covered where the scene's top surface at the head, at that instant, is
                // another body's (1 um above this one's top).
                head_covered: scene.height(st.head_mm[0], st.head_mm[1], t) > st.head_mm[2] + 1e-3,
            })
        })
        .collect()
}

impl Drop for SimInstrument {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Answer the control frames that have arrived (waiting up to `wait` for the first).
/// Returns `false` when the host is gone.
fn serve_control(inst: &mut Instrument, rx: &mut RingRx, tx: &mut RingTx, wait: Duration) -> bool {
    inst.serve(rx, tx, wait).unwrap_or(false)
}

fn run(
    mut inst: Instrument,
    mut rx: RingRx,
    mut tx: RingTx,
    mut stream: RingTx,
    stop: &AtomicBool,
) {
    while !stop.load(Ordering::Relaxed) {
        // Idle: wait for the host; streaming: only look.
        let wait = if inst.server().streaming() == 0 {
            Duration::from_millis(1)
        } else {
            Duration::ZERO
        };
        if !serve_control(&mut inst, &mut rx, &mut tx, wait) {
            return;
        }
        // Control is answered between batches of rendered rows too: a stop or a status
        // request never waits for a whole step of pixels.
        let bytes = match inst.step_serving(STEP, &mut rx, &mut tx) {
            Ok((bytes, true)) => bytes,
            Ok((_, false)) | Err(_) => return,
        };
        // Backpressure from the host: keep answering control meanwhile (a stop must get
        // through while the stream waits), give up only when the host is gone or we are told
        // to stop. A timed-out send reports how many bytes the ring took; send the rest.
        let mut rest = &bytes[..];
        while !rest.is_empty() {
            match stream.send(rest, Duration::from_millis(20)) {
                Ok(()) => break,
                Err(LinkError::Timeout { done, .. }) if !stop.load(Ordering::Relaxed) => {
                    rest = rest.get(done..).unwrap_or_default();
                    if !serve_control(&mut inst, &mut rx, &mut tx, Duration::ZERO) {
                        return;
                    }
                }
                Err(_) => return,
            }
        }
    }
}
