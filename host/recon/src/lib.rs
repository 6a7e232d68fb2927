//! MCAM 3D reconstruction (the paper's Sec. 2.3-2.5, Methods, Supplementary S3-S4), on frames
//! the host stored.
//!
//! - [`instrument`]: the nominal instrument (grid, optics, readout).
//! - [`calibration`]: a calibration as `calib.json` holds it, its report, and its checks.
//! - [`calibrate`]: poses, distortion and photometry from a flat target (the stitching loss).
//! - [`photometric`]: the photometric-only pass for transmission-lit videos (their background).
//! - [`fit`]: the stitching fit both share (splats, residuals, the Gauss-Newton solve).
//! - [`camera`]: one camera's model (pose, distortion, photometry) and the orthorectification
//!   of Eq. 2.
//! - [`image`]: raw Bayer frames to the grey images the losses compare, and image utilities
//!   (box means, erosion).
//! - [`canvas`]: the composite grid, splatting and sampling.
//! - [`stitch`]: backprojection of every camera into one composite, and the stitching loss.
//! - [`cnn`]: the CNN height method (burn): network, patches, self-supervised loss, training.
//! - [`direct`]: the per-frame height optimization (the baseline).
//! - [`evaluate`]: gauge-block accuracy and precision as the paper's Table S1 defines them.
//! - [`segment`]: the gauge blocks found in a height map without ground truth.

pub mod calibrate;
pub mod calibration;
pub mod camera;
pub mod canvas;
pub mod cnn;
pub mod direct;
pub mod evaluate;
pub mod fit;
pub mod image;
pub mod instrument;
pub mod photometric;
pub mod segment;
pub mod stitch;

pub use camera::{Camera, CameraParams};
pub use instrument::Instrument;
