//! Gauge blocks found in a height map without ground truth (real recordings): the map is split
//! into the background plane and the regions standing above it (Otsu's split on the heights
//! two cameras see finds the background; half the lowest nominal height above its median is
//! the threshold), both are eroded so that only flat interiors count, the largest
//! raised regions are the blocks, and nominal heights are assigned by rank. Each block's
//! footprint is its region with holes filled, so that pixels below the threshold inside a
//! block still count. Rank matching can swap blocks whose heights the map does not separate:
//! when two blocks' medians are closer than their spread it refuses (a layout file, matched
//! by position, is the reliable way: [`crate::evaluate::gauge_blocks`]). The evaluation is
//! then [`crate::evaluate::report`], the same Table S1 as with ground truth.

use crate::evaluate::{GaugeReport, Samples, report, robust_sigma};
use crate::image::{Gray, erode};

/// Why the blocks could not be found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    /// No nominal heights, or one that is not a positive number.
    #[error("gauge heights must be positive numbers (mm), at least one: {0}")]
    Heights(String),
    /// Too few valid heights to tell blocks from background.
    #[error("only {0} height(s) two cameras see: nothing to segment")]
    Empty(usize),
    /// Two blocks measured closer together than their spread: matching by rank could swap
    /// them.
    #[error(
        "two blocks measured {low_mm:.3} and {high_mm:.3} mm (medians) are closer than their \
         spread ({spread_um:.0} um): matching nominal heights by rank could swap them; give \
         their positions with --gauge-layout"
    )]
    Ambiguous {
        /// The lower block's median height, mm.
        low_mm: f64,
        /// The higher block's, mm.
        high_mm: f64,
        /// The larger of their robust spreads, micrometres.
        spread_um: f64,
    },
    /// Fewer raised regions than blocks named.
    #[error(
        "found {found} flat region(s) above the background (at least {min_area_px} pixels \
         after eroding {erode_px} px), but {named} gauge height(s) were given"
    )]
    TooFew {
        /// Regions found.
        found: usize,
        /// Heights given.
        named: usize,
        /// Smallest region kept, pixels.
        min_area_px: usize,
        /// Erosion, pixels.
        erode_px: usize,
    },
}

/// What the segmentation labels each pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    /// Not evaluated (invalid, an edge, or a region that is not a block).
    None,
    /// The background plane (nominal 0).
    Background,
    /// Block `k` of the nominal heights in ascending order.
    Block(usize),
}

/// The blocks found and the evaluation.
#[derive(Debug, Clone)]
pub struct Segmentation {
    /// Per pixel, row-major.
    pub labels: Vec<Label>,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// The height separating background from blocks, mm.
    pub threshold_mm: f64,
    /// Raised regions left out (beyond the largest, one per block), pixels each.
    pub ignored_regions: Vec<usize>,
    /// Table S1.
    pub report: GaugeReport,
}

/// Find the blocks of `nominal_mm` (any order) in `heights` (`valid` pixels only), eroding
/// the block and background regions by `erode_px`, keeping raised regions of at least
/// `min_area_px` pixels after erosion.
pub fn find_blocks(
    heights: &Gray,
    valid: &dyn Fn(usize) -> bool,
    nominal_mm: &[f64],
    erode_px: usize,
    min_area_px: usize,
) -> Result<Segmentation, SegmentError> {
    if nominal_mm.is_empty() || nominal_mm.iter().any(|h| !h.is_finite() || *h <= 0.0) {
        return Err(SegmentError::Heights(format!("{nominal_mm:?}")));
    }
    let (w, h) = (heights.width, heights.height);
    let ok: Vec<bool> = (0..w * h)
        .map(|k| valid(k) && heights.data[k].is_finite())
        .collect();
    let values: Vec<f64> = (0..w * h)
        .filter(|&k| ok[k])
        .map(|k| f64::from(heights.data[k]))
        .collect();
    if values.len() < 16 {
        return Err(SegmentError::Empty(values.len()));
    }
    // Otsu splits background from blocks; the background's level (its median) plus half the
    // lowest nominal height then separates them, so that a low block is not taken for
    // background when the blocks differ widely in height.
    let split = otsu(&values);
    let mut below: Vec<f64> = values.iter().copied().filter(|v| *v <= split).collect();
    below.sort_by(f64::total_cmp);
    let lowest = nominal_mm.iter().copied().fold(f64::INFINITY, f64::min);
    let threshold = match below.get(below.len() / 2) {
        Some(bg) => bg + lowest / 2.0,
        None => split,
    };
    // Points the reconstruction left without a height (seen, but NaN) belong to whatever
    // surrounds them: they count as both raised and low, so that they do not cut holes the
    // erosion would grow; they add no samples.
    let unknown: Vec<bool> = (0..w * h).map(|k| valid(k) && !ok[k]).collect();
    let raised: Vec<bool> = (0..w * h)
        .map(|k| ok[k] && f64::from(heights.data[k]) > threshold)
        .collect();
    let low: Vec<bool> = (0..w * h)
        .map(|k| (ok[k] && !raised[k]) || unknown[k])
        .collect();
    let raised: Vec<bool> = (0..w * h).map(|k| raised[k] || unknown[k]).collect();
    let raised = erode(&raised, w, h, erode_px);
    let low: Vec<bool> = erode(&low, w, h, erode_px)
        .into_iter()
        .zip(&ok)
        .map(|(l, o)| l && *o)
        .collect();
    let mut regions = components(&raised, w, h);
    // A region must be mostly measured heights, not a patch of unknown ones.
    regions.retain(|r| {
        let measured = r.iter().filter(|&&k| ok[k]).count();
        measured >= min_area_px && 2 * measured >= r.len()
    });
    regions.sort_by_key(|r| std::cmp::Reverse(r.len()));
    if regions.len() < nominal_mm.len() {
        return Err(SegmentError::TooFew {
            found: regions.len(),
            named: nominal_mm.len(),
            min_area_px,
            erode_px,
        });
    }
    let ignored_regions = regions[nominal_mm.len()..].iter().map(Vec::len).collect();
    regions.truncate(nominal_mm.len());
    // Each block's footprint is its region with the holes filled: every pixel inside counts,
    // whatever its height (outliers below the threshold are the block's too).
    let regions: Vec<Vec<usize>> = regions
        .iter()
        .map(|r| fill_holes(r, w, h).into_iter().filter(|&k| ok[k]).collect())
        .collect();
    let mut nominal = nominal_mm.to_vec();
    nominal.sort_by(f64::total_cmp);
    // Rank: the lowest region is the smallest nominal height.
    let stats: Vec<(f64, f64)> = regions
        .iter()
        .map(|r| {
            let v: Vec<f64> = r.iter().map(|&k| f64::from(heights.data[k])).collect();
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            (sorted[sorted.len() / 2], robust_sigma(&v))
        })
        .collect();
    let mut order: Vec<usize> = (0..regions.len()).collect();
    order.sort_by(|&a, &b| stats[a].0.total_cmp(&stats[b].0));
    for pair in order.windows(2) {
        let (a, b) = (stats[pair[0]], stats[pair[1]]);
        let spread = a.1.max(b.1);
        if b.0 - a.0 < spread {
            return Err(SegmentError::Ambiguous {
                low_mm: a.0,
                high_mm: b.0,
                spread_um: spread * 1e3,
            });
        }
    }
    let mut labels: Vec<Label> = low
        .iter()
        .map(|&b| if b { Label::Background } else { Label::None })
        .collect();
    // Table S1's rows: the background, then the blocks from the lowest.
    let mut samples: Vec<Samples> = vec![Samples::new(0.0)];
    for k in (0..w * h).filter(|&k| low[k]) {
        samples[0].push(f64::from(heights.data[k]));
    }
    for (block, &r) in order.iter().enumerate() {
        let mut s = Samples::new(nominal[block]);
        for &k in &regions[r] {
            labels[k] = Label::Block(block);
            s.push(f64::from(heights.data[k]));
        }
        samples.push(s);
    }
    Ok(Segmentation {
        labels,
        width: w,
        height: h,
        threshold_mm: threshold,
        ignored_regions,
        report: report(&samples),
    })
}

/// `region` (pixel indices of a `w x h` image) with its holes filled: every pixel of its
/// bounding box that the outside cannot reach without crossing the region.
fn fill_holes(region: &[usize], w: usize, h: usize) -> Vec<usize> {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for &k in region {
        let (x, y) = (k % w, k / w);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    if region.is_empty() {
        return Vec::new();
    }
    // A box one pixel larger on every side, so that its border is outside the region.
    let (bw, bh) = (x1 - x0 + 3, y1 - y0 + 3);
    let mut inside = vec![false; bw * bh];
    for &k in region {
        inside[(k / w - y0 + 1) * bw + (k % w - x0 + 1)] = true;
    }
    let mut outside = vec![false; bw * bh];
    let mut stack = vec![0usize];
    outside[0] = true;
    while let Some(k) = stack.pop() {
        let (x, y) = (k % bw, k / bw);
        let mut go = |n: usize| {
            if !inside[n] && !outside[n] {
                outside[n] = true;
                stack.push(n);
            }
        };
        if x > 0 {
            go(k - 1);
        }
        if x + 1 < bw {
            go(k + 1);
        }
        if y > 0 {
            go(k - bw);
        }
        if y + 1 < bh {
            go(k + bw);
        }
    }
    (1..bh - 1)
        .flat_map(|y| (1..bw - 1).map(move |x| (x, y)))
        .filter(|&(x, y)| !outside[y * bw + x])
        .map(|(x, y)| (y - 1 + y0) * w + (x - 1 + x0))
        .collect()
}

/// Otsu's threshold of `values`: the split of a 256-bin histogram (between the 0.1 and 99.9
/// percentiles) with the largest between-class variance.
///
/// Our own rather than imageproc's `otsu_level`: that one takes 8-bit images (these are
/// heights in mm and composite levels as floats), and sums `level * count` in `u32`, which
/// overflows from about 16.8 million pixels, less than one 9x6 composite.
pub fn otsu(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let at = |q: f64| sorted[((sorted.len() - 1) as f64 * q) as usize];
    let (lo, hi) = (at(0.001), at(0.999));
    if hi <= lo {
        return lo;
    }
    const BINS: usize = 256;
    let mut hist = [0f64; BINS];
    for &v in values {
        let b = ((v - lo) / (hi - lo) * BINS as f64).clamp(0.0, (BINS - 1) as f64) as usize;
        hist[b] += 1.0;
    }
    let total: f64 = hist.iter().sum();
    let sum_all: f64 = hist.iter().enumerate().map(|(i, c)| i as f64 * c).sum();
    let (mut w0, mut s0, mut best, mut split) = (0.0, 0.0, -1.0, 0);
    for (i, c) in hist.iter().enumerate() {
        w0 += c;
        s0 += i as f64 * c;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (s0 / w0, (sum_all - s0) / w1);
        let between = w0 * w1 * (m0 - m1).powi(2);
        if between > best {
            best = between;
            split = i;
        }
    }
    lo + (split as f64 + 1.0) / BINS as f64 * (hi - lo)
}

/// The 4-connected regions of `mask` (row-major, `w x h`), each as its pixel indices (in the
/// order of a breadth-first search from its first pixel), the regions in the raster order of
/// their first pixel.
///
/// Our own rather than imageproc's `connected_components`: that one keeps a union-find
/// forest of two `usize` per pixel and a `u32` label image, 21 bytes a pixel against this
/// search's 1, and snapshots are segmented in parallel: on a 16-core machine with 9x6 1x
/// composites (36 Mpx) that is about 12 GB more at once.
pub fn components(mask: &[bool], w: usize, h: usize) -> Vec<Vec<usize>> {
    let mut seen = vec![false; w * h];
    let mut out = Vec::new();
    for start in 0..w * h {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        let mut region = vec![start];
        let mut next = 0;
        while next < region.len() {
            let k = region[next];
            next += 1;
            let (x, y) = (k % w, k / w);
            let mut visit = |n: usize| {
                if mask[n] && !seen[n] {
                    seen[n] = true;
                    region.push(n);
                }
            };
            if x > 0 {
                visit(k - 1);
            }
            if x + 1 < w {
                visit(k + 1);
            }
            if y > 0 {
                visit(k - w);
            }
            if y + 1 < h {
                visit(k + w);
            }
        }
        out.push(region);
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A 200 x 120 map: background at 0.05 mm, three blocks with a little noise.
    fn map() -> Gray {
        let mut g = Gray::new(200, 120);
        for y in 0..120 {
            for x in 0..200 {
                let noise = (((x * 7 + y * 13) % 11) as f32 - 5.0) * 0.002;
                let h = match (x, y) {
                    (20..=59, 30..=89) => 1.25,
                    (80..=119, 30..=89) => 1.05,
                    (140..=179, 30..=89) => 1.45,
                    _ => 0.05,
                };
                g.data[y * 200 + x] = h + noise;
            }
        }
        g
    }

    #[test]
    fn finds_blocks_by_rank_and_removes_the_offset() {
        let g = map();
        let s = find_blocks(&g, &|_| true, &[1.4, 1.0, 1.2], 3, 100).unwrap();
        let r = &s.report;
        assert_eq!(r.gauge_blocks.len(), 4);
        assert_eq!(r.gauge_blocks[0].nominal_mm, 0.0);
        let noms: Vec<f64> = r.gauge_blocks.iter().map(|b| b.nominal_mm).collect();
        assert_eq!(noms, vec![0.0, 1.0, 1.2, 1.4]);
        // Every region sits 0.05 mm above its nominal: the offset takes it all.
        assert!((r.offset_um - 50.0).abs() < 1.0, "{r:?}");
        assert!(r.mean_accuracy_um < 1.0, "{r:?}");
        assert!(r.mean_precision_um > 1.0 && r.mean_precision_um < 10.0);
        // Block interiors only: 40 x 60 eroded by 3 on each side.
        assert_eq!(r.gauge_blocks[1].pixels, 34 * 54);
        assert_eq!(s.labels[60 * 200 + 100], Label::Block(0));
        assert_eq!(s.labels[60 * 200 + 160], Label::Block(2));
        assert_eq!(s.labels[60 * 200 + 60], Label::None);
        assert_eq!(s.labels[5 * 200 + 5], Label::Background);
    }

    /// Regions join through edges, not corners; a U joins its arms; the regions come in the
    /// raster order of their first pixel.
    #[test]
    fn components_are_four_connected() {
        let rows = ["#.#..#", "#.#.#.", "###...", "......", "##..##"];
        let (w, h) = (rows[0].len(), rows.len());
        let mask: Vec<bool> = rows
            .iter()
            .flat_map(|r| r.bytes().map(|b| b == b'#'))
            .collect();
        let mut regions = components(&mask, w, h);
        for r in &mut regions {
            r.sort_unstable();
        }
        assert_eq!(
            regions,
            vec![
                vec![0, 2, 6, 8, 12, 13, 14],
                vec![5],
                vec![10],
                vec![24, 25],
                vec![28, 29],
            ]
        );
        assert!(components(&[false; 12], 4, 3).is_empty());
    }

    #[test]
    fn a_wrong_count_or_height_is_an_error() {
        let g = map();
        let e = find_blocks(&g, &|_| true, &[1.0, 1.1, 1.2, 1.4], 3, 100).unwrap_err();
        assert!(
            matches!(
                e,
                SegmentError::TooFew {
                    found: 3,
                    named: 4,
                    ..
                }
            ),
            "{e}"
        );
        assert!(find_blocks(&g, &|_| true, &[], 3, 100).is_err());
        assert!(find_blocks(&g, &|_| true, &[1.0, -2.0], 3, 100).is_err());
        assert!(matches!(
            find_blocks(&g, &|_| false, &[1.0], 3, 100),
            Err(SegmentError::Empty(0))
        ));
        // Fewer heights than regions: the largest are kept, the rest reported.
        let s = find_blocks(&g, &|_| true, &[1.0, 1.2], 3, 100).unwrap();
        assert_eq!(s.ignored_regions.len(), 1);
    }

    #[test]
    fn outliers_inside_a_block_count() {
        let mut g = map();
        // A 6 x 6 patch of the 1.05 mm block read at the background's height.
        for y in 55..61 {
            for x in 97..103 {
                g.data[y * 200 + x] = 0.05;
            }
        }
        let s = find_blocks(&g, &|_| true, &[1.4, 1.0, 1.2], 3, 100).unwrap();
        let b = &s.report.gauge_blocks[1];
        // The hole (grown by the erosion) is filled: the whole interior counts.
        assert_eq!(b.pixels, 34 * 54, "{b:?}");
        // Its 36 outliers 1 mm low show in the precision, not in the robust precision.
        assert!(b.precision_um > 100.0, "{b:?}");
        assert!(b.robust_precision_um < 10.0, "{b:?}");
    }

    #[test]
    fn blocks_closer_than_their_spread_are_refused() {
        let mut g = map();
        // The 1.05 mm block read at 1.24 mm with 50 um noise: within the 1.25 mm block's spread.
        for y in 30..90 {
            for x in 80..120 {
                let noise = (((x * 7 + y * 13) % 11) as f32 - 5.0) * 0.02;
                g.data[y * 200 + x] = 1.24 + noise;
            }
        }
        let e = find_blocks(&g, &|_| true, &[1.4, 1.0, 1.2], 3, 100).unwrap_err();
        assert!(matches!(e, SegmentError::Ambiguous { .. }), "{e}");
        assert!(e.to_string().contains("--gauge-layout"), "{e}");
    }
}
