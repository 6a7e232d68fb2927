//! `mcam demo`: the end-to-end demonstration. By default the simulated instrument: firmware,
//! sensors and a scene in-process, the preset planned and applied over the control link, an
//! acquisition through the pipeline into a Zarr store, PNG previews written. With `--synthetic`: synthetic 54-camera
//! snapshots over the PCIe link model, with optional link faults.

use std::io::IsTerminal;

use super::choices::MethodArg;
use anyhow::{Context, bail};
use fpga_proto::link::fault::FaultConfig;
use fpga_proto::synth::SynthConfig;
use host::demo::link::{self, DemoConfig, DemoReport};
use host::reconstruction::{CnnOptions, Method};
use recon::cnn::train::TrainConfig;

/// Options of `mcam demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run the synthetic link demonstration instead of the simulated instrument.
    #[arg(long)]
    synthetic: bool,
    /// Scene (preset or TOML file) for the simulated instrument.
    #[arg(long, default_value = "gauge-blocks")]
    scene: String,
    /// Camera grid `ROWSxCOLS` of the simulated instrument (at most 9x6).
    #[arg(long, default_value = "2x3", value_parser = datasheet::grid::parse)]
    grid: (usize, usize),
    /// Sensor mode of the simulated instrument (a preset).
    #[arg(long, default_value = "230fps",
          value_parser = clap::builder::PossibleValuesParser::new(host::plan::PRESETS))]
    mode: String,
    /// Snapshots to acquire.
    #[arg(long, default_value_t = 2)]
    snapshots: u32,
    /// Directory for the Zarr store (`demo.zarr`) and the PNG previews.
    #[arg(long, default_value = "demo-out")]
    out: std::path::PathBuf,
    /// Cameras in the synthetic array (1-54).
    #[arg(long, default_value_t = 54)]
    cameras: u8,
    /// Snapshots to stream.
    #[arg(long, default_value_t = 4)]
    frames: u32,
    /// Pixels per row.
    #[arg(long, default_value_t = 1024)]
    width: u16,
    /// Rows per camera frame.
    #[arg(long, default_value_t = 384)]
    height: u16,
    /// Bit error rate to inject on the link (0 for a clean link).
    #[arg(long, default_value_t = 0.0)]
    bit_error_rate: f64,
    /// Seed of the pixel pattern and of the faults.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Skip calibration and reconstruction (acquisition and previews only).
    #[arg(long)]
    no_reconstruction: bool,
    /// Height method of the reconstruction: `cnn` (trained on the run) or `direct`.
    #[arg(long, value_enum, default_value_t = MethodArg::Cnn)]
    method: MethodArg,
    /// Training steps of the CNN.
    #[arg(long, default_value_t = 300)]
    steps: usize,
    /// Calibrate from the one flat snapshot of the target only (no raised snapshot): what a
    /// single flat target leaves undetermined then comes from the instrument's tolerances.
    #[arg(long)]
    flat_only: bool,
    /// Also run the OpenCV peer (StereoSGBM, and with Lucas-Kanade refinement) on the last
    /// gauge snapshot with the simulator's true geometry, evaluated the same way (needs
    /// python3 with opencv-python-headless and numpy).
    #[arg(long)]
    peer: bool,
    /// The peer script (default: the repository's `host/tests/python/peer_sgbm.py`).
    #[arg(long, requires = "peer")]
    peer_script: Option<std::path::PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Run the demonstration and print its report.
pub fn run(args: &Args) -> anyhow::Result<()> {
    if args.synthetic {
        return run_synthetic(args);
    }
    let config = host::demo::instrument::SimDemoConfig {
        rows: args.grid.0,
        cols: args.grid.1,
        scene: args.scene.clone(),
        mode: args.mode.clone(),
        snapshots: u64::from(args.snapshots),
        out: Some(args.out.clone()),
        seed: args.seed,
        progress: !args.json && std::io::stderr().is_terminal(),
        reconstruct: !args.no_reconstruction,
        flat_only: args.flat_only,
        peer: args.peer.then(|| {
            args.peer_script.clone().unwrap_or_else(|| {
                std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/peer_sgbm.py")
            })
        }),
        method: match args.method {
            MethodArg::Direct => Method::Direct(Default::default()),
            MethodArg::Cnn => {
                if args.steps == 0 {
                    bail!("--steps must be at least 1");
                }
                // The scene says how it is lit (a real sample: the user says, `--light`).
                let truth = host::reconstruction::truth::scene(&args.scene)?;
                let light = host::reconstruction::truth::light_of(&truth);
                Method::Cnn(CnnOptions {
                    train: TrainConfig::for_light(light).with_steps(args.steps),
                    ..CnnOptions::default()
                })
            }
        },
    };
    let r =
        host::demo::instrument::run(&config).context("demo on the simulated instrument failed")?;
    if args.json {
        outln!("{}", super::out::json_with_out(&r, &args.out)?);
        return Ok(());
    }
    outln!(
        "MCAM demo: {} cameras ({}x{}), {} ({:.1} fps), scene {}",
        r.cameras,
        args.grid.0,
        args.grid.1,
        r.mode,
        r.fps,
        args.scene
    );
    outln!("  bytes on the link     {:>12}", r.bytes);
    outln!(
        "  camera frames         {:>12} complete, {} incomplete",
        r.frames_complete,
        r.frames_incomplete
    );
    outln!("  start skew            {:>12.3} us", r.start_skew_s * 1e6);
    outln!("  link problems         {:>12}", r.stats.decoder.problems());
    if let Some(s) = &r.store {
        outln!("  zarr store            {}", s.display());
    }
    for p in &r.previews {
        outln!("  preview               {}", p.display());
    }
    if let Some(rec) = &r.reconstruction {
        outln!(
            "  calibration           {} ({}, {:.1} s, stitching loss {:.2e} -> {:.2e})",
            rec.calibration.display(),
            if args.flat_only {
                "one flat snapshot"
            } else {
                "flat and raised snapshots"
            },
            rec.calibration_seconds,
            rec.calibration_loss.0,
            rec.calibration_loss.1
        );
        if let Some(s) = &rec.calibration_summary {
            outln!("  calibration sources   {s}");
        }
        for w in &rec.calibration_warnings {
            outln!("  calibration warning   {w}");
        }
        if let Some(t) = &rec.training {
            outln!(
                "  cnn training          {} steps in {:.1} s ({:.2} s per step)",
                t.steps,
                t.seconds,
                t.seconds_per_step
            );
        }
        outln!(
            "  reconstruction        {} ({}, {:.1} s per frame, {:.1} s of it the heights)",
            rec.store.display(),
            rec.method,
            rec.seconds_per_frame,
            rec.height_seconds_per_frame
        );
        for p in &rec.previews {
            outln!("  preview               {}", p.display());
        }
        if let Some(g) = &rec.gauge {
            for b in &g.gauge_blocks {
                let what = if b.nominal_mm == 0.0 {
                    "background      ".to_string()
                } else {
                    format!("gauge block {:.3}", b.nominal_mm)
                };
                outln!(
                    "  {what} mm   accuracy {:>5.1} um, precision {:>5.1} um",
                    b.accuracy_um,
                    b.precision_um
                );
            }
            let ds = rec.downsample;
            let paper = match recon::evaluate::paper_table_s1(ds) {
                Some((a, p)) => format!("paper at {ds}x: {a} / {p}"),
                None => format!("the paper has no {ds}x column"),
            };
            outln!(
                "  Table S1 (mean)       accuracy {:.1} um, precision {:.1} um ({paper})",
                g.mean_accuracy_um,
                g.mean_precision_um
            );
        }
        if let Some((g, _)) = &rec.network_alone {
            outln!(
                "  network alone         accuracy {:.1} um, precision {:.1} um (before the registration refinement)",
                g.mean_accuracy_um,
                g.mean_precision_um
            );
        }
        if !rec.peers.is_empty() {
            print_peers(rec);
        }
    }
    Ok(())
}

/// The reconstruction and the OpenCV peer side by side on the last gauge snapshot.
fn print_peers(rec: &host::demo::instrument::DemoReconstruction) {
    let mut t = super::out::table([
        "method (last snapshot)",
        "acc um",
        "prec um",
        "robust um",
        "cover %",
        "heights s",
        "MP/s",
    ]);
    let mp = |s: f64| {
        rec.peers.first().map_or(f64::NAN, |p| {
            p.megapixels_per_s * p.seconds_per_frame / s.max(1e-9)
        })
    };
    let mut rows: Vec<(String, &recon::evaluate::GaugeReport, f64, f64)> = Vec::new();
    if let Some(g) = &rec.gauge {
        rows.push((
            format!("mcam {} (calibrated)", rec.method),
            g,
            rec.height_seconds_per_frame,
            mp(rec.height_seconds_per_frame),
        ));
    }
    if let Some((g, s)) = &rec.network_alone {
        rows.push(("mcam cnn, network alone".into(), g, *s, mp(*s)));
    }
    for p in &rec.peers {
        rows.push((
            format!("OpenCV {} (true geometry)", p.method),
            &p.gauge,
            p.seconds_per_frame,
            p.megapixels_per_s,
        ));
    }
    for (name, g, s, m) in rows {
        t.add_row([
            name,
            format!("{:.1}", g.mean_accuracy_um),
            format!("{:.1}", g.mean_precision_um),
            format!("{:.1}", g.mean_robust_precision_um),
            format!("{:.1}", g.coverage * 100.0),
            format!("{s:.2}"),
            format!("{m:.3}"),
        ]);
    }
    outln!("{t}");
}

fn run_synthetic(args: &Args) -> anyhow::Result<()> {
    if !(1..=54).contains(&args.cameras) {
        bail!("--cameras must be between 1 and 54, got {}", args.cameras);
    }
    let bytes = u64::from(args.cameras)
        * u64::from(args.width)
        * u64::from(args.height)
        * u64::from(args.frames);
    if bytes > 2 << 30 {
        bail!(
            "{} snapshots of {} x {} x {} pixels is {:.1} GB, more than the 2 GB the demo holds in memory",
            args.frames,
            args.cameras,
            args.width,
            args.height,
            bytes as f64 / 1e9
        );
    }
    if args.width == 0 || args.height == 0 || args.frames == 0 {
        bail!("--width, --height and --frames must be at least 1");
    }
    if !(0.0..1.0).contains(&args.bit_error_rate) {
        bail!(
            "--bit-error-rate must be in [0, 1), got {}",
            args.bit_error_rate
        );
    }
    let config = DemoConfig {
        stream: SynthConfig {
            cameras: args.cameras,
            width: args.width,
            height: args.height,
            rows_per_packet: 16,
            frames: args.frames,
            line_cycles: 2400,
            seed: args.seed,
        },
        faults: (args.bit_error_rate > 0.0).then(|| FaultConfig {
            bit_error_rate: args.bit_error_rate,
            ..FaultConfig::seeded(args.seed)
        }),
        link_bytes_per_s: 5.25e9,
        dma_buffer: 256 * 1024,
    };
    let report = link::run(&config).context("demo over the PCIe link model failed")?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    Ok(())
}

fn print_report(r: &DemoReport) {
    let d = &r.decoder;
    outln!(
        "MCAM link demo: {} cameras x {} snapshots over the PCIe link model",
        r.cameras,
        r.snapshots
    );
    outln!("  bytes on the link     {:>12}", r.bytes);
    outln!(
        "  decoded at            {:>12.2} GB/s (wall time, both ends on this machine)",
        r.bytes_per_s / 1e9
    );
    outln!(
        "  camera frames         {:>12} complete, {} incomplete",
        r.frames_complete,
        r.frames_incomplete
    );
    outln!("  packets delivered     {:>12}", d.packets);
    outln!(
        "  problems              {:>12} (bad headers {}, bad payload CRC {}, truncated {}, missing {}, duplicates {}, reordered {})",
        d.problems(),
        d.bad_headers,
        d.bad_payload_crc,
        d.truncated,
        d.seq_missing,
        d.duplicates,
        d.reordered
    );
    if let Some(f) = &r.faults {
        outln!(
            "  injected bit flips    {:>12} in {} buffers",
            f.bits_flipped,
            f.buffers_corrupted
        );
    }
    outln!("  ring overflows        {:>12}", r.ring.buffers_overwritten);
}
