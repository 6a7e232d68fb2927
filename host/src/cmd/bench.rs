//! `mcam bench`: performance measurements, each against a baseline taken in the same run.

use super::choices::InputArg;
use clap::{Args, Subcommand};
use host::bench::{self, IngestConfig};
use recon::cnn::net::Input;

/// Options of `mcam bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, Subcommand)]
enum What {
    /// Host ingest (decode, verify, assemble) vs a bare CRC pass and memcpy.
    Ingest {
        /// Snapshots of 54 cameras in the synthetic stream.
        #[arg(long, default_value_t = 4)]
        snapshots: u32,
        /// Rounds, each running the ingest and every baseline once (the best of each counts).
        #[arg(long, default_value_t = 15)]
        repeats: u32,
        /// Rows per stream packet (the acquisition plan's default unless given).
        #[arg(long, default_value_t = host::plan::DEFAULT_ROWS_PER_PACKET)]
        rows_per_packet: u16,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// CNN training step time and inference throughput vs the direct method.
    Cnn {
        /// Training steps timed.
        #[arg(long, default_value_t = 10)]
        steps: usize,
        /// Crop side of the training batches (a multiple of 8).
        #[arg(long, default_value_t = 64)]
        patch: usize,
        /// Run on the GPU (a build with `--features wgpu`).
        #[arg(long)]
        gpu: bool,
        /// With `--gpu`, accept a software adapter (a renderer on the CPU, such as llvmpipe)
        /// where no GPU is; refused otherwise.
        #[arg(long, requires = "gpu")]
        gpu_allow_software: bool,
        /// The network's input: `sweep` (the default), `rgb` (the paper's) or `high-pass`.
        #[arg(long, value_enum, default_value_t = InputArg::Sweep)]
        input: InputArg,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Run `mcam bench`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    match args.what {
        What::Cnn {
            steps,
            patch,
            gpu,
            gpu_allow_software,
            input,
            json,
        } => {
            let input = Input::from(input);
            let r = host::bench::cnn::cnn(&host::bench::cnn::CnnBenchConfig {
                steps,
                patch,
                gpu,
                allow_software: gpu_allow_software,
                input,
            })?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
                return Ok(());
            }
            if !r.optimized {
                eprintln!(
                    "mcam: warning: unoptimized host build; run `cargo run --release -p host -- bench cnn`"
                );
            }
            outln!(
                "{} {} ({}, {:?} input): training {:.3} s per step ({:.1} crops of {} px); inference {:.2} MP/s, direct {:.2} MP/s ({:.2} x) on a {}x{} composite",
                r.device.backend,
                r.device.adapter,
                r.device.kind,
                r.input,
                r.training_step_s,
                r.crops_per_step,
                r.patch,
                r.inference_megapixels_per_s,
                r.direct_megapixels_per_s,
                r.inference_vs_direct,
                r.composite.0,
                r.composite.1
            );
            Ok(())
        }
        What::Ingest {
            snapshots,
            repeats,
            rows_per_packet,
            json,
        } => {
            if snapshots == 0 || repeats == 0 {
                anyhow::bail!("--snapshots and --repeats must be at least 1");
            }
            let rows = IngestConfig::default().height;
            if !(1..=rows).contains(&rows_per_packet) {
                anyhow::bail!(
                    "--rows-per-packet must be 1 to {rows} (the benchmark's frame height), got {rows_per_packet}"
                );
            }
            let r = bench::ingest(&IngestConfig {
                snapshots,
                repeats,
                rows_per_packet,
                ..IngestConfig::default()
            })?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
                return Ok(());
            }
            if !r.optimized {
                eprintln!(
                    "mcam: warning: unoptimized build; run `cargo run --release -p host -- bench ingest`"
                );
            }
            let gb = |v: f64| v / 1e9;
            outln!(
                "{} bytes, {} packets, {} snapshots of 54 cameras (one core, 4 MiB buffers)",
                r.bytes,
                r.packets,
                r.snapshots
            );
            outln!(
                "ingest  {:>7.2} GB/s  ({:.2} x the CRC pass; target >= 0.8)",
                gb(r.ingest_bytes_per_s),
                r.ingest_vs_crc
            );
            outln!("crc32c  {:>7.2} GB/s", gb(r.crc_bytes_per_s));
            outln!("memcpy  {:>7.2} GB/s", gb(r.memcpy_bytes_per_s));
            outln!(
                "crc per packet {:>7.2} GB/s  (the verification alone, packet by packet)",
                gb(r.crc_packets_bytes_per_s)
            );
            for (name, need) in &r.required {
                outln!(
                    "needs   {:>7.2} GB/s  {name} ({:.2}x headroom)",
                    gb(*need),
                    r.ingest_bytes_per_s / need
                );
            }
            Ok(())
        }
    }
}
