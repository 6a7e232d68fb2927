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
    let flat = camera.to_plane(u, v);
    let mut p = flat;
    if let Some(hm) = heights {
        for _ in 0..3 {
            let h = height_at(canvas, hm, p[0], p[1]);
            p = camera.toward_lens(flat, h);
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
    splat_points(
        canvas,
        &landing(cam, img.width, img.height, canvas, point),
        img,
    )
}

/// Where each pixel of a `width` x `height` frame of `cam` lands on `canvas`, and its gain
/// (`None` for a gain so low it is a calibration gone wrong, not light).
fn landing(
    cam: &Camera,
    width: usize,
    height: usize,
    canvas: &Canvas,
    point: impl Fn(f64, f64) -> [f64; 2],
) -> Vec<Option<(f64, f64, f32)>> {
    let mut out = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
            let p = point(u, v);
            let (cx, cy) = canvas.to_canvas(p[0], p[1]);
            let g = cam.gain(u, v) as f32;
            out.push((g > 0.2).then_some((cx, cy, g)));
        }
    }
    out
}

/// Splat `img`'s pixels where [`landing`] put them, gain divided out.
fn splat_points(
    canvas: &Canvas,
    points: &[Option<(f64, f64, f32)>],
    img: &Gray,
) -> (Vec<f32>, Vec<f32>) {
    let mut acc = Accumulator::new(*canvas);
    for (p, value) in points.iter().zip(&img.data) {
        if let Some((cx, cy, g)) = p {
            acc.splat(*cx, *cy, value / g);
        }
    }
    acc.into_parts()
}

/// Sum per-camera parts into the composite and its weights.
fn sum_parts(
    canvas: &Canvas,
    parts: impl IntoIterator<Item = (Vec<f32>, Vec<f32>)>,
) -> (Gray, Gray) {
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
    sum_parts(canvas, parts)
}

/// [`composite`] of the three colour planes of every camera (by camera, `None` for missing
/// ones): each pixel's place on the surface is found once for all three.
pub fn composite_rgb(
    planes: &[Option<[Gray; 3]>],
    cameras: &[Camera],
    canvas: &Canvas,
    heights: Option<&Gray>,
) -> [Gray; 3] {
    let parts: Vec<[(Vec<f32>, Vec<f32>); 3]> = cameras
        .par_iter()
        .zip(planes.par_iter())
        .filter_map(|(cam, p)| p.as_ref().map(|p| (cam, p)))
        .map(|(cam, p)| {
            let points = landing(cam, p[0].width, p[0].height, canvas, |u, v| {
                surface_point(cam, canvas, heights, u, v)
            });
            [0, 1, 2].map(|ch| splat_points(canvas, &points, &p[ch]))
        })
        .collect();
    let mut by_channel: [Vec<(Vec<f32>, Vec<f32>)>; 3] = Default::default();
    for [r, g, b] in parts {
        by_channel[0].push(r);
        by_channel[1].push(g);
        by_channel[2].push(b);
    }
    by_channel.map(|parts| sum_parts(canvas, parts).0)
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
