//! The command server: `fpga-proto` control requests in, responses out, over the parallel
//! master. Each request is answered under its own id with a status code and, for register and
//! streaming requests, one result per targeted camera.
//!
//! Repeats are safe: every request is idempotent by design (absolute writes, masked
//! read-modify-write, start/stop that do nothing when already in that state), and a repeated
//! request (same id, same bytes) is answered from a cache of recent responses without touching
//! the buses again. A frame whose header is intact but whose body fails its CRC is answered with
//! [`Status::CrcError`] under the header's id; one whose header is not intact cannot be answered.
//!
//! One file, long: the command server answers every control opcode, and each answer's checks sit beside it.

use alloc::collections::VecDeque;
use alloc::vec::Vec;
use core::num::NonZeroU32;

use fpga_proto::wire::control::{
    CameraResult, CameraResults, DeviceStatus, Frame, ModifyRegister, Opcode, PingInfo,
    ReadRegister, Request, RequestFrame, ResponseBody, ResponseFrame, Status, StreamConfig, Target,
    TriggerConfig, TriggerMode, WriteRegister, WriteRegisterEach,
};
use fpga_proto::wire::stream::PixelFormat;

use crate::driver::CciWrite;
use crate::parallel::{Lockstep, ParallelI2c, bits};

/// Responses kept for repeated requests.
pub const CACHE: usize = 32;

/// Counters the server reports in `GetStatus`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServerStats {
    /// Requests executed.
    pub requests: u64,
    /// Requests answered from the cache.
    pub repeats: u64,
    /// Requests rejected for a bad CRC.
    pub crc_errors: u64,
    /// Camera transactions that failed.
    pub i2c_errors: u64,
}

/// The firmware's command server.
#[derive(Debug)]
pub struct CommandServer<P> {
    bus: P,
    address: u8,
    present: u64,
    failed: u64,
    streaming: u64,
    stream: StreamConfig,
    trigger: TriggerConfig,
    /// Cameras whose `external_trigger` bit is set.
    trigger_bit: u64,
    cache: VecDeque<(u32, Vec<u8>, Vec<u8>)>,
    stats: ServerStats,
    /// Link counters from the packetizer, reported as they are.
    pub link: DeviceStatus,
    uptime_cycles: u64,
}

impl<P: ParallelI2c> CommandServer<P> {
    /// A server over `bus`, where the cameras in `present` came up (and `failed` did not).
    pub fn new(bus: P, address: u8, present: u64, failed: u64) -> Self {
        Self {
            bus,
            address,
            present,
            failed,
            streaming: 0,
            stream: StreamConfig {
                rows_per_packet: fpga_proto::wire::stream::DEFAULT_ROWS_PER_PACKET,
                pixel_format: PixelFormat::Raw8 as u8,
                enabled: present,
            },
            trigger: TriggerConfig {
                mode: TriggerMode::FreeRun,
                delay_ns: 0,
            },
            trigger_bit: 0,
            cache: VecDeque::new(),
            stats: ServerStats::default(),
            link: DeviceStatus::default(),
            uptime_cycles: 0,
        }
    }

    /// The master (simulation controls, tests).
    pub fn bus(&mut self) -> &mut P {
        &mut self.bus
    }

    /// Give the master back.
    pub fn destroy(self) -> P {
        self.bus
    }

    /// Cameras streaming now.
    pub fn streaming(&self) -> u64 {
        self.streaming
    }

    /// The packetizer settings the host asked for.
    pub fn stream_config(&self) -> StreamConfig {
        self.stream
    }

    /// Counters.
    pub fn stats(&self) -> ServerStats {
        self.stats
    }

    /// Tell the server the FPGA's time (for `GetStatus`).
    pub fn set_uptime_cycles(&mut self, cycles: u64) {
        self.uptime_cycles = cycles;
    }

    /// Answer one verified frame from the control decoder; `None` if it cannot be answered (no
    /// trustworthy request id).
    pub fn handle(&mut self, frame: &[u8]) -> Option<Vec<u8>> {
        let view = Frame::new_unchecked(frame);
        if view.check_header().is_err() {
            return None;
        }
        let id = NonZeroU32::new(view.request_id())?;
        let opcode_raw = view.opcode();
        let reply = |status: Status, opcode: Opcode| ResponseFrame {
            id,
            opcode,
            status,
            detail: 0,
            body: ResponseBody::Empty,
        };
        if view.check().is_err() {
            self.stats.crc_errors += 1;
            let opcode = Opcode::from_u16(opcode_raw).unwrap_or(Opcode::Ping);
            return encode(&reply(Status::CrcError, opcode));
        }
        if let Some((_, _, cached)) = self
            .cache
            .iter()
            .find(|(cid, req, _)| *cid == id.get() && req == frame)
        {
            self.stats.repeats += 1;
            return Some(cached.clone());
        }
        let response = match RequestFrame::parse(frame) {
            Ok(req) => self.execute(req),
            Err(fpga_proto::ControlError::UnknownOpcode(_)) => {
                reply(Status::NotImplemented, Opcode::Ping)
            }
            Err(_) => reply(
                Status::Malformed,
                Opcode::from_u16(opcode_raw).unwrap_or(Opcode::Ping),
            ),
        };
        let bytes = encode(&response)?;
        if self.cache.len() == CACHE {
            self.cache.pop_front();
        }
        self.cache
            .push_back((id.get(), frame.to_vec(), bytes.clone()));
        Some(bytes)
    }

    /// Answer a frame whose header was intact but whose body failed its CRC (the control
    /// decoder's `BadBody`): `CrcError` under its id, so the host resends at once.
    pub fn crc_error(&mut self, header: &[u8]) -> Option<Vec<u8>> {
        let view = Frame::new_unchecked(header);
        view.check_header().ok()?;
        let id = NonZeroU32::new(view.request_id())?;
        self.stats.crc_errors += 1;
        let opcode = Opcode::from_u16(view.opcode()).unwrap_or(Opcode::Ping);
        encode(&ResponseFrame {
            id,
            opcode,
            status: Status::CrcError,
            detail: 0,
            body: ResponseBody::Empty,
        })
    }

    fn mask(&self, target: Target) -> u64 {
        match target {
            Target::One(c) => 1u64 << (c & 63),
            Target::Set(m) => m,
            Target::All => self.present,
        }
    }

    fn execute(&mut self, req: RequestFrame) -> ResponseFrame {
        self.stats.requests += 1;
        let id = req.id;
        let opcode = req.request.opcode();
        let done = |status: Status, detail: u8, body: ResponseBody| ResponseFrame {
            id,
            opcode,
            status,
            detail,
            body,
        };
        match req.request {
            Request::Ping => done(
                Status::Ok,
                0,
                ResponseBody::Ping(PingInfo {
                    stream_version: fpga_proto::wire::stream::VERSION,
                    camera_slots: self.bus.buses() as u8,
                    present: self.present,
                    firmware: firmware_version(),
                    capabilities: 0,
                }),
            ),
            Request::ReadRegister(ReadRegister {
                target,
                addr,
                width,
            }) => {
                let mask = self.mask(target);
                let (r, values) = self.read_values(mask, addr, width);
                self.results(mask, self.present, r, |cam| values[cam])
                    .map_or_else(|(s, d, b)| done(s, d, b), |b| done(Status::Ok, 0, b))
            }
            Request::WriteRegister(WriteRegister { target, addr, data }) => {
                let mask = self.mask(target);
                let mut bytes = Vec::with_capacity(2 + data.len());
                bytes.extend_from_slice(&addr.to_be_bytes());
                bytes.extend_from_slice(&data);
                let r = self
                    .bus
                    .write_all(mask & self.present, self.address, &bytes);
                self.note_state_writes(addr, &data, r.acked);
                self.results(mask, self.present, r, |_| 0)
                    .map_or_else(|(s, d, b)| done(s, d, b), |b| done(Status::Ok, 0, b))
            }
            Request::WriteRegisterEach(WriteRegisterEach {
                addr,
                width,
                values,
            }) => {
                let mask = values.iter().fold(0u64, |m, v| m | 1 << (v.camera & 63));
                if mask.count_ones() as usize != values.len() {
                    // Two values for one camera: which one was meant is unknowable.
                    return done(Status::InvalidValue, 0, ResponseBody::Empty);
                }
                let r = self.write_values(addr, width, values.iter().map(|v| (v.camera, v.value)));
                self.results(mask, self.present, r, |_| 0)
                    .map_or_else(|(s, d, b)| done(s, d, b), |b| done(Status::Ok, 0, b))
            }
            Request::ModifyRegister(ModifyRegister {
                target,
                addr,
                width,
                mask: bits_mask,
                value,
            }) => {
                let mask = self.mask(target);
                let (r, values) = self.read_values(mask, addr, width);
                let new: Vec<(u8, u32)> = bits(r.acked)
                    .map(|cam| {
                        let old = values[cam];
                        let full = if width >= 4 {
                            u32::MAX
                        } else {
                            (1u32 << (8 * u32::from(width))) - 1
                        };
                        (cam as u8, ((old & !bits_mask) | (value & bits_mask)) & full)
                    })
                    .collect();
                let w = self.write_values(addr, width, new.iter().copied());
                let merged = Lockstep {
                    acked: w.acked,
                    nacked: r.nacked | w.nacked,
                    faulted: r.faulted | w.faulted,
                };
                self.results(mask, self.present, merged, |cam| {
                    new.iter()
                        .find(|(c, _)| usize::from(*c) == cam)
                        .map_or(0, |v| v.1)
                })
                .map_or_else(|(s, d, b)| done(s, d, b), |b| done(Status::Ok, 0, b))
            }
            Request::StreamStart(target) | Request::StreamStop(target) => {
                let on = opcode == Opcode::StreamStart;
                // Cameras that `ConfigureStream` disabled are left alone by a start and answered,
                // like missing ones, as NoSuchCamera; the rest camera by camera.
                let disabled = if on {
                    self.present & !self.stream.enabled
                } else {
                    0
                };
                let mask = self.mask(target);
                let wanted = mask & self.present & !disabled;
                let byte = if on {
                    ccs::mode::STREAMING
                } else {
                    ccs::mode::STANDBY
                };
                let mut bytes = [0u8; 3];
                bytes[..2].copy_from_slice(&ccs::reg::MODE_SELECT.addr.to_be_bytes());
                bytes[2] = byte;
                // Already in the asked state: nothing to send (idempotent).
                let todo = if on {
                    wanted & !self.streaming
                } else {
                    wanted & self.streaming
                };
                let r = if todo == 0 {
                    Lockstep::default()
                } else if on {
                    self.start(todo, &bytes)
                } else {
                    self.bus.write_all(todo, self.address, &bytes)
                };
                if on {
                    self.streaming |= r.acked;
                } else {
                    self.streaming &= !r.acked;
                }
                let all = Lockstep {
                    acked: r.acked | (wanted & !todo),
                    ..r
                };
                self.results(mask, self.present & !disabled, all, |_| 0)
                    .map_or_else(|(s, d, b)| done(s, d, b), |b| done(Status::Ok, 0, b))
            }
            Request::ConfigureStream(cfg) => {
                match PixelFormat::from_u8(cfg.pixel_format) {
                    Err(_) => return done(Status::InvalidValue, 0, ResponseBody::Empty),
                    // The link carries 8-bit pixels (the sensors' csi_data_format 0x0A08).
                    Ok(PixelFormat::Raw10) => {
                        return done(Status::NotImplemented, 0, ResponseBody::Empty);
                    }
                    Ok(PixelFormat::Raw8) => {}
                }
                if self.streaming != 0 {
                    return done(Status::Busy, 0, ResponseBody::Empty);
                }
                self.stream = StreamConfig {
                    enabled: cfg.enabled & self.present,
                    ..cfg
                };
                done(Status::Ok, 0, ResponseBody::Empty)
            }
            Request::SetTrigger(t) => {
                // Free-run: started by the lockstep stream-on write. External: armed, then
                // started by one edge of the FPGA's trigger line, if this master drives one.
                // One frame per software trigger is not implemented.
                let supported = match t.mode {
                    TriggerMode::FreeRun => true,
                    TriggerMode::External => self.bus.has_trigger(),
                    TriggerMode::Software => false,
                };
                if !supported {
                    return done(Status::NotImplemented, 0, ResponseBody::Empty);
                }
                self.trigger = t;
                done(Status::Ok, 0, ResponseBody::Empty)
            }
            Request::SoftwareTrigger(_) => done(Status::NotImplemented, 0, ResponseBody::Empty),
            Request::GetStatus => done(
                Status::Ok,
                0,
                ResponseBody::Status(DeviceStatus {
                    streaming: self.streaming,
                    present: self.present,
                    failed: self.failed,
                    i2c_errors: self.stats.i2c_errors,
                    crc_errors: self.stats.crc_errors,
                    uptime_cycles: self.uptime_cycles,
                    ..self.link
                }),
            ),
            Request::ResetCounters => {
                self.stats = ServerStats::default();
                self.link = DeviceStatus::default();
                done(Status::Ok, 0, ResponseBody::Empty)
            }
        }
    }

    /// Read a `width`-byte register from the present cameras in `mask`, values by camera.
    fn read_values(&mut self, mask: u64, addr: u16, width: u8) -> (Lockstep, [u32; 64]) {
        let w = usize::from(width.clamp(1, 4));
        let mut out = [[0u8; 4]; 64];
        let r = self
            .bus
            .read_all(mask & self.present, self.address, addr, w, &mut out);
        (r, out.map(|b| big_endian(&b[..w])))
    }

    /// Start the cameras in `todo`: in free-run by the stream-on write itself; with the
    /// external trigger by arming them (the trigger bit, then stream-on) and firing one edge.
    fn start(&mut self, todo: u64, stream_on: &[u8]) -> Lockstep {
        let external = self.trigger.mode == TriggerMode::External;
        let flip = if external {
            todo & !self.trigger_bit
        } else {
            todo & self.trigger_bit
        };
        let mut failed = Lockstep::default();
        let mut ready = todo;
        if flip != 0 {
            let bit = CciWrite::new(ccs::vendor::EXTERNAL_TRIGGER, u32::from(external));
            let r = self.bus.write_all(flip, self.address, bit.as_bytes());
            if external {
                self.trigger_bit |= r.acked;
            } else {
                self.trigger_bit &= !r.acked;
            }
            ready &= !r.failed();
            failed.nacked |= r.nacked;
            failed.faulted |= r.faulted;
        }
        let r = self.bus.write_all(ready, self.address, stream_on);
        if external && r.acked != 0 {
            self.bus.fire_trigger(r.acked, self.trigger.delay_ns);
        }
        Lockstep {
            acked: r.acked,
            nacked: r.nacked | failed.nacked,
            faulted: r.faulted | failed.faulted,
        }
    }

    /// The trigger mode the next stream start uses.
    pub fn trigger(&self) -> TriggerConfig {
        self.trigger
    }

    /// A plain register write that covers `mode_select` or `software_reset` changes what is
    /// streaming; keep track so later stream requests stay truthful.
    fn note_state_writes(&mut self, addr: u16, data: &[u8], acked: u64) {
        let byte_at = |reg: u16| {
            reg.checked_sub(addr)
                .and_then(|i| data.get(usize::from(i)))
                .copied()
        };
        if let Some(v) = byte_at(ccs::reg::MODE_SELECT.addr) {
            if v & 1 == 1 {
                self.streaming |= acked;
            } else {
                self.streaming &= !acked;
            }
        }
        if byte_at(ccs::reg::SOFTWARE_RESET.addr).is_some_and(|v| v & 1 == 1) {
            self.streaming &= !acked;
            self.trigger_bit &= !acked;
        }
        if let Some(v) = byte_at(ccs::vendor::EXTERNAL_TRIGGER.addr) {
            if v & 1 == 1 {
                self.trigger_bit |= acked;
            } else {
                self.trigger_bit &= !acked;
            }
        }
    }

    fn write_values(
        &mut self,
        addr: u16,
        width: u8,
        values: impl Iterator<Item = (u8, u32)>,
    ) -> Lockstep {
        let w = usize::from(width.clamp(1, 4));
        let bufs: Vec<(u8, [u8; 6])> = values
            .filter(|(c, _)| *c < 64 && self.present >> c & 1 == 1)
            .map(|(c, v)| {
                let mut b = [0u8; 6];
                b[..2].copy_from_slice(&addr.to_be_bytes());
                b[2..2 + w].copy_from_slice(&v.to_be_bytes()[4 - w..]);
                (c, b)
            })
            .collect();
        let writes: Vec<(u8, &[u8])> = bufs.iter().map(|(c, b)| (*c, &b[..2 + w])).collect();
        self.bus.write_each(self.address, &writes)
    }

    /// Per-camera results for the cameras in `mask` (those not in `available` are
    /// NoSuchCamera); the first failure becomes the request's status (`Err`), with its camera in
    /// the detail.
    fn results(
        &mut self,
        mask: u64,
        available: u64,
        r: Lockstep,
        value: impl Fn(usize) -> u32,
    ) -> Result<ResponseBody, (Status, u8, ResponseBody)> {
        let mut first_failure: Option<(Status, u8)> = None;
        let mut results = Vec::new();
        for cam in bits(mask) {
            let bit = 1u64 << cam;
            let status = if available & bit == 0 {
                Status::NoSuchCamera
            } else if r.nacked & bit != 0 {
                Status::Nack
            } else if r.faulted & bit != 0 {
                Status::Timeout
            } else {
                Status::Ok
            };
            if status != Status::Ok {
                self.stats.i2c_errors += u64::from(status != Status::NoSuchCamera);
                first_failure.get_or_insert((status, cam as u8));
            }
            let v = if status == Status::Ok { value(cam) } else { 0 };
            results.push(CameraResult {
                camera: cam as u8,
                status: status as u8,
                value: v,
            });
        }
        let body = ResponseBody::Cameras(CameraResults { results });
        match first_failure {
            None => Ok(body),
            Some((status, camera)) => Err((status, camera, body)),
        }
    }
}

/// The value of a register's big-endian bytes.
fn big_endian(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0u32, |acc, &b| (acc << 8) | u32::from(b))
}

fn encode(r: &ResponseFrame) -> Option<Vec<u8>> {
    let mut out = Vec::new();
    r.emit(&mut out).ok()?;
    Some(out)
}

fn firmware_version() -> [u16; 3] {
    let mut parts = env!("CARGO_PKG_VERSION")
        .split('.')
        .map(|p| p.parse::<u16>().unwrap_or(0));
    [
        parts.next().unwrap_or(0),
        parts.next().unwrap_or(0),
        parts.next().unwrap_or(0),
    ]
}
