//! Gauge-block accuracy and precision as the paper's Table S1 defines them: remove the one
//! global height offset that minimizes the mean squared error over all evaluated pixels (the
//! blocks and the background, nominal 0); then per block and for the background, accuracy is
//! |mean error| and precision the standard deviation of the heights (interiors only: edges are
//! eroded so that only flat regions count). The means are over the background and the blocks,
//! as Table S1's are. Beside the precision, a robust precision (1.4826 x the median absolute
//! deviation, which equals the standard deviation for Gaussian errors and ignores outliers)
//! tells heavy tails from plain noise. Every pixel of a block's eroded footprint counts; those
//! the reconstruction left without a height (NaN: no view could decide) are counted as
//! missing, so that a sparse map cannot look precise unnoticed. Blocks are matched by
//! position ([`gauge_blocks`], from the truth or a layout file); without either,
//! [`crate::segment`] finds them.

use serde::Serialize;

use crate::canvas::Canvas;
use crate::image::Gray;

/// A gauge block: where it stands and how tall it is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Block {
    /// Centre, mm.
    pub center_mm: [f64; 2],
    /// Size, mm.
    pub size_mm: [f64; 2],
    /// Nominal height, mm.
    pub nominal_mm: f64,
}

/// One block's result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BlockResult {
    /// Nominal height, mm.
    pub nominal_mm: f64,
    /// |mean error| after the global offset, micrometres (NaN, written `null`, if unseen).
    pub accuracy_um: f64,
    /// Standard deviation within the block, micrometres.
    pub precision_um: f64,
    /// 1.4826 x the median absolute deviation within the block, micrometres.
    pub robust_precision_um: f64,
    /// Pixels evaluated.
    pub pixels: usize,
    /// Pixels of the footprint the reconstruction left without a height.
    pub missing: usize,
}

/// The evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GaugeReport {
    /// Mean of the accuracies of the background and the blocks, micrometres.
    pub mean_accuracy_um: f64,
    /// Mean of their precisions, micrometres.
    pub mean_precision_um: f64,
    /// Mean of their robust precisions, micrometres.
    pub mean_robust_precision_um: f64,
    /// Share of the evaluated footprints' pixels that have a height.
    pub coverage: f64,
    /// The global offset removed, micrometres.
    pub offset_um: f64,
    /// The background (nominal 0, first), then each block.
    pub gauge_blocks: Vec<BlockResult>,
}

/// The paper's Table S1 means (accuracy, precision, um) at a readout binning of 1, 2 or 4:
/// 1x 18.4 / 16.7, 2x 9.8 / 26.9, 4x 37.1 / 74.3. `None` for other binnings.
pub fn paper_table_s1(downsample: u32) -> Option<(f64, f64)> {
    match downsample {
        1 => Some((18.4, 16.7)),
        2 => Some((9.8, 26.9)),
        4 => Some((37.1, 74.3)),
        _ => None,
    }
}

/// Evaluate `heights` (mm, on `canvas`) at `blocks`, eroding each by `margin_mm`; pixels where
/// `valid` is false (fewer than two cameras see them) are skipped. The background (nominal 0)
/// is every valid pixel farther than `margin_mm` from all blocks: it is the first entry of the
/// report's blocks, as in Table S1. Points within `margin_mm` of an invalid one (the edge of
/// what two cameras see) are left out too, as [`crate::segment::find_blocks`] leaves them out.
/// Valid pixels whose height is not finite count as missing.
pub fn gauge_blocks(
    canvas: &Canvas,
    heights: &Gray,
    valid: &dyn Fn(usize) -> bool,
    blocks: &[Block],
    margin_mm: f64,
) -> GaugeReport {
    let mut samples: Vec<Samples> = std::iter::once(0.0)
        .chain(blocks.iter().map(|b| b.nominal_mm))
        .map(Samples::new)
        .collect();
    let r = (margin_mm / canvas.pixel_mm)
        .round()
        .clamp(0.0, (canvas.width + canvas.height) as f64) as usize;
    let inner = crate::image::erode(
        &(0..canvas.width * canvas.height)
            .map(valid)
            .collect::<Vec<_>>(),
        canvas.width,
        canvas.height,
        r,
    );
    for j in 0..canvas.height {
        for i in 0..canvas.width {
            let k = j * canvas.width + i;
            if !inner[k] {
                continue;
            }
            let (x, y) = canvas.center(i, j);
            let within = |b: &Block, m: f64| {
                (x - b.center_mm[0]).abs() <= b.size_mm[0] / 2.0 + m
                    && (y - b.center_mm[1]).abs() <= b.size_mm[1] / 2.0 + m
            };
            let h = f64::from(heights.data[k]);
            if let Some(b) = blocks.iter().position(|b| within(b, -margin_mm)) {
                samples[b + 1].push(h);
            } else if !blocks.iter().any(|b| within(b, margin_mm)) {
                samples[0].push(h);
            }
        }
    }
    report(&samples)
}

/// The heights found at one block (or the background), and how many of its pixels had none.
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    /// Nominal height, mm.
    pub nominal_mm: f64,
    /// Heights found, mm.
    pub heights: Vec<f64>,
    /// Pixels without a height.
    pub missing: usize,
}

impl Samples {
    /// No samples yet at a block of `nominal_mm`.
    pub fn new(nominal_mm: f64) -> Self {
        Self {
            nominal_mm,
            heights: Vec::new(),
            missing: 0,
        }
    }

    /// Add a pixel's height (a non-finite one counts as missing).
    pub fn push(&mut self, h: f64) {
        if h.is_finite() {
            self.heights.push(h);
        } else {
            self.missing += 1;
        }
    }
}

/// The median of `v` (NaN if empty); `v` is reordered.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// 1.4826 x the median absolute deviation of `v` from its median (NaN if empty).
pub fn robust_sigma(v: &[f64]) -> f64 {
    let mut w = v.to_vec();
    let m = median(&mut w);
    let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    1.4826 * median(&mut dev)
}

/// Table S1 from height samples grouped by nominal height (mm): the global offset minimizing
/// the MSE over every sample, then per group |mean error|, standard deviation and robust
/// standard deviation.
pub fn report(samples: &[Samples]) -> GaugeReport {
    // The offset minimizing the MSE over all pixels is their mean error.
    let (mut sum, mut n) = (0.0, 0usize);
    for s in samples {
        sum += s.heights.iter().map(|h| h - s.nominal_mm).sum::<f64>();
        n += s.heights.len();
    }
    let offset = if n > 0 { sum / n as f64 } else { 0.0 };
    let results: Vec<BlockResult> = samples
        .iter()
        .map(|s| {
            let h = &s.heights;
            let m = h.len().max(1) as f64;
            let mean = h.iter().sum::<f64>() / m;
            let var = h.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / m;
            BlockResult {
                nominal_mm: s.nominal_mm,
                accuracy_um: if h.is_empty() {
                    f64::NAN
                } else {
                    (mean - offset - s.nominal_mm).abs() * 1e3
                },
                precision_um: var.sqrt() * 1e3,
                robust_precision_um: robust_sigma(h) * 1e3,
                pixels: h.len(),
                missing: s.missing,
            }
        })
        .collect();
    // Blocks no two cameras see have nothing to say; the means are over the others.
    let seen: Vec<&BlockResult> = results.iter().filter(|r| r.pixels > 0).collect();
    let k = seen.len().max(1) as f64;
    let (found, missing) = results
        .iter()
        .fold((0, 0), |(a, b), r| (a + r.pixels, b + r.missing));
    GaugeReport {
        mean_accuracy_um: seen.iter().map(|r| r.accuracy_um).sum::<f64>() / k,
        mean_precision_um: seen.iter().map(|r| r.precision_um).sum::<f64>() / k,
        mean_robust_precision_um: seen.iter().map(|r| r.robust_precision_um).sum::<f64>() / k,
        coverage: found as f64 / (found + missing).max(1) as f64,
        offset_um: offset * 1e3,
        gauge_blocks: results,
    }
}

/// Registration error of cameras `est` against the true `truth`, pixels RMS over overlapping
/// views: a pixel of one camera is mapped to the focal plane and into a neighbour with the
/// estimate, and compared with where the true geometry puts it (a grid of every 16th pixel).
/// A motion of the whole array, which no calibration can see, does not count.
pub fn registration_rms(est: &[crate::Camera], truth: &[crate::Camera]) -> f64 {
    let (mut s, mut n) = (0.0, 0u64);
    for a in 0..est.len().min(truth.len()) {
        let (w, h) = truth[a].instrument.frame;
        let (w, h) = (f64::from(w), f64::from(h));
        for b in 0..est.len().min(truth.len()) {
            if a == b {
                continue;
            }
            let mut v = 8.0;
            while v < h - 8.0 {
                let mut u = 8.0;
                while u < w - 8.0 {
                    let pt = truth[a].unproject(u, v, 0.0);
                    let (tu, tv) = truth[b].project(pt[0], pt[1], 0.0);
                    if tu >= 4.0 && tu < w - 4.0 && tv >= 4.0 && tv < h - 4.0 {
                        let pe = est[a].unproject(u, v, 0.0);
                        let (eu, ev) = est[b].project(pe[0], pe[1], 0.0);
                        s += (eu - tu).powi(2) + (ev - tv).powi(2);
                        n += 1;
                    }
                    u += 16.0;
                }
                v += 16.0;
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// Height error against a true height map on the same grid, over `valid` pixels with a
/// height: the RMS of the raw error and after removing the one global offset (the mean error),
/// micrometres, and the number of pixels.
pub fn height_rmse(
    heights: &Gray,
    truth: &Gray,
    valid: &dyn Fn(usize) -> bool,
) -> (f64, f64, usize) {
    let errs: Vec<f64> = (0..heights.data.len().min(truth.data.len()))
        .filter(|&k| valid(k) && heights.data[k].is_finite())
        .map(|k| f64::from(heights.data[k]) - f64::from(truth.data[k]))
        .collect();
    let n = errs.len().max(1) as f64;
    let raw = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let mean = errs.iter().sum::<f64>() / n;
    let centred = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    (raw * 1e3, centred * 1e3, errs.len())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Two blocks side by side on a 0.1 mm grid, read at `left` and `right` mm, background 0.
    fn map(left: f32, right: f32) -> (Canvas, Gray, Vec<Block>) {
        let canvas = Canvas {
            x0: 0.0,
            y0: 0.0,
            pixel_mm: 0.1,
            width: 300,
            height: 100,
        };
        let blocks = vec![
            Block {
                center_mm: [7.5, 5.0],
                size_mm: [5.0, 5.0],
                nominal_mm: 1.0,
            },
            Block {
                center_mm: [22.5, 5.0],
                size_mm: [5.0, 5.0],
                nominal_mm: 1.02,
            },
        ];
        let mut g = canvas.image();
        for j in 0..canvas.height {
            for i in 0..canvas.width {
                let (x, y) = canvas.center(i, j);
                let on = |b: &Block| {
                    (x - b.center_mm[0]).abs() <= 2.5 && (y - b.center_mm[1]).abs() <= 2.5
                };
                g.data[j * canvas.width + i] = if on(&blocks[0]) {
                    left
                } else if on(&blocks[1]) {
                    right
                } else {
                    0.0
                };
            }
        }
        (canvas, g, blocks)
    }

    #[test]
    fn blocks_are_matched_by_position_not_by_rank() {
        // The 1.00 mm block read 1.03, the 1.02 mm block read 1.01: ranked, each would get the
        // other's nominal height and look 10 um off; by position they are 30 and 10 um off.
        let (canvas, g, blocks) = map(1.03, 1.01);
        let r = gauge_blocks(&canvas, &g, &|_| true, &blocks, 0.5);
        let acc: Vec<f64> = r.gauge_blocks.iter().map(|b| b.accuracy_um).collect();
        let offset = r.offset_um / 1e3;
        assert!((acc[1] - (30.0 - offset * 1e3).abs()).abs() < 0.5, "{r:?}");
        assert!((acc[2] - (10.0 + offset * 1e3).abs()).abs() < 0.5, "{r:?}");
        assert!(acc[1] > 20.0, "{r:?}");
    }

    #[test]
    fn missing_heights_are_counted_not_dropped_silently() {
        let (canvas, mut g, blocks) = map(1.0, 1.02);
        // A third of the first block without a height.
        let mut holes = 0;
        for (k, v) in g.data.iter_mut().enumerate() {
            let (i, j) = (k % canvas.width, k / canvas.width);
            if (55..75).contains(&i) && (30..70).contains(&j) && i % 3 == 0 {
                *v = f32::NAN;
                holes += 1;
            }
        }
        let r = gauge_blocks(&canvas, &g, &|_| true, &blocks, 0.5);
        let b = &r.gauge_blocks[1];
        assert!(b.missing > 0 && b.missing <= holes, "{b:?}");
        assert!(r.coverage < 1.0);
        assert!(b.accuracy_um < 1.0 && b.precision_um < 1.0, "{b:?}");
    }

    #[test]
    fn robust_sigma_is_the_standard_deviation_without_the_tails() {
        let mut v: Vec<f64> = (0..1000)
            .map(|i| {
                // A deterministic near-Gaussian sample: sum of 12 uniforms.
                let mut s = 0.0;
                for k in 0..12u64 {
                    s += (crate::evaluate::tests::hash(i * 12 + k) as f64) / (u32::MAX as f64);
                }
                s - 6.0
            })
            .collect();
        let plain = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        assert!((robust_sigma(&v) / plain(&v) - 1.0).abs() < 0.1);
        // 3 % outliers at 50 sigma: the standard deviation explodes, the robust one does not.
        for x in v.iter_mut().take(30) {
            *x = 50.0;
        }
        assert!(plain(&v) > 5.0);
        assert!(robust_sigma(&v) < 1.2);
    }

    fn hash(i: u64) -> u32 {
        let mut z = i.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as u32
    }
}
