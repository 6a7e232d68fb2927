//! Register sequences from text files, applied over the simulated bus.
//!
//! Format, one item a line: `0xADDR 0xVALUE` (a one-byte write to a 16-bit register index, one
//! transaction; decimal numbers are accepted too), `wait_ms N` (let N milliseconds pass), blank
//! lines, and `#` comments (also after an item). Each write starts when the bus is free after
//! the previous one; [`ReplayReport::i2c_time_s`] is the bus time the whole sequence took, waits
//! included.

use serde::Serialize;

use crate::cci;
use crate::sensor::{Event, Sensor, SensorConfig};
use crate::time::SimTime;

/// One step of a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Write one byte.
    Write {
        /// Register index.
        addr: u16,
        /// Value.
        value: u8,
    },
    /// Let time pass.
    WaitMs(u64),
}

/// A line that is not a step.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {reason}: `{text}`")]
pub struct ParseError {
    /// 1-based line number.
    pub line: usize,
    /// The line's text.
    pub text: String,
    /// What is wrong.
    pub reason: &'static str,
}

/// Longest `wait_ms` a sequence may ask for.
pub const MAX_WAIT_MS: u64 = 3_600_000;

fn number(s: &str) -> Option<u64> {
    match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u64::from_str_radix(hex, 16).ok(),
        None => s.parse().ok(),
    }
}

/// Parse a sequence.
pub fn parse(text: &str) -> Result<Vec<Step>, ParseError> {
    let mut steps = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let err = |reason| ParseError {
            line: i + 1,
            text: raw.trim().to_string(),
            reason,
        };
        let words: Vec<&str> = content.split_whitespace().collect();
        let step = match words.as_slice() {
            ["wait_ms", n] => {
                let ms =
                    number(n).ok_or_else(|| err("wait_ms needs a whole number of milliseconds"))?;
                if ms > MAX_WAIT_MS {
                    return Err(err("wait_ms is over an hour"));
                }
                Step::WaitMs(ms)
            }
            [addr, value] => {
                let addr = number(addr).ok_or_else(|| err("register address is not a number"))?;
                let value = number(value).ok_or_else(|| err("value is not a number"))?;
                let addr =
                    u16::try_from(addr).map_err(|_| err("register address is over 0xFFFF"))?;
                let value = u8::try_from(value)
                    .map_err(|_| err("value is over 0xFF (one byte per write)"))?;
                Step::Write { addr, value }
            }
            _ => return Err(err("expected `0xADDR 0xVALUE` or `wait_ms N`")),
        };
        steps.push(step);
    }
    Ok(steps)
}

/// A register value the sensor could not use as written.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ClampReport {
    /// Register name.
    pub register: &'static str,
    /// Value written.
    pub written: u32,
    /// Value used.
    pub used: u32,
}

/// The sensor's state after a sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayReport {
    /// Pixel rate from the PLL registers.
    pub pixel_rate_hz: f64,
    /// Line length used, pixel clocks.
    pub line_length_pck: u32,
    /// Frame length used, lines.
    pub frame_length_lines: u32,
    /// Line time, seconds.
    pub line_time_s: f64,
    /// Frame time, seconds.
    pub frame_time_s: f64,
    /// Frame rate, Hz.
    pub frame_rate_hz: f64,
    /// Integration time, seconds.
    pub exposure_s: f64,
    /// Output width.
    pub output_width: u16,
    /// Output height.
    pub output_height: u16,
    /// Streaming at the end of the sequence.
    pub streaming: bool,
    /// Bus time of the sequence, waits included, seconds.
    pub i2c_time_s: f64,
    /// Writes applied.
    pub writes: usize,
    /// Registers the sensor clamped.
    pub clamps: Vec<ClampReport>,
    /// Frames read out in the extra run time.
    pub frames: u64,
    /// Mean start-to-start period of those frames, seconds.
    pub measured_frame_period_s: Option<f64>,
}

/// Apply `steps` to a fresh sensor, then let it run `run_for` more.
pub fn run(steps: &[Step], config: SensorConfig, run_for: SimTime) -> (Sensor, ReplayReport) {
    let mut sensor = Sensor::new(config);
    let mut t = SimTime::ZERO;
    let mut writes = 0;
    for step in steps {
        match *step {
            Step::Write { addr, value } => {
                // The sensor answers its own address; a NACK cannot happen here.
                let end = sensor
                    .write_registers(t, addr, &[value])
                    .unwrap_or(t + cci::write_duration(3));
                t = end + cci::BUS_FREE;
                writes += 1;
            }
            Step::WaitMs(ms) => t += SimTime::from_ms(ms),
        }
    }
    let i2c_time = t;
    let starts: Vec<SimTime> = sensor
        .run_until(t + run_for)
        .iter()
        .filter_map(|e| match e {
            Event::FrameStart(f) => Some(f.start()),
            _ => None,
        })
        .collect();
    let timing = sensor
        .current_frame()
        .map(|f| f.timing.clone())
        .unwrap_or_else(|| sensor.next_timing());
    let rate = sensor.pll().pixel_clock().map_or(0.0, |c| c.hz());
    let line_time_s = f64::from(timing.line_length_pck) / rate;
    let frame_time_s = timing.frame_cycles() as f64 / rate;
    let measured = (starts.len() >= 2).then(|| {
        starts
            .last()
            .map_or(0.0, |l| l.saturating_since(starts[0]).as_secs_f64())
            / (starts.len() - 1) as f64
    });
    let report = ReplayReport {
        pixel_rate_hz: rate,
        line_length_pck: timing.line_length_pck,
        frame_length_lines: timing.frame_length_lines,
        line_time_s,
        frame_time_s,
        frame_rate_hz: 1.0 / frame_time_s,
        exposure_s: timing.exposure_cycles() as f64 / rate,
        output_width: timing.readout.width,
        output_height: timing.readout.height,
        streaming: sensor.is_streaming(),
        i2c_time_s: i2c_time.as_secs_f64(),
        writes,
        clamps: timing
            .clamps
            .iter()
            .map(|c| ClampReport {
                register: c.register,
                written: c.written,
                used: c.used,
            })
            .collect(),
        frames: starts.len() as u64,
        measured_frame_period_s: measured,
    };
    (sensor, report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_writes_waits_and_comments() {
        let steps = parse("# header\n0x0100 0x01  # stream on\n\nwait_ms 10\n0x0342 19\n").unwrap();
        assert_eq!(
            steps,
            [
                Step::Write {
                    addr: 0x0100,
                    value: 1
                },
                Step::WaitMs(10),
                Step::Write {
                    addr: 0x0342,
                    value: 19
                }
            ]
        );
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse("0x0100 0x01\n0x0340 0x1234\n").unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.to_string().contains("over 0xFF"), "{e}");
        let e = parse("0x0100\n").unwrap_err();
        assert!(e.to_string().starts_with("line 1: expected"), "{e}");
        let e = parse("wait_ms soon\n").unwrap_err();
        assert!(e.to_string().contains("wait_ms"), "{e}");
        let e = parse("wait_ms 99999999999999999\n").unwrap_err();
        assert!(e.to_string().contains("over an hour"), "{e}");
        let e = parse("0x10000 0x00\n").unwrap_err();
        assert!(e.to_string().contains("0xFFFF"), "{e}");
    }

    #[test]
    fn bus_time_is_exact() {
        // Two one-byte writes: 2 x (370 us + 4.7 us bus free), then a 1 ms wait.
        let steps = parse("0x0340 0x0C\n0x0341 0x7A\nwait_ms 1\n").unwrap();
        let (_, r) = run(&steps, SensorConfig::default(), SimTime::ZERO);
        assert!(
            (r.i2c_time_s - (2.0 * 374.7e-6 + 1e-3)).abs() < 1e-12,
            "{}",
            r.i2c_time_s
        );
        assert_eq!(r.frame_length_lines, 0x0C7A);
    }
}
