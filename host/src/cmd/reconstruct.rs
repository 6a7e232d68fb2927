//! `mcam reconstruct`: height maps and composites of every frame of a run.

use std::path::PathBuf;

use super::choices::{InputArg, LightArg, MethodArg, NormArg, RegistrationArg};
use anyhow::{Context, bail};
use clap::Args;
use host::reconstruction::{CnnOptions, FrameSet, Method, Stage};
use recon::calibration::Calibration;
use recon::cnn::net::{Input, Norm};
use recon::cnn::train::{Light, Rejection, TrainConfig};
use recon::cnn::views::Registration;
use recon::direct::DirectConfig;

/// Options of `mcam reconstruct`.
#[derive(Debug, Args)]
pub struct ReconstructArgs {
    /// The acquisition to reconstruct.
    pub(crate) run: PathBuf,
    /// Calibration from `mcam calibrate`.
    #[arg(long)]
    pub(crate) calibration: PathBuf,
    /// Output store (a new directory).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Method: `cnn` (train the height network on the run, or apply `--model`, then infer every
    /// frame) or `direct` (per-frame height search).
    #[arg(long, value_enum, default_value_t = MethodArg::Cnn)]
    pub(crate) method: MethodArg,
    /// Apply this trained network (from `--save-model`) instead of training one.
    #[arg(long)]
    pub(crate) model: Option<PathBuf>,
    /// Save the trained network here (burnpack), for later runs' `--model`.
    #[arg(long)]
    pub(crate) save_model: Option<PathBuf>,
    /// Frames to train on: `A..B` or a comma list (default: up to 16 spread over the run).
    #[arg(long)]
    train_frames: Option<String>,
    /// Training steps.
    #[arg(long, default_value_t = 300)]
    steps: usize,
    /// How the sample was lit: `reflection` (gauge blocks, insects) or `transmission`
    /// (back-lit zebrafish: high-pass input, training on patches with organisms).
    #[arg(long, value_enum, default_value_t = LightArg::Reflection)]
    light: LightArg,
    /// Where the network normalizes over the batch: `encoder` (default), `batch` (every block,
    /// the reference's layout; compresses heights with small batches) or `none`.
    #[arg(long, value_enum, default_value_t = NormArg::Encoder)]
    norm: NormArg,
    /// What the network sees of each camera: `sweep` (its RGB and a plane-sweep cost volume,
    /// its disagreement with its row neighbours at 25 heights from -0.4 to 2.0 mm; beyond the
    /// paper, and the default), `rgb` (the paper's input: its RGB and its neighbours'
    /// resampled as if flat) or `high-pass` (the paper's layout, each colour plane normalized
    /// by its local mean and contrast).
    #[arg(long, value_enum)]
    input: Option<InputArg>,
    /// What the registration compares, every round: `high-pass` or `intensity` (RGB with the
    /// cameras' gains divided out, the paper's choice for transmission). Default: `high-pass`.
    #[arg(long, value_enum)]
    registration: Option<RegistrationArg>,
    /// Train only on patches where organisms are: at least 10 % of the patch darker than
    /// 130/255 (the reference's patch rejection, for sparse organisms on a bright background).
    #[arg(long)]
    organism_patches: bool,
    /// Encoder-decoder levels (the reference uses 4 at 2x and 5 at 1x; on the simulator's gauge
    /// blocks, 300 steps, those were less accurate than 3).
    #[arg(long, default_value_t = 3)]
    depth: usize,
    /// Training crop side, camera pixels (a multiple of 2^depth).
    #[arg(long, default_value_t = 64)]
    patch: usize,
    /// Weight of the height consistency between views, every round (default: the light's).
    #[arg(long, allow_hyphen_values = true)]
    lambda_height: Option<f64>,
    /// Weight of the background support (heights pulled to 0 where the input is bright),
    /// every round (default: the light's; 0 turns it off).
    #[arg(long, allow_hyphen_values = true)]
    lambda_support: Option<f64>,
    /// Weight of the heights' total variation in each training crop (steps capped at
    /// 0.1 mm), every round (default 0: off, as in the paper).
    #[arg(long, allow_hyphen_values = true)]
    lambda_smooth: Option<f64>,
    /// Run the network on the GPU (a build with `--features wgpu`).
    #[arg(long)]
    gpu: bool,
    /// With `--gpu`, accept a software adapter (a renderer on the CPU, such as llvmpipe)
    /// where no GPU is; refused otherwise, as it runs the network far slower than the CPU.
    #[arg(long, requires = "gpu")]
    gpu_allow_software: bool,
    /// `cnn`: register the network's heights to the views within this many mm of them (a
    /// local sweep of `direct`'s cost, its confidence and Lucas-Kanade steps); 0 keeps the
    /// network's heights as they are.
    #[arg(long, default_value_t = host::reconstruction::CNN_REFINE_MM)]
    refine_mm: f64,
    /// Write PNG previews (composite, height with a scale bar) here.
    #[arg(long)]
    pub(crate) png: Option<PathBuf>,
    /// The height previews' colormap.
    #[arg(long, value_enum, default_value_t = CmapArg::Turbo, requires = "png")]
    pub(crate) cmap: CmapArg,
    /// The height previews' colour range `LO,HI` in mm (default: the first frame's 1st..99th
    /// percentile, kept for every frame).
    #[arg(long, value_parser = parse_clim, allow_hyphen_values = true, requires = "png")]
    pub(crate) clim: Option<(f64, f64)>,
    /// Lowest height searched by `direct`, mm.
    #[arg(long, default_value_t = -0.4, allow_hyphen_values = true)]
    h_min: f64,
    /// Highest height searched by `direct`, mm.
    #[arg(long, default_value_t = 2.0)]
    h_max: f64,
    /// Step between the heights `direct` tries, mm.
    #[arg(long, default_value_t = DirectConfig::default().step)]
    step_mm: f64,
    /// `direct`'s aggregation window radius, composite pixels (its smoothness prior; default
    /// 6 at 4x, scaled to the same millimetres at finer readouts).
    #[arg(long)]
    window: Option<usize>,
    /// `direct`'s high-pass normalization radius, camera pixels (default 4 at 4x, scaled).
    #[arg(long)]
    high_pass: Option<usize>,
    /// `direct`'s Lucas-Kanade refinements of each height after the sweep (0: the parabola's
    /// only; default 3).
    #[arg(long)]
    refinements: Option<usize>,
    /// Print the report as JSON.
    #[arg(long)]
    pub(crate) json: bool,
    /// Replace the output if it exists (only a store or an empty directory is replaced).
    #[arg(long, conflicts_with_all = ["shard", "frames", "resume"])]
    pub(crate) force: bool,
    /// Only make the output with room for every frame, writing none (training the CNN first
    /// and saving it with `--save-model`, unless `--model` is given); then `--shard` or
    /// `--frames` processes, each writing its own frames, fill it (`mcam slurm` does this).
    #[arg(long, conflicts_with_all = ["shard", "frames", "resume", "png"])]
    pub(crate) prepare: bool,
    /// Reconstruct shard I of N (from 0: `2/3`), N contiguous shards of the run's frames, into
    /// an output made by `--prepare`.
    #[arg(long, value_parser = host::reconstruction::FrameSet::parse_shard, conflicts_with = "frames")]
    pub(crate) shard: Option<host::reconstruction::FrameSet>,
    /// Reconstruct frames A..B (half open) into an output made by `--prepare`.
    #[arg(long)]
    pub(crate) frames: Option<String>,
    /// Into an existing output, reconstruct only the frames (of `--shard`, `--frames`, or all)
    /// not yet marked done: an interrupted reconstruction, or a cancelled shard, continues.
    #[arg(long)]
    pub(crate) resume: bool,
    /// The output's layout: `ome`, OME-Zarr images of the height and the composite (axes,
    /// units, pyramids, compressed; napari's and xarray's readers open them), or `plain`,
    /// every array at the root as earlier versions wrote (float32 composite, uncompressed).
    #[arg(long, value_enum, default_value_t = FormatArg::Ome, conflicts_with_all = ["shard", "frames", "resume"])]
    pub(crate) format: FormatArg,
}

/// `--cmap`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum CmapArg {
    /// Turbo (the paper's height maps).
    Turbo,
    /// Viridis.
    Viridis,
}

/// `LO,HI`, finite, LO below HI.
fn parse_clim(s: &str) -> Result<(f64, f64), String> {
    let parsed = s
        .split_once(',')
        .and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?)));
    match parsed {
        Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo < hi => Ok((lo, hi)),
        Some(_) => Err(format!("`{s}`: LO must be below HI, both finite")),
        None => Err(format!("`{s}` is not LO,HI in mm (e.g. -0.5,1.5)")),
    }
}

/// `--format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum FormatArg {
    /// OME-Zarr 0.5 images (`mcam-recon/2`).
    Ome,
    /// Every array at the root (`mcam-recon/1`).
    Plain,
}

impl ReconstructArgs {
    /// How a new output is made.
    fn create(
        &self,
        overwrite: host::store::output::Overwrite,
    ) -> host::reconstruction::part::Create {
        host::reconstruction::part::Create {
            overwrite,
            layout: match self.format {
                FormatArg::Ome => host::reconstruction::ome::Layout::Ome,
                FormatArg::Plain => host::reconstruction::ome::Layout::Plain,
            },
        }
    }

    /// What this process does to the output.
    fn stage(&self) -> anyhow::Result<Stage> {
        let overwrite = host::store::output::Overwrite::from_force(self.force);
        if self.prepare {
            return Ok(Stage::Prepare(self.create(overwrite)));
        }
        let set = match (&self.shard, &self.frames) {
            (Some(s), _) => s.clone(),
            (None, Some(f)) => {
                if !f.contains("..") {
                    bail!("--frames {f} is not a range A..B");
                }
                // The frame-list parser the other verbs use; a range comes back ascending.
                let frames = super::frames_arg::parse_frames(f, "--frames")?;
                match (frames.first(), frames.last()) {
                    (Some(&a), Some(&b)) => FrameSet::Range(a..b + 1),
                    _ => bail!("--frames {f} is empty"),
                }
            }
            (None, None) if self.resume => FrameSet::All,
            (None, None) => return Ok(Stage::Whole(self.create(overwrite))),
        };
        Ok(Stage::Frames {
            set,
            resume: self.resume,
        })
    }
}

/// The method the options ask for, and the calibration (read and checked), with the direct
/// method's windows set for its readout.
pub(crate) fn method_of(args: &ReconstructArgs) -> anyhow::Result<(Method, Calibration)> {
    let method = match args.method {
        MethodArg::Direct => {
            if !(args.h_min.is_finite() && args.h_max.is_finite() && args.h_max > args.h_min) {
                bail!("--h-min must be below --h-max");
            }
            if !(args.step_mm.is_finite() && args.step_mm > 0.0) {
                bail!("--step-mm must be positive, got {}", args.step_mm);
            }
            if (args.h_max - args.h_min) / args.step_mm > 10_000.0 {
                bail!(
                    "--step-mm {} makes more than 10000 heights to try",
                    args.step_mm
                );
            }
            if [args.window, args.high_pass]
                .iter()
                .flatten()
                .any(|&r| r == 0 || r > 256)
            {
                bail!("--window and --high-pass must be 1 to 256 pixels");
            }
            // The windows' defaults depend on the readout, known from the calibration below.
            if args.refinements.is_some_and(|r| r > 10) {
                bail!("--refinements must be 0 to 10");
            }
            let d = DirectConfig::default();
            Method::Direct(DirectConfig {
                h_min: args.h_min,
                h_max: args.h_max,
                step: args.step_mm,
                refinements: args.refinements.unwrap_or(d.refinements),
                ..d
            })
        }
        MethodArg::Cnn => {
            if args.steps == 0 {
                bail!("--steps must be at least 1");
            }
            if !(1..=7).contains(&args.depth) {
                bail!("--depth must be 1 to 7, got {}", args.depth);
            }
            let light = Light::from(args.light);
            let norm = Norm::from(args.norm);
            let mut train = TrainConfig {
                patch: args.patch,
                ..TrainConfig::for_light(light)
            }
            .with_steps(args.steps);
            train.net.norm = norm;
            train.net.depth = args.depth;
            if let Some(i) = args.input {
                train.net.input = Input::from(i);
            }
            let registration = args.registration.map(Registration::from);
            if args.organism_patches {
                train.rejection = Some(Rejection::reference());
            }
            for (name, value) in [
                ("--lambda-height", args.lambda_height),
                ("--lambda-support", args.lambda_support),
                ("--lambda-smooth", args.lambda_smooth),
            ] {
                if let Some(v) = value
                    && !(v.is_finite() && v >= 0.0)
                {
                    bail!("{name} must be a number 0 or more, got {v}");
                }
            }
            for r in &mut train.rounds {
                if let Some(reg) = registration {
                    r.registration = reg;
                }
                if let Some(v) = args.lambda_height {
                    r.weights.lambda_height = v;
                }
                if let Some(v) = args.lambda_support {
                    r.weights.lambda_support = v;
                }
                if let Some(v) = args.lambda_smooth {
                    r.weights.lambda_smooth = v;
                }
            }
            Method::Cnn(CnnOptions {
                model: args.model.clone(),
                save_model: args.save_model.clone(),
                train,
                train_frames: args
                    .train_frames
                    .as_deref()
                    .map(|s| super::frames_arg::parse_frames(s, "--train-frames"))
                    .transpose()?,
                gpu: args.gpu,
                gpu_allow_software: args.gpu_allow_software,
                refine_mm: if !(args.refine_mm.is_finite() && (0.0..=5.0).contains(&args.refine_mm))
                {
                    bail!("--refine-mm must be 0 to 5 mm, got {}", args.refine_mm);
                } else {
                    (args.refine_mm > 0.0).then_some(args.refine_mm)
                },
            })
        }
    };
    let text = std::fs::read_to_string(&args.calibration)
        .with_context(|| format!("cannot read {}", args.calibration.display()))?;
    let cal = Calibration::parse(&text)
        .with_context(|| format!("calibration {}", args.calibration.display()))?;
    let mut method = method;
    if let Method::Direct(cfg) = &mut method {
        let d = DirectConfig::for_readout(cal.instrument.downsample);
        cfg.window = args.window.unwrap_or(d.window);
        cfg.high_pass = args.high_pass.unwrap_or(d.high_pass);
    }
    Ok((method, cal))
}

/// Run `mcam reconstruct`.
pub fn run(args: &ReconstructArgs) -> anyhow::Result<()> {
    let stage = args.stage()?;
    let (method, cal) = method_of(args)?;
    let previews = args
        .png
        .as_ref()
        .map(|dir| host::reconstruction::preview::Previews {
            dir: dir.clone(),
            style: host::reconstruction::figure::HeightStyle {
                cmap: match args.cmap {
                    CmapArg::Turbo => host::reconstruction::figure::Colormap::Turbo,
                    CmapArg::Viridis => host::reconstruction::figure::Colormap::Viridis,
                },
                clim: args.clim,
            },
        });
    // Progress on the terminal (indicatif draws nothing where stderr is not one), none with
    // --json: the training steps, then the frames, each with its rate and time left.
    let bar = if args.json {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(0)
    };
    let style = |what: &str| {
        indicatif::ProgressStyle::with_template(&format!(
            "{what} {{bar:30}} {{pos}}/{{len}} [{{elapsed_precise}}, {{eta}} left] {{per_sec}}"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
    };
    let mut shown = None;
    let r = host::reconstruction::reconstruct_stage(
        &args.run,
        &cal,
        &args.out,
        &stage,
        &method,
        previews.as_ref(),
        &mut |p| {
            use host::reconstruction::Progress;
            let (name, pos, len) = match p {
                Progress::Training { step, steps } => ("training", step as u64, steps as u64),
                Progress::Frame { done, total } => ("frames  ", done, total),
            };
            if shown != Some(name) {
                shown = Some(name);
                // Length and style first: a bar of length 0 draws full.
                bar.set_length(len);
                bar.set_style(style(name));
                bar.set_position(0);
                bar.reset_elapsed();
                bar.reset_eta();
            }
            bar.set_position(pos);
        },
    );
    bar.finish_and_clear();
    let r = r.with_context(|| format!("reconstruction of {}", args.run.display()))?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        if let Some(t) = &r.training {
            outln!(
                "trained {} steps on {} frames in {:.1} s ({:.3} s per step)",
                t.steps,
                t.frames.len(),
                t.seconds,
                t.seconds_per_step
            );
        }
        outln!(
            "{} frames ({}), composite {}x{} at {:.1} um, {:.2} s per frame ({:.2} MP/s; heights {:.2} s) -> {}",
            r.frames,
            r.method,
            r.composite.0,
            r.composite.1,
            r.pixel_um,
            r.seconds_per_frame,
            r.megapixels_per_s,
            r.height_seconds_per_frame,
            args.out.display()
        );
        for p in &r.previews {
            outln!("  preview {}", p.display());
        }
        if r.skipped > 0 {
            outln!("  {} frames skipped: marked done before", r.skipped);
        }
        if !r.finished {
            outln!(
                "  {} of {} frames done in {}",
                r.frames_done,
                r.store_frames,
                args.out.display()
            );
        }
    }
    Ok(())
}
