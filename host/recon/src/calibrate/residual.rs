//! The calibration's residuals per camera: where a fitted camera disagrees with the others in
//! their overlaps, for the residual map figure (`mcam calibrate --png`).

use rayon::prelude::*;

use crate::calibration::Calibration;
use crate::canvas::Canvas;
use crate::fit::cameras_of;
use crate::image::Gray;
use crate::stitch::splat_camera_at;

/// One camera's residual: its measured grey levels minus the composite of every other camera
/// reprojected into it (with its gain), on a grid of every `step`-th camera pixel; NaN where
/// no other camera sees the point.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ResidualMap {
    /// The camera's row in the array.
    pub row: usize,
    /// Its column.
    pub col: usize,
    /// Grid columns (the camera's width / `step`).
    pub width: usize,
    /// Grid rows.
    pub height: usize,
    /// Camera pixels between grid points.
    pub step: usize,
    /// Residuals, grey levels (0..1 scale of the images), row-major; NaN outside the overlaps.
    #[serde(skip)]
    pub residual: Vec<f32>,
    /// Root mean square over the overlap, grey levels.
    pub rms: f64,
    /// The fraction of the grid in an overlap.
    pub overlap: f64,
}

/// The residual map of every camera of `calibration` on its target snapshot `images` (the
/// flat target at height 0), sampled every `step` pixels.
pub fn residual_maps(calibration: &Calibration, images: &[Gray], step: usize) -> Vec<ResidualMap> {
    let step = step.max(1);
    let cameras = cameras_of(&calibration.instrument, &calibration.cameras);
    let canvas = Canvas::covering(&cameras);
    let n = canvas.width * canvas.height;
    // Every camera's splat summed (one accumulator per worker, not one per camera).
    let (sum, weight) = cameras
        .par_iter()
        .zip(images.par_iter())
        .fold(
            || (vec![0f32; n], vec![0f32; n]),
            |(mut s, mut w), (cam, img)| {
                let (cs, cw) = splat_camera_at(cam, img, &canvas, 0.0);
                for k in 0..n {
                    s[k] += cs[k];
                    w[k] += cw[k];
                }
                (s, w)
            },
        )
        .reduce(
            || (vec![0f32; n], vec![0f32; n]),
            |(mut a, mut aw), (b, bw)| {
                for k in 0..n {
                    a[k] += b[k];
                    aw[k] += bw[k];
                }
                (a, aw)
            },
        );
    cameras
        .par_iter()
        .zip(images.par_iter())
        .enumerate()
        .map(|(c, (cam, img))| {
            // The others' composite: everyone's sums less this camera's own.
            let (own, own_w) = splat_camera_at(cam, img, &canvas, 0.0);
            let mut others = canvas.image();
            for k in 0..n {
                let w = weight[k] - own_w[k];
                others.data[k] = if w > 1e-3 {
                    (sum[k] - own[k]) / w
                } else {
                    f32::NAN
                };
            }
            let (gw, gh) = (img.width / step, img.height / step);
            let mut residual = vec![f32::NAN; gw * gh];
            let (mut sq, mut seen) = (0f64, 0usize);
            for gy in 0..gh {
                for gx in 0..gw {
                    let (x, y) = (gx * step + step / 2, gy * step + step / 2);
                    let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
                    let p = cam.unproject(u, v, 0.0);
                    let (cx, cy) = canvas.to_canvas(p[0], p[1]);
                    if let Some(o) = others.sample(cx, cy).filter(|o| o.is_finite()) {
                        let d =
                            img.data[y * img.width + x] - (f64::from(o) * cam.gain(u, v)) as f32;
                        residual[gy * gw + gx] = d;
                        sq += f64::from(d) * f64::from(d);
                        seen += 1;
                    }
                }
            }
            let cols = calibration.instrument.cols;
            ResidualMap {
                row: c / cols,
                col: c % cols,
                width: gw,
                height: gh,
                step,
                residual,
                rms: if seen > 0 {
                    (sq / seen as f64).sqrt()
                } else {
                    f64::NAN
                },
                overlap: seen as f64 / (gw * gh).max(1) as f64,
            }
        })
        .collect()
}
