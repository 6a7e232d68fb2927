//! Linking that keeps identities through crossings, short occlusions and organisms entering
//! or leaving the field: the two-step linear-assignment tracker of Jaqaman et al. (2008,
//! "Robust single-particle tracking in live-cell time-lapse sequences", Nature Methods 5,
//! 695-702), with a constant-velocity motion model.
//!
//! 1. Frame to frame: each track's position in the next frame is predicted from its last two
//!    (constant velocity; the last position for a track one frame old), and the frame's links
//!    are the assignment of least total squared distance from the predictions to the
//!    detections, within `search_mm` of them; a track may instead end, at the cost of a link
//!    `search_mm` long (the alternative cost of the paper's block matrix), and detections
//!    nobody takes start new tracks.
//! 2. Gap closing: the segments step 1 made are joined end to start across up to `max_gap`
//!    missed frames (an organism hidden under another, lost at an edge, or not segmented), by
//!    a second assignment: an end at frame `e` with velocity `v` predicts `p + v (s - e)` for a
//!    start at frame `s`; the cost is the squared miss over the frames between (a longer gap
//!    tolerates more), within `search_mm`, and an end may stay an end at the alternative cost.
//!
//! Where two organisms overlap, the segmentation sees one region: a track that finds no
//! detection of its own while the region one track took is much larger than its own last one
//! ([`super::segment::MERGED`] times) is hidden under or beside that other organism, and both then coast on
//! their predictions (the merged region's centroid, between them, would bend both tracks)
//! until they part, up to `max_gap` frames: Jaqaman's merge and split events, for animals that
//! pass over one another rather than fuse. Coasted points are reported as such.

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

use super::link::{LinkError, Point};

/// Costs are whole square micrometres.
const UM2_PER_MM2: f64 = 1e6;

/// The least-cost assignment of `n` rows to `m` columns, where `cost(i, j)` (mm^2) is `None`
/// for a forbidden pair and any row may go unassigned at the cost `alternative` (mm^2).
pub(crate) fn assign(
    n: usize,
    m: usize,
    cost: impl Fn(usize, usize) -> Option<f64>,
    alternative: f64,
) -> Result<Vec<Option<usize>>, LinkError> {
    if n == 0 {
        return Ok(Vec::new());
    }
    let too_large = LinkError::TooLarge {
        prev: n,
        next: m,
        search_mm: alternative.sqrt(),
    };
    let alt = (alternative * UM2_PER_MM2).round().max(1.0) as i64;
    let forbidden = alt.checked_mul(n as i64 + 1).ok_or(too_large.clone())?;
    if i128::from(forbidden) * (n + m) as i128 * 4 > i128::from(i64::MAX) {
        return Err(too_large);
    }
    let mut costs = vec![forbidden; n * (m + n)];
    for i in 0..n {
        for j in 0..m {
            if let Some(c) = cost(i, j) {
                costs[i * (m + n) + j] = (c * UM2_PER_MM2).round().min(alt as f64) as i64;
            }
        }
        costs[i * (m + n) + m + i] = alt;
    }
    // n rows of m + n costs, as built above.
    #[allow(clippy::expect_used)]
    let matrix = Matrix::from_vec(n, m + n, costs).expect("n rows of m + n costs");
    let (_, columns) = kuhn_munkres_min(&matrix);
    Ok(columns.into_iter().map(|j| (j < m).then_some(j)).collect())
}

fn dist2(a: Point, b: Point) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// One detection: where, and how large.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Position, mm.
    pub position_mm: Point,
    /// Area, mm^2.
    pub area_mm2: f64,
    /// Length along its axis, mm.
    pub length_mm: f64,
}

/// Where a track is in one frame: a detection of its own, or (`None`) coasting at its
/// prediction while hidden in a merged region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Node {
    /// The frame.
    pub frame: usize,
    /// The detection, `None` while coasting.
    pub detection: Option<usize>,
    /// The position, mm.
    pub position_mm: Point,
}

/// A track: its nodes, frame by frame (gaps closed by step 2 leave frames out).
pub type Track = Vec<Node>;

/// A segment's last position and its velocity there (mm per frame, over up to its last three
/// frames; zero for one frame), and the area of its last own detection.
fn end_state(s: &[Node], frames: &[Vec<Observation>]) -> Option<(usize, Point, Point, f64)> {
    let last = s.last()?;
    let back = s.len().saturating_sub(4);
    let first = &s[back];
    let dt = (last.frame - first.frame) as f64;
    let v = if dt > 0.0 {
        [
            (last.position_mm[0] - first.position_mm[0]) / dt,
            (last.position_mm[1] - first.position_mm[1]) / dt,
        ]
    } else {
        [0.0, 0.0]
    };
    let area = s
        .iter()
        .rev()
        .find_map(|n| n.detection.map(|d| frames[n.frame][d].area_mm2))
        .unwrap_or(0.0);
    Some((last.frame, last.position_mm, v, area))
}

/// The tracks through the detections of a sequence of frames, numbered from 0 in the order
/// they start (frame, then detection): every detection is on one track, but for merged
/// regions, which are on none (their tracks coast through them).
pub fn link(
    frames: &[Vec<Observation>],
    search_mm: f64,
    max_gap: usize,
) -> Result<Vec<Track>, LinkError> {
    if !(search_mm > 0.0 && search_mm.is_finite()) {
        return Err(LinkError::SearchRadius(search_mm));
    }
    for (f, frame) in frames.iter().enumerate() {
        if let Some((index, o)) = frame
            .iter()
            .enumerate()
            .find(|(_, o)| !(o.position_mm[0].is_finite() && o.position_mm[1].is_finite()))
        {
            return Err(LinkError::Position {
                frame: f,
                index,
                point: o.position_mm,
            });
        }
    }
    let r2 = search_mm * search_mm;
    // Step 1: frame-to-frame segments.
    let mut segments: Vec<Track> = Vec::new();
    let mut open: Vec<usize> = Vec::new();
    for (f, frame) in frames.iter().enumerate() {
        let state: Vec<(Point, f64, usize)> = open
            .iter()
            .filter_map(|&s| {
                let (e, p, v, area) = end_state(&segments[s], frames)?;
                let dt = (f - e) as f64;
                let coasted = segments[s]
                    .iter()
                    .rev()
                    .take_while(|n| n.detection.is_none())
                    .count();
                Some(([p[0] + v[0] * dt, p[1] + v[1] * dt], area, coasted))
            })
            .collect();
        let links = assign(
            open.len(),
            frame.len(),
            |i, j| {
                let d = dist2(state[i].0, frame[j].position_mm);
                (d <= r2).then_some(d)
            },
            r2,
        )?;
        let mut taken: Vec<Option<usize>> = vec![None; frame.len()];
        for (i, j) in links.iter().enumerate() {
            if let Some(j) = j {
                taken[*j] = Some(i);
            }
        }
        // Tracks left without a detection, hidden in a merged region another took.
        let mut coasting = vec![false; open.len()];
        let mut merged = vec![false; frame.len()];
        for (i, j) in links.iter().enumerate() {
            let (predicted, area, coasted) = state[i];
            if j.is_some() || coasted >= max_gap {
                continue;
            }
            let host = (0..frame.len())
                .filter(|&k| {
                    // Hidden within the region: its prediction no farther from the region's
                    // centre than half the region's length (or the search radius).
                    let reach = (frame[k].length_mm / 2.0).max(search_mm);
                    taken[k].is_some()
                        && frame[k].area_mm2 >= super::segment::MERGED * area
                        && dist2(predicted, frame[k].position_mm) <= reach * reach
                })
                .min_by(|&a, &b| {
                    dist2(predicted, frame[a].position_mm)
                        .total_cmp(&dist2(predicted, frame[b].position_mm))
                });
            if let Some(k) = host {
                coasting[i] = true;
                merged[k] = true;
            }
        }
        let mut still = Vec::new();
        for (i, j) in links.into_iter().enumerate() {
            let seg = open[i];
            match j {
                // The track that took a merged region coasts too.
                Some(j) if !merged[j] => segments[seg].push(Node {
                    frame: f,
                    detection: Some(j),
                    position_mm: frame[j].position_mm,
                }),
                Some(_) => segments[seg].push(Node {
                    frame: f,
                    detection: None,
                    position_mm: state[i].0,
                }),
                None if coasting[i] => segments[seg].push(Node {
                    frame: f,
                    detection: None,
                    position_mm: state[i].0,
                }),
                None => continue,
            }
            still.push(seg);
        }
        for j in (0..frame.len()).filter(|&j| taken[j].is_none()) {
            segments.push(vec![Node {
                frame: f,
                detection: Some(j),
                position_mm: frame[j].position_mm,
            }]);
            still.push(segments.len() - 1);
        }
        open = still;
    }
    // A segment's coasting tail (it ended hidden) is dropped: gap closing bridges from its
    // last own detection.
    for s in &mut segments {
        while s.last().is_some_and(|n| n.detection.is_none()) {
            s.pop();
        }
    }
    segments.retain(|s| !s.is_empty());
    // Step 2: close gaps, end to start.
    let ends: Vec<(usize, Point, Point, f64)> = segments
        .iter()
        .filter_map(|s| end_state(s, frames))
        .collect();
    let starts: Vec<(usize, Point)> = segments
        .iter()
        .filter_map(|s| s.first().map(|n| (n.frame, n.position_mm)))
        .collect();
    let joins = assign(
        segments.len(),
        segments.len(),
        |i, j| {
            let (e, p, v, _) = ends[i];
            let (s, q) = starts[j];
            if s <= e + 1 || s - e - 1 > max_gap {
                return None;
            }
            let dt = (s - e) as f64;
            let d = dist2([p[0] + v[0] * dt, p[1] + v[1] * dt], q) / dt;
            (d <= r2).then_some(d)
        },
        r2,
    )?;
    let mut continued = vec![false; segments.len()];
    for j in joins.iter().flatten() {
        continued[*j] = true;
    }
    let mut heads: Vec<usize> = (0..segments.len()).filter(|&s| !continued[s]).collect();
    heads.sort_by_key(|&s| {
        segments[s]
            .first()
            .map_or((usize::MAX, 0), |n| (n.frame, n.detection.unwrap_or(0)))
    });
    Ok(heads
        .into_iter()
        .map(|head| {
            let mut track = Vec::new();
            let mut s = Some(head);
            while let Some(k) = s {
                track.extend_from_slice(&segments[k]);
                s = joins[k];
            }
            track
        })
        .collect())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn obs(p: Point) -> Observation {
        Observation {
            position_mm: p,
            area_mm2: 1.0,
            length_mm: 0.5,
        }
    }

    /// The track of the detection at `p` in frame `f` (`None`: on no track).
    fn track_at(
        tracks: &[Track],
        frames: &[Vec<Observation>],
        f: usize,
        p: Point,
    ) -> Option<usize> {
        let k = frames[f]
            .iter()
            .position(|o| dist2(o.position_mm, p) < 1e-9)?;
        tracks
            .iter()
            .position(|t| t.iter().any(|n| n.frame == f && n.detection == Some(k)))
    }

    /// Two organisms cross in an X, and while they overlap the segmentation sees one region
    /// of twice the area (halfway between them) for three frames: both coast through it on
    /// their motion and come out with their own identities. Without coasting or memory (the
    /// paper's rule) one of them is lost at the merge and comes back as a new track.
    #[test]
    fn identities_survive_a_crossing_with_a_merged_region() {
        let at = |t: f64| {
            (
                [t * 0.2 - 2.0, t * 0.2 - 2.0],
                [t * 0.2 - 2.0, 2.2 - t * 0.2],
            )
        };
        let frames: Vec<Vec<Observation>> = (0..21)
            .map(|t| {
                let (a, b) = at(f64::from(t));
                if (9..=11).contains(&t) {
                    vec![Observation {
                        position_mm: [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
                        area_mm2: 2.0,
                        length_mm: 0.5,
                    }]
                } else if t % 2 == 0 {
                    vec![obs(a), obs(b)]
                } else {
                    vec![obs(b), obs(a)]
                }
            })
            .collect();
        let tracks = link(&frames, 0.5, 3).unwrap();
        assert_eq!(tracks.len(), 2, "{tracks:?}");
        for t in (0..21).filter(|t| !(9..=11).contains(t)) {
            let (a, b) = at(t as f64);
            assert_eq!(track_at(&tracks, &frames, t, a), Some(0), "frame {t}");
            assert_eq!(track_at(&tracks, &frames, t, b), Some(1), "frame {t}");
        }
        // Through the merge both coast, near where they are.
        for t in 9..=11 {
            let (a, b) = at(t as f64);
            for (track, truth) in [(&tracks[0], a), (&tracks[1], b)] {
                let n = track.iter().find(|n| n.frame == t).unwrap();
                assert_eq!(n.detection, None);
                assert!(dist2(n.position_mm, truth) < 1e-6, "frame {t}: {n:?}");
            }
        }
        // The paper's rule loses one at the merge.
        let points: Vec<Vec<Point>> = frames
            .iter()
            .map(|f| f.iter().map(|o| o.position_mm).collect())
            .collect();
        let ids = super::super::link::link(&points, 0.5).unwrap();
        let distinct: std::collections::BTreeSet<usize> = ids.iter().flatten().copied().collect();
        assert!(distinct.len() >= 3, "{ids:?}");
    }

    /// An organism missing for up to `max_gap` frames (not segmented, not merged) keeps its
    /// track across the gap; missing longer, it comes back as a new one.
    #[test]
    fn gaps_close_only_within_max_gap() {
        let pos = |t: usize| [t as f64 * 0.1, 0.0];
        let other = |t: usize| [9.0, 9.0 + t as f64 * 0.05];
        let with_gap = |gap: std::ops::Range<usize>| -> Vec<Vec<Observation>> {
            (0..12)
                .map(|t| {
                    if gap.contains(&t) {
                        vec![obs(other(t))]
                    } else {
                        vec![obs(pos(t)), obs(other(t))]
                    }
                })
                .collect()
        };
        let short = with_gap(4..6);
        let tracks = link(&short, 0.3, 2).unwrap();
        assert_eq!(tracks.len(), 2, "{tracks:?}");
        assert_eq!(
            track_at(&tracks, &short, 11, pos(11)),
            track_at(&tracks, &short, 0, pos(0))
        );
        let long = with_gap(4..8);
        let tracks = link(&long, 0.3, 2).unwrap();
        assert_eq!(tracks.len(), 3, "{tracks:?}");
        assert_ne!(
            track_at(&tracks, &long, 11, pos(11)),
            track_at(&tracks, &long, 0, pos(0))
        );
        // The other organism keeps one track throughout.
        assert_eq!(tracks.iter().filter(|t| t.len() == 12).count(), 1);
    }

    #[test]
    fn bad_input_is_named() {
        assert!(matches!(
            link(&[vec![obs([0.0, 0.0])]], f64::NAN, 2),
            Err(LinkError::SearchRadius(r)) if r.is_nan()
        ));
        assert!(matches!(
            link(&[vec![obs([0.0, f64::INFINITY])]], 1.0, 2),
            Err(LinkError::Position {
                frame: 0,
                index: 0,
                ..
            })
        ));
    }
}
