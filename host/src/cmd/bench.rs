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
        #[arg(long, default_value_t = 20)]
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
        /// Runs of each height method timed (the best counts).
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=100))]
        repeats: u32,
        /// Leave out the peer (OpenCV StereoSGBM, and with Lucas-Kanade, on the same frame;
        /// it needs python3 with opencv-python-headless and numpy).
        #[arg(long)]
        no_peer: bool,
        /// The peer script (default: the repository's `host/tests/python/peer_sgbm.py`).
        #[arg(long, conflicts_with = "no_peer")]
        peer_script: Option<std::path::PathBuf>,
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
            repeats,
            no_peer,
            ref peer_script,
            json,
        } => {
            let input = Input::from(input);
            let peer = (!no_peer).then(|| {
                peer_script.clone().unwrap_or_else(|| {
                    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                        .join("tests/python/peer_sgbm.py")
                })
            });
            let r = host::bench::cnn::cnn(&host::bench::cnn::CnnBenchConfig {
                steps,
                patch,
                gpu,
                allow_software: gpu_allow_software,
                input,
                repeats: repeats as usize,
                peer,
            })?;
            if let Some(e) = &r.peer_error {
                eprintln!("mcam: warning: the peer did not run: {e}");
            }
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
                "{} {} ({}, {:?} input), {}x{} composite: training {:.3} s per step ({:.1} crops of {} px)",
                r.device.backend,
                r.device.adapter,
                r.device.kind,
                r.input,
                r.composite.0,
                r.composite.1,
                r.training_step_s,
                r.crops_per_step,
                r.patch,
            );
            let s = &r.seconds_per_frame;
            outln!(
                "  cnn            {:6.2} s per frame  {:5.2} MP/s",
                s.cnn,
                r.inference_megapixels_per_s
            );
            outln!(
                "  cnn+refine     {:6.2} s per frame  {:5.2} MP/s",
                s.cnn_refined,
                r.refined_megapixels_per_s
            );
            outln!(
                "  direct         {:6.2} s per frame  {:5.2} MP/s  median {:.3} mm (object at {} mm)",
                s.direct,
                r.direct_megapixels_per_s,
                r.direct_median_mm,
                r.object_mm
            );
            for p in &r.peer {
                outln!(
                    "  {:<15}{:6.2} s per frame  {:5.2} MP/s  median {:.3} mm; direct is {:.2}x as fast",
                    format!("opencv {}", p.method),
                    p.seconds,
                    p.megapixels_per_s,
                    p.median_mm,
                    p.direct_vs_this
                );
            }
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
            outln!(
                "decode  {:>7.2} GB/s  ({:.2} x the CRC pass; decode and verify, no assembly)",
                gb(r.decode_bytes_per_s),
                r.decode_vs_crc
            );
            outln!("crc32c  {:>7.2} GB/s", gb(r.crc_bytes_per_s));
            outln!("memcpy  {:>7.2} GB/s", gb(r.memcpy_bytes_per_s));
            outln!(
                "crc per packet {:>7.2} GB/s  (the verification alone, packet by packet)",
                gb(r.crc_packets_bytes_per_s)
            );
            outln!(
                "store   {:>7.2} GB/s  (into an acquisition store, uncompressed)",
                gb(r.store_bytes_per_s)
            );
            outln!(
                "store zstd {:>4.2} GB/s  ({:.2}x the uncompressed writer; {:.2}x smaller on these pseudo-random pixels)",
                gb(r.store_zstd_bytes_per_s),
                r.zstd_vs_plain_store,
                r.zstd_size_ratio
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
