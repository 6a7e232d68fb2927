//! The options of `mcam reconstruct` as one clap struct, shared by the command and the Python
//! package (`mcam.reconstruct(..., **options)` passes its keywords through the same parser), and
//! what they resolve to: the stage, the method, the calibration and the previews.

use std::path::{Path, PathBuf};

use clap::Args;
use recon::calibration::Calibration;
use recon::cnn::net::{Input, Norm};
use recon::cnn::train::{Light, Rejection, TrainConfig};
use recon::cnn::views::Registration;
use recon::direct::DirectConfig;

use super::choices::{CmapArg, FormatArg, InputArg, LightArg, MethodArg, NormArg, RegistrationArg};
use super::figure::HeightStyle;
use super::part::Create;
use super::preview::Previews;
use super::{CnnOptions, FrameSet, Method, Stage};
use crate::store::output::Overwrite;

/// Options that cannot be used as given, or a calibration that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum OptionsError {
    /// An option's value (the message names the option).
    #[error("{0}")]
    Invalid(String),
    /// The options as words did not parse (clap's message, naming the option).
    #[error("{0}")]
    Parse(String),
    /// The calibration file could not be read.
    #[error("cannot read {}", path.display())]
    Read {
        /// The calibration file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The calibration file is not a calibration.
    #[error("calibration {}", path.display())]
    Calibration {
        /// The calibration file.
        path: PathBuf,
        /// Why.
        #[source]
        source: recon::calibration::check::InvalidCalibration,
    },
}

fn invalid<T>(message: impl Into<String>) -> Result<T, OptionsError> {
    Err(OptionsError::Invalid(message.into()))
}

/// Frames as `A..B` (half open) or `a,b,c`, the value of `flag` (named in the errors).
pub fn parse_frames(s: &str, flag: &str) -> Result<Vec<u64>, OptionsError> {
    let number = |f: &str| {
        f.trim()
            .parse::<u64>()
            .map_err(|_| OptionsError::Invalid(format!("`{f}` in {flag} is not a frame number")))
    };
    if let Some((a, b)) = s.split_once("..") {
        let (a, b) = (number(a)?, number(b)?);
        if b <= a {
            return invalid(format!("{flag} {s} is empty"));
        }
        return Ok((a..b).collect());
    }
    s.split(',').map(number).collect()
}

/// `LO,HI`, finite, LO below HI.
pub fn parse_clim(s: &str) -> Result<(f64, f64), String> {
    let parsed = s
        .split_once(',')
        .and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?)));
    match parsed {
        Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo < hi => Ok((lo, hi)),
        Some(_) => Err(format!("`{s}`: LO must be below HI, both finite")),
        None => Err(format!("`{s}` is not LO,HI in mm (e.g. -0.5,1.5)")),
    }
}

/// Every option of `mcam reconstruct` but the run, `--calibration`, `--out` and `--json`.
#[derive(Debug, Clone, Args)]
pub struct ReconstructOptions {
    /// Method: `cnn` (train the height network on the run, or apply `--model`, then infer every
    /// frame) or `direct` (per-frame height search).
    #[arg(long, value_enum, default_value_t = MethodArg::Cnn)]
    pub method: MethodArg,
    /// Apply this trained network (from `--save-model`) instead of training one.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Save the trained network here (burnpack), for later runs' `--model`.
    #[arg(long)]
    pub save_model: Option<PathBuf>,
    /// Frames to train on: `A..B` or a comma list (default: up to 16 spread over the run).
    #[arg(long)]
    pub train_frames: Option<String>,
    /// Training steps.
    #[arg(long, default_value_t = 300)]
    pub steps: usize,
    /// How the sample was lit: `reflection` (gauge blocks, insects) or `transmission`
    /// (back-lit zebrafish: high-pass input, training on patches with organisms).
    #[arg(long, value_enum, default_value_t = LightArg::Reflection)]
    pub light: LightArg,
    /// Where the network normalizes over the batch: `encoder` (default), `batch` (every block,
    /// the reference's layout; compresses heights with small batches) or `none`.
    #[arg(long, value_enum, default_value_t = NormArg::Encoder)]
    pub norm: NormArg,
    /// What the network sees of each camera: `sweep` (its RGB and a plane-sweep cost volume,
    /// its disagreement with its row neighbours at 25 heights from -0.4 to 2.0 mm; beyond the
    /// paper, and the default), `rgb` (the paper's input: its RGB and its neighbours'
    /// resampled as if flat) or `high-pass` (the paper's layout, each colour plane normalized
    /// by its local mean and contrast).
    #[arg(long, value_enum)]
    pub input: Option<InputArg>,
    /// What the registration compares, every round: `high-pass` or `intensity` (RGB with the
    /// cameras' gains divided out, the paper's choice for transmission). Default: `high-pass`.
    #[arg(long, value_enum)]
    pub registration: Option<RegistrationArg>,
    /// Train only on patches where organisms are: at least 10 % of the patch darker than
    /// 130/255 (the reference's patch rejection, for sparse organisms on a bright background).
    #[arg(long)]
    pub organism_patches: bool,
    /// Encoder-decoder levels (the reference uses 4 at 2x and 5 at 1x; on the simulator's gauge
    /// blocks, 300 steps, those were less accurate than 3).
    #[arg(long, default_value_t = 3)]
    pub depth: usize,
    /// Training crop side, camera pixels (a multiple of 2^depth).
    #[arg(long, default_value_t = 64)]
    pub patch: usize,
    /// Weight of the height consistency between views, every round (default: the light's).
    #[arg(long, allow_hyphen_values = true)]
    pub lambda_height: Option<f64>,
    /// Weight of the background support (heights pulled to 0 where the input is bright),
    /// every round (default: the light's; 0 turns it off).
    #[arg(long, allow_hyphen_values = true)]
    pub lambda_support: Option<f64>,
    /// Weight of the heights' total variation in each training crop (steps capped at
    /// 0.1 mm), every round (default 0: off, as in the paper).
    #[arg(long, allow_hyphen_values = true)]
    pub lambda_smooth: Option<f64>,
    /// Run the network on the GPU (a build with `--features wgpu`).
    #[arg(long)]
    pub gpu: bool,
    /// With `--gpu`, accept a software adapter (a renderer on the CPU, such as llvmpipe)
    /// where no GPU is; refused otherwise, as it runs the network far slower than the CPU.
    #[arg(long, requires = "gpu")]
    pub gpu_allow_software: bool,
    /// `cnn`: register the network's heights to the views within this many mm of them (a
    /// local sweep of `direct`'s cost, its confidence and Lucas-Kanade steps); 0 keeps the
    /// network's heights as they are.
    #[arg(long, default_value_t = crate::reconstruction::CNN_REFINE_MM)]
    pub refine_mm: f64,
    /// Write PNG previews (composite, height with a scale bar) here.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// The height previews' colormap.
    #[arg(long, value_enum, default_value_t = CmapArg::Turbo, requires = "png")]
    pub cmap: CmapArg,
    /// The height previews' colour range `LO,HI` in mm (default: the first frame's 1st..99th
    /// percentile, kept for every frame).
    #[arg(long, value_parser = parse_clim, allow_hyphen_values = true, requires = "png")]
    pub clim: Option<(f64, f64)>,
    /// Lowest height searched by `direct`, mm.
    #[arg(long, default_value_t = -0.4, allow_hyphen_values = true)]
    pub h_min: f64,
    /// Highest height searched by `direct`, mm.
    #[arg(long, default_value_t = 2.0)]
    pub h_max: f64,
    /// Step between the heights `direct` tries, mm.
    #[arg(long, default_value_t = DirectConfig::default().step)]
    pub step_mm: f64,
    /// `direct`'s aggregation window radius, composite pixels (its smoothness prior; default
    /// 6 at 4x, scaled to the same millimetres at finer readouts).
    #[arg(long)]
    pub window: Option<usize>,
    /// `direct`'s high-pass normalization radius, camera pixels (default 4 at 4x, scaled).
    #[arg(long)]
    pub high_pass: Option<usize>,
    /// `direct`'s Lucas-Kanade refinements of each height after the sweep (0: the parabola's
    /// only; default 3).
    #[arg(long)]
    pub refinements: Option<usize>,
    /// Replace the output if it exists (only a store or an empty directory is replaced).
    #[arg(long, conflicts_with_all = ["shard", "frames", "resume"])]
    pub force: bool,
    /// Only make the output with room for every frame, writing none (training the CNN first
    /// and saving it with `--save-model`, unless `--model` is given); then `--shard` or
    /// `--frames` processes, each writing its own frames, fill it (`mcam slurm` does this).
    #[arg(long, conflicts_with_all = ["shard", "frames", "resume", "png"])]
    pub prepare: bool,
    /// Reconstruct shard I of N (from 0: `2/3`), N contiguous shards of the run's frames, into
    /// an output made by `--prepare`.
    #[arg(long, value_parser = crate::reconstruction::FrameSet::parse_shard, conflicts_with = "frames")]
    pub shard: Option<crate::reconstruction::FrameSet>,
    /// Reconstruct frames A..B (half open) into an output made by `--prepare`.
    #[arg(long)]
    pub frames: Option<String>,
    /// Into an existing output, reconstruct only the frames (of `--shard`, `--frames`, or all)
    /// not yet marked done: an interrupted reconstruction, or a cancelled shard, continues.
    #[arg(long)]
    pub resume: bool,
    /// The output's layout: `ome`, OME-Zarr images of the height and the composite (axes,
    /// units, pyramids, compressed; napari's and xarray's readers open them), or `plain`,
    /// every array at the root as earlier versions wrote (float32 composite, uncompressed).
    #[arg(long, value_enum, default_value_t = FormatArg::Ome, conflicts_with_all = ["shard", "frames", "resume"])]
    pub format: FormatArg,
}

/// What [`ReconstructOptions`] come to for one run.
#[derive(Debug)]
pub struct Resolved {
    /// What this process does to the output.
    pub stage: Stage,
    /// The height method, its windows set for the calibration's readout.
    pub method: Method,
    /// The calibration, read and parsed (checked when the reconstruction starts).
    pub calibration: Calibration,
    /// The previews asked for.
    pub previews: Option<Previews>,
}

impl Default for ReconstructOptions {
    /// The command's defaults (no option given).
    fn default() -> Self {
        Self::from_words(std::iter::empty::<String>())
            .unwrap_or_else(|e| unreachable!("the defaults of mcam reconstruct parse: {e}"))
    }
}

impl ReconstructOptions {
    /// The options from command-line words (`["--method", "direct", "--h-max=1.5"]`), through
    /// the command's own parser: its checks, defaults and messages.
    pub fn from_words<I, S>(words: I) -> Result<Self, OptionsError>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<str>,
    {
        crate::words::parse("reconstruct", words).map_err(OptionsError::Parse)
    }

    /// How a new output is made.
    fn create(&self, overwrite: Overwrite) -> Create {
        Create {
            overwrite,
            layout: self.format.into(),
        }
    }

    /// What this process does to the output.
    pub fn stage(&self) -> Result<Stage, OptionsError> {
        let overwrite = Overwrite::from_force(self.force);
        if self.prepare {
            return Ok(Stage::Prepare(self.create(overwrite)));
        }
        let set = match (&self.shard, &self.frames) {
            (Some(s), _) => s.clone(),
            (None, Some(f)) => {
                if !f.contains("..") {
                    return invalid(format!("--frames {f} is not a range A..B"));
                }
                // The frame-list parser the other verbs use; a range comes back ascending.
                let frames = parse_frames(f, "--frames")?;
                match (frames.first(), frames.last()) {
                    (Some(&a), Some(&b)) => FrameSet::Range(a..b + 1),
                    _ => return invalid(format!("--frames {f} is empty")),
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

    /// The previews asked for (`--png`, `--cmap`, `--clim`).
    pub fn previews(&self) -> Option<Previews> {
        self.png.as_ref().map(|dir| Previews {
            dir: dir.clone(),
            style: HeightStyle {
                cmap: self.cmap.into(),
                clim: self.clim,
            },
        })
    }

    /// The method the options ask for (checked), without the readout-dependent windows.
    fn method(&self) -> Result<Method, OptionsError> {
        Ok(match self.method {
            MethodArg::Direct => {
                if !(self.h_min.is_finite() && self.h_max.is_finite() && self.h_max > self.h_min) {
                    return invalid("--h-min must be below --h-max");
                }
                if !(self.step_mm.is_finite() && self.step_mm > 0.0) {
                    return invalid(format!("--step-mm must be positive, got {}", self.step_mm));
                }
                if (self.h_max - self.h_min) / self.step_mm > 10_000.0 {
                    return invalid(format!(
                        "--step-mm {} makes more than 10000 heights to try",
                        self.step_mm
                    ));
                }
                if [self.window, self.high_pass]
                    .iter()
                    .flatten()
                    .any(|&r| r == 0 || r > 256)
                {
                    return invalid("--window and --high-pass must be 1 to 256 pixels");
                }
                if self.refinements.is_some_and(|r| r > 10) {
                    return invalid("--refinements must be 0 to 10");
                }
                let d = DirectConfig::default();
                Method::Direct(DirectConfig {
                    h_min: self.h_min,
                    h_max: self.h_max,
                    step: self.step_mm,
                    refinements: self.refinements.unwrap_or(d.refinements),
                    ..d
                })
            }
            MethodArg::Cnn => {
                if self.steps == 0 {
                    return invalid("--steps must be at least 1");
                }
                if !(1..=7).contains(&self.depth) {
                    return invalid(format!("--depth must be 1 to 7, got {}", self.depth));
                }
                let light = Light::from(self.light);
                let mut train = TrainConfig {
                    patch: self.patch,
                    ..TrainConfig::for_light(light)
                }
                .with_steps(self.steps);
                train.net.norm = Norm::from(self.norm);
                train.net.depth = self.depth;
                if let Some(i) = self.input {
                    train.net.input = Input::from(i);
                }
                let registration = self.registration.map(Registration::from);
                if self.organism_patches {
                    train.rejection = Some(Rejection::reference());
                }
                for (name, value) in [
                    ("--lambda-height", self.lambda_height),
                    ("--lambda-support", self.lambda_support),
                    ("--lambda-smooth", self.lambda_smooth),
                ] {
                    if let Some(v) = value
                        && !(v.is_finite() && v >= 0.0)
                    {
                        return invalid(format!("{name} must be a number 0 or more, got {v}"));
                    }
                }
                for r in &mut train.rounds {
                    if let Some(reg) = registration {
                        r.registration = reg;
                    }
                    if let Some(v) = self.lambda_height {
                        r.weights.lambda_height = v;
                    }
                    if let Some(v) = self.lambda_support {
                        r.weights.lambda_support = v;
                    }
                    if let Some(v) = self.lambda_smooth {
                        r.weights.lambda_smooth = v;
                    }
                }
                if !(self.refine_mm.is_finite() && (0.0..=5.0).contains(&self.refine_mm)) {
                    return invalid(format!(
                        "--refine-mm must be 0 to 5 mm, got {}",
                        self.refine_mm
                    ));
                }
                Method::Cnn(CnnOptions {
                    model: self.model.clone(),
                    save_model: self.save_model.clone(),
                    train,
                    train_frames: self
                        .train_frames
                        .as_deref()
                        .map(|s| parse_frames(s, "--train-frames"))
                        .transpose()?,
                    gpu: self.gpu,
                    gpu_allow_software: self.gpu_allow_software,
                    refine_mm: (self.refine_mm > 0.0).then_some(self.refine_mm),
                })
            }
        })
    }

    /// Everything the options ask for, with the calibration read from `calibration` and the
    /// direct method's windows set for its readout.
    pub fn resolve(&self, calibration: &Path) -> Result<Resolved, OptionsError> {
        let stage = self.stage()?;
        let mut method = self.method()?;
        let text = std::fs::read_to_string(calibration).map_err(|source| OptionsError::Read {
            path: calibration.to_path_buf(),
            source,
        })?;
        let cal = Calibration::parse(&text).map_err(|source| OptionsError::Calibration {
            path: calibration.to_path_buf(),
            source,
        })?;
        if let Method::Direct(cfg) = &mut method {
            let d = DirectConfig::for_readout(cal.instrument.downsample);
            cfg.window = self.window.unwrap_or(d.window);
            cfg.high_pass = self.high_pass.unwrap_or(d.high_pass);
        }
        Ok(Resolved {
            stage,
            method,
            calibration: cal,
            previews: self.previews(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::{ReconstructOptions, parse_frames};
    use crate::reconstruction::choices::MethodArg;

    #[test]
    fn frame_ranges_and_lists() {
        assert_eq!(parse_frames("2..5", "--f").ok(), Some(vec![2, 3, 4]));
        assert_eq!(parse_frames("7, 1,3", "--f").ok(), Some(vec![7, 1, 3]));
        let e = parse_frames("3..3", "--frames")
            .err()
            .map(|e| e.to_string());
        assert_eq!(e.as_deref(), Some("--frames 3..3 is empty"));
        let e = parse_frames("1,x", "--frames").err().map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("`x` in --frames")));
    }

    #[test]
    fn words_go_through_the_command_s_parser() {
        let d = ReconstructOptions::default();
        assert_eq!(d.method, MethodArg::Cnn);
        assert_eq!(d.steps, 300);
        assert!((d.h_min + 0.4).abs() < 1e-12);
        let o = ReconstructOptions::from_words(["--method", "direct", "--h-max=1.5"]);
        let o = o.unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(o.method, MethodArg::Direct);
        assert!((o.h_max - 1.5).abs() < 1e-12);
        let e = ReconstructOptions::from_words(["--method", "magic"])
            .err()
            .map(|e| e.to_string());
        assert!(
            e.as_deref()
                .is_some_and(|e| e.contains("magic") && e.contains("--method")),
            "{e:?}"
        );
        let e = ReconstructOptions::from_words(["--cmap", "viridis"])
            .err()
            .map(|e| e.to_string());
        assert!(e.as_deref().is_some_and(|e| e.contains("--png")), "{e:?}");
        let e = ReconstructOptions::from_words(["--nonsense"])
            .err()
            .map(|e| e.to_string());
        assert!(
            e.as_deref().is_some_and(|e| e.contains("--nonsense")),
            "{e:?}"
        );
    }
}
