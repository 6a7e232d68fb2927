//! Stitching: backproject every camera's pixels onto one composite (averaging where views
//! overlap), optionally through a height map; reproject the composite into each camera; the
//! stitching loss is the MSE between the reprojection and the measured pixels.

use rayon::prelude::*;

use crate::camera::Camera;
use crate::canvas::{Accumulator, Canvas};
use crate::image::Gray;

/// Height at an object point from a canvas-sized height map (0 outside it).
pub fn height_at(canvas: &Canvas, heights: &Gray, x: f64, y: f64) -> f64 {
    let (cx, cy) = canvas.to_canvas(x, y);
    heights.sample(cx, cy).map_or(0.0, f64::from)
}

/// The object point a pixel sees on the surface `heights` (flat if `None`): the Eq. 2
/// orthorectification, iterated to the surface.
pub fn surface_point(
    camera: &Camera,
    canvas: &Canvas,
    heights: Option<&Gray>,
    u: f64,
    v: f64,
) -> [f64; 2] {
    let mut p = camera.unproject(u, v, 0.0);
    if let Some(hm) = heights {
        for _ in 0..3 {
            let h = height_at(canvas, hm, p[0], p[1]);
            p = camera.unproject(u, v, h);
        }
    }
    p
}

/// One camera's backprojection onto `canvas`: the weighted sums and the weights (gain divided
/// out; pixels whose gain is implausibly low left out).
pub fn splat_camera(
    cam: &Camera,
    img: &Gray,
    canvas: &Canvas,
    heights: Option<&Gray>,
) -> (Vec<f32>, Vec<f32>) {
    splat_with(cam, img, canvas, |u, v| {
        surface_point(cam, canvas, heights, u, v)
    })
}

/// [`splat_camera`] of a flat surface at height `h` mm.
pub fn splat_camera_at(cam: &Camera, img: &Gray, canvas: &Canvas, h: f64) -> (Vec<f32>, Vec<f32>) {
    splat_with(cam, img, canvas, |u, v| cam.unproject(u, v, h))
}

fn splat_with(
    cam: &Camera,
    img: &Gray,
    canvas: &Canvas,
    point: impl Fn(f64, f64) -> [f64; 2],
) -> (Vec<f32>, Vec<f32>) {
    let mut acc = Accumulator::new(*canvas);
    for y in 0..img.height {
        for x in 0..img.width {
            let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
            let p = point(u, v);
            let (cx, cy) = canvas.to_canvas(p[0], p[1]);
            let g = cam.gain(u, v) as f32;
            // A gain this low is a calibration gone wrong, not light: leave it out.
            if g > 0.2 {
                acc.splat(cx, cy, img.data[y * img.width + x] / g);
            }
        }
    }
    acc.into_parts()
}

/// Backproject `images` (by camera, `None` for missing ones) into a composite on `canvas`,
/// dividing out each camera's photometric gain. Returns the composite and its weights.
pub fn composite(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    heights: Option<&Gray>,
) -> (Gray, Gray) {
    // One accumulator per camera in parallel, then summed.
    let parts: Vec<(Vec<f32>, Vec<f32>)> = cameras
        .par_iter()
        .zip(images.par_iter())
        .filter_map(|(cam, img)| img.as_ref().map(|img| (cam, img)))
        .map(|(cam, img)| splat_camera(cam, img, canvas, heights))
        .collect();
    let mut sum = vec![0f32; canvas.width * canvas.height];
    let mut weight = vec![0f32; canvas.width * canvas.height];
    for (s, w) in parts {
        for k in 0..sum.len() {
            sum[k] += s[k];
            weight[k] += w[k];
        }
    }
    let mut img = canvas.image();
    let mut wt = canvas.image();
    for k in 0..sum.len() {
        wt.data[k] = weight[k];
        if weight[k] > 1e-6 {
            img.data[k] = sum[k] / weight[k];
        }
    }
    (img, wt)
}

/// The stitching loss: mean squared difference between each camera's measured pixels and the
/// composite reprojected into it (with the camera's gain), over pixels the composite covers.
pub fn stitching_loss(
    images: &[Option<Gray>],
    cameras: &[Camera],
    canvas: &Canvas,
    composite: &Gray,
    heights: Option<&Gray>,
) -> f64 {
    let (sum, n) = cameras
        .par_iter()
        .zip(images.par_iter())
        .filter_map(|(cam, img)| img.as_ref().map(|img| (cam, img)))
        .map(|(cam, img)| {
            let mut sum = 0f64;
            let mut n = 0u64;
            for y in 0..img.height {
                for x in 0..img.width {
                    let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
                    let p = surface_point(cam, canvas, heights, u, v);
                    let (cx, cy) = canvas.to_canvas(p[0], p[1]);
                    if let Some(c) = composite.sample(cx, cy) {
                        let d =
                            f64::from(c) * cam.gain(u, v) - f64::from(img.data[y * img.width + x]);
                        sum += d * d;
                        n += 1;
                    }
                }
            }
            (sum, n)
        })
        .reduce(|| (0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    if n == 0 {
        f64::INFINITY
    } else {
        sum / n as f64
    }
}
