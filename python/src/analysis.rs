//! The analysis verbs on stores, as `mcam calibrate`, `reconstruct`, `evaluate` and `track`
//! run them: `reconstruct`'s, `evaluate`'s and `track`'s keyword options go through the
//! commands' own parsers ([`host::reconstruction::options::ReconstructOptions`],
//! [`host::evaluation::EvaluateOptions`], [`host::track::options::TrackFlags`]);
//! `calibrate`'s are typed arguments with the command's names and defaults. Long computations
//! release the GIL.

use std::path::{Path, PathBuf};

use clap::Args;
use host::evaluation::{EvaluateError, EvaluateOptions};
use host::reconstruction::options::{ReconstructOptions, Resolved, parse_frames};
use host::store::output::{FileClaim, Overwrite};
use host::track::options::{TrackFlags, TrackRunError};
use pyo3::prelude::*;

use crate::{bad_option, failed, to_py};

/// A Python progress callable `(stage, done, total)`, called from released-GIL code; the
/// first exception it raises stops the calls and is raised when the work returns.
struct Callback {
    f: Option<Py<PyAny>>,
    error: Option<PyErr>,
}

impl Callback {
    fn new(f: Option<Py<PyAny>>) -> Self {
        Self { f, error: None }
    }

    fn call(&mut self, stage: &str, done: u64, total: u64) {
        let Some(f) = &self.f else { return };
        if self.error.is_some() {
            return;
        }
        Python::attach(|py| {
            if let Err(e) = f.call1(py, (stage, done, total)) {
                self.error = Some(e);
            }
        });
    }

    /// The callable's exception, if it raised one.
    fn finish(self) -> PyResult<()> {
        self.error.map_or(Ok(()), Err)
    }
}

/// Calibrate from a snapshot of the flat target (`mcam calibrate`), write the calibration
/// (JSON) to `out` and return it as a dict.
///
/// `frame`: the snapshot (default the last); `raised` and `raised_mm`: the same target raised
/// on a stage, and its height; `photometric_only` with `calibration` (and `frames`, `"A..B"`
/// or `"a,b"`): refit only the photometry of an earlier calibration on a transmission-lit
/// video's background. `force` replaces `out`. `progress(stage, done, total)` is called
/// after each iteration of the fit.
#[pyfunction]
#[pyo3(signature = (target, out, *, frame=None, raised=None, raised_mm=None,
    photometric_only=false, calibration=None, frames=None, png=None, force=false, progress=None))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate<'py>(
    py: Python<'py>,
    target: PathBuf,
    out: PathBuf,
    frame: Option<u64>,
    raised: Option<PathBuf>,
    raised_mm: Option<f64>,
    photometric_only: bool,
    calibration: Option<PathBuf>,
    frames: Option<String>,
    png: Option<PathBuf>,
    force: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    if png.is_some() && photometric_only {
        return Err(bad_option(
            "png (the residual map) is for a geometric calibration, not photometric_only",
        ));
    }
    let claim = FileClaim::new(&out, Overwrite::from_force(force)).map_err(|e| failed(&e))?;
    if raised.is_some() != raised_mm.is_some() {
        return Err(bad_option("raised and raised_mm go together"));
    }
    if raised_mm.is_some_and(|h| !h.is_finite()) {
        return Err(bad_option("raised_mm must be a finite height in mm"));
    }
    let cal = if photometric_only {
        let Some(path) = calibration else {
            return Err(bad_option(
                "photometric_only needs calibration (the geometry to keep)",
            ));
        };
        if frame.is_some() || raised.is_some() {
            return Err(bad_option(
                "photometric_only takes frames, not frame or raised",
            ));
        }
        let frames = frames
            .as_deref()
            .map(|s| parse_frames(s, "frames"))
            .transpose()
            .map_err(|e| bad_option(e.to_string()))?;
        let geometry = read_calibration(&path)?;
        let mut callback = Callback::new(progress);
        let cal = py.detach(|| {
            host::reconstruction::calibrate_photometric_observed(
                &target,
                &geometry,
                frames.as_deref(),
                &mut |done, total| callback.call("background", done as u64, total as u64),
            )
        });
        callback.finish()?;
        cal
    } else {
        if frames.is_some() || calibration.is_some() {
            return Err(bad_option(
                "frames and calibration are for photometric_only",
            ));
        }
        let raised: Vec<(PathBuf, f64)> = raised.into_iter().zip(raised_mm).collect();
        let mut callback = Callback::new(progress);
        let cal = py.detach(|| {
            host::reconstruction::calibrate_observed(&target, frame, &raised, &mut |done, total| {
                callback.call("fitting", done as u64, total as u64);
            })
        });
        callback.finish()?;
        cal
    }
    .map_err(|e| failed(&e))?;
    let text = serde_json::to_string_pretty(&cal).map_err(|e| failed(&e))?;
    claim.publish(text.as_bytes()).map_err(|e| failed(&e))?;
    let mut value = serde_json::to_value(&cal).map_err(|e| failed(&e))?;
    if let Some(dir) = png {
        let figure = py
            .detach(|| host::reconstruction::calibrate::residual_png(&target, frame, &cal, &dir))
            .map_err(|e| failed(&e))?;
        value["residual_figure"] = serde_json::to_value(&figure).map_err(|e| failed(&e))?;
    }
    to_py(py, &value)
}

fn read_calibration(path: &Path) -> PyResult<recon::calibration::Calibration> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| crate::McamError::new_err(format!("cannot read {}: {e}", path.display())))?;
    recon::calibration::Calibration::parse(&text).map_err(|e| {
        crate::McamError::new_err(format!(
            "calibration {}: {}",
            path.display(),
            host::error_chain(&e)
        ))
    })
}

/// Reconstruct `run` with `calibration` into the store `out` (`mcam reconstruct`); returns the
/// report. `words` are the command's options (`["--method", "direct"]`, built by
/// `mcam.reconstruct`'s keywords); `progress(stage, done, total)` is called as training steps
/// and frames finish.
#[pyfunction]
#[pyo3(signature = (run, calibration, out, words, progress=None))]
pub fn reconstruct<'py>(
    py: Python<'py>,
    run: PathBuf,
    calibration: PathBuf,
    out: PathBuf,
    words: Vec<String>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let options = ReconstructOptions::from_words(&words).map_err(|e| bad_option(e.to_string()))?;
    let Resolved {
        stage,
        method,
        calibration: cal,
        previews,
    } = options.resolve(&calibration).map_err(|e| match e {
        host::reconstruction::options::OptionsError::Invalid(_)
        | host::reconstruction::options::OptionsError::Parse(_) => bad_option(e.to_string()),
        other => failed(&other),
    })?;
    let mut callback = Callback::new(progress);
    let report = py.detach(|| {
        host::reconstruction::reconstruct_stage(
            &run,
            &cal,
            &out,
            &stage,
            &method,
            previews.as_ref(),
            &mut |p| {
                use host::reconstruction::Progress;
                let (name, done, total) = match p {
                    Progress::Training { step, steps } => ("training", step as u64, steps as u64),
                    Progress::Frame { done, total } => ("frames", done, total),
                };
                callback.call(name, done, total);
            },
        )
    });
    let report = report.map_err(|e| failed(&e))?;
    callback.finish()?;
    to_py(py, &report)
}

/// The help of `mcam reconstruct`'s options (what `mcam.reconstruct` takes as keywords).
#[pyfunction]
pub fn reconstruct_help() -> String {
    let mut command = ReconstructOptions::augment_args(clap::Command::new(
        "mcam.reconstruct(run, calibration, out, **options)",
    ));
    command.render_long_help().to_string()
}

/// Score a reconstruction or tracks (`mcam evaluate PATH ...`): `words` are the command's
/// options (`--truth`, `--gauge-layout`, `--gauge-heights`, `--margin-mm`, `--png`,
/// `--match-mm`, `--no-align`) through its own parser; returns what `--json` prints, and
/// `warnings`.
#[pyfunction]
pub fn evaluate<'py>(
    py: Python<'py>,
    path: PathBuf,
    words: Vec<String>,
) -> PyResult<Bound<'py, PyAny>> {
    let options = EvaluateOptions::from_words(&words).map_err(|e| bad_option(e.to_string()))?;
    let mut warnings = Vec::new();
    let outcome = py
        .detach(|| host::evaluation::evaluate(&path, &options, &mut |w| warnings.push(w)))
        .map_err(|e| match e {
            EvaluateError::Options(m) => bad_option(m),
            other => failed(&other),
        })?;
    let mut json = outcome.to_json();
    json["warnings"] = serde_json::json!(warnings);
    to_py(py, &json)
}

/// `evaluate`'s options (`mcam evaluate --help`'s).
#[pyfunction]
pub fn evaluate_help() -> String {
    let mut command =
        EvaluateOptions::augment_args(clap::Command::new("mcam.evaluate(path, **options)"));
    command.render_long_help().to_string()
}

/// Find the organisms of the reconstruction `recon` in every snapshot, link and measure them
/// (`mcam track RECON --out OUT ...`): `words` are the command's options through its own
/// parser. Writes the tables, `summary.json`, the figures and any video into `out`; returns
/// the summary, with `warnings`.
#[pyfunction]
pub fn track<'py>(
    py: Python<'py>,
    recon: PathBuf,
    out: PathBuf,
    words: Vec<String>,
) -> PyResult<Bound<'py, PyAny>> {
    let flags = TrackFlags::from_words(&words).map_err(|e| bad_option(e.to_string()))?;
    let mut warnings = Vec::new();
    let report = py
        .detach(|| host::track::options::track(&recon, &out, &flags, &mut |w| warnings.push(w)))
        .map_err(|e| match e {
            TrackRunError::Options(m) => bad_option(m),
            other => failed(&other),
        })?;
    let mut json = report.json;
    json["warnings"] = serde_json::json!(warnings);
    to_py(py, &json)
}

/// `track`'s options (`mcam track --help`'s).
#[pyfunction]
pub fn track_help() -> String {
    let mut command =
        TrackFlags::augment_args(clap::Command::new("mcam.track(recon, out, **options)"));
    command.render_long_help().to_string()
}
