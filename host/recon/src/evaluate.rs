//! Gauge-block accuracy and precision as the paper's Table S1 defines them: remove the one
//! global height offset that minimizes the mean squared error over all evaluated pixels (the
//! blocks and the background, nominal 0); then per block and for the background, accuracy is
//! |mean error| and precision the standard deviation of the heights (interiors only: edges are
//! eroded so that only flat regions count). The means are over the background and the blocks,
//! as Table S1's are. Without ground truth, [`crate::segment`] finds the blocks.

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
    /// Pixels evaluated.
    pub pixels: usize,
}

/// The evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GaugeReport {
    /// Mean of the accuracies of the background and the blocks, micrometres.
    pub mean_accuracy_um: f64,
    /// Mean of their precisions, micrometres.
    pub mean_precision_um: f64,
    /// The global offset removed, micrometres.
    pub offset_um: f64,
    /// The background (nominal 0, first), then each block.
    pub gauge_blocks: Vec<BlockResult>,
}

/// Evaluate `heights` (mm, on `canvas`) at `blocks`, eroding each by `margin_mm`; pixels where
/// `valid` is false are skipped. The background (nominal 0) is every valid pixel farther than
/// `margin_mm` from all blocks: it is the first entry of the report's blocks, as in Table S1.
/// Points within `margin_mm` of an invalid one (the edge of what two cameras see) are left
/// out too, as [`crate::segment::gauge_blocks`] leaves them out.
pub fn gauge_blocks(
    canvas: &Canvas,
    heights: &Gray,
    valid: &dyn Fn(usize) -> bool,
    blocks: &[Block],
    margin_mm: f64,
) -> GaugeReport {
    let mut samples: Vec<(f64, Vec<f64>)> = std::iter::once(0.0)
        .chain(blocks.iter().map(|b| b.nominal_mm))
        .map(|n| (n, Vec::new()))
        .collect();
    let r = (margin_mm / canvas.pixel_mm)
        .round()
        .clamp(0.0, (canvas.width + canvas.height) as f64) as usize;
    let inner = crate::segment::erode(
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
                samples[b + 1].1.push(h);
            } else if !blocks.iter().any(|b| within(b, margin_mm)) {
                samples[0].1.push(h);
            }
        }
    }
    report(&samples)
}

/// Table S1 from height samples grouped by nominal height (mm): the global offset minimizing
/// the MSE over every sample, then per group |mean error| and standard deviation.
pub fn report(samples: &[(f64, Vec<f64>)]) -> GaugeReport {
    // The offset minimizing the MSE over all pixels is their mean error.
    let (mut sum, mut n) = (0.0, 0usize);
    for (nominal, s) in samples {
        sum += s.iter().map(|h| h - nominal).sum::<f64>();
        n += s.len();
    }
    let offset = if n > 0 { sum / n as f64 } else { 0.0 };
    let results: Vec<BlockResult> = samples
        .iter()
        .map(|(nominal, s)| {
            let m = s.len().max(1) as f64;
            let mean = s.iter().sum::<f64>() / m;
            let var = s.iter().map(|h| (h - mean).powi(2)).sum::<f64>() / m;
            BlockResult {
                nominal_mm: *nominal,
                accuracy_um: if s.is_empty() {
                    f64::NAN
                } else {
                    (mean - offset - nominal).abs() * 1e3
                },
                precision_um: var.sqrt() * 1e3,
                pixels: s.len(),
            }
        })
        .collect();
    // Blocks no two cameras see have nothing to say; the means are over the others.
    let seen: Vec<&BlockResult> = results.iter().filter(|r| r.pixels > 0).collect();
    let k = seen.len().max(1) as f64;
    GaugeReport {
        mean_accuracy_um: seen.iter().map(|r| r.accuracy_um).sum::<f64>() / k,
        mean_precision_um: seen.iter().map(|r| r.precision_um).sum::<f64>() / k,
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

/// Height error against a true height map on the same grid, over `valid` pixels: the RMS of
/// the raw error and after removing the one global offset (the mean error), micrometres.
pub fn height_rmse(
    heights: &Gray,
    truth: &Gray,
    valid: &dyn Fn(usize) -> bool,
) -> (f64, f64, usize) {
    let errs: Vec<f64> = (0..heights.data.len().min(truth.data.len()))
        .filter(|&k| valid(k))
        .map(|k| f64::from(heights.data[k]) - f64::from(truth.data[k]))
        .collect();
    let n = errs.len().max(1) as f64;
    let raw = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let mean = errs.iter().sum::<f64>() / n;
    let centred = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    (raw * 1e3, centred * 1e3, errs.len())
}
