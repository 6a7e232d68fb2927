//! Splitting a region that holds several organisms (two larvae crossing over one another
//! are one region while they overlap): a Gaussian mixture with full covariances fitted to the
//! region's pixel positions by expectation-maximization, one elongated component per animal,
//! each pixel then given to the component most likely to hold it. `k` bodies have `2k` tips
//! (the region's extreme points); the fit starts from every way of pairing the tips into `k`
//! bodies, each component laid along the segment between its two tips, and of the fits keeps
//! the straightest (the least mean squared distance of the pixels to the components' axes as
//! segments), since only one pairing is the bodies' own and bodies are straight: the
//! likelihood would prefer compact pieces, such as the diagonal halves of two bodies crossing
//! at their middles, or the two ends of a pair side by side. Given one animal's usual length,
//! fits whose parts are close to that long come first, then those roughly that long.

/// A 2D Gaussian component.
#[derive(Debug, Clone, Copy)]
struct Component {
    weight: f64,
    mean: [f64; 2],
    /// Covariance `[sxx, sxy, syy]`.
    cov: [f64; 3],
}

impl Component {
    /// The log density at `p`, with the weight.
    fn log_density(&self, p: [f64; 2]) -> f64 {
        let [a, b, c] = self.cov;
        let det = (a * c - b * b).max(1e-18);
        let (dx, dy) = (p[0] - self.mean[0], p[1] - self.mean[1]);
        let q = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det;
        self.weight.max(1e-12).ln() - 0.5 * q - 0.5 * det.ln() - std::f64::consts::TAU.ln()
    }
}

/// The ranges of a part's length, as a share of one animal's, that a split is preferred
/// within, the first before the second (see [`split`]).
const TIERS: [(f64, f64); 2] = [(0.8, 1.25), (0.7, 1.4)];

/// Iterations of expectation-maximization per start.
const ITERATIONS: usize = 40;

/// The `k` parts of the region whose pixels are at `points` (each part a list of indices into
/// `points`), or `None` where it cannot be split (too few pixels, a degenerate fit).
pub fn split(
    points: &[[f64; 2]],
    k: usize,
    pixel_mm: f64,
    length_mm: Option<f64>,
) -> Option<Vec<Vec<usize>>> {
    let n = points.len();
    if k < 2 || n < 8 * k {
        return None;
    }
    let floor = (pixel_mm * pixel_mm) / 12.0;
    // The straightest fit whose parts are each close to one animal's length, else the
    // straightest whose parts are roughly that long, else the straightest of any. Likelihood
    // does not tell two bodies crossing at their middles (a plus) from its diagonal halves:
    // each half, an L of two half-bodies, is as compact as a body (on the simulated flies one
    // over the other, the halves were the likelier).
    let mut best: [Option<(f64, Vec<Component>)>; TIERS.len() + 1] = Default::default();
    let tier = |comps: &[Component]| {
        let Some(l) = length_mm else {
            return 0;
        };
        let ratio = |c: &Component| {
            let [a, b, d] = c.cov;
            let major = 0.5 * (a + d) + (0.25 * (a - d).powi(2) + b * b).sqrt();
            // A uniform rod of length L has variance L^2 / 12 along it.
            (12.0 * major).sqrt() / l
        };
        TIERS
            .iter()
            .position(|&(lo, hi)| comps.iter().all(|c| (lo..=hi).contains(&ratio(c))))
            .unwrap_or(TIERS.len())
    };
    // Two sets of tips: the extreme points, and for two bodies side by side (heading the same
    // way or passing head to head) the corners of the region's two ends across its axis.
    let mut tip_sets = vec![extreme_points(points, 2 * k)];
    if k == 2 {
        tip_sets.extend(end_corners(points));
    }
    for tips in &tip_sets {
        for pairs in pairings(&(0..tips.len()).collect::<Vec<_>>()) {
            let init: Vec<Component> = pairs
                .iter()
                .map(|&(a, b)| along(points[tips[a]], points[tips[b]], k, floor))
                .collect();
            let (_, comps) = fit(points, init, floor);
            let t = tier(&comps);
            let cost = straightness(points, &comps);
            if best[t].as_ref().is_none_or(|(b, _)| cost < *b) {
                best[t] = Some((cost, comps));
            }
        }
    }
    let (_, comps) = best.into_iter().flatten().next()?;
    let mut parts = vec![Vec::new(); k];
    for (i, p) in points.iter().enumerate() {
        let j = (0..k)
            .max_by(|&a, &b| {
                comps[a]
                    .log_density(*p)
                    .total_cmp(&comps[b].log_density(*p))
            })
            .unwrap_or(0);
        parts[j].push(i);
    }
    parts.iter().all(|p| p.len() >= 8).then_some(parts)
}

/// `m` points spread over the region's outline: the farthest from the centroid, then each
/// the farthest from those already chosen.
fn extreme_points(points: &[[f64; 2]], m: usize) -> Vec<usize> {
    let n = points.len() as f64;
    let c = points
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let mut chosen: Vec<usize> = Vec::with_capacity(m);
    let mut nearest: Vec<f64> = points.iter().map(|p| d2(*p, c)).collect();
    for _ in 0..m.min(points.len()) {
        let Some((i, _)) = nearest.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) else {
            break;
        };
        chosen.push(i);
        for (d, p) in nearest.iter_mut().zip(points) {
            *d = d.min(d2(*p, points[i]));
        }
    }
    chosen
}

/// The four corners of a region's two ends: along its principal axis, among the pixels of
/// each end (the outer tenth of its extent), the two farthest apart across the axis. `None`
/// for a region without extent.
fn end_corners(points: &[[f64; 2]]) -> Option<Vec<usize>> {
    let n = points.len() as f64;
    let c = points
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (s, co) = angle.sin_cos();
    let along = |p: &[f64; 2]| (p[0] - c[0]) * co + (p[1] - c[1]) * s;
    let across = |p: &[f64; 2]| -(p[0] - c[0]) * s + (p[1] - c[1]) * co;
    let (lo, hi) = points
        .iter()
        .map(along)
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if hi <= lo {
        return None;
    }
    let cut = 0.1 * (hi - lo);
    let mut corners = Vec::with_capacity(4);
    for end in [lo, hi] {
        let at_end: Vec<usize> = (0..points.len())
            .filter(|&i| (along(&points[i]) - end).abs() <= cut)
            .collect();
        let by = |i: &usize| across(&points[*i]);
        let min = at_end
            .iter()
            .copied()
            .min_by(|a, b| by(a).total_cmp(&by(b)))?;
        let max = at_end
            .iter()
            .copied()
            .max_by(|a, b| by(a).total_cmp(&by(b)))?;
        corners.extend([min, max]);
    }
    Some(corners)
}

/// Every way of pairing up `items` (an even number), as lists of pairs.
fn pairings(items: &[usize]) -> Vec<Vec<(usize, usize)>> {
    let Some((&first, rest)) = items.split_first() else {
        return vec![Vec::new()];
    };
    let mut out = Vec::new();
    for (i, &other) in rest.iter().enumerate() {
        let remaining: Vec<usize> = rest
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, &v)| v)
            .collect();
        for mut tail in pairings(&remaining) {
            tail.insert(0, (first, other));
            out.push(tail);
        }
    }
    out
}

/// A component laid along the segment from `a` to `b` (a uniform rod's variance along it,
/// a pixel's across), weighted `1 / k`.
fn along(a: [f64; 2], b: [f64; 2], k: usize, floor: f64) -> Component {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let (u, v) = (len2 / 12.0, (len2 / 100.0).max(floor));
    let (c, s) = if len2 > 0.0 {
        (dx / len2.sqrt(), dy / len2.sqrt())
    } else {
        (1.0, 0.0)
    };
    Component {
        weight: 1.0 / k as f64,
        mean: [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
        cov: [
            u * c * c + v * s * s,
            (u - v) * c * s,
            u * s * s + v * c * c,
        ],
    }
}

/// How far the pixels `points` lie from the bodies `comps` stand for: the mean squared
/// distance of each to the nearest component's segment (its mean, along its major axis, as
/// long as a uniform rod of its variance). Bodies are straight: this is least for the split
/// along each body, where the likelihood may prefer compact halves.
fn straightness(points: &[[f64; 2]], comps: &[Component]) -> f64 {
    let segments: Vec<([f64; 2], [f64; 2], f64)> = comps
        .iter()
        .map(|c| {
            let [a, b, d] = c.cov;
            let angle = 0.5 * (2.0 * b).atan2(a - d);
            let major = 0.5 * (a + d) + (0.25 * (a - d).powi(2) + b * b).sqrt();
            (c.mean, [angle.cos(), angle.sin()], (3.0 * major).sqrt())
        })
        .collect();
    let total: f64 = points
        .iter()
        .map(|p| {
            segments
                .iter()
                .map(|(m, u, half)| {
                    let (dx, dy) = (p[0] - m[0], p[1] - m[1]);
                    let t = (dx * u[0] + dy * u[1]).clamp(-half, *half);
                    (dx - t * u[0]).powi(2) + (dy - t * u[1]).powi(2)
                })
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    total / points.len().max(1) as f64
}

/// Expectation-maximization from the components `init`: the log-likelihood and the
/// components. Variances never fall below `floor` (a pixel's own).
fn fit(points: &[[f64; 2]], init: Vec<Component>, floor: f64) -> (f64, Vec<Component>) {
    let k = init.len();
    let n = points.len() as f64;
    let mut comps = init;
    let mut resp = vec![0.0; points.len() * k];
    let mut ll = f64::NEG_INFINITY;
    for _ in 0..ITERATIONS {
        // E: responsibilities, by log-sum-exp.
        ll = 0.0;
        for (i, p) in points.iter().enumerate() {
            let logs: Vec<f64> = comps.iter().map(|c| c.log_density(*p)).collect();
            let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let sum: f64 = logs.iter().map(|l| (l - top).exp()).sum();
            ll += top + sum.ln();
            for j in 0..k {
                resp[i * k + j] = (logs[j] - top).exp() / sum;
            }
        }
        // M: weights, means, covariances.
        for (j, c) in comps.iter_mut().enumerate() {
            let w: f64 = (0..points.len()).map(|i| resp[i * k + j]).sum();
            if w < 1e-9 {
                continue;
            }
            let mut m = [0.0, 0.0];
            for (i, p) in points.iter().enumerate() {
                m[0] += resp[i * k + j] * p[0] / w;
                m[1] += resp[i * k + j] * p[1] / w;
            }
            let mut s = [0.0, 0.0, 0.0];
            for (i, p) in points.iter().enumerate() {
                let (dx, dy) = (p[0] - m[0], p[1] - m[1]);
                let r = resp[i * k + j] / w;
                s[0] += r * dx * dx;
                s[1] += r * dx * dy;
                s[2] += r * dy * dy;
            }
            s[0] = s[0].max(floor);
            s[2] = s[2].max(floor);
            *c = Component {
                weight: w / n,
                mean: m,
                cov: s,
            };
        }
    }
    (ll, comps)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Pixels of a 4 x 0.8 mm body centred at `c` along `angle`, on a 0.04 mm grid.
    fn body(c: [f64; 2], angle: f64) -> Vec<[f64; 2]> {
        shape(c, angle, 4.0, 0.8)
    }

    /// Pixels of a `length` x `width` mm ellipse centred at `c` along `angle`, on a 0.04 mm
    /// grid.
    fn shape(c: [f64; 2], angle: f64, length: f64, width: f64) -> Vec<[f64; 2]> {
        let (s, co) = angle.sin_cos();
        let (a, b) = (length / 2.0, width / 2.0);
        let mut out = Vec::new();
        for i in -60..=60 {
            for j in -60..=60 {
                let (u, v) = (f64::from(i) * 0.04, f64::from(j) * 0.04);
                if (u / a).powi(2) + (v / b).powi(2) <= 1.0 {
                    out.push([c[0] + u * co - v * s, c[1] + u * s + v * co]);
                }
            }
        }
        out
    }

    /// The region two bodies (centre, angle) make together, each pixel once (as a mask has
    /// it), split in two with `length_mm` expected: how far each body's centre is from the
    /// nearer part's centroid, mm.
    fn misses(a: ([f64; 2], f64), b: ([f64; 2], f64), length_mm: Option<f64>) -> (f64, f64) {
        let mut points = body(a.0, a.1);
        points.extend(body(b.0, b.1));
        misses_of(points, a.0, b.0, length_mm)
    }

    /// [`misses`] for the pixels `points` of two bodies centred at `a` and `b`.
    fn misses_of(
        points: Vec<[f64; 2]>,
        a: [f64; 2],
        b: [f64; 2],
        length_mm: Option<f64>,
    ) -> (f64, f64) {
        let mut seen = std::collections::BTreeSet::new();
        let union: Vec<[f64; 2]> = points
            .into_iter()
            .filter(|p| seen.insert(((p[0] * 25.0).round() as i64, (p[1] * 25.0).round() as i64)))
            .collect();
        let parts = split(&union, 2, 0.04, length_mm).unwrap();
        let centre = |part: &Vec<usize>| {
            let n = part.len() as f64;
            part.iter().fold([0.0, 0.0], |m, &i| {
                [m[0] + union[i][0] / n, m[1] + union[i][1] / n]
            })
        };
        let d = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
        let (c0, c1) = (centre(&parts[0]), centre(&parts[1]));
        if d(c0, a) < d(c1, a) {
            (d(c0, a), d(c1, b))
        } else {
            (d(c1, a), d(c0, b))
        }
    }

    /// Two bodies crossing in an X (their centres 0.6 mm apart): each part is one body, its
    /// centroid within a fraction of a body width of the body's. Started from the tips as
    /// points rather than as bodies, EM found a worse split here: a part 0.8 mm off both.
    #[test]
    fn two_bodies_in_an_x_come_apart() {
        let (da, db) = misses(([0.0, 0.0], 0.3), ([0.6, 0.2], 1.6), Some(4.0));
        assert!(da < 0.15 && db < 0.15, "{da} {db}");
    }

    /// Two bodies crossing at their middles, one over the other (a plus, as two simulated
    /// flies walking across each other's path made): each part is one body. By likelihood
    /// alone the plus's diagonal halves (each an L of two half-bodies) fit better, a part
    /// 0.6 mm off both centres.
    #[test]
    fn two_bodies_in_a_plus_come_apart() {
        for (b, angle) in [([0.1, 0.15], 1.5), ([-0.2, 0.1], 1.75), ([0.0, 0.0], 1.57)] {
            let mut points = shape([0.0, 0.0], -0.2, 2.5, 1.0);
            points.extend(shape(b, angle, 2.4, 1.0));
            // One fly's length as tracking measures it: 0.88 of the ellipse's (its extent's
            // 2nd to 98th percentile).
            let (da, db) = misses_of(points, [0.0, 0.0], b, Some(2.15));
            assert!(da < 0.15 && db < 0.15, "{b:?} {angle}: {da} {db}");
        }
    }

    /// Two larvae passing head to head, almost on top of one another, as the simulated 60fps
    /// reconstruction saw them (`testdata/side-by-side.csv`): the likeliest mixture cut the
    /// pair across into two short halves, a centroid 0.86 mm from either larva's centre (an
    /// identity swap for both); the straightest split, and the one of one animal's length,
    /// is along.
    #[test]
    fn two_larvae_side_by_side_come_apart() {
        let px = 0.0192;
        let mut points = Vec::new();
        for line in include_str!("testdata/side-by-side.csv")
            .lines()
            .filter(|l| !l.starts_with('#'))
        {
            let v: Vec<i64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            for i in v[1]..=v[2] {
                points.push([(i as f64 + 0.5) * px, (v[0] as f64 + 0.5) * px]);
            }
        }
        let truth = [[0.133, -0.187], [-0.133, 0.187]];
        let worst = |parts: &[Vec<usize>]| {
            let c: Vec<[f64; 2]> = parts
                .iter()
                .map(|part| {
                    let n = part.len() as f64;
                    part.iter().fold([0.0, 0.0], |m, &i| {
                        [m[0] + points[i][0] / n, m[1] + points[i][1] / n]
                    })
                })
                .collect();
            let d = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
            let straight = d(c[0], truth[0]).max(d(c[1], truth[1]));
            let crossed = d(c[0], truth[1]).max(d(c[1], truth[0]));
            straight.min(crossed)
        };
        // Chosen by straightness, the split is along with or without the length expected
        // (by likelihood, without it, it was across: 0.86 mm).
        let along = split(&points, 2, px, Some(3.7)).unwrap();
        let unknown = split(&points, 2, px, None).unwrap();
        // A part's centroid sits toward its larva's head (0.38 mm here): the detection's
        // position is the middle of the part's extent instead.
        assert!(worst(&along) < 0.5, "{}", worst(&along));
        assert!(
            worst(&unknown) < 0.5,
            "without the length: {}",
            worst(&unknown)
        );
    }

    #[test]
    fn too_small_a_region_is_not_split() {
        assert!(split(&[[0.0, 0.0]; 10], 2, 0.04, None).is_none());
        assert!(split(&body([0.0, 0.0], 0.0), 1, 0.04, None).is_none());
    }
}
