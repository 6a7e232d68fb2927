//! `mcam calibrate`: poses, distortion and photometry from a target acquisition, and the
//! photometric-only refit on a video's background.

use super::*;

/// Calibrate from snapshot `frame` (default: the last) of the target acquisition at `path`,
/// and from the last snapshot of each `raised` acquisition (the same target raised to a known
/// height in mm, e.g. on a stage), if any.
pub fn calibrate(
    path: &Path,
    frame: Option<u64>,
    raised: &[(PathBuf, f64)],
) -> Result<Calibration, ReconError> {
    calibrate_observed(path, frame, raised, &mut |_, _| {})
}

/// [`calibrate`](fn@calibrate), saying how far the fit is: `progress(done, total)` outer iterations.
pub fn calibrate_observed(
    path: &Path,
    frame: Option<u64>,
    raised: &[(PathBuf, f64)],
    progress: recon::calibrate::Progress<'_>,
) -> Result<Calibration, ReconError> {
    let _span = tracing::info_span!("calibrate", target = %path.display()).entered();
    let run = RunReader::open(path)?;
    let f = frame.unwrap_or(run.frames.saturating_sub(1));
    let images = whole_snapshot(&run, path, f)?;
    let instrument = run.instrument()?;
    let mut targets = Vec::with_capacity(raised.len());
    for (p, h) in raised {
        if !(h.is_finite() && *h != 0.0 && h.abs() <= 20.0) {
            return Err(ReconError::Input(format!(
                "the raised target's height must be non-zero and within 20 mm, got {h}"
            )));
        }
        let r = RunReader::open(p)?;
        if let Some((theirs, ours)) = readout_mismatch(&r.instrument()?, &instrument) {
            return Err(ReconError::Input(format!(
                "{} is a {theirs}, the target a {ours}",
                p.display()
            )));
        }
        let raised_images = whole_snapshot(&r, p, r.frames.saturating_sub(1))?;
        // The flat target given again (the same store or a copy) would fit lenses far off.
        if raised_images
            .iter()
            .zip(&images)
            .all(|(a, b)| a.data == b.data)
        {
            return Err(ReconError::Input(format!(
                "{} holds the same pixels as the flat target {}: a raised target must be the \
                 target raised by {h} mm",
                p.display(),
                path.display()
            )));
        }
        targets.push(recon::calibrate::RaisedTarget {
            images: raised_images,
            height_mm: *h,
        });
    }
    tracing::info!(cameras = images.len(), raised = targets.len(), "fitting");
    let cal = recon::calibrate::calibrate_observed(
        &instrument,
        &images,
        &targets,
        &CalibrateConfig::default(),
        &run.initial_cameras()?,
        progress,
    );
    tracing::info!(
        loss_before = cal.loss_before,
        loss_after = cal.loss_after,
        "calibrated"
    );
    Ok(cal)
}

/// Snapshot `f` of `run` with every camera whole, for calibration.
fn whole_snapshot(run: &RunReader, path: &Path, f: u64) -> Result<Vec<Gray>, ReconError> {
    if run.frames == 0 {
        return Err(ReconError::Input(format!(
            "{} holds no snapshots",
            path.display()
        )));
    }
    if f >= run.frames {
        return Err(ReconError::Input(format!(
            "snapshot {f} does not exist ({} in {})",
            run.frames,
            path.display()
        )));
    }
    let images = run.gray(f)?;
    if let Some(c) = images.iter().position(Option::is_none) {
        return Err(ReconError::Input(format!(
            "camera {c} of snapshot {f} of {} is incomplete: calibration needs every camera whole",
            path.display()
        )));
    }
    Ok(images.into_iter().flatten().collect())
}

/// The photometric-only pass: refit the photometry of `calibration` on the maximum projection
/// over `frames` (default: every snapshot) of the transmission-lit video at `path`, keeping
/// its geometry. Incomplete cameras of a snapshot are left out of that snapshot.
pub fn calibrate_photometric(
    path: &Path,
    calibration: &Calibration,
    frames: Option<&[u64]>,
) -> Result<Calibration, ReconError> {
    calibrate_photometric_observed(path, calibration, frames, &mut |_, _| {})
}

/// [`calibrate_photometric`], telling `progress(done, total)` after each snapshot read into
/// the background (the pass's long part on a long video).
pub fn calibrate_photometric_observed(
    path: &Path,
    calibration: &Calibration,
    frames: Option<&[u64]>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Calibration, ReconError> {
    calibration
        .validate()
        .map_err(|e| crate::reconstruction::unusable("the calibration is not usable", e))?;
    let run = RunReader::open(path)?;
    let ins = run.instrument()?;
    if let Some((cal, video)) = readout_mismatch(&calibration.instrument, &ins) {
        return Err(ReconError::Input(format!(
            "the calibration is for a {cal}, {} is a {video}",
            path.display()
        )));
    }
    let all: Vec<u64> = (0..run.frames).collect();
    let frames = frames.unwrap_or(&all);
    if frames.is_empty() {
        return Err(ReconError::Input(format!(
            "{} holds no snapshots",
            path.display()
        )));
    }
    let mut max = recon::photometric::MaxProjection::new();
    for (k, &f) in frames.iter().enumerate() {
        if f >= run.frames {
            return Err(ReconError::Input(format!(
                "snapshot {f} does not exist ({} in {})",
                run.frames,
                path.display()
            )));
        }
        max.add(&run.gray(f)?)
            .map_err(|e| crate::reconstruction::unusable(format!("snapshot {f}"), e))?;
        progress(k + 1, frames.len());
    }
    let count = max.frames();
    let background = max.finish(ins.rows * ins.cols).map_err(|c| {
        ReconError::Input(format!(
            "camera {c} is incomplete in every snapshot used: the background needs each camera whole at least once"
        ))
    })?;
    Ok(recon::photometric::photometric(
        calibration,
        &background,
        count,
        &recon::photometric::PhotometricConfig::default(),
    ))
}

/// The residual maps of `calibration` on snapshot `frame` (default: the last) of the target
/// acquisition at `path` (see [`recon::calibrate::residual`]), sampled so that a map is about
/// 160 points wide.
pub fn residuals(
    path: &Path,
    frame: Option<u64>,
    calibration: &Calibration,
) -> Result<Vec<recon::calibrate::residual::ResidualMap>, ReconError> {
    let run = RunReader::open(path)?;
    let f = frame.unwrap_or(run.frames.saturating_sub(1));
    let images = whole_snapshot(&run, path, f)?;
    if images.len() != calibration.cameras.len() {
        return Err(ReconError::Input(format!(
            "{} has {} cameras, the calibration {}",
            path.display(),
            images.len(),
            calibration.cameras.len()
        )));
    }
    let step = (run.width / 160).max(1);
    Ok(recon::calibrate::residual::residual_maps(
        calibration,
        &images,
        step,
    ))
}

/// The calibration residual figure written by [`residual_png`]: where, how many cameras, and
/// the camera with the largest residual.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ResidualFigure {
    /// The PNG.
    pub path: PathBuf,
    /// Cameras drawn.
    pub cameras: usize,
    /// The largest RMS residual, grey levels of 255, and its camera's row and column; `None`
    /// where no two cameras overlap.
    pub worst: Option<(f64, usize, usize)>,
}

impl ResidualFigure {
    /// One line saying where the figure is and how large the residuals are.
    pub fn line(&self) -> String {
        match self.worst {
            Some((rms, row, col)) => format!(
                "residual map: {} (largest RMS {rms:.2} grey levels of 255, camera ({row}, {col}))",
                self.path.display()
            ),
            None => format!(
                "residual map: {} (no overlap between cameras)",
                self.path.display()
            ),
        }
    }
}

/// Why the residual figure was not drawn.
#[derive(Debug, thiserror::Error)]
pub enum ResidualFigureError {
    /// The residuals could not be computed (the target, or the calibration against it).
    #[error("the calibration's residuals")]
    Residuals(#[source] ReconError),
    /// The folder could not be made.
    #[error("cannot make {}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The figure could not be drawn.
    #[error(transparent)]
    Figure(#[from] crate::track::figures::FigureError),
}

/// Draw `residuals.png` into `dir`: per camera of `calibration`, its grey levels on snapshot
/// `frame` (default the last) of the target `target` minus the other cameras' composite in
/// the overlaps ([`residuals`], `mcam calibrate --png`).
pub fn residual_png(
    target: &Path,
    frame: Option<u64>,
    calibration: &Calibration,
    dir: &Path,
) -> Result<ResidualFigure, ResidualFigureError> {
    std::fs::create_dir_all(dir).map_err(|source| ResidualFigureError::Folder {
        path: dir.to_path_buf(),
        source,
    })?;
    let maps = residuals(target, frame, calibration).map_err(ResidualFigureError::Residuals)?;
    let path = dir.join("residuals.png");
    let name = target.file_name().map_or_else(
        || target.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let worst = maps
        .iter()
        .filter(|m| m.rms.is_finite())
        .max_by(|a, b| a.rms.total_cmp(&b.rms))
        .map(|w| (w.rms * 255.0, w.row, w.col));
    let title = format!(
        "Calibration residuals on {name}: {} cameras, stitching loss {:.2e} -> {:.2e}",
        maps.len(),
        calibration.loss_before,
        calibration.loss_after
    );
    let ins = &calibration.instrument;
    crate::charts::residual_figure(&path, &maps, (ins.rows, ins.cols), &title)?;
    Ok(ResidualFigure {
        path,
        cameras: maps.len(),
        worst,
    })
}
