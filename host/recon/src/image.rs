//! Raw Bayer frames to grey images, and the local normalization the height search compares.

use rayon::prelude::*;

/// A single-channel image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Gray {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Values.
    pub data: Vec<f32>,
}

impl Gray {
    /// A `width x height` image of zeros.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// The value at integer `(x, y)`, clamped to the border.
    pub fn at(&self, x: isize, y: isize) -> f32 {
        let x = x.clamp(0, self.width as isize - 1) as usize;
        let y = y.clamp(0, self.height as isize - 1) as usize;
        self.data[y * self.width + x]
    }

    /// Bilinear sample at frame coordinates `(u, v)` (pixel centres at `+0.5`); `None` outside.
    pub fn sample(&self, u: f64, v: f64) -> Option<f32> {
        let x = u - 0.5;
        let y = v - 0.5;
        if !(x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64)
        {
            return None;
        }
        // Non-negative here, so truncation is the floor.
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let w = self.width;
        let d = &self.data;
        let top = d[y0 * w + x0] * (1.0 - fx) + d[y0 * w + x1] * fx;
        let bottom = d[y1 * w + x0] * (1.0 - fx) + d[y1 * w + x1] * fx;
        Some(top * (1.0 - fy) + bottom * fy)
    }
}

/// Luminance of a raw Bayer frame (any 2 x 2 pattern): the mean of each pixel's 2 x 2
/// neighbourhood, which holds one of each colour site, so every pattern gives the same grey.
pub fn bayer_to_gray(raw: &[u8], width: usize, height: usize) -> Gray {
    let mut g = Gray::new(width, height);
    if width < 2 || height < 2 || raw.len() < width * height {
        return g;
    }
    for y in 0..height {
        let y1 = if y + 1 < height { y + 1 } else { y - 1 };
        for x in 0..width {
            let x1 = if x + 1 < width { x + 1 } else { x - 1 };
            let s = u32::from(raw[y * width + x])
                + u32::from(raw[y * width + x1])
                + u32::from(raw[y1 * width + x])
                + u32::from(raw[y1 * width + x1]);
            g.data[y * width + x] = s as f32 / (4.0 * 255.0);
        }
    }
    g
}

/// Box mean over a `(2r+1)^2` window (clamped at the border), by separable running sums.
pub fn box_mean(img: &Gray, r: usize) -> Gray {
    let (w, h) = (img.width, img.height);
    let mut out = Gray::new(w, h);
    if w == 0 || h == 0 || img.data.len() < w * h {
        return out;
    }
    // Separable running sums (in f64, so they do not drift): each row's window sums, then
    // down each column of those, in bands of rows in parallel.
    let mut rows = vec![0f64; w * h];
    rows.par_chunks_mut(w)
        .zip(img.data.par_chunks(w))
        .for_each(|(sums, src)| {
            let mut s: f64 = src[..(r + 1).min(w)].iter().map(|v| f64::from(*v)).sum();
            for x in 0..w {
                sums[x] = s;
                if x + r + 1 < w {
                    s += f64::from(src[x + r + 1]);
                }
                if x >= r {
                    s -= f64::from(src[x - r]);
                }
            }
        });
    let x_count: Vec<f64> = (0..w)
        .map(|x| ((x + r + 1).min(w) - x.saturating_sub(r)) as f64)
        .collect();
    const BAND: usize = 16;
    out.data
        .par_chunks_mut(BAND * w)
        .enumerate()
        .for_each(|(b, band)| {
            let first = b * BAND;
            let mut acc = vec![0f64; w];
            for y in first.saturating_sub(r)..(first + r + 1).min(h) {
                for (a, v) in acc.iter_mut().zip(&rows[y * w..(y + 1) * w]) {
                    *a += v;
                }
            }
            for (k, line) in band.chunks_mut(w).enumerate() {
                let y = first + k;
                let count = ((y + r + 1).min(h) - y.saturating_sub(r)) as f64;
                for ((o, a), c) in line.iter_mut().zip(&acc).zip(&x_count) {
                    *o = (a / (c * count)) as f32;
                }
                if y + r + 1 < h {
                    let add = &rows[(y + r + 1) * w..(y + r + 2) * w];
                    for (a, v) in acc.iter_mut().zip(add) {
                        *a += v;
                    }
                }
                if y >= r {
                    let sub = &rows[(y - r) * w..(y - r + 1) * w];
                    for (a, v) in acc.iter_mut().zip(sub) {
                        *a -= v;
                    }
                }
            }
        });
    out
}

/// Normalized high-pass: `(I - mean) / std` over a `(2r+1)^2` window. Removes each camera's
/// gain, vignetting and illumination differences before views are compared.
pub fn normalized_high_pass(img: &Gray, r: usize) -> Gray {
    let mean = box_mean(img, r);
    let sq = Gray {
        data: img.data.iter().map(|v| v * v).collect(),
        ..img.clone()
    };
    let mean_sq = box_mean(&sq, r);
    let mut out = Gray::new(img.width, img.height);
    for i in 0..img.data.len() {
        let var = (mean_sq.data[i] - mean.data[i] * mean.data[i]).max(0.0);
        out.data[i] = (img.data[i] - mean.data[i]) / (var.sqrt() + 1e-3);
    }
    out
}

/// The colour filter layout of a Bayer sensor (the datasheet's, through [`imaging`]).
pub use imaging::BayerPattern;

/// The colour planes of an 8-bit Bayer frame with `pattern`, each at full size and scaled to
/// 0..1 ([`imaging::demosaic`], the project's one demosaic).
pub fn bayer_to_rgb_with(
    raw: &[u8],
    width: usize,
    height: usize,
    pattern: BayerPattern,
) -> [Gray; 3] {
    imaging::demosaic(raw, width, height, pattern, 255.0).map(|data| Gray {
        width,
        height,
        data,
    })
}

/// `mask` (row-major, `w x h`) eroded by a `(2r+1)^2` square: a pixel stays if its whole
/// window is set (outside the image counts as unset).
///
/// imageproc's erosion (through its distance transform, in the L-infinity norm: the square)
/// clears every pixel within `k <= 255` of an unset one; a one-pixel unset border makes the
/// outside count, and wider squares are eroded in steps (squares add: `a` then `b` is `a + b`).
pub fn erode(mask: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    if r == 0 {
        return mask.to_vec();
    }
    if r.saturating_mul(2).saturating_add(1) > w.min(h) {
        return vec![false; w * h];
    }
    let (Ok(pw), Ok(ph)) = (u32::try_from(w + 2), u32::try_from(h + 2)) else {
        return vec![false; w * h];
    };
    let mut img = image::GrayImage::from_fn(pw, ph, |x, y| {
        let (x, y) = (x as usize, y as usize);
        let set = x > 0 && y > 0 && x <= w && y <= h && mask[(y - 1) * w + x - 1];
        image::Luma([if set { 255 } else { 0 }])
    });
    in_steps(r, |k| {
        imageproc::morphology::erode_mut(&mut img, imageproc::distance_transform::Norm::LInf, k);
    });
    let raw = img.as_raw();
    let mut out = vec![false; w * h];
    for (y, row) in out.chunks_exact_mut(w).enumerate() {
        let src = &raw[(y + 1) * (w + 2) + 1..(y + 1) * (w + 2) + 1 + w];
        for (o, v) in row.iter_mut().zip(src) {
            *o = *v != 0;
        }
    }
    out
}

/// A square of radius `r` applied as squares of at most 254 (`step(k)` each; squares add):
/// imageproc's distance transform saturates at 255, so one step of 255 would reach everything.
fn in_steps(r: usize, mut step: impl FnMut(u8)) {
    let mut left = r;
    while left > 0 {
        let k = left.min(usize::from(u8::MAX - 1));
        step(k as u8);
        left -= k;
    }
}

/// `mask` (row-major, `w x h`) dilated by a `(2r+1)^2` square: a pixel is set if any pixel
/// of its window is (imageproc's dilation in the L-infinity norm, in steps of at most 254).
pub fn dilate(mask: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    if r == 0 || mask.len() != w * h {
        return mask.to_vec();
    }
    let (Ok(pw), Ok(ph)) = (u32::try_from(w), u32::try_from(h)) else {
        return mask.to_vec();
    };
    let mut img = image::GrayImage::from_fn(pw, ph, |x, y| {
        image::Luma([if mask[y as usize * w + x as usize] {
            255
        } else {
            0
        }])
    });
    in_steps(r, |k| {
        imageproc::morphology::dilate_mut(&mut img, imageproc::distance_transform::Norm::LInf, k);
    });
    img.as_raw().iter().map(|v| *v != 0).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The erosion agrees with its definition (every pixel of the window set, outside unset),
    /// at the borders, for holes, and for squares wider than one distance-transform step.
    #[test]
    fn erode_is_the_window_test() {
        let (w, h) = (613, 29);
        let mask: Vec<bool> = (0..w * h)
            .map(|k| (k * 7919) % 97 != 0 && (k % w) < 600)
            .collect();
        for r in [1, 2, 5, 14] {
            let got = erode(&mask, w, h, r);
            for y in 0..h {
                for x in 0..w {
                    let inside = x >= r && y >= r && x + r < w && y + r < h;
                    let want = inside
                        && (y - r..=y + r).all(|yy| (x - r..=x + r).all(|xx| mask[yy * w + xx]));
                    assert_eq!(got[y * w + x], want, "r {r} at ({x}, {y})");
                }
            }
        }
        // A square of side 601 eroded by 260 (two steps) keeps its centre pixel only.
        let n = 601;
        let full = vec![true; n * n];
        let e = erode(&full, n, n, 300);
        assert_eq!(e.iter().filter(|v| **v).count(), 1);
        assert!(e[300 * n + 300]);
        let e = erode(&full, n, n, 260);
        assert_eq!(e.iter().filter(|v| **v).count(), 81 * 81);
    }

    /// The dilation agrees with its definition (any pixel of the window set), at the borders
    /// and for squares wider than one dilation step.
    #[test]
    fn dilate_is_the_window_test() {
        let (w, h) = (71, 23);
        let mask: Vec<bool> = (0..w * h).map(|k| (k * 7919) % 211 == 0).collect();
        for r in [1, 2, 5, 14] {
            let got = dilate(&mask, w, h, r);
            for y in 0..h {
                for x in 0..w {
                    let want = (y.saturating_sub(r)..(y + r + 1).min(h)).any(|j| {
                        (x.saturating_sub(r)..(x + r + 1).min(w)).any(|i| mask[j * w + i])
                    });
                    assert_eq!(got[y * w + x], want, "r {r} at ({x}, {y})");
                }
            }
        }
        let n = 601;
        let mut one = vec![false; n * n];
        one[300 * n + 300] = true;
        assert_eq!(
            dilate(&one, n, n, 300).iter().filter(|v| **v).count(),
            n * n
        );
        assert_eq!(
            dilate(&one, n, n, 260).iter().filter(|v| **v).count(),
            521 * 521
        );
    }

    /// The running sums agree with the definition (a clipped window's plain mean), at the
    /// borders and for windows wider than the image.
    #[test]
    fn box_mean_is_the_clipped_window_mean() {
        let (w, h) = (37, 41);
        let mut img = Gray::new(w, h);
        for (k, v) in img.data.iter_mut().enumerate() {
            *v = ((k * 7919) % 101) as f32 / 101.0;
        }
        for r in [0, 1, 6, 20, 50] {
            let fast = box_mean(&img, r);
            for y in 0..h {
                for x in 0..w {
                    let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                    let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
                    let mut s = 0f64;
                    for yy in y0..y1 {
                        for xx in x0..x1 {
                            s += f64::from(img.data[yy * w + xx]);
                        }
                    }
                    let want = s / ((x1 - x0) * (y1 - y0)) as f64;
                    let got = f64::from(fast.data[y * w + x]);
                    assert!(
                        (got - want).abs() < 1e-6,
                        "r {r} at ({x}, {y}): {got} vs {want}"
                    );
                }
            }
        }
    }
}
