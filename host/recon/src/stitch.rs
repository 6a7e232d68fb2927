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
    let n = canvas.width * canvas.height;
    let mut sums: [(Vec<f32>, Vec<f32>); 3] =
        std::array::from_fn(|_| (vec![0f32; n], vec![0f32; n]));
    let present: Vec<(&Camera, &[Gray; 3])> = cameras
        .iter()
        .zip(planes)
        .filter_map(|(cam, p)| p.as_ref().map(|p| (cam, p)))
        .collect();
    // Cameras a few at a time (as many as there are threads), each splatted onto the
    // rectangle its pixels land on, then added in camera order: at 1x a whole-canvas
    // accumulator per camera and colour would be 1.2 GB (189 GB for 9 x 6).
    for chunk in present.chunks(rayon::current_num_threads().max(1)) {
        let parts: Vec<[Option<Part>; 3]> = chunk
            .par_iter()
            .map(|(cam, p)| {
                let points = landing(cam, p[0].width, p[0].height, canvas, |u, v| {
                    surface_point(cam, canvas, heights, u, v)
                });
                [0, 1, 2].map(|ch| splat_part(canvas, &points, &p[ch]))
            })
            .collect();
        for channels in parts {
            for (part, (sum, weight)) in channels.iter().zip(sums.iter_mut()) {
                if let Some(part) = part {
                    part.add_to(canvas, sum, weight);
                }
            }
        }
    }
    sums.map(|(sum, weight)| {
        let mut img = canvas.image();
        for (v, (s, w)) in img.data.iter_mut().zip(sum.iter().zip(&weight)) {
            if *w > 1e-6 {
                *v = s / w;
            }
        }
        img
    })
}

/// One camera's splatted pixels on the canvas rectangle they land on.
struct Part {
    /// First column and row on the canvas.
    i0: usize,
    j0: usize,
    /// Columns.
    width: usize,
    /// Weighted sums and weights, row-major over the rectangle.
    sum: Vec<f32>,
    weight: Vec<f32>,
}

impl Part {
    /// Add into whole-canvas sums and weights (what a whole-canvas accumulator would add).
    fn add_to(&self, canvas: &Canvas, sum: &mut [f32], weight: &mut [f32]) {
        for (r, (s, w)) in self
            .sum
            .chunks(self.width.max(1))
            .zip(self.weight.chunks(self.width.max(1)))
            .enumerate()
        {
            let k = (self.j0 + r) * canvas.width + self.i0;
            for (t, v) in sum[k..k + s.len()].iter_mut().zip(s) {
                *t += v;
            }
            for (t, v) in weight[k..k + w.len()].iter_mut().zip(w) {
                *t += v;
            }
        }
    }
}

/// [`splat_points`] onto the smallest rectangle of the canvas holding every canvas pixel the
/// points reach (`None` if they reach none). A point's position less the rectangle's integer
/// corner is exact, so every weight is the whole canvas's.
fn splat_part(canvas: &Canvas, points: &[Option<(f64, f64, f32)>], img: &Gray) -> Option<Part> {
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for (cx, cy, _) in points.iter().flatten() {
        lo = [lo[0].min(*cx), lo[1].min(*cy)];
        hi = [hi[0].max(*cx), hi[1].max(*cy)];
    }
    if lo[0] > hi[0] {
        return None;
    }
    // The 4 neighbours of a point at `c` are floor(c - 0.5) and the next.
    let first = |v: f64, n: usize| ((v - 0.5).floor().max(0.0) as usize).min(n);
    let last = |v: f64, n: usize| (((v - 0.5).floor() + 2.0).max(0.0) as usize).min(n);
    let (i0, i1) = (first(lo[0], canvas.width), last(hi[0], canvas.width));
    let (j0, j1) = (first(lo[1], canvas.height), last(hi[1], canvas.height));
    if i0 >= i1 || j0 >= j1 {
        return None;
    }
    let rect = Canvas {
        width: i1 - i0,
        height: j1 - j0,
        ..*canvas
    };
    let mut acc = Accumulator::new(rect);
    for (p, value) in points.iter().zip(&img.data) {
        if let Some((cx, cy, g)) = p {
            acc.splat(cx - i0 as f64, cy - j0 as f64, value / g);
        }
    }
    let (sum, weight) = acc.into_parts();
    Some(Part {
        i0,
        j0,
        width: rect.width,
        sum,
        weight,
    })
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
