//! Device control: the [`Mcam`] handle, opened from an address ([`Uri`]), with one API for the
//! simulated instrument, a `firmware-shim` process, a serial control line and a USB board:
//! identify the sensors, apply a [`Plan`], set exposure and gain, start, stop, read counters,
//! and hand the stream link to the acquisition pipeline.
//!
//! One file, long: the `Mcam` handle has one method per control request, each with the checks of its answer.

mod sim;
pub mod uri;

use std::sync::Arc;
use std::time::Duration;

use firmware_shim::instrument::FrameSettings;
use fpga_proto::link::control::{ClientError, ControlClient};
use fpga_proto::link::{LinkError, LinkRx, LinkTx, serial, unix, usb};
use fpga_proto::wire::control::{
    DeviceStatus, Request, ResponseBody, ResponseFrame, Status, StreamConfig, Target,
    TriggerConfig, TriggerMode, WriteRegister,
};
use fpga_proto::wire::stream::PixelFormat;

use crate::plan::{self, Exposure, ModeRequest, Plan, PlanError, Sync};
pub use uri::{SimSpec, Uri, UriError};

/// Why a device operation failed.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The address is malformed.
    #[error(transparent)]
    Uri(#[from] UriError),
    /// A link could not be opened or failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The control client got no usable answer.
    #[error(transparent)]
    Control(#[from] ClientError),
    /// The firmware refused a request.
    #[error("the instrument answered {opcode} with {status:?}{}", camera_note(*status, *detail))]
    Refused {
        /// What was asked.
        opcode: &'static str,
        /// The answer.
        status: Status,
        /// Its detail byte (the camera of a NACK).
        detail: u8,
    },
    /// The answer had an unexpected body.
    #[error("unexpected answer to {0}")]
    Unexpected(&'static str),
    /// The simulated instrument could not be built: `context` says which step failed.
    #[error("simulated instrument: {context}")]
    Sim {
        /// The step (its scene, its bring-up, its thread, its link faults).
        context: &'static str,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + std::marker::Sync>,
    },
    /// The grid behind the link is unknown or inconsistent.
    #[error("{0}")]
    Grid(String),
    /// A plan was refused.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// Something needs a plan first.
    #[error("no mode applied yet: apply a plan first")]
    NoPlan,
    /// The stream link is in use by an acquisition.
    #[error("the stream link is in use")]
    StreamBusy,
}

impl DeviceError {
    /// The simulated instrument's step `context` failed because of `source`.
    pub(crate) fn sim(
        context: &'static str,
        source: impl Into<Box<dyn std::error::Error + Send + std::marker::Sync>>,
    ) -> Self {
        Self::Sim {
            context,
            source: source.into(),
        }
    }
}

fn camera_note(status: Status, detail: u8) -> String {
    if status == Status::Nack {
        format!(" (camera {detail})")
    } else {
        String::new()
    }
}

/// What the instrument says about itself (the record an acquisition store keeps of it).
pub use crate::schema::acquisition::IdentityRecord as Identity;

/// The exposure and gain camera `c` actually used for frame `f`, where a backend sees them.
pub type SettingsLookup = Arc<dyn Fn(u8, u32) -> Option<FrameSettings> + Send + std::marker::Sync>;

/// The organisms' ground truth of one snapshot, from each camera's settings for it (their
/// rolling shutters' timing), where a backend knows it.
pub type TruthLookup = Arc<
    dyn Fn(&[Option<FrameSettings>]) -> Vec<crate::store::truth::OrganismTruth>
        + Send
        + std::marker::Sync,
>;

/// What a backend knows of its instrument beyond what the control link reports, for the store
/// to keep. A board knows nothing more; the simulator knows what it is looking at. It is
/// plain data (the store's attributes), so that nothing outside the simulator's backend
/// handles the simulator's types.
#[derive(Clone, Default)]
pub struct Provenance {
    /// The ground truth a store keeps under `ground_truth` (the simulator's scene and seed).
    pub ground_truth: Option<crate::schema::acquisition::GroundTruth>,
    /// The cameras' actual geometry, kept under `geometry.cameras` (the simulator's poses and
    /// distortion, fixed by its seed); `None` where only the nominal geometry is known.
    pub cameras: Option<Vec<crate::schema::acquisition::CameraTruth>>,
    /// The exposure and gain each sensor actually used, frame by frame.
    pub settings: Option<SettingsLookup>,
    /// The organisms' ground truth, snapshot by snapshot.
    pub organisms: Option<TruthLookup>,
}

impl std::fmt::Debug for Provenance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Provenance")
            .field("ground_truth", &self.ground_truth.is_some())
            .field("cameras", &self.cameras.as_ref().map(Vec::len))
            .field("settings", &self.settings.is_some())
            .field("organisms", &self.organisms.is_some())
            .finish()
    }
}

type Client = ControlClient<Box<dyn LinkTx>, Box<dyn LinkRx>>;

/// An open instrument.
pub struct Mcam {
    uri: String,
    client: Client,
    stream: Option<Box<dyn LinkRx>>,
    grid: (usize, usize),
    slots: u8,
    present: u64,
    firmware: [u16; 3],
    plan: Option<Plan>,
    provenance: Provenance,
    /// The FPGA's buffers, as the planner must assume them.
    buffering: firmware_shim::buffering::Buffering,
    // Dropped last: stops the simulator thread after the links are gone.
    _sim: Option<sim::SimInstrument>,
}

impl std::fmt::Debug for Mcam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mcam")
            .field("uri", &self.uri)
            .field("grid", &self.grid)
            .field("present", &format_args!("{:#x}", self.present))
            .finish_non_exhaustive()
    }
}

/// Control timeout per attempt, and attempts.
const CONTROL_TIMEOUT: Duration = Duration::from_millis(500);
const CONTROL_ATTEMPTS: u32 = 4;

impl Mcam {
    /// Open the instrument at `uri` and ask who it is.
    pub fn open(uri: &str) -> Result<Self, DeviceError> {
        let parsed = Uri::parse(uri)?;
        let buffering = match &parsed {
            Uri::Sim(spec) => firmware_shim::buffering::Buffering {
                frame_buffer_bytes: spec.frame_buffer_bytes,
                ..Default::default()
            },
            _ => firmware_shim::buffering::Buffering::default(),
        };
        let Links {
            tx,
            rx,
            stream,
            grid,
            sim,
            provenance,
        } = connect(&parsed)?;
        let mut client = ControlClient::new(tx, rx, CONTROL_TIMEOUT, CONTROL_ATTEMPTS);
        let ping = ask(&mut client, Request::Ping, "Ping")?;
        let ResponseBody::Ping(info) = ping.body else {
            return Err(DeviceError::Unexpected("Ping"));
        };
        let grid = match grid {
            Some(g) => g,
            None if info.camera_slots == 54 => (9, 6),
            None => {
                return Err(DeviceError::Grid(format!(
                    "the instrument drives {} camera slots; say how they are arranged with cameras=RxC in the address",
                    info.camera_slots
                )));
            }
        };
        if grid.0 * grid.1 != usize::from(info.camera_slots) {
            return Err(DeviceError::Grid(format!(
                "a {}x{} grid is {} cameras but the instrument drives {} slots",
                grid.0,
                grid.1,
                grid.0 * grid.1,
                info.camera_slots
            )));
        }
        Ok(Self {
            uri: uri.to_string(),
            client,
            stream: Some(stream),
            grid,
            slots: info.camera_slots,
            present: info.present,
            firmware: info.firmware,
            plan: None,
            provenance,
            buffering,
            _sim: sim,
        })
    }

    /// The address this was opened with.
    pub fn uri(&self) -> &str {
        &self.uri
    }

    /// Camera grid.
    pub fn grid(&self) -> (usize, usize) {
        self.grid
    }

    /// Cameras present (bit per camera).
    pub fn present(&self) -> u64 {
        self.present
    }

    /// The plan applied last.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    /// What the backend knows beyond the control link (the simulator's ground truth; nothing
    /// for a board).
    pub fn provenance(&self) -> &Provenance {
        &self.provenance
    }

    /// Ping and read every present sensor's model id.
    pub fn identify(&mut self) -> Result<Identity, DeviceError> {
        let models = self.read_register(ccs::reg::SENSOR_MODEL_ID)?;
        Ok(Identity {
            uri: self.uri.clone(),
            slots: self.slots,
            present: self.present,
            firmware: self.firmware,
            models,
            grid: self.grid,
        })
    }

    /// The control link's counters: requests made, resends after a timeout, stale and bad
    /// responses.
    pub fn control_stats(&self) -> fpga_proto::link::control::ClientStats {
        self.client.stats()
    }

    /// Read a register from every present sensor: `(camera, value)` for each that answered.
    pub fn read_register(
        &mut self,
        register: ccs::Register,
    ) -> Result<Vec<(u8, u32)>, DeviceError> {
        let r = ask(
            &mut self.client,
            Request::ReadRegister(fpga_proto::wire::control::ReadRegister {
                target: Target::All,
                addr: register.addr,
                width: register.width,
            }),
            "ReadRegister",
        )?;
        let ResponseBody::Cameras(c) = r.body else {
            return Err(DeviceError::Unexpected("ReadRegister"));
        };
        Ok(c.results
            .iter()
            .filter(|r| r.status == Status::Ok as u8)
            .map(|r| (r.camera, r.value))
            .collect())
    }

    /// Plan `request` for this instrument's grid and buffers (the request's grid, FIFO depth
    /// and frame buffer are replaced).
    pub fn plan_for(&self, request: &ModeRequest) -> Result<Plan, DeviceError> {
        let mut r = request.clone();
        r.grid = self.grid;
        r.fifo_rows = self.buffering.fifo_rows;
        r.frame_buffer_bytes = self.buffering.frame_buffer_bytes;
        Ok(plan::plan(&r)?)
    }

    /// Apply a plan: stop streaming, configure the packetizer, write every register to every
    /// present sensor (lockstep). The plan must be for this grid.
    pub fn apply(&mut self, plan: &Plan) -> Result<(), DeviceError> {
        if plan.grid != self.grid {
            return Err(DeviceError::Grid(format!(
                "the plan is for a {}x{} grid, the instrument is {}x{}",
                plan.grid.0, plan.grid.1, self.grid.0, self.grid.1
            )));
        }
        self.stop()?;
        ask(
            &mut self.client,
            Request::ConfigureStream(StreamConfig {
                rows_per_packet: plan.rows_per_packet,
                pixel_format: PixelFormat::Raw8 as u8,
                enabled: self.present,
            }),
            "ConfigureStream",
        )?;
        for w in &plan.registers {
            self.write(w.addr, w.width, w.value)?;
        }
        self.plan = Some(plan.clone());
        Ok(())
    }

    fn write(&mut self, addr: u16, width: u8, value: u32) -> Result<(), DeviceError> {
        let bytes = value.to_be_bytes();
        let data = bytes[4 - usize::from(width.clamp(1, 4))..].to_vec();
        ask(
            &mut self.client,
            Request::WriteRegister(WriteRegister {
                target: Target::All,
                addr,
                data,
            }),
            "WriteRegister",
        )?;
        Ok(())
    }

    /// Change the exposure of the applied mode (checked by re-planning: it must fit the frame
    /// and meet the overlap). Returns the new plan.
    pub fn set_exposure(&mut self, seconds: f64) -> Result<Plan, DeviceError> {
        self.replan(|r| r.exposure = Exposure::Seconds(seconds))
    }

    /// Change the analogue gain of the applied mode. Returns the new plan.
    pub fn set_gain(&mut self, gain: f64) -> Result<Plan, DeviceError> {
        self.replan(|r| r.gain = gain)
    }

    fn replan(&mut self, change: impl FnOnce(&mut ModeRequest)) -> Result<Plan, DeviceError> {
        let old = self.plan.clone().ok_or(DeviceError::NoPlan)?;
        let mut r = request_of(&old);
        change(&mut r);
        let new = plan::plan(&r)?;
        // Only what changed goes over the bus, under grouped parameter hold: the sensors
        // latch the whole change at one frame start, and apply integration time and gain to
        // the same frame (safe while streaming). A failed write still releases the hold.
        let changed: Vec<_> = new
            .registers
            .iter()
            .zip(&old.registers)
            .filter(|(a, b)| a.value != b.value || a.addr != b.addr)
            .map(|(a, _)| *a)
            .collect();
        if !changed.is_empty() {
            let hold = ccs::reg::GROUPED_PARAMETER_HOLD;
            self.write(hold.addr, hold.width, 1)?;
            let written = changed
                .iter()
                .try_for_each(|w| self.write(w.addr, w.width, w.value));
            let released = self.write(hold.addr, hold.width, 0);
            written?;
            released?;
        }
        self.plan = Some(new.clone());
        Ok(new)
    }

    /// Change exposure and analogue gain of the applied mode together (checked by re-planning).
    /// They are written under grouped parameter hold, so every sensor applies both from the
    /// same frame. Returns the new plan.
    pub fn set_exposure_and_gain(&mut self, seconds: f64, gain: f64) -> Result<Plan, DeviceError> {
        self.replan(|r| {
            r.exposure = Exposure::Seconds(seconds);
            r.gain = gain;
        })
    }

    /// Start streaming on every present camera, the way the applied plan says: free-running
    /// from the stream-on write, or armed and started by the FPGA's trigger edge.
    pub fn start(&mut self) -> Result<(), DeviceError> {
        let sync = self.plan.as_ref().map_or(Sync::FreeRun, |p| p.sync);
        let mode = match sync {
            Sync::FreeRun => TriggerMode::FreeRun,
            Sync::Trigger => TriggerMode::External,
        };
        ask(
            &mut self.client,
            Request::SetTrigger(TriggerConfig { mode, delay_ns: 0 }),
            "SetTrigger",
        )?;
        ask(
            &mut self.client,
            Request::StreamStart(Target::All),
            "StreamStart",
        )?;
        Ok(())
    }

    /// Stop streaming, and discard whatever the stream link still holds (the frame in flight
    /// finishes on the sensors), so the next acquisition starts clean.
    pub fn stop(&mut self) -> Result<(), DeviceError> {
        ask(
            &mut self.client,
            Request::StreamStop(Target::All),
            "StreamStop",
        )?;
        if let Some(s) = self.stream.as_mut() {
            drain(s.as_mut());
        }
        Ok(())
    }

    /// The firmware's counters.
    pub fn status(&mut self) -> Result<DeviceStatus, DeviceError> {
        let r = ask(&mut self.client, Request::GetStatus, "GetStatus")?;
        match r.body {
            ResponseBody::Status(s) => Ok(s),
            _ => Err(DeviceError::Unexpected("GetStatus")),
        }
    }

    /// Zero the firmware's counters.
    pub fn reset_counters(&mut self) -> Result<(), DeviceError> {
        ask(&mut self.client, Request::ResetCounters, "ResetCounters")?;
        Ok(())
    }

    /// Take the stream link (for the acquisition pipeline); give it back with
    /// [`Mcam::return_stream`].
    pub fn take_stream(&mut self) -> Result<Box<dyn LinkRx>, DeviceError> {
        self.stream.take().ok_or(DeviceError::StreamBusy)
    }

    /// Give the stream link back.
    pub fn return_stream(&mut self, stream: Box<dyn LinkRx>) {
        self.stream = Some(stream);
    }
}

/// The links of an opened instrument, before it has been asked who it is.
struct Links {
    tx: Box<dyn LinkTx>,
    rx: Box<dyn LinkRx>,
    stream: Box<dyn LinkRx>,
    grid: Option<(usize, usize)>,
    sim: Option<sim::SimInstrument>,
    provenance: Provenance,
}

impl Links {
    /// A board (or `firmware-shim` process): no simulator thread, no ground truth.
    fn board(
        tx: Box<dyn LinkTx>,
        rx: Box<dyn LinkRx>,
        stream: Box<dyn LinkRx>,
        grid: Option<(usize, usize)>,
    ) -> Self {
        Self {
            tx,
            rx,
            stream,
            grid,
            sim: None,
            provenance: Provenance::default(),
        }
    }
}

/// The receiving half of a stream socket.
fn stream_socket(path: &std::path::Path) -> Result<Box<dyn LinkRx>, DeviceError> {
    let (_tx, rx) = unix::connect(path)?;
    Ok(Box::new(rx))
}

fn connect(parsed: &Uri) -> Result<Links, DeviceError> {
    Ok(match parsed {
        Uri::Sim(spec) => {
            let (instrument, links) = sim::SimInstrument::start(spec)?;
            let provenance = instrument.provenance();
            Links {
                tx: Box::new(links.control_tx),
                rx: Box::new(links.control_rx),
                stream: match spec.link_faults {
                    None => Box::new(links.stream_rx),
                    Some(f) => Box::new(
                        fpga_proto::link::fault::FaultyRx::new(
                            links.stream_rx,
                            f,
                            Arc::new(fpga_proto::link::clock::SystemClock::new(
                                std::time::Instant::now(),
                            )),
                        )
                        .map_err(|e| DeviceError::sim("link faults", e))?,
                    ),
                },
                grid: Some(spec.grid),
                sim: Some(instrument),
                provenance,
            }
        }
        Uri::Unix {
            control,
            stream,
            grid,
        } => {
            let (tx, rx) = unix::connect(control)?;
            Links::board(Box::new(tx), Box::new(rx), stream_socket(stream)?, *grid)
        }
        Uri::Serial {
            device,
            baud,
            stream,
            grid,
        } => {
            let (tx, rx) = serial::open(device, *baud)?;
            Links::board(Box::new(tx), Box::new(rx), stream_socket(stream)?, *grid)
        }
        Uri::Usb { vid, pid, grid } => {
            let ctx = usb::context()?;
            let (tx, rx) = usb::open(&ctx, usb::UsbConfig::new(*vid, *pid))?;
            // The stream is its own interface (1), so the two handles claim different ones.
            let (_stx, srx) = usb::open(
                &ctx,
                usb::UsbConfig {
                    interface: 1,
                    endpoint_in: 0x82,
                    endpoint_out: 0x02,
                    ..usb::UsbConfig::new(*vid, *pid)
                },
            )?;
            Links::board(Box::new(tx), Box::new(rx), Box::new(srx), *grid)
        }
    })
}

/// Read and drop stream bytes until the link has been quiet for 100 ms (at most 5 s).
fn drain(s: &mut dyn LinkRx) {
    let started = std::time::Instant::now();
    while started.elapsed() < Duration::from_secs(5) {
        match s.recv(Duration::from_millis(100)) {
            Ok(_) => {}
            Err(_) => return,
        }
    }
}

/// The request a plan came from (enough to re-plan it with one thing changed).
pub fn request_of(p: &Plan) -> ModeRequest {
    ModeRequest {
        name: p.name.clone(),
        crop: p.crop,
        downsample: p.downsample,
        rate: plan::Rate::Fps(p.fps),
        exposure: Exposure::Seconds(p.exposure_s),
        overlap: p.required_overlap,
        misalignment_rows: Some(p.misalignment_rows),
        start_skew_s: p.start_skew_s,
        grid: p.grid,
        link_bytes_per_s: p.link_bytes_per_s,
        fifo_rows: p.fifo_rows,
        frame_buffer_bytes: p.frame_buffer_bytes,
        line_length_pck: Some(p.line_length_pck),
        gain: p.gain,
        rows_per_packet: p.rows_per_packet,
        sync: p.sync,
    }
}

fn ask(
    client: &mut Client,
    request: Request,
    opcode: &'static str,
) -> Result<ResponseFrame, DeviceError> {
    let r = client.request(request)?;
    if r.status != Status::Ok {
        return Err(DeviceError::Refused {
            opcode,
            status: r.status,
            detail: r.detail,
        });
    }
    Ok(r)
}
