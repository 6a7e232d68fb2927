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

/// The colour filter layout of a Bayer sensor, named as datasheets do: the first two sites of
/// the first row, then the first two of the second (`Gbrg`: G B G B ..., then R G R G ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum BayerPattern {
    /// R G / G B (the simulator's sensor).
    #[default]
    Rggb,
    /// B G / G R.
    Bggr,
    /// G R / B G.
    Grbg,
    /// G B / R G.
    Gbrg,
}

impl BayerPattern {
    /// Every pattern.
    pub const ALL: [Self; 4] = [Self::Rggb, Self::Bggr, Self::Grbg, Self::Gbrg];

    /// The datasheet name (`"GBRG"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Rggb => "RGGB",
            Self::Bggr => "BGGR",
            Self::Grbg => "GRBG",
            Self::Gbrg => "GBRG",
        }
    }

    /// The pattern a datasheet name means (any case).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|p| p.name().eq_ignore_ascii_case(name))
    }

    /// The pattern of a frame whose first site is this one's `(dx, dy)` (each 0 or 1): what a
    /// crop at an odd column or row reads.
    pub fn shifted(self, dx: u32, dy: u32) -> Self {
        let (dx, dy) = ((dx % 2) as usize, (dy % 2) as usize);
        let same = |p: &Self| {
            (0..2).all(|y| (0..2).all(|x| p.channel(x, y) == self.channel(x + dx, y + dy)))
        };
        Self::ALL.into_iter().find(same).unwrap_or(self)
    }

    /// The channel (0 R, 1 G, 2 B) of the site at column `x`, row `y`.
    pub fn channel(self, x: usize, y: usize) -> usize {
        // Where red sits in the 2 x 2 tile; blue is diagonal to it, green elsewhere.
        let (rx, ry) = match self {
            Self::Rggb => (0, 0),
            Self::Bggr => (1, 1),
            Self::Grbg => (1, 0),
            Self::Gbrg => (0, 1),
        };
        match (x % 2 == rx, y % 2 == ry) {
            (true, true) => 0,
            (false, false) => 2,
            _ => 1,
        }
    }
}

/// The colour planes of an RGGB Bayer frame (R at even rows and columns), each at full size:
/// see [`bayer_to_rgb_with`].
pub fn bayer_to_rgb(raw: &[u8], width: usize, height: usize) -> [Gray; 3] {
    bayer_to_rgb_with(raw, width, height, BayerPattern::Rggb)
}

/// The colour planes of a Bayer frame with `pattern`, each at full size: every pixel's
/// channel is the mean of that channel's sites in its 3 x 3 neighbourhood (bilinear
/// demosaicing), scaled to 0..1.
pub fn bayer_to_rgb_with(
    raw: &[u8],
    width: usize,
    height: usize,
    pattern: BayerPattern,
) -> [Gray; 3] {
    let mut out = [
        Gray::new(width, height),
        Gray::new(width, height),
        Gray::new(width, height),
    ];
    if raw.len() < width * height {
        return out;
    }
    let channel = |x: usize, y: usize| pattern.channel(x, y);
    for y in 0..height {
        for x in 0..width {
            let mut sum = [0f32; 3];
            let mut n = [0f32; 3];
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx < 0 || yy < 0 || xx >= width as i64 || yy >= height as i64 {
                        continue;
                    }
                    let (xx, yy) = (xx as usize, yy as usize);
                    let c = channel(xx, yy);
                    sum[c] += f32::from(raw[yy * width + xx]);
                    n[c] += 1.0;
                }
            }
            for c in 0..3 {
                out[c].data[y * width + x] = if n[c] > 0.0 {
                    sum[c] / n[c] / 255.0
                } else {
                    0.0
                };
            }
        }
    }
    out
}

/// `mask` (row-major, `w x h`) eroded by a `(2r+1)^2` square: a pixel stays if its whole
/// window is set (outside the image counts as unset).
pub fn erode(mask: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    if r == 0 {
        return mask.to_vec();
    }
    if 2 * r.min(w.max(h)) + 1 > w.min(h) {
        return vec![false; w * h];
    }
    let mut sat = vec![0u32; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0u32;
        for x in 0..w {
            row += u32::from(mask[y * w + x]);
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
        }
    }
    let full = ((2 * r + 1) * (2 * r + 1)) as u32;
    let mut out = vec![false; w * h];
    for y in r..h.saturating_sub(r) {
        for x in r..w.saturating_sub(r) {
            let (x0, y0, x1, y1) = (x - r, y - r, x + r + 1, y + r + 1);
            let n = sat[y1 * (w + 1) + x1] + sat[y0 * (w + 1) + x0]
                - sat[y0 * (w + 1) + x1]
                - sat[y1 * (w + 1) + x0];
            out[y * w + x] = n == full;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// The datasheet layouts, restated as the 2 x 2 tile read row by row.
    #[test]
    fn bayer_patterns_match_their_names() {
        for (p, tile) in [
            (BayerPattern::Rggb, "RGGB"),
            (BayerPattern::Bggr, "BGGR"),
            (BayerPattern::Grbg, "GRBG"),
            (BayerPattern::Gbrg, "GBRG"),
        ] {
            let read: String = [
                (0, 0),
                (1, 0),
                (0, 1),
                (1, 1),
                (2, 2),
                (3, 2),
                (2, 3),
                (3, 3),
            ]
            .iter()
            .map(|&(x, y)| ['R', 'G', 'B'][p.channel(x, y)])
            .collect();
            assert_eq!(read, format!("{tile}{tile}"), "{p:?}");
            assert_eq!(BayerPattern::from_name(&tile.to_lowercase()), Some(p));
        }
        assert_eq!(BayerPattern::from_name("RGBG"), None);
        // One site right of GBRG's first is B G / G R; one down is R G / G B.
        assert_eq!(BayerPattern::Gbrg.shifted(1, 0), BayerPattern::Bggr);
        assert_eq!(BayerPattern::Gbrg.shifted(0, 1), BayerPattern::Rggb);
        assert_eq!(BayerPattern::Rggb.shifted(1, 1), BayerPattern::Bggr);
        assert_eq!(BayerPattern::Grbg.shifted(0, 0), BayerPattern::Grbg);
    }

    /// A flat colour mosaicked with any pattern comes back as that colour.
    #[test]
    fn demosaicing_honours_the_pattern() {
        let rgb = [200u8, 100, 40];
        for p in BayerPattern::ALL {
            let raw: Vec<u8> = (0..8 * 6).map(|i| rgb[p.channel(i % 8, i / 8)]).collect();
            let planes = bayer_to_rgb_with(&raw, 8, 6, p);
            for (c, plane) in planes.iter().enumerate() {
                let want = f32::from(rgb[c]) / 255.0;
                assert!(
                    plane.data.iter().all(|v| (v - want).abs() < 1e-6),
                    "{p:?} {c}"
                );
            }
        }
    }
}
