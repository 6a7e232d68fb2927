//! The analysis verbs on stores, as `mcam calibrate`, `reconstruct`, `evaluate` and `track`
//! run them: `reconstruct`'s keyword options go through the command's own parser
//! ([`host::reconstruction::options::ReconstructOptions`]); the others' are typed arguments
//! with the command's names and defaults. Long computations release the GIL.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use host::reconstruction::options::{ReconstructOptions, Resolved, parse_frames};
use host::store::output::{FileClaim, Overwrite};
use host::track::run::{FigureOptions, Kind, TrackOptions};
use host::track::segment::Channel;
use host::track::tracks::{LinkConfig, Method};
use pyo3::prelude::*;

use crate::{bad_option, failed, to_py};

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
    photometric_only=false, calibration=None, frames=None, force=false, progress=None))]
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
    force: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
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
        py.detach(|| {
            host::reconstruction::calibrate_photometric(&target, &geometry, frames.as_deref())
        })
    } else {
        if frames.is_some() || calibration.is_some() {
            return Err(bad_option(
                "frames and calibration are for photometric_only",
            ));
        }
        let raised: Vec<(PathBuf, f64)> = raised.into_iter().zip(raised_mm).collect();
        let mut callback_error = None;
        let cal = py.detach(|| {
            host::reconstruction::calibrate_observed(&target, frame, &raised, &mut |done, total| {
                let Some(f) = &progress else { return };
                if callback_error.is_none() {
                    Python::attach(|py| {
                        if let Err(e) = f.call1(py, ("fitting", done, total)) {
                            callback_error = Some(e);
                        }
                    });
                }
            })
        });
        if let Some(e) = callback_error {
            return Err(e);
        }
        cal
    }
    .map_err(|e| failed(&e))?;
    let text = serde_json::to_string_pretty(&cal).map_err(|e| failed(&e))?;
    claim.publish(text.as_bytes()).map_err(|e| failed(&e))?;
    to_py(py, &cal)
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
    let mut callback_error = None;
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
                let Some(f) = &progress else { return };
                if callback_error.is_some() {
                    return;
                }
                let (name, done, total) = match p {
                    Progress::Training { step, steps } => ("training", step as u64, steps as u64),
                    Progress::Frame { done, total } => ("frames", done, total),
                };
                Python::attach(|py| {
                    if let Err(e) = f.call1(py, (name, done, total)) {
                        callback_error = Some(e);
                    }
                });
            },
        )
    });
    let report = report.map_err(|e| failed(&e))?;
    if let Some(e) = callback_error {
        return Err(e);
    }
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

/// Score the reconstruction `recon` against the simulated run `truth` (`mcam evaluate RECON
/// --truth RUN`): per frame the height RMSE over points two cameras see, on the organisms,
/// and the gauge blocks' accuracy and precision (Table S1) where the scene has them.
#[pyfunction]
#[pyo3(signature = (recon, truth, *, margin_mm=1.0))]
pub fn evaluate<'py>(
    py: Python<'py>,
    recon: PathBuf,
    truth: PathBuf,
    margin_mm: f64,
) -> PyResult<Bound<'py, PyAny>> {
    if !(margin_mm.is_finite() && margin_mm >= 0.0) {
        return Err(bad_option(format!(
            "margin_mm must be 0 or more, got {margin_mm}"
        )));
    }
    let e = py
        .detach(|| host::reconstruction::evaluate(&recon, &truth, margin_mm))
        .map_err(|e| failed(&e))?;
    to_py(py, &e)
}

/// Score tracks (a `track` output folder, or its `tracks.csv` / `tracks.parquet`) against the
/// simulated run `truth` (`mcam evaluate TRACKS --truth RUN`): precision, recall, MOTA,
/// IDF1, identity switches, and position, head-height, heading, elevation and vergence errors.
#[pyfunction]
#[pyo3(signature = (tracks, truth, *, match_mm=1.0, align=true))]
pub fn evaluate_tracks<'py>(
    py: Python<'py>,
    tracks: PathBuf,
    truth: PathBuf,
    match_mm: f64,
    align: bool,
) -> PyResult<Bound<'py, PyAny>> {
    if !(match_mm > 0.0 && match_mm.is_finite()) {
        return Err(bad_option(format!(
            "match_mm must be a positive length, got {match_mm}"
        )));
    }
    let table = if tracks.is_dir() {
        tracks.join("tracks.csv")
    } else {
        tracks
    };
    use host::track::table;
    let rows = if table.extension().is_some_and(|e| e == "parquet") {
        table::read_parquet(&table)
    } else {
        table::read_csv(&table)
    }
    .map_err(|e| failed(&e))?;
    let run = host::store::reader::RunReader::open(&truth).map_err(|e| failed(&e))?;
    let Some(mut record) = run.organisms().map_err(|e| failed(&e))? else {
        return Err(bad_option(format!(
            "{} has no organisms' ground truth (only simulated acquisitions of scenes with organisms do)",
            truth.display()
        )));
    };
    host::track::evaluate::restrict_to_tracked_field(&mut record, &table)
        .map_err(|e| failed(&e))?;
    let s = host::track::evaluate::score(&rows, &record, match_mm, align);
    to_py(py, &s)
}

/// A closed choice by its command-line name.
fn choice<T: ValueEnum>(what: &str, value: &str) -> PyResult<T> {
    T::from_str(value, true).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_string()))
            .collect();
        bad_option(format!("{what} `{value}`: one of {}", names.join(", ")))
    })
}

/// Find the organisms of the reconstruction `recon` in every snapshot, link and measure them
/// (`mcam track`), and write the tables (`tracks.csv`, `tracks.parquet`, `detections.csv`),
/// `summary.json` and, with `figures`, the plots into `out`; returns the summary.
#[pyfunction]
#[pyo3(signature = (recon, out, *, kind="zebrafish", method="lap", search_mm=1.5, max_gap=5,
    channel=None, threshold=None, low_threshold=None, min_area_mm2=None, figures=true,
    depth_mm=2.3, length_mm=4.0, split=true, force=false))]
#[allow(clippy::too_many_arguments)]
pub fn track<'py>(
    py: Python<'py>,
    recon: PathBuf,
    out: PathBuf,
    kind: &str,
    method: &str,
    search_mm: f64,
    max_gap: usize,
    channel: Option<&str>,
    threshold: Option<f64>,
    low_threshold: Option<f64>,
    min_area_mm2: Option<f64>,
    figures: bool,
    depth_mm: f64,
    length_mm: f64,
    split: bool,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    if !(search_mm > 0.0 && search_mm.is_finite()) {
        return Err(bad_option(format!(
            "search_mm must be a positive length, got {search_mm}"
        )));
    }
    if !(depth_mm > 0.0 && length_mm > 0.0) {
        return Err(bad_option("depth_mm and length_mm must be positive"));
    }
    for (name, t) in [("threshold", threshold), ("low_threshold", low_threshold)] {
        if t.is_some_and(|t| !t.is_finite()) {
            return Err(bad_option(format!("{name} must be a finite number")));
        }
    }
    if min_area_mm2.is_some_and(|a| !(a > 0.0 && a.is_finite())) {
        return Err(bad_option("min_area_mm2 must be a positive area"));
    }
    if out.exists() && !force {
        return Err(bad_option(format!(
            "{} exists: choose a new folder, or force=True to replace its tables",
            out.display()
        )));
    }
    let options = TrackOptions {
        kind: choice::<Kind>("kind", kind)?,
        channel: channel
            .map(|c| choice::<Channel>("channel", c))
            .transpose()?,
        threshold,
        low_threshold,
        min_area_mm2,
        link: LinkConfig {
            method: choice::<Method>("method", method)?,
            search_mm,
            max_gap,
        },
        split,
    };
    let summary = py
        .detach(|| {
            let tracked = host::track::run::track(&recon, &options)?;
            host::track::run::write(
                &out,
                &tracked,
                figures.then_some(FigureOptions {
                    depth_mm,
                    length_mm,
                }),
            )?;
            Ok::<_, host::track::run::TrackError>(tracked.summary)
        })
        .map_err(|e| failed(&e))?;
    to_py(py, &summary)
}
