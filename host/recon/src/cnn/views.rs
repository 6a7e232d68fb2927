//! What the network sees and what the loss compares, prepared on the CPU from one frame: per
//! camera its RGB planes, its registration channels, and its row neighbours; per crop (a
//! rectangle of one camera's pixels) the network's input and the geometry that places each pixel on a
//! composite at any height (Eq. 2 is linear in height: `position = flat + height * shift`).
//!
//! The input, as [`Input`] says: the paper's 9 channels (the camera's RGB, then its left and
//! right neighbours' RGB resampled into its pixels as if the sample were flat, zeros where a
//! neighbour is missing or does not see the pixel), or the camera's RGB and a plane-sweep cost
//! volume (see [`FrameViews::crop`]'s sweep: the direct method's registration cost, per camera
//! pixel and candidate height).

use rayon::prelude::*;

use super::net::{Input, SWEEP_LEVELS, SWEEP_MAX_MM, SWEEP_MIN_MM, sweep_height};
use crate::camera::Camera;
use crate::canvas::Canvas;
use crate::direct::DirectConfig;
use crate::image::{Gray, box_mean, normalized_high_pass};

/// What the registration loss compares between views.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Registration {
    /// Grey level after the normalized high-pass (reflection-lit scenes: removes gain,
    /// vignetting and illumination differences between views).
    HighPass,
    /// RGB with each camera's photometric gain divided out (transmission-lit scenes).
    Intensity,
}

impl Registration {
    /// Channels compared.
    pub fn channels(self) -> usize {
        match self {
            Self::HighPass => 1,
            Self::Intensity => 3,
        }
    }
}

/// One camera's images of a frame.
#[derive(Debug, Clone)]
pub struct View {
    /// Its model.
    pub camera: Camera,
    /// RGB planes, 0..1.
    pub rgb: [Gray; 3],
    /// The network's input planes where they differ from `rgb` ([`Input::HighPass`]).
    pub high_pass: Option<[Gray; 3]>,
    /// The grey level's normalized high-pass that the plane sweep compares ([`Input::Sweep`]).
    pub sweep: Option<Gray>,
    /// Registration channels.
    pub reg: Vec<Gray>,
    /// Index (in the frame's list) of the camera left of it in its row.
    pub left: Option<usize>,
    /// Index of the camera right of it.
    pub right: Option<usize>,
}

impl View {
    /// Frame width.
    pub fn width(&self) -> usize {
        self.rgb[0].width
    }

    /// Frame height.
    pub fn height(&self) -> usize {
        self.rgb[0].height
    }

    /// The planes the network sees.
    pub fn input(&self) -> &[Gray; 3] {
        self.high_pass.as_ref().unwrap_or(&self.rgb)
    }
}

/// Every present camera of one frame.
#[derive(Debug, Clone)]
pub struct FrameViews {
    /// The cameras with images (missing ones left out).
    pub views: Vec<View>,
}

/// Normalization window radius of the high-pass registration channel, camera pixels.
const HIGH_PASS_RADIUS: usize = 4;

impl FrameViews {
    /// The views of one frame: `rgb[k]` is camera `cameras[k]`'s demosaiced planes (`None` when
    /// missing); the registration channels box-blurred over `(2 blur + 1)^2` pixels; the
    /// network's input planes as `input` says.
    pub fn new(
        rgb: &[Option<[Gray; 3]>],
        cameras: &[Camera],
        registration: Registration,
        blur: usize,
        input: Input,
    ) -> Self {
        let present: Vec<usize> = (0..cameras.len().min(rgb.len()))
            .filter(|&k| rgb[k].is_some())
            .collect();
        let find = |row: usize, col: Option<usize>| {
            col.and_then(|col| {
                present
                    .iter()
                    .position(|&k| cameras[k].row == row && cameras[k].col == col)
            })
        };
        let views = present
            .iter()
            .filter_map(|&k| {
                let planes = rgb[k].clone()?;
                let cam = cameras[k];
                let reg = match registration {
                    Registration::HighPass => {
                        vec![normalized_high_pass(&gray_of(&planes), HIGH_PASS_RADIUS)]
                    }
                    Registration::Intensity => {
                        planes.iter().map(|p| divide_gain(p, &cam)).collect()
                    }
                };
                let reg = if blur > 0 {
                    reg.iter().map(|g| box_mean(g, blur)).collect()
                } else {
                    reg
                };
                let high_pass = (input == Input::HighPass).then(|| {
                    planes
                        .each_ref()
                        .map(|p| normalized_high_pass(p, HIGH_PASS_RADIUS))
                });
                let sweep = (input == Input::Sweep).then(|| {
                    normalized_high_pass(&gray_of(&planes), sweep_windows(&cam).high_pass)
                });
                Some(View {
                    camera: cam,
                    high_pass,
                    sweep,
                    rgb: planes,
                    reg,
                    left: find(cam.row, cam.col.checked_sub(1)),
                    right: find(cam.row, Some(cam.col + 1)),
                })
            })
            .collect();
        Self { views }
    }

    /// Indices of the views that see object point `(x, y)` on the focal plane.
    pub fn seeing(&self, x: f64, y: f64) -> Vec<usize> {
        (0..self.views.len())
            .filter(|&k| {
                let v = &self.views[k];
                let (u, w) = v.camera.project(x, y, 0.0);
                u >= 0.0 && w >= 0.0 && u < v.width() as f64 && w < v.height() as f64
            })
            .collect()
    }
}

/// The plane sweep's normalization and aggregation windows: the direct method's for
/// `camera`'s readout, with a 7 x 7 aggregation at 4x (the network adds the spatial context
/// the direct method's wider window gives it).
fn sweep_windows(camera: &Camera) -> DirectConfig {
    DirectConfig::for_readout_with_window(camera.instrument.downsample, SWEEP_WINDOW_4X)
}

/// The sweep's aggregation window radius at 4x, composite pixels.
const SWEEP_WINDOW_4X: usize = 3;

/// Luminance from RGB planes: `(R + 2G + B) / 4`, as the 2 x 2 Bayer mean gives.
pub fn gray_of(planes: &[Gray; 3]) -> Gray {
    let mut g = planes[1].clone();
    for (i, v) in g.data.iter_mut().enumerate() {
        *v = 0.25 * (planes[0].data[i] + 2.0 * *v + planes[2].data[i]);
    }
    g
}

fn divide_gain(plane: &Gray, cam: &Camera) -> Gray {
    let mut out = plane.clone();
    for y in 0..plane.height {
        for x in 0..plane.width {
            let g = cam.gain(x as f64 + 0.5, y as f64 + 0.5).max(0.2) as f32;
            out.data[y * plane.width + x] /= g;
        }
    }
    out
}

/// A rectangle of one view's pixels, ready for the network and the loss.
#[derive(Debug, Clone, PartialEq)]
pub struct Crop {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// The network's input channels, channel-major (`[channels, height, width]`, channels as
    /// [`Input::channels`]).
    pub input: Vec<f32>,
    /// Registration channels, pixel-major (`[height * width, channels]`).
    pub reg: Vec<f32>,
    /// Composite `x` of each pixel on the focal plane, composite pixels.
    pub flat_x: Vec<f32>,
    /// Composite `y` on the focal plane.
    pub flat_y: Vec<f32>,
    /// Composite `x` moved per millimetre of height (toward the vanishing point).
    pub shift_x: Vec<f32>,
    /// Composite `y` moved per millimetre.
    pub shift_y: Vec<f32>,
    /// Own green channel (for the background-support mask).
    pub green: Vec<f32>,
}

impl FrameViews {
    /// The crop of view `k` with top-left pixel `(x0, y0)` and size `width x height` (inside
    /// the frame), its positions on `canvas`.
    pub fn crop(
        &self,
        k: usize,
        (x0, y0): (usize, usize),
        (width, height): (usize, usize),
        canvas: &Canvas,
    ) -> Crop {
        let v = &self.views[k];
        let n = width * height;
        let channels = v.reg.len();
        let inputs = if v.sweep.is_some() {
            Input::Sweep.channels()
        } else {
            Input::Rgb.channels()
        };
        let mut c = Crop {
            width,
            height,
            input: vec![0.0; inputs * n],
            reg: vec![0.0; channels * n],
            flat_x: vec![0.0; n],
            flat_y: vec![0.0; n],
            shift_x: vec![0.0; n],
            shift_y: vec![0.0; n],
            green: vec![0.0; n],
        };
        let lens = v.camera.lens();
        let neighbours = [v.left, v.right];
        // The sweep starts from the same focal-plane points.
        let mut plane = Vec::with_capacity(if v.sweep.is_some() { n } else { 0 });
        for j in 0..height {
            for i in 0..width {
                let (px, py) = (x0 + i, y0 + j);
                let p = j * width + i;
                let (u, w) = (px as f64 + 0.5, py as f64 + 0.5);
                let q = v.camera.to_plane(u, w);
                if v.sweep.is_some() {
                    plane.push(q);
                }
                let (cx, cy) = canvas.to_canvas(q[0], q[1]);
                c.flat_x[p] = cx as f32;
                c.flat_y[p] = cy as f32;
                let s = 1.0 / (lens[2] * canvas.pixel_mm);
                c.shift_x[p] = ((lens[0] - q[0]) * s) as f32;
                c.shift_y[p] = ((lens[1] - q[1]) * s) as f32;
                let idx = py * v.width() + px;
                for ch in 0..3 {
                    c.input[ch * n + p] = v.input()[ch].data[idx];
                }
                c.green[p] = v.rgb[1].data[idx];
                for (ch, r) in v.reg.iter().enumerate() {
                    c.reg[p * channels + ch] = r.data[idx];
                }
                if v.sweep.is_some() {
                    continue;
                }
                for (slot, nb) in neighbours.iter().enumerate() {
                    let Some(nb) = nb.map(|m| &self.views[m]) else {
                        continue;
                    };
                    let (nu, nv) = nb.camera.project(q[0], q[1], 0.0);
                    for ch in 0..3 {
                        if let Some(val) = nb.input()[ch].sample(nu, nv) {
                            c.input[(3 + 3 * slot + ch) * n + p] = val;
                        }
                    }
                }
            }
        }
        if v.sweep.is_some() {
            self.sweep_costs(k, (x0, y0), (width, height), &plane, &mut c.input[3 * n..]);
        }
        c
    }

    /// The plane-sweep cost volume of view `k`'s rectangle (channel-major, [`SWEEP_LEVELS`]
    /// planes): at each candidate height, the squared difference between the view's normalized
    /// high-pass and its row neighbours' where the pixel's ray meets that height, averaged over
    /// the neighbours that see it and over a window (the direct method's cost, per camera
    /// pixel), then divided by its mean over the heights, so that 1 is a typical mismatch and
    /// the best registered height stands out by how much less it costs. Pixels no neighbour
    /// sees have 1 at every height (no preference). `plane` holds each pixel's focal-plane
    /// point (row-major).
    fn sweep_costs(
        &self,
        k: usize,
        (x0, y0): (usize, usize),
        (width, height): (usize, usize),
        plane: &[[f64; 2]],
        out: &mut [f32],
    ) {
        let v = &self.views[k];
        let Some(own) = &v.sweep else { return };
        let n = width * height;
        // Sums and counts by row, each row's levels one after another (`[row][level][column]`):
        // rows in parallel, and a level's plane gathered a row at a time.
        let row_len = width * SWEEP_LEVELS;
        let mut sum = vec![0f32; n * SWEEP_LEVELS];
        let mut count = vec![0f32; n * SWEEP_LEVELS];
        let mid = 0.5 * (SWEEP_MIN_MM + SWEEP_MAX_MM);
        let neighbours: Vec<(&Camera, &Gray)> = [v.left, v.right]
            .into_iter()
            .flatten()
            .filter_map(|m| {
                let nb = &self.views[m];
                nb.sweep.as_ref().map(|g| (&nb.camera, g))
            })
            .collect();
        // Where each candidate height sits between the lowest (-1) and the highest (1).
        let ts: Vec<f64> = (0..SWEEP_LEVELS)
            .map(|d| 2.0 * (sweep_height(d) - SWEEP_MIN_MM) / (SWEEP_MAX_MM - SWEEP_MIN_MM) - 1.0)
            .collect();
        sum.par_chunks_mut(row_len)
            .zip(count.par_chunks_mut(row_len))
            .enumerate()
            .for_each(|(j, (sum, count))| {
                for i in 0..width {
                    let (px, py) = (x0 + i, y0 + j);
                    let q = plane[j * width + i];
                    let a = own.data[py * v.width() + px];
                    for &(camera, theirs) in &neighbours {
                        // The neighbour's pixel at three heights, exactly; in between, the
                        // parabola through them (parallax is 1 / distance: nearly linear in
                        // height over a few millimetres).
                        let at = |h: f64| {
                            let p = v.camera.toward_lens(q, h);
                            camera.project(p[0], p[1], h)
                        };
                        let (lo, mi, hi) = (at(SWEEP_MIN_MM), at(mid), at(SWEEP_MAX_MM));
                        for (d, &t) in ts.iter().enumerate() {
                            let quad = |l: f64, m: f64, h: f64| {
                                m + 0.5 * t * (h - l) + 0.5 * t * t * (h + l - 2.0 * m)
                            };
                            let (nu, nv) = (quad(lo.0, mi.0, hi.0), quad(lo.1, mi.1, hi.1));
                            if let Some(b) = theirs.sample(nu, nv) {
                                sum[d * width + i] += (a - b) * (a - b);
                                count[d * width + i] += 1.0;
                            }
                        }
                    }
                }
            });
        let r = sweep_windows(&v.camera).window;
        let plane = |data: &[f32], d: usize| {
            let mut g = Gray::new(width, height);
            for (row, src) in g
                .data
                .chunks_mut(width.max(1))
                .zip(data.chunks(row_len.max(1)))
            {
                row.copy_from_slice(&src[d * width..(d + 1) * width]);
            }
            g
        };
        // Each level's windowed mean cost (-1 where no neighbour sees the pixel), written in
        // place, then each pixel's levels divided by their mean over the levels seen.
        out[..SWEEP_LEVELS * n]
            .par_chunks_mut(n.max(1))
            .enumerate()
            .for_each(|(d, level)| {
                let (s, c) = (box_mean(&plane(&sum, d), r), box_mean(&plane(&count, d), r));
                for ((o, s), c) in level.iter_mut().zip(&s.data).zip(&c.data) {
                    *o = if *c > 1e-3 { s / c } else { -1.0 };
                }
            });
        drop((sum, count));
        let (mut total, mut known) = (vec![0f32; n], vec![0f32; n]);
        for level in out[..SWEEP_LEVELS * n].chunks(n.max(1)) {
            for ((t, k), c) in total.iter_mut().zip(&mut known).zip(level) {
                if *c >= 0.0 {
                    *t += c;
                    *k += 1.0;
                }
            }
        }
        for (t, k) in total.iter_mut().zip(&known) {
            *t /= k.max(1.0);
        }
        out[..SWEEP_LEVELS * n]
            .par_chunks_mut(n.max(1))
            .for_each(|level| {
                for (c, mean) in level.iter_mut().zip(&total) {
                    *c = if *c >= 0.0 && *mean > 1e-6 {
                        *c / mean
                    } else {
                        1.0
                    };
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraParams;
    use crate::instrument::Instrument;

    /// A texture on the object, varying over a few readout pixels (about 0.03 mm at 4x).
    fn texture(x: f64, y: f64) -> f32 {
        let w = std::f64::consts::TAU / 0.17;
        (0.5 + 0.2 * (w * x).sin() * (0.7 * w * y).cos() + 0.15 * (1.3 * w * (x + y)).sin()) as f32
    }

    /// Camera `cam`'s planes of a flat textured object standing `h` mm high.
    fn planes(cam: &Camera, h: f64) -> [Gray; 3] {
        let (w, hh) = (
            cam.instrument.frame.0 as usize,
            cam.instrument.frame.1 as usize,
        );
        let mut g = Gray::new(w, hh);
        for y in 0..hh {
            for x in 0..w {
                let p = cam.unproject(x as f64 + 0.5, y as f64 + 0.5, h);
                g.data[y * w + x] = texture(p[0], p[1]);
            }
        }
        [g.clone(), g.clone(), g]
    }

    #[test]
    fn the_sweep_costs_least_at_the_objects_height() {
        // Two neighbouring cameras of a 1 x 2 array at the 4x readout, looking at a textured
        // plane 1.2 mm high (candidate level 16 of 0..24: -0.4 + 16 * 0.1).
        let ins = Instrument::mcam(1, 2, (56, 792), 4, (1024, 384));
        let cams: Vec<Camera> = (0..2)
            .map(|c| Camera::new(ins, 0, c, CameraParams::default()))
            .collect();
        let h = 1.2;
        let rgb: Vec<Option<[Gray; 3]>> = cams.iter().map(|c| Some(planes(c, h))).collect();
        let frame = FrameViews::new(&rgb, &cams, Registration::HighPass, 0, Input::Sweep);
        // A 16 x 16 crop of the left camera that the right one sees.
        let x0 = (0..1024 - 16)
            .rev()
            .find(|&u| {
                let p = cams[0].unproject(u as f64, 192.0, h);
                let (nu, _) = cams[1].project(p[0], p[1], h);
                nu > 40.0
            })
            .map(|u| u - 60)
            .unwrap_or(0);
        let canvas = Canvas::covering(&cams);
        let c = frame.crop(0, (x0, 184), (16, 16), &canvas);
        let n = 16 * 16;
        assert_eq!(c.input.len(), (3 + SWEEP_LEVELS) * n);
        let mut hits = 0;
        for p in 0..n {
            let cost = |d: usize| c.input[(3 + d) * n + p];
            let best = (0..SWEEP_LEVELS)
                .min_by(|&a, &b| cost(a).total_cmp(&cost(b)))
                .unwrap_or(0);
            hits += usize::from(best == 16);
            // Normalized: the mean over the heights is 1, the best far below it.
            let mean = (0..SWEEP_LEVELS).map(cost).sum::<f32>() / SWEEP_LEVELS as f32;
            assert!((mean - 1.0).abs() < 1e-3, "{mean}");
        }
        assert!(
            hits > n * 9 / 10,
            "{hits} of {n} pixels cost least at 1.2 mm"
        );
    }
}
