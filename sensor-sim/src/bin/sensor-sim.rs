//! `sensor-sim`: the simulated sensor from the command line.
//!
//! `sensor-sim replay --regs FILE [--run-ms N] [--json]` applies a register sequence over the
//! simulated bus and prints the resulting state.

use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use sensor_sim::replay::{self, ReplayReport};
use sensor_sim::{SensorConfig, SimTime};

/// A cycle-accurate simulated MIPI CCS image sensor (IMX214-like).
#[derive(Debug, Parser)]
#[command(name = "sensor-sim", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Apply a register-write sequence over the simulated bus and print the resulting state.
    Replay {
        /// The sequence: `0xADDR 0xVALUE` per line, `wait_ms N`, `#` comments.
        #[arg(long)]
        regs: std::path::PathBuf,
        /// Let the sensor run this many milliseconds after the sequence (to count frames).
        #[arg(long, default_value_t = 0)]
        run_ms: u64,
        /// 7-bit I2C address of the sensor.
        #[arg(long, default_value_t = ccs::DEFAULT_I2C_ADDRESS)]
        address: u8,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sensor-sim: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Replay {
            regs,
            run_ms,
            address,
            json,
        } => {
            let text = std::fs::read_to_string(&regs)
                .with_context(|| format!("cannot read {}", regs.display()))?;
            let steps = replay::parse(&text).with_context(|| format!("{}", regs.display()))?;
            let config = SensorConfig {
                i2c_address: address,
                ..SensorConfig::default()
            };
            let (_, report) = replay::run(&steps, config, SimTime::from_ms(run_ms));
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print_report(&report);
            }
            Ok(())
        }
    }
}

fn print_report(r: &ReplayReport) {
    println!("writes          {}", r.writes);
    println!("i2c time        {:.6} s", r.i2c_time_s);
    println!("pixel rate      {:.3} Mpix/s", r.pixel_rate_hz / 1e6);
    println!(
        "line            {} pck = {:.3} us",
        r.line_length_pck,
        r.line_time_s * 1e6
    );
    println!(
        "frame           {} lines = {:.3} ms ({:.3} fps)",
        r.frame_length_lines,
        r.frame_time_s * 1e3,
        r.frame_rate_hz
    );
    println!("exposure        {:.3} ms", r.exposure_s * 1e3);
    println!("output          {} x {}", r.output_width, r.output_height);
    println!("streaming       {}", r.streaming);
    for c in &r.clamps {
        println!(
            "clamped         {}: written {}, used {}",
            c.register, c.written, c.used
        );
    }
    if let Some(p) = r.measured_frame_period_s {
        println!(
            "frames run      {} (measured period {:.3} ms)",
            r.frames,
            p * 1e3
        );
    }
}
