//! Finding organisms in one reconstructed snapshot, by the paper's rule: threshold the
//! photometric composite (or, for animals on a patterned floor, the height map), take the
//! connected regions large enough to be an animal, and measure each: its body centre and
//! extent along its first principal axis, heading and elevation ([`super::pose`]), the head
//! and its height, and for zebrafish the eyes (the darkest parts of the green channel inside
//! the head, each an ellipse of equal second moments) and the angle between them.
//!
//! The cut is a hysteresis threshold: a region is the pixels above a low threshold connected
//! to at least one above the high one. The high threshold (Otsu's split of the values the
//! cameras saw, kept clear of the background's noise) says where an animal is; the low one (just above the background's own
//! spread) says where its outline is, so that a body whose ends are thin (a fly's ellipsoid,
//! a larva's tail) is cut at its edge and not partway in, unevenly, which moves its centre.
//! Both are chosen from the data unless given; [`thresholds_of`] computes them once for a
//! video so that every frame is cut alike.

use recon::canvas::Canvas;

use super::pose::{self, Pixel};

/// What the threshold cuts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Channel {
    /// One minus the composite's brightness (animals dark on a bright back-lit floor).
    Darkness,
    /// The height map, mm (animals standing on a patterned floor).
    Height,
}

impl Channel {
    /// Whether the outline is cut by hysteresis (a low threshold) by default. Not for the
    /// heights: the reconstruction's windows smear a body's height over its outline, and a
    /// low threshold then joins flies walking past each other into one region for longer
    /// (on the simulated `flies-tracking`, IDF1 1.0 with the plain cut, 0.93 with the low
    /// threshold); a composite's darkness has no such halo.
    pub fn outline_by_default(self) -> bool {
        matches!(self, Self::Darkness)
    }
}

/// How organisms are cut out of a snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentConfig {
    /// The channel thresholded.
    pub channel: Channel,
    /// The high threshold: a region holds at least one pixel above it.
    pub threshold: f64,
    /// The low threshold: a region is the pixels above it connected to one above
    /// `threshold` (at most `threshold`; equal to it for a plain cut).
    pub low_threshold: f64,
    /// Regions smaller than this are not organisms (debris, noise), mm^2.
    pub min_area_mm2: f64,
    /// Look for zebrafish eyes.
    pub eyes: bool,
    /// One organism's usual area, mm^2: a region [`MERGED`] times larger or more holds
    /// several, and is split ([`super::split`]). `None`: regions are never split.
    pub single_area_mm2: Option<f64>,
    /// One organism's usual length, mm: the parts of a split region are about this long.
    pub single_length_mm: Option<f64>,
}

/// A region this many times one organism's usual area holds more than one (two larvae
/// crossing at right angles covered 1.5 to 1.6 times one in the simulator; single larvae of one clutch differ by
/// less than 1.2 times in area). The linker ([`super::lap`]) uses the same figure to tell a
/// track hidden in a merged region.
pub const MERGED: f64 = 1.45;

/// The most organisms one region is split into. A region larger than this many animals (by
/// [`GROUP_MAX`]) is not a group of them but a failed segmentation (a threshold that cut the
/// background, a shadow, the rim of the field): it is refused, counted, and not split.
pub const MOST_PARTS: usize = 4;

/// A region over this many times one organism's usual area is refused (see [`MOST_PARTS`]).
pub const GROUP_MAX: f64 = MOST_PARTS as f64 + 0.5;

/// What [`detect`] found in one snapshot.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Segmented {
    /// The organisms.
    pub detections: Vec<Detection>,
    /// Regions refused as far larger than [`MOST_PARTS`] organisms, by their area in mm^2.
    pub refused_mm2: Vec<f64>,
    /// The share of the seen pixels above the threshold.
    pub foreground: f64,
}

/// One snapshot of a reconstruction, on its canvas.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// The canvas.
    pub canvas: &'a Canvas,
    /// The composite, RGB interleaved, 0..1.
    pub rgb: &'a [f32],
    /// The height map, mm (NaN: none).
    pub height: &'a [f32],
    /// Cameras seeing each point.
    pub views: &'a [u8],
    /// The video's bare floor, where learned: the regions cut from the heights are outlined
    /// by their colour against it ([`super::floor`]).
    pub floor: Option<&'a super::floor::Floor>,
}

/// An organism found in one snapshot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Detection {
    /// Body centre (the middle of its extent along its axis), mm.
    pub position_mm: [f64; 2],
    /// The region's centroid, mm.
    pub centroid_mm: [f64; 2],
    /// Area, mm^2.
    pub area_mm2: f64,
    /// Length along the principal axis, mm.
    pub length_mm: f64,
    /// Heading, radians from +x (sign from the weighted centroid; a track may flip it).
    pub heading_rad: f64,
    /// Elevation of the 3D principal axis, radians (head up positive, for the heading).
    pub elevation_rad: f64,
    /// The head on the focal plane, mm (between the eyes where they were found).
    pub head_mm: [f64; 2],
    /// The height map at the head, mm (NaN where it has none).
    pub head_height_mm: f64,
    /// The angle between the eyes' major axes, radians (zebrafish whose eyes were found).
    pub vergence_rad: Option<f64>,
    /// The head, its height and the eyes measured at the other end, for a track that finds
    /// this detection's heading backwards and turns it round.
    pub reversed: Head,
    /// The region reaches the edge of what the cameras saw: the animal may be cut off.
    pub at_edge: bool,
    /// How far to trust it, 0..1: the share of its pixels with a height, halved at the edge
    /// (and again where it was split from a merged region).
    pub confidence: f64,
    /// Split from a region that held several organisms.
    pub split: bool,
}

/// The least share of the body within 0.2 mm of the head that must have heights for the head
/// to get one.
pub const MIN_HEAD_COVER: f64 = 0.75;

/// A body's end taken as its head: where the head is and what was measured there.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Head {
    /// The head on the focal plane, mm (between the eyes where they were found).
    pub mm: [f64; 2],
    /// The height map at the head, mm (NaN where it has none).
    pub height_mm: f64,
    /// The angle between the eyes' major axes, radians (where eyes were found there).
    pub vergence_rad: Option<f64>,
}

/// The value of `channel` at pixel `k`, `None` where the cameras saw nothing there.
fn value(s: &Snapshot<'_>, channel: Channel, k: usize) -> Option<f64> {
    if s.views.get(k).copied().unwrap_or(0) == 0 {
        return None;
    }
    match channel {
        Channel::Darkness => {
            let px = s.rgb.get(3 * k..3 * k + 3)?;
            let lum = f64::from(px[0] + px[1] + px[2]) / 3.0;
            // Where one camera sees, a colour but no height: still an organism's pixel. A
            // black composite is no light at all, not darkness.
            (lum > 0.0).then_some(1.0 - lum)
        }
        Channel::Height => {
            let h = f64::from(*s.height.get(k)?);
            h.is_finite().then_some(h)
        }
    }
}

/// The background's spread above its median, in robust standard deviations, that the low
/// threshold sits at: below it a pixel is as likely background as outline.
pub const OUTLINE_SIGMAS: f64 = 5.0;

/// The least the high threshold sits above the background's median, in its robust standard
/// deviations. Otsu's split assumes two classes of comparable size; organisms sparse in a
/// wide field (12 larvae on a 9x6 field cover 0.1 % of it) leave one, the background, which
/// it cuts in half.
pub const ORGANISM_SIGMAS: f64 = 8.0;

/// The thresholds for `channel` in one snapshot, `(high, low)`. The background is the
/// median `m` of the values and their robust standard deviation `s` (1.4826 times the median
/// absolute deviation): organisms cover less than half a field. The high threshold is
/// Otsu's, raised to `m +` [`ORGANISM_SIGMAS`] `s` where it falls in the background's noise,
/// or `high` where given; the low one `m +` [`OUTLINE_SIGMAS`] `s`, at most the high one (the
/// high one where `s` is 0).
/// `None` where the snapshot has too few values. A video takes the median of a few
/// snapshots' ([`thresholds_of`]).
pub fn levels_of(s: &Snapshot<'_>, channel: Channel, high: Option<f64>) -> Option<(f64, f64)> {
    let mut values: Vec<f64> = (0..s.views.len())
        .filter_map(|k| value(s, channel, k))
        .collect();
    if values.len() < 16 {
        return None;
    }
    let otsu = recon::segment::otsu(&values);
    let m = median(&mut values)?;
    let mut dev: Vec<f64> = values.iter().map(|x| (x - m).abs()).collect();
    let spread = 1.4826 * median(&mut dev).unwrap_or(0.0);
    let high = high.unwrap_or_else(|| otsu.max(m + ORGANISM_SIGMAS * spread));
    // No spread (over half the values alike: a flat or quantized background) says nothing of
    // where an outline ends: a plain cut.
    let low = if spread > 0.0 {
        (m + OUTLINE_SIGMAS * spread).min(high)
    } else {
        high
    };
    Some((high, low))
}

/// The thresholds of a video: the medians of [`levels_of`] its snapshots in `levels`, `None`
/// where there are none.
pub fn thresholds_of(levels: &[(f64, f64)]) -> Option<(f64, f64)> {
    let mut high: Vec<f64> = levels.iter().map(|l| l.0).collect();
    let mut low: Vec<f64> = levels.iter().map(|l| l.1).collect();
    let (high, low) = (median(&mut high)?, median(&mut low)?);
    Some((high, low.min(high)))
}

/// The median of `v` (the upper one of an even count), reordering it.
pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// The organisms in snapshot `s`, and the regions refused.
pub fn detect(s: &Snapshot<'_>, config: &SegmentConfig) -> Segmented {
    let (w, h) = (s.canvas.width, s.canvas.height);
    let n = w * h;
    if s.rgb.len() < 3 * n || s.height.len() < n || s.views.len() < n {
        return Segmented::default();
    }
    let low = config.low_threshold.min(config.threshold);
    let mut seen = 0usize;
    let mut high = vec![false; n];
    let mask: Vec<bool> = (0..n)
        .map(|k| {
            let v = value(s, config.channel, k);
            seen += usize::from(v.is_some());
            high[k] = v.is_some_and(|v| v > config.threshold);
            v.is_some_and(|v| v > low)
        })
        .collect();
    let foreground = high.iter().filter(|m| **m).count() as f64 / seen.max(1) as f64;
    let px_mm = s.canvas.pixel_mm;
    let min_pixels = (config.min_area_mm2 / (px_mm * px_mm)).ceil().max(3.0) as usize;
    let single = config
        .single_area_mm2
        .map(|a| a / (px_mm * px_mm))
        .filter(|a| *a > 0.0);
    let mut out = Vec::new();
    let mut refused_mm2 = Vec::new();
    let regions: Vec<Vec<usize>> = recon::segment::components(&mask, w, h)
        .into_iter()
        .filter(|r| r.len() >= min_pixels && r.iter().any(|&k| high[k]))
        .collect();
    let regions = match s.floor {
        Some(floor) => floor.outline(s, regions),
        None => regions,
    };
    for region in regions {
        let ratio = single.map_or(1.0, |a| region.len() as f64 / a);
        if ratio > GROUP_MAX {
            refused_mm2.push(region.len() as f64 * px_mm * px_mm);
            continue;
        }
        let k = if ratio >= MERGED {
            (ratio.round() as usize).clamp(2, MOST_PARTS)
        } else {
            1
        };
        let parts = if k > 1 {
            let points: Vec<[f64; 2]> = region
                .iter()
                .map(|&p| {
                    let (x, y) = s.canvas.center(p % w, p / w);
                    [x, y]
                })
                .collect();
            super::split::split(&points, k, px_mm, config.single_length_mm).map(|parts| {
                parts
                    .into_iter()
                    .map(|part| part.into_iter().map(|i| region[i]).collect::<Vec<_>>())
                    .collect::<Vec<_>>()
            })
        } else {
            None
        };
        match parts {
            Some(parts) => out.extend(
                parts
                    .iter()
                    .filter_map(|p| measure(s, config, p).map(|d| Detection { split: true, ..d })),
            ),
            None => out.extend(measure(s, config, &region)),
        }
    }
    Segmented {
        detections: out,
        refused_mm2,
        foreground,
    }
}

/// Measure the region `region` (pixel indices) of `s`.
fn measure(s: &Snapshot<'_>, config: &SegmentConfig, region: &[usize]) -> Option<Detection> {
    let c = s.canvas;
    let w = c.width;
    let at = |k: usize| c.center(k % w, k / w);
    let darkness = |k: usize| {
        let p = &s.rgb[3 * k..3 * k + 3];
        (1.0 - f64::from(p[0] + p[1] + p[2]) / 3.0).max(0.0)
    };
    let pixels: Vec<Pixel> = region
        .iter()
        .map(|&k| {
            let (x, y) = at(k);
            let hk = f64::from(s.height[k]);
            Pixel {
                x_mm: x,
                y_mm: y,
                weight: darkness(k),
                height_mm: hk,
            }
        })
        .collect();
    // The pose wants heights everywhere; where the map has none, the region's median.
    let mut heights: Vec<f64> = pixels
        .iter()
        .map(|p| p.height_mm)
        .filter(|h| h.is_finite())
        .collect();
    let with_height = heights.len() as f64 / pixels.len() as f64;
    heights.sort_by(f64::total_cmp);
    let median = heights.get(heights.len() / 2).copied().unwrap_or(0.0);
    let filled: Vec<Pixel> = pixels
        .iter()
        .map(|p| Pixel {
            height_mm: if p.height_mm.is_finite() {
                p.height_mm
            } else {
                median
            },
            ..*p
        })
        .collect();
    let pose = pose::pose(&filled, None)?;
    let (hs, hc) = pose.heading_rad.sin_cos();
    // The body's extent along its axis (2nd to 98th percentile, so that a stray pixel does not
    // move the centre).
    let mut along: Vec<f64> = pixels
        .iter()
        .map(|p| (p.x_mm - pose.centroid_mm[0]) * hc + (p.y_mm - pose.centroid_mm[1]) * hs)
        .collect();
    along.sort_by(f64::total_cmp);
    let q = |f: f64| along[((along.len() - 1) as f64 * f).round() as usize];
    let (lo, hi) = (q(0.02), q(0.98));
    let mid = (lo + hi) / 2.0;
    let position = [
        pose.centroid_mm[0] + mid * hc,
        pose.centroid_mm[1] + mid * hs,
    ];
    let half = (hi - lo) / 2.0;
    // The head at the end the heading points to, or at the other.
    let head_at = |heading: f64| {
        let (hs, hc) = heading.sin_cos();
        let eyes = if config.eyes {
            eyes(s, region, position, heading, half)
        } else {
            None
        };
        let head = eyes.map_or(
            [
                position[0] + sensor_sim::organism::HEAD_ALONG * half * hc,
                position[1] + sensor_sim::organism::HEAD_ALONG * half * hs,
            ],
            |e| e.midpoint_mm,
        );
        let around: Vec<f64> = pixels
            .iter()
            .filter(|p| (p.x_mm - head[0]).hypot(p.y_mm - head[1]) <= 0.2)
            .map(|p| p.height_mm)
            .collect();
        let near_head: Vec<f64> = around.iter().copied().filter(|h| h.is_finite()).collect();
        // The body's top at the head: its 90th percentile within 0.2 mm (the head is a dome;
        // its median, the dome's flanks included, read 0.1 mm under the top on the
        // simulator's larvae, the 90th percentile 0.03 mm). None where much of the head has
        // no height: a head at the rim of what two cameras see, whose few heights are the
        // rim's (on the simulated larvae, errors of 0.2-0.9 mm).
        let enough = near_head.len() as f64 >= MIN_HEAD_COVER * around.len() as f64;
        Head {
            mm: head,
            height_mm: if enough {
                percentile(near_head, 0.9)
            } else {
                f64::NAN
            },
            vergence_rad: eyes.map(|e| e.vergence_rad),
        }
    };
    let front = head_at(pose.heading_rad);
    let reversed = head_at(pose.heading_rad + std::f64::consts::PI);
    let at_edge = region.iter().any(|&k| {
        let (x, y) = (k % w, k / w);
        x == 0
            || y == 0
            || x + 1 == w
            || y + 1 == c.height
            || [k - 1, k + 1, k - w, k + w]
                .iter()
                .any(|&m| s.views.get(m).copied().unwrap_or(0) == 0)
    });
    Some(Detection {
        position_mm: position,
        centroid_mm: pose.centroid_mm,
        area_mm2: region.len() as f64 * c.pixel_mm * c.pixel_mm,
        length_mm: hi - lo,
        heading_rad: pose.heading_rad,
        elevation_rad: pose.elevation_rad,
        head_mm: front.mm,
        head_height_mm: front.height_mm,
        vergence_rad: front.vergence_rad,
        reversed,
        at_edge,
        confidence: with_height * if at_edge { 0.5 } else { 1.0 },
        split: false,
    })
}

/// The `q` quantile of `v` (0..1, nearest rank), NaN for none.
fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// A zebrafish's two eyes.
#[derive(Debug, Clone, Copy)]
struct Eyes {
    midpoint_mm: [f64; 2],
    vergence_rad: f64,
}

/// The eyes of the larva `region` whose body centre is `centre`, heading `heading` and half
/// length `half`: in its front half, the pixels whose green is darker than a third of the way
/// from the darkest to the body's median, the two largest such regions, each's major axis by
/// its second moments (MATLAB's `regionprops` orientation), and the angle between them; none
/// where the two are not a pair across the axis of the front half.
fn eyes(
    s: &Snapshot<'_>,
    region: &[usize],
    centre: [f64; 2],
    heading: f64,
    half: f64,
) -> Option<Eyes> {
    let c = s.canvas;
    let w = c.width;
    let (hs, hc) = heading.sin_cos();
    let front: Vec<usize> = region
        .iter()
        .copied()
        .filter(|&k| {
            let (x, y) = c.center(k % w, k / w);
            ((x - centre[0]) * hc + (y - centre[1]) * hs) > 0.2 * half
        })
        .collect();
    if front.len() < 8 {
        return None;
    }
    // The front half's width across the axis (2nd to 98th percentile): the head's, which the
    // eyes span.
    let mut across_front: Vec<f64> = front
        .iter()
        .map(|&k| {
            let (x, y) = c.center(k % w, k / w);
            -(x - centre[0]) * hs + (y - centre[1]) * hc
        })
        .collect();
    across_front.sort_by(f64::total_cmp);
    let at = |f: f64| across_front[((across_front.len() - 1) as f64 * f).round() as usize];
    let width = at(0.98) - at(0.02);
    let green = |k: usize| f64::from(s.rgb[3 * k + 1]);
    let mut g: Vec<f64> = front.iter().map(|&k| green(k)).collect();
    g.sort_by(f64::total_cmp);
    let (dark, body) = (g[g.len() / 100], g[g.len() / 2]);
    let cut = dark + (body - dark) / 3.0;
    // The dark pixels as a mask over the region's bounding box.
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for &k in &front {
        let (x, y) = (k % w, k / w);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let mut mask = vec![false; bw * bh];
    for &k in &front {
        if green(k) < cut {
            mask[(k / w - y0) * bw + (k % w - x0)] = true;
        }
    }
    let mut blobs = recon::segment::components(&mask, bw, bh);
    blobs.sort_by_key(|b| std::cmp::Reverse(b.len()));
    if blobs.len() < 2 || blobs[1].len() < 4 {
        return None;
    }
    let moments = |b: &[usize]| {
        let n = b.len() as f64;
        let pts: Vec<[f64; 2]> = b
            .iter()
            .map(|&m| [(m % bw) as f64, (m / bw) as f64])
            .collect();
        let (mx, my) = pts
            .iter()
            .fold((0.0, 0.0), |(a, b), p| (a + p[0] / n, b + p[1] / n));
        let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        for p in &pts {
            let (dx, dy) = (p[0] - mx, p[1] - my);
            sxx += dx * dx / n;
            syy += dy * dy / n;
            sxy += dx * dy / n;
        }
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let (cx, cy) = c.center(x0 + mx.round() as usize, y0 + my.round() as usize);
        // Sub-pixel: the rounding's remainder back in.
        let centre = [
            cx + (mx - mx.round()) * c.pixel_mm,
            cy + (my - my.round()) * c.pixel_mm,
        ];
        (centre, angle)
    };
    let (a, b) = (moments(&blobs[0]), moments(&blobs[1]));
    // A larva's two eyes sit side by side across its axis, alike in size. Two dark blobs that
    // do not (where another larva lies across this one's head, or a stripe is darker than an
    // eye) are not its eyes: better no eyes than the wrong head and vergence.
    let across = |p: [f64; 2]| -(p[0] - centre[0]) * hs + (p[1] - centre[1]) * hc;
    let (va, vb) = (across(a.0), across(b.0));
    let apart = (a.0[0] - b.0[0]).hypot(a.0[1] - b.0[1]);
    let alike = blobs[0].len() <= 3 * blobs[1].len();
    if !(va * vb < 0.0
        && (0.25 * width..=0.9 * width).contains(&apart)
        && (va + vb).abs() / 2.0 <= 0.25 * width
        && alike)
    {
        return None;
    }
    // The angle between two lines, 0..pi/2.
    let d = (a.1 - b.1).rem_euclid(std::f64::consts::PI);
    let vergence = d.min(std::f64::consts::PI - d);
    Some(Eyes {
        midpoint_mm: [(a.0[0] + b.0[0]) / 2.0, (a.0[1] + b.0[1]) / 2.0],
        vergence_rad: vergence,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A canvas of `n` x `n` pixels of `pixel_mm`, centred on the origin.
    fn canvas(n: usize, pixel_mm: f64) -> Canvas {
        Canvas {
            x0: -(n as f64) * pixel_mm / 2.0,
            y0: -(n as f64) * pixel_mm / 2.0,
            pixel_mm,
            width: n,
            height: n,
        }
    }

    /// Uniform noise in -1..1, the same for the same pixel.
    fn noise(k: usize) -> f64 {
        let mut x = (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
        x ^= x >> 31;
        x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x ^= x >> 29;
        (x % 2_000_001) as f64 / 1_000_000.0 - 1.0
    }

    /// A back-lit field: brightness 0.8 with noise of `spread` (uniform), and larvae along +x
    /// centred at `centres` (4 mm long, 0.6 mm wide), whose darkness is 0.7 at the head
    /// (+x) falling to `tail` at the tail's tip.
    fn field(c: &Canvas, spread: f64, centres: &[[f64; 2]], tail: f64) -> Vec<f32> {
        let mut rgb = vec![0f32; 3 * c.width * c.height];
        for k in 0..c.width * c.height {
            let (x, y) = c.center(k % c.width, k / c.width);
            let mut lum = 0.8 + spread * noise(k);
            for m in centres {
                let (u, v) = ((x - m[0]) / 2.0, (y - m[1]) / 0.3);
                if u * u + v * v <= 1.0 {
                    let darkness = tail + (0.7 - tail) * (u + 1.0) / 2.0;
                    lum = 1.0 - darkness;
                }
            }
            rgb[3 * k..3 * k + 3].fill(lum as f32);
        }
        rgb
    }

    /// A snapshot's buffers: a composite on its canvas, no heights, one camera everywhere.
    struct Buffers {
        canvas: Canvas,
        rgb: Vec<f32>,
        height: Vec<f32>,
        views: Vec<u8>,
    }

    impl Buffers {
        fn new(canvas: Canvas, rgb: Vec<f32>) -> Self {
            let n = canvas.width * canvas.height;
            Self {
                canvas,
                rgb,
                height: vec![f32::NAN; n],
                views: vec![1; n],
            }
        }

        fn snapshot(&self) -> Snapshot<'_> {
            Snapshot {
                canvas: &self.canvas,
                rgb: &self.rgb,
                height: &self.height,
                views: &self.views,
                floor: None,
            }
        }
    }

    fn config(threshold: f64, low_threshold: f64, single_area_mm2: Option<f64>) -> SegmentConfig {
        SegmentConfig {
            channel: Channel::Darkness,
            threshold,
            low_threshold,
            min_area_mm2: 0.2,
            eyes: false,
            single_area_mm2,
            single_length_mm: None,
        }
    }

    #[test]
    fn sparse_organisms_are_cut_clear_of_the_background_noise() {
        // Two larvae on a 40 x 40 mm field: 0.2 % of it, as 12 larvae on a 9x6 array.
        let c = canvas(1000, 0.04);
        let b = Buffers::new(c, field(&c, 0.06, &[[-8.0, 3.0], [9.0, -5.0]], 0.7));
        let s = b.snapshot();
        // Otsu's split alone cuts the background's noise in half.
        let darkness: Vec<f64> = (0..b.views.len())
            .filter_map(|k| value(&s, Channel::Darkness, k))
            .collect();
        let otsu = recon::segment::otsu(&darkness);
        assert!(otsu < 0.26, "otsu {otsu}");
        let (high, low) = levels_of(&s, Channel::Darkness, None).expect("levels");
        assert!(high > 0.3 && high < 0.7, "high {high}");
        assert!(low > 0.26 && low <= high, "low {low}");
        let found = detect(&s, &config(high, low, None));
        assert_eq!(found.detections.len(), 2, "{:?}", found.detections);
        assert!(found.foreground < 0.01, "foreground {}", found.foreground);
        // A given threshold is kept.
        assert_eq!(
            levels_of(&s, Channel::Darkness, Some(0.5)).map(|l| l.0),
            Some(0.5)
        );
        assert_eq!(
            thresholds_of(&[(0.5, 0.3), (0.4, 0.45), (0.6, 0.2)]),
            Some((0.5, 0.3))
        );
    }

    #[test]
    fn the_low_threshold_takes_a_fading_tail_to_its_tip() {
        // The tail fades to darkness 0.3: a plain cut at 0.45 loses its last part, and the
        // body centre moves toward the head.
        let c = canvas(400, 0.02);
        let b = Buffers::new(c, field(&c, 0.02, &[[0.0, 0.0]], 0.3));
        let s = b.snapshot();
        let (_, low) = levels_of(&s, Channel::Darkness, Some(0.45)).expect("levels");
        let centre = |low: f64| {
            let found = detect(&s, &config(0.45, low, None));
            assert_eq!(found.detections.len(), 1);
            found.detections[0].position_mm
        };
        let plain = centre(0.45);
        let outlined = centre(low);
        assert!(plain[0] > 0.2, "plain cut centre {plain:?}");
        assert!(
            outlined[0].abs() < 0.03,
            "outlined centre {outlined:?} (low {low})"
        );
        assert!(outlined[1].abs() < 0.02, "{outlined:?}");
    }

    #[test]
    fn a_flat_background_gives_a_plain_cut() {
        // No noise at all: the background's spread is 0 and says nothing of an outline.
        let c = canvas(300, 0.02);
        let b = Buffers::new(c, field(&c, 0.0, &[[0.0, 0.0]], 0.3));
        let (high, low) = levels_of(&b.snapshot(), Channel::Darkness, None).expect("levels");
        assert_eq!(low, high);
        assert!(high > 0.2 && high < 0.7, "high {high}");
        assert_eq!(
            detect(&b.snapshot(), &config(high, low, None))
                .detections
                .len(),
            1
        );
    }

    #[test]
    fn a_region_far_larger_than_a_group_of_organisms_is_refused() {
        // A shadow of 24 mm^2 where one larva covers about 1.9: more than four, refused
        // (not split into four false larvae); the larva beside it is found.
        let c = canvas(500, 0.02);
        let mut rgb = field(&c, 0.02, &[[-2.0, 3.0]], 0.7);
        for k in 0..500 * 500 {
            let (x, y) = c.center(k % 500, k / 500);
            if x.abs() < 3.0 && (y + 2.5).abs() < 2.0 {
                rgb[3 * k..3 * k + 3].fill(0.2);
            }
        }
        let b = Buffers::new(c, rgb);
        let s = b.snapshot();
        let found = detect(&s, &config(0.45, 0.45, Some(1.9)));
        assert_eq!(found.detections.len(), 1, "{:?}", found.detections);
        assert_eq!(found.refused_mm2.len(), 1);
        assert!(
            (found.refused_mm2[0] - 24.0).abs() < 0.5,
            "{:?}",
            found.refused_mm2
        );
        // Without one organism's area known, nothing is refused.
        let found = detect(&s, &config(0.45, 0.45, None));
        assert!(found.refused_mm2.is_empty());
        assert_eq!(found.detections.len(), 2);
    }
}
