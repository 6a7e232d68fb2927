//! One simulated sensor: the register file behind a CCI (I2C) target, and the timing engine
//! that turns the latched registers into frames and rows at exact pixel-clock cycles.
//!
//! Time is always an argument. A transaction starting at `t` runs the engine up to each byte's
//! acknowledge before that byte takes effect, so register writes land in the right frame.
//! [`Sensor::run_until`] hands out what happened up to a time, in order.
//!
//! Behaviour, as a CCS sensor's:
//! - `mode_select = 1` starts streaming [`STREAM_ON_DELAY_PCK`](ccs::limits::STREAM_ON_DELAY_PCK)
//!   cycles after the acknowledge of its data byte; the PLL is latched then. `mode_select = 0`
//!   stops at the end of the current frame (at once if no frame is being read).
//! - At each frame start the timing registers latch ([`FrameTiming`]); while
//!   `grouped_parameter_hold` is 1 nothing latches, so held writes apply together at the first
//!   frame start after it returns to 0.
//! - Gain written during frame N applies to frame N+1; integration time written during frame
//!   N applies to frame N+2 (frame N+1's rows start integrating during frame N).
//! - A grouped update (written under `grouped_parameter_hold`, released during frame N) lands
//!   in one frame: its integration time applies to frame N+2 as always, and the sensor holds
//!   its gain back one frame so that it applies to N+2 as well (frame N+1 keeps the old gain).
//! - `software_reset = 1` restores every default and enters standby at once; for
//!   [`RESET_BUSY`] after it the sensor is initialising and acknowledges nothing (a driver
//!   waits out a settle time before the next transaction).
//! - A sensor may stretch the clock: with [`SensorConfig::clock_stretch`] it holds SCL low that
//!   long after each written data byte's acknowledge, and the master waits.
//! - With the vendor register `external_trigger` set, `mode_select = 1` arms the sensor instead
//!   (PLL locked, no frames) and [`Sensor::trigger`], a rising edge on its XVS input, starts it:
//!   the edge is sampled on the sensor's next EXTCLK edge ([`SensorConfig::extclk_phase`]) and
//!   the first frame follows as after a stream-on acknowledge. Frames then free-run.
//! - Each row's integration ends when its readout line begins and lasts
//!   `coarse x line_length_pck + fine` cycles.
//!
//! One file, long: the sensor is one state machine (CCI target, register file, grouped hold, streaming) on one timebase.

use std::collections::VecDeque;
use std::sync::Arc;

use ccs::{limits, reg};

use crate::cci;
use crate::clock::{PixelClock, Pll};
use crate::regs::RegisterFile;
use crate::time::SimTime;
use crate::timing::FrameTiming;

/// A sensor's fixed wiring.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorConfig {
    /// 7-bit I2C address.
    pub i2c_address: u8,
    /// External clock, Hz.
    pub extclk_hz: u64,
    /// Emit a [`Event::Row`] for every row (for pixel rendering); otherwise only frame events,
    /// from which every row's timing is computed exactly ([`Frame::row`]).
    pub emit_rows: bool,
    /// The model id the sensor reports (a wrong part is a fault the firmware must catch).
    pub model_id: u16,
    /// Clock stretching: SCL held low this long after each written data byte's acknowledge
    /// (zero: never).
    pub clock_stretch: SimTime,
    /// Where this sensor's EXTCLK edges lie: at this offset plus whole periods from time 0
    /// (clock-tree skew between sensors sharing one oscillator).
    pub extclk_phase: SimTime,
    /// How long the trigger edge takes from the FPGA's pin to this sensor's XVS input.
    pub trigger_delay: SimTime,
}

/// How long after a software reset the sensor acknowledges nothing: 500 us, the model's
/// assumption (half the 1 ms settle that drivers of this sensor family wait).
pub const RESET_BUSY: SimTime = SimTime::from_us(500);

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            i2c_address: ccs::DEFAULT_I2C_ADDRESS,
            extclk_hz: 24_000_000,
            emit_rows: false,
            model_id: ccs::MODEL_ID_VALUE,
            clock_stretch: SimTime::ZERO,
            extclk_phase: SimTime::ZERO,
            trigger_delay: SimTime::ZERO,
        }
    }
}

/// One frame as the sensor reads it out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Frames since streaming started, from 0.
    pub index: u64,
    /// Start-of-frame, cycles since the streaming anchor.
    pub start_cycle: u64,
    /// The time of cycle 0 (the acknowledge of `mode_select = 1`).
    pub anchor: SimTime,
    /// The pixel clock.
    pub clock: PixelClock,
    /// Latched settings.
    pub timing: FrameTiming,
    /// Integration time of this frame's rows, cycles.
    pub exposure_cycles: u64,
}

/// Exact timing of one output row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowTiming {
    /// Frame index.
    pub frame: u64,
    /// Output row.
    pub row: u16,
    /// Array row where it starts.
    pub array_row: u32,
    /// Readout cycle (integration end).
    pub readout_cycle: u64,
    /// Integration start cycle (0 if integration would have begun before streaming did).
    pub exposure_start_cycle: u64,
    /// Readout (integration end) time.
    pub readout: SimTime,
    /// Integration start time.
    pub exposure_start: SimTime,
}

impl Frame {
    /// The time of a cycle.
    pub fn time_of(&self, cycle: u64) -> SimTime {
        self.anchor + self.clock.span_of_ceil(cycle)
    }

    /// Start-of-frame time.
    pub fn start(&self) -> SimTime {
        self.time_of(self.start_cycle)
    }

    /// End-of-frame cycle: after the last readout line.
    pub fn end_cycle(&self) -> u64 {
        self.start_cycle
            + u64::from(self.timing.readout.lines) * u64::from(self.timing.line_length_pck)
    }

    /// Next frame's start cycle.
    pub fn next_start_cycle(&self) -> u64 {
        self.start_cycle + self.timing.frame_cycles()
    }

    /// Readout cycle of output row `row`.
    pub fn row_readout_cycle(&self, row: u16) -> u64 {
        let line = u64::from(self.timing.readout.line_of_row(row));
        self.start_cycle + line * u64::from(self.timing.line_length_pck)
    }

    /// Timing of output row `row`.
    pub fn row(&self, row: u16) -> RowTiming {
        let readout_cycle = self.row_readout_cycle(row);
        let exposure_start_cycle = readout_cycle.saturating_sub(self.exposure_cycles);
        RowTiming {
            frame: self.index,
            row,
            array_row: self.timing.readout.array_row(row),
            readout_cycle,
            exposure_start_cycle,
            readout: self.time_of(readout_cycle),
            exposure_start: self.time_of(exposure_start_cycle),
        }
    }
}

/// What the sensor did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// A frame started (its settings latched).
    FrameStart(Arc<Frame>),
    /// A row was read out (only with [`SensorConfig::emit_rows`]).
    Row(RowTiming),
    /// A frame's last row was read out.
    FrameEnd {
        /// Frame index.
        frame: u64,
        /// Time of the end.
        at: SimTime,
    },
    /// Streaming stopped (after a frame end, on `mode_select = 0` or a reset).
    Stopped {
        /// When.
        at: SimTime,
    },
}

impl Event {
    /// When it happened.
    pub fn time(&self) -> SimTime {
        match self {
            Self::FrameStart(f) => f.start(),
            Self::Row(r) => r.readout,
            Self::FrameEnd { at, .. } | Self::Stopped { at } => *at,
        }
    }
}

/// Why a transaction failed on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum I2cError {
    /// A byte was not acknowledged.
    #[error("NACK on byte {byte} of the transaction (transaction ended at {end})")]
    Nack {
        /// Byte index, 0 = the address byte.
        byte: usize,
        /// When the master's STOP completed.
        end: SimTime,
    },
}

/// One part of an I2C transaction (as embedded-hal's `Operation`).
#[derive(Debug)]
pub enum Op<'a> {
    /// Bytes to the target.
    Write(&'a [u8]),
    /// Bytes from the target.
    Read(&'a mut [u8]),
}

/// Counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SensorStats {
    /// Transactions addressed to this sensor.
    pub transactions: u64,
    /// Transactions for other addresses (not acknowledged).
    pub foreign_transactions: u64,
    /// Transactions that started before the bus-free time after the previous STOP.
    pub bus_free_violations: u64,
    /// Frames read out.
    pub frames: u64,
    /// Transactions not acknowledged because the sensor was still initialising after a reset.
    pub busy_nacks: u64,
}

#[derive(Debug)]
struct Streaming {
    frame: Arc<Frame>,
    /// Start of frame emitted (settings latched) for `frame`.
    started: bool,
    next_row: u16,
    ended: bool,
    stop_requested: bool,
    /// Integration time latched at the last frame start, for the next frame.
    next_exposure: (u32, u32),
}

#[derive(Debug)]
enum State {
    Standby,
    /// Streaming requested with the external trigger enabled: waiting for the XVS edge.
    Armed {
        clock: PixelClock,
    },
    /// Between the stream-on acknowledge and the first frame start.
    Starting {
        anchor: SimTime,
        clock: PixelClock,
    },
    Streaming(Streaming),
}

/// One simulated image sensor.
#[derive(Debug)]
pub struct Sensor {
    config: SensorConfig,
    regs: RegisterFile,
    state: State,
    /// Events generated and not yet handed out.
    pending: VecDeque<Event>,
    /// Time up to which the engine has run.
    now: SimTime,
    /// CCI register index for the next data byte.
    index: u16,
    bus_free_at: SimTime,
    stats: SensorStats,
    last_timing: Option<FrameTiming>,
    /// The hold was released since the last frame start: the next latch defers its gain.
    group_released: bool,
    /// The gains (analogue code, digital) the last frame used.
    applied_gain: Option<(u32, [u32; 4])>,
    /// Initialising after a software reset until then: nothing is acknowledged.
    busy_until: SimTime,
}

impl Sensor {
    /// A sensor in standby, registers at their defaults.
    pub fn new(config: SensorConfig) -> Self {
        let mut regs = RegisterFile::new();
        regs.set(reg::MODEL_ID, u32::from(config.model_id));
        regs.set(reg::SENSOR_MODEL_ID, u32::from(config.model_id));
        Self {
            config,
            regs,
            state: State::Standby,
            pending: VecDeque::new(),
            now: SimTime::ZERO,
            index: 0,
            bus_free_at: SimTime::ZERO,
            stats: SensorStats::default(),
            last_timing: None,
            group_released: false,
            applied_gain: None,
            busy_until: SimTime::ZERO,
        }
    }

    /// The wiring.
    pub fn config(&self) -> SensorConfig {
        self.config
    }

    /// The registers (as read over the bus).
    pub fn registers(&self) -> &RegisterFile {
        &self.regs
    }

    /// Counters.
    pub fn stats(&self) -> SensorStats {
        self.stats
    }

    /// Whether frames are being read out (or about to be).
    pub fn is_streaming(&self) -> bool {
        !matches!(self.state, State::Standby)
    }

    /// Whether the sensor is armed, waiting for its trigger edge.
    pub fn is_armed(&self) -> bool {
        matches!(self.state, State::Armed { .. })
    }

    /// A rising edge on the XVS (trigger) input leaves the FPGA at `at`: an armed sensor starts
    /// on the first EXTCLK edge after it arrives. Returns when the sensor took it (`None` if it
    /// was not armed and the edge did nothing).
    pub fn trigger(&mut self, at: SimTime) -> Option<SimTime> {
        let arrives = at + self.config.trigger_delay;
        self.advance(arrives);
        let State::Armed { clock } = self.state else {
            return None;
        };
        let period = 1_000_000_000_000u64.div_ceil(self.config.extclk_hz.max(1));
        let phase = self.config.extclk_phase.as_ps() % period;
        let t = arrives.as_ps();
        let edge = if t <= phase {
            phase
        } else {
            phase + (t - phase).div_ceil(period) * period
        };
        let anchor = SimTime(edge);
        self.state = State::Starting { anchor, clock };
        Some(anchor)
    }

    /// The frame being read out now, if any.
    pub fn current_frame(&self) -> Option<Arc<Frame>> {
        match &self.state {
            State::Streaming(s) => Some(s.frame.clone()),
            _ => None,
        }
    }

    /// The PLL the registers describe now.
    pub fn pll(&self) -> Pll {
        Pll {
            extclk_hz: self.config.extclk_hz,
            pre_pll_clk_div: self.regs.get(reg::PRE_PLL_CLK_DIV),
            pll_multiplier: self.regs.get(reg::PLL_MULTIPLIER),
            vt_sys_clk_div: self.regs.get(reg::VT_SYS_CLK_DIV),
            vt_pix_clk_div: self.regs.get(reg::VT_PIX_CLK_DIV),
            pixel_paths: ccs::PIXEL_PATHS,
        }
    }

    /// The timing the next frame start would latch from the registers as they are.
    pub fn next_timing(&self) -> FrameTiming {
        FrameTiming::from_registers(&self.regs)
    }

    /// Everything that happened up to `t`, in time order.
    pub fn run_until(&mut self, t: SimTime) -> Vec<Event> {
        self.advance(t);
        let n = self.pending.iter().take_while(|e| e.time() <= t).count();
        self.pending.drain(..n).collect()
    }

    /// One I2C transaction starting (START condition) at `start`. Returns when its STOP
    /// completes; the bus may be used again [`cci::BUS_FREE`] later.
    pub fn transaction(
        &mut self,
        start: SimTime,
        address: u8,
        ops: &mut [Op<'_>],
    ) -> Result<SimTime, I2cError> {
        if start < self.bus_free_at {
            self.stats.bus_free_violations += 1;
        }
        let mut t = start + cci::START;
        let mut byte = 0usize;
        let mut first_write = true;
        let mut index_bytes = 0u8;
        for (i, op) in ops.iter_mut().enumerate() {
            if i > 0 {
                t += cci::REPEATED_START;
            }
            // The address byte.
            t += cci::BYTE;
            if address != self.config.i2c_address {
                self.stats.foreign_transactions += 1;
                let end = t + cci::STOP;
                self.bus_free_at = end + cci::BUS_FREE;
                return Err(I2cError::Nack { byte, end });
            }
            if t < self.busy_until {
                // Still initialising after a software reset.
                self.stats.busy_nacks += 1;
                let end = t + cci::STOP;
                self.bus_free_at = end + cci::BUS_FREE;
                return Err(I2cError::Nack { byte, end });
            }
            byte += 1;
            match op {
                Op::Write(bytes) => {
                    for &b in bytes.iter() {
                        t += cci::BYTE;
                        byte += 1;
                        if first_write && index_bytes < 2 {
                            self.index = if index_bytes == 0 {
                                u16::from(b) << 8
                            } else {
                                self.index | u16::from(b)
                            };
                            index_bytes += 1;
                            continue;
                        }
                        self.advance(t);
                        self.write_byte(t, self.index, b);
                        self.index = self.index.wrapping_add(1);
                        t += self.config.clock_stretch;
                    }
                    first_write = false;
                }
                Op::Read(buf) => {
                    for slot in buf.iter_mut() {
                        t += cci::BYTE;
                        byte += 1;
                        self.advance(t);
                        *slot = self.regs.byte(self.index);
                        self.index = self.index.wrapping_add(1);
                    }
                }
            }
        }
        self.stats.transactions += 1;
        let end = t + cci::STOP;
        self.bus_free_at = end + cci::BUS_FREE;
        Ok(end)
    }

    /// CCI register write: index then `data`, auto-incrementing. Returns the STOP time.
    pub fn write_registers(
        &mut self,
        start: SimTime,
        addr: u16,
        data: &[u8],
    ) -> Result<SimTime, I2cError> {
        let mut bytes = Vec::with_capacity(2 + data.len());
        bytes.extend_from_slice(&addr.to_be_bytes());
        bytes.extend_from_slice(data);
        let address = self.config.i2c_address;
        self.transaction(start, address, &mut [Op::Write(&bytes)])
    }

    /// CCI register read: index, repeated START, `buf.len()` bytes. Returns the STOP time.
    pub fn read_registers(
        &mut self,
        start: SimTime,
        addr: u16,
        buf: &mut [u8],
    ) -> Result<SimTime, I2cError> {
        let index = addr.to_be_bytes();
        let address = self.config.i2c_address;
        self.transaction(start, address, &mut [Op::Write(&index), Op::Read(buf)])
    }

    /// A data byte's acknowledge at `t`: store it and apply its side effects.
    fn write_byte(&mut self, t: SimTime, addr: u16, value: u8) {
        let held = self.regs.get(reg::GROUPED_PARAMETER_HOLD) & 1 == 1;
        if !self.regs.write_byte(addr, value) {
            return;
        }
        if addr == reg::GROUPED_PARAMETER_HOLD.addr {
            self.group_released |= held && value & 1 == 0;
        } else if addr == reg::MODE_SELECT.addr {
            self.mode_select(t, value & 1 == 1);
        } else if addr == reg::SOFTWARE_RESET.addr && value & 1 == 1 {
            self.regs.reset();
            self.busy_until = t + RESET_BUSY;
            self.regs
                .set(reg::MODEL_ID, u32::from(self.config.model_id));
            self.regs
                .set(reg::SENSOR_MODEL_ID, u32::from(self.config.model_id));
            if self.is_streaming() {
                self.pending.push_back(Event::Stopped { at: t });
            }
            self.state = State::Standby;
            self.last_timing = None;
            self.group_released = false;
            self.applied_gain = None;
        }
    }

    fn mode_select(&mut self, t: SimTime, on: bool) {
        match (&mut self.state, on) {
            (State::Standby, true) => {
                // The PLL locks on the programmed dividers; a nonsensical PLL does not start.
                if let Some(clock) = self.pll().pixel_clock() {
                    self.state = if self.regs.get(ccs::vendor::EXTERNAL_TRIGGER) & 1 == 1 {
                        State::Armed { clock }
                    } else {
                        State::Starting { anchor: t, clock }
                    };
                }
            }
            (State::Armed { .. }, false) => {
                self.state = State::Standby;
                self.pending.push_back(Event::Stopped { at: t });
            }
            (State::Starting { .. }, false) => {
                self.state = State::Standby;
                self.pending.push_back(Event::Stopped { at: t });
            }
            (State::Streaming(s), false) => {
                if s.ended {
                    self.state = State::Standby;
                    self.pending.push_back(Event::Stopped { at: t });
                } else {
                    s.stop_requested = true;
                }
            }
            (State::Streaming(s), true) => s.stop_requested = false,
            _ => {}
        }
    }

    /// Latch the settings for a frame starting now.
    fn latch(
        &mut self,
        index: u64,
        start_cycle: u64,
        anchor: SimTime,
        clock: PixelClock,
        prev_exposure: Option<(u32, u32)>,
    ) -> (Frame, (u32, u32)) {
        let held = self.regs.get(reg::GROUPED_PARAMETER_HOLD) & 1 == 1;
        let timing = match (&self.last_timing, held) {
            (Some(last), true) => last.clone(),
            _ => FrameTiming::from_registers(&self.regs),
        };
        self.last_timing = Some(timing.clone());
        let latched_exposure = (timing.coarse, timing.fine);
        // This frame integrates with what was latched a frame ago (two-frame latency).
        let (coarse, fine) = prev_exposure.unwrap_or(latched_exposure);
        let max_coarse =
            timing.frame_length_lines - u32::from(limits::COARSE_INTEGRATION_TIME_MAX_MARGIN);
        let coarse = coarse.min(max_coarse);
        let fine = fine.min(timing.line_length_pck - 1);
        let exposure_cycles =
            u64::from(coarse) * u64::from(timing.line_length_pck) + u64::from(fine);
        let mut timing = timing;
        timing.coarse = coarse;
        timing.fine = fine;
        // The first frame after a grouped update keeps the gain of the frame before; the new
        // gain comes with the new integration time, a frame later.
        if !held
            && std::mem::take(&mut self.group_released)
            && prev_exposure.is_some()
            && let Some((analogue, digital)) = self.applied_gain
        {
            timing.analogue_gain = analogue;
            timing.digital_gain = digital;
        }
        self.applied_gain = Some((timing.analogue_gain, timing.digital_gain));
        (
            Frame {
                index,
                start_cycle,
                anchor,
                clock,
                timing,
                exposure_cycles,
            },
            latched_exposure,
        )
    }

    /// Run the engine up to `t`, queueing events. Comparisons are in whole cycles: an event at
    /// cycle `c` is due by `t` when `c <= cycles_in(t - anchor)`.
    fn advance(&mut self, t: SimTime) {
        if t <= self.now {
            return;
        }
        loop {
            match &mut self.state {
                State::Standby | State::Armed { .. } => break,
                State::Starting { anchor, clock } => {
                    let (anchor, clock) = (*anchor, *clock);
                    if t < anchor || clock.cycles_in(t - anchor) < limits::STREAM_ON_DELAY_PCK {
                        break;
                    }
                    let (frame, next) =
                        self.latch(0, limits::STREAM_ON_DELAY_PCK, anchor, clock, None);
                    self.begin_frame(frame, next);
                }
                State::Streaming(s) => {
                    let f = s.frame.clone();
                    let now_cycle = f.clock.cycles_in(t.saturating_since(f.anchor));
                    if !s.started {
                        s.started = true;
                        self.pending.push_back(Event::FrameStart(f));
                        continue;
                    }
                    let height = f.timing.readout.height;
                    if s.next_row < height {
                        let due = |row: u16| f.row_readout_cycle(row) <= now_cycle;
                        if !due(s.next_row) {
                            break;
                        }
                        if self.config.emit_rows {
                            self.pending.push_back(Event::Row(f.row(s.next_row)));
                            s.next_row += 1;
                        } else {
                            // Rows are not events here: skip to the first row not yet due.
                            let (mut lo, mut hi) = (s.next_row, height);
                            while lo < hi {
                                let mid = lo + (hi - lo) / 2;
                                if due(mid) { lo = mid + 1 } else { hi = mid }
                            }
                            s.next_row = lo;
                        }
                        continue;
                    }
                    if !s.ended {
                        if f.end_cycle() > now_cycle {
                            break;
                        }
                        s.ended = true;
                        self.stats.frames += 1;
                        let count = (self.regs.get(reg::FRAME_COUNT) + 1) & 0xFF;
                        self.regs.set(reg::FRAME_COUNT, count);
                        let at = f.time_of(f.end_cycle());
                        self.pending
                            .push_back(Event::FrameEnd { frame: f.index, at });
                        if s.stop_requested {
                            self.state = State::Standby;
                            self.pending.push_back(Event::Stopped { at });
                        }
                        continue;
                    }
                    let next_start = f.next_start_cycle();
                    if next_start > now_cycle {
                        break;
                    }
                    let prev = s.next_exposure;
                    let (frame, next) =
                        self.latch(f.index + 1, next_start, f.anchor, f.clock, Some(prev));
                    self.begin_frame(frame, next);
                }
            }
        }
        self.now = t;
    }

    fn begin_frame(&mut self, frame: Frame, next_exposure: (u32, u32)) {
        self.state = State::Streaming(Streaming {
            frame: Arc::new(frame),
            started: false,
            next_row: 0,
            ended: false,
            stop_requested: false,
            next_exposure,
        });
    }
}
