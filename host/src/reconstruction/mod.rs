//! The reconstruction stage on stores: the verbs `mcam calibrate` ([`calibrate`](mod@calibrate)),
//! `mcam reconstruct` ([`reconstruct`](mod@reconstruct)) and `mcam evaluate`
//! ([`evaluate`](mod@evaluate)), `RECON.zarr` ([`store`]),
//! reconstructing a run in parts ([`part`]), its PNG previews ([`preview`]), the OpenCV peer ([`peer`]), measured gauge layouts
//! ([`gauge_layout`]), and the simulator's ground truth as stores keep it ([`truth`]). The
//! algorithms are the `recon` crate's; this module runs them on stores and files.

pub mod calibrate;
pub mod choices;
pub mod evaluate;
pub mod figure;
mod frames;
pub mod gauge_layout;
pub mod ome;
pub mod options;
pub mod part;
pub mod peer;
pub mod preview;
pub mod reconstruct;
pub mod store;
pub mod truth;

pub use calibrate::{
    calibrate, calibrate_observed, calibrate_photometric, calibrate_photometric_observed,
};
pub use evaluate::{
    Evaluation, FrameEvaluation, FrameGauges, GaugeOptions, evaluate, evaluate_gauges,
    evaluate_layout, views,
};
pub use part::{FrameSet, Stage};
pub use reconstruct::{
    CNN_REFINE_MM, CnnOptions, Method, Progress, ReconReport, TrainingReport, reconstruct,
    reconstruct_into, reconstruct_stage,
};
pub use truth::{truth_blocks, truth_scene};

use std::path::{Path, PathBuf};

use recon::calibrate::{CalibrateConfig, Calibration};
use recon::canvas::Canvas;
use recon::cnn::Model;
use recon::cnn::train::TrainConfig;
use recon::direct::{DirectConfig, HeightMap};
use recon::evaluate::GaugeReport;
use recon::image::Gray;
use serde::Serialize;
use serde_json::json;

use crate::reconstruction::store::{ReconStore, ReconWriter};
use crate::store::StoreError;
use crate::store::output::Overwrite;
use crate::store::reader::RunReader;

/// Why a reconstruction verb failed.
#[derive(Debug, thiserror::Error)]
pub enum ReconError {
    /// A store could not be read or written.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A file could not be read or written.
    #[error("{}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A preview could not be written.
    #[error(transparent)]
    Preview(#[from] preview::PreviewError),
    /// A store's or file's record is missing a field or has a malformed one.
    #[error(transparent)]
    Schema(#[from] crate::schema::SchemaError),
    /// The height network could not be built, trained, loaded or saved.
    #[error(transparent)]
    Cnn(#[from] recon::cnn::CnnError),
    /// The input does not allow it.
    #[error("{0}")]
    Input(String),
    /// Part of the input could not be used: `context` names it, `source` says why.
    #[error("{context}")]
    Unusable {
        /// What could not be used (a frame, a scene, the calibration).
        context: String,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// `context` could not be used because of `source`.
pub(crate) fn unusable(
    context: impl Into<String>,
    source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
) -> ReconError {
    ReconError::Unusable {
        context: context.into(),
        source: source.into(),
    }
}

fn file_err(path: &Path, e: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> ReconError {
    ReconError::File {
        path: path.to_path_buf(),
        source: e.into(),
    }
}

/// `None` when `a` and `b` read the same cameras the same way (grid, frame size, binning,
/// crop); otherwise each described as "RxC grid of WxH frames at Nx".
fn readout_mismatch(a: &recon::Instrument, b: &recon::Instrument) -> Option<(String, String)> {
    let key = |i: &recon::Instrument| (i.rows, i.cols, i.frame, i.downsample, i.crop_origin);
    let describe = |i: &recon::Instrument| {
        format!(
            "{}x{} grid of {}x{} frames at {}x",
            i.rows, i.cols, i.frame.0, i.frame.1, i.downsample
        )
    };
    (key(a) != key(b)).then(|| (describe(a), describe(b)))
}
