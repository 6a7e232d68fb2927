//! The `mcam` verbs, one file each.

/// `outln!` for a verb's output (see [`out`]).
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cmd::out::write(format_args!($($arg)*), true)
    };
}

/// `print!` for a verb's output (see [`out`]).
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cmd::out::write(format_args!($($arg)*), false)
    };
}

pub(crate) mod out;

mod acquire;
mod bench;
mod calibrate;
mod choices;
mod completions;
mod connect_args;
mod demo;
mod evaluate;
mod export;
mod frames_arg;
mod import;
mod man;
mod mode_args;
mod modes;
mod plan;
mod reconstruct;
mod replay;
mod script;
mod slurm;
mod summary;
mod timeline;
mod track;

use clap::{Parser, Subcommand};

/// Control, acquisition and 3D reconstruction for the MCAM / 3D-RAPID multi-camera microscope.
#[derive(Debug, Parser)]
#[command(name = "mcam", version = host::VERSION, about, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the end-to-end demonstration on the simulated instrument.
    Demo(demo::Args),
    /// Print the preset modes (the paper's Table 1) as a table or JSON.
    Modes(modes::ModesArgs),
    /// Plan a preset or custom mode: timing, register values, I2C time.
    Plan(plan::PlanArgs),
    /// Acquire snapshots from an instrument into a Zarr store.
    Acquire(acquire::AcquireArgs),
    /// Rebuild the frames of a raw link recording into a Zarr store.
    Replay(replay::ReplayArgs),
    /// Run an acquisition script (Rhai).
    Script(script::ScriptArgs),
    /// Performance measurements (against a baseline in the same run).
    Bench(bench::BenchArgs),
    /// Import a recording made by other software (netCDF or Zarr) into a store.
    Import(import::ImportArgs),
    /// Export a store as a netCDF file in the reference code's layout (`mcam_data`).
    Export(export::ExportArgs),
    /// Calibrate poses, distortion and photometry from a flat-target acquisition.
    Calibrate(calibrate::CalibrateArgs),
    /// Reconstruct height maps and composites of a run.
    Reconstruct(reconstruct::ReconstructArgs),
    /// Reconstruct a run on a Slurm cluster: a job array, one task per shard of frames.
    Slurm(slurm::SlurmArgs),
    /// Evaluate a reconstruction's gauge blocks (Table S1), or tracks against the truth.
    Evaluate(evaluate::EvaluateArgs),
    /// Track the organisms of a reconstruction: positions, head heights, elevation, vergence.
    Track(track::TrackArgs),
    /// Draw an acquisition's timeline: every camera's frame starts, incomplete and missing ones.
    Timeline(timeline::TimelineArgs),
    /// Print a shell's completion script (`mcam completions bash > /etc/bash_completion.d/mcam`).
    Completions(completions::CompletionsArgs),
    /// Write the manual pages (`mcam.1` and one per verb) into a folder.
    Man(man::ManArgs),
}

/// Run the verb the arguments name.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Modes(args) => modes::run(&args),
        Command::Plan(args) => plan::run(&args),
        Command::Acquire(args) => acquire::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Script(args) => script::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Import(args) => import::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Reconstruct(args) => reconstruct::run(&args),
        Command::Slurm(args) => slurm::run(&args),
        Command::Evaluate(args) => evaluate::run(&args),
        Command::Track(args) => track::run(&args),
        Command::Timeline(args) => timeline::run(&args),
        Command::Completions(args) => completions::run(&args),
        Command::Man(args) => man::run(&args),
    }
}
