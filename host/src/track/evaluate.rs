//! Scoring tracks against the simulator's ground truth (the acquisition's `organisms` array,
//! [`crate::store::truth`]) by the standard multi-object tracking measures.
//!
//! Per snapshot, the tracks' rows (hypotheses) are matched to the organisms by the assignment
//! of least total distance within `match_mm`. An organism wholly in view counts: matched it is
//! a true positive, unmatched a miss; one partly in view is "don't care" (a row matched to it
//! is neither right nor wrong, and so is a row at the field's edge within [`EDGE_MM`] of it:
//! the same animal, cut off); a row matched to nothing else is a false positive. An identity
//! switch is an organism matched to another track than the last one it was matched to.
//! MOTA = 1 - (misses + false positives + switches) / organisms in view (Bernardin and
//! Stiefelhagen 2008); IDF1 = 2 IDTP / (organisms in view + rows counted), IDTP the most
//! co-occurrences (within `match_mm`) any one-to-one pairing of organisms and tracks achieves
//! (Ristani et al. 2016). The errors are over the true positives: position (the body centre),
//! head height, heading, elevation and vergence, each where both sides have it; a head that
//! another organism lies over (the truth's `head_covered`) has no height of its own to find,
//! and is counted in `heads_covered` instead of scored.
//!
//! A calibration from a flat target fixes the array's frame on the focal plane only up to a
//! translation (moving every camera together changes no image), so the tracks' frame may sit
//! a little off the simulator's: with `align`, the one offset that minimizes the squared
//! position error of a first matching is removed (and reported) before scoring, as Table S1
//! removes one global height offset.

use std::collections::BTreeMap;

use serde::Serialize;

use super::tracks::Row;
use crate::store::reader::OrganismRecord;
use crate::store::truth::Visibility;

/// An error's distribution over the matches.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Matches with the quantity on both sides.
    pub n: usize,
    /// Mean signed error (the bias).
    pub mean: f64,
    /// Root mean square.
    pub rmse: f64,
    /// Median of the absolute error.
    pub median_abs: f64,
    /// 95th percentile of the absolute error.
    pub p95_abs: f64,
}

impl ErrorStats {
    fn of(mut errors: Vec<f64>) -> Self {
        errors.retain(|e| e.is_finite());
        let n = errors.len();
        if n == 0 {
            return Self {
                n,
                mean: f64::NAN,
                rmse: f64::NAN,
                median_abs: f64::NAN,
                p95_abs: f64::NAN,
            };
        }
        let mean = errors.iter().sum::<f64>() / n as f64;
        let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
        let mut abs: Vec<f64> = errors.iter().map(|e| e.abs()).collect();
        abs.sort_by(f64::total_cmp);
        let q = |f: f64| abs[((n - 1) as f64 * f).round() as usize];
        Self {
            n,
            mean,
            rmse,
            median_abs: q(0.5),
            p95_abs: q(0.95),
        }
    }
}

/// The scores of one set of tracks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scores {
    /// The organisms' kinds scored.
    pub kinds: Vec<String>,
    /// Snapshots scored.
    pub snapshots: usize,
    /// Organisms wholly in view, summed over the snapshots.
    pub ground_truth: usize,
    /// Rows counted (not matched to an organism only partly in view).
    pub hypotheses: usize,
    /// True positives.
    pub matches: usize,
    /// False positives.
    pub false_positives: usize,
    /// Misses.
    pub misses: usize,
    /// Identity switches.
    pub id_switches: usize,
    /// TP / (TP + FP).
    pub precision: f64,
    /// TP / (TP + misses).
    pub recall: f64,
    /// Multi-object tracking accuracy.
    pub mota: f64,
    /// Identity F1.
    pub idf1: f64,
    /// The offset removed from the tracks' positions (tracks minus truth), mm.
    pub offset_mm: [f64; 2],
    /// Distinct organisms in view at some point.
    pub organisms: usize,
    /// Tracks.
    pub tracks: usize,
    /// Position error, um.
    pub position_um: ErrorStats,
    /// Head height error, um (of heads no other organism covers).
    pub head_height_um: ErrorStats,
    /// Matches whose head another organism covered (one swimming over it): its height is
    /// not the top surface's, and is not scored.
    pub heads_covered: usize,
    /// Heading error, degrees.
    pub heading_deg: ErrorStats,
    /// Elevation error, degrees.
    pub elevation_deg: ErrorStats,
    /// Vergence error, degrees.
    pub vergence_deg: ErrorStats,
}

/// Count as only partly in view every organism wholly in view whose body (centre and both
/// ends) is not all where `in_field` holds: for tracks cut out of the height map, the
/// organisms outside the field two cameras see could not have been found, and are no one's
/// miss.
pub fn restrict_to_field(truth: &mut OrganismRecord, in_field: impl Fn([f64; 2]) -> bool) {
    let k = 1.0 / sensor_sim::organism::HEAD_ALONG;
    for o in truth.snapshots.iter_mut().flatten() {
        if o.visible != Visibility::Whole {
            continue;
        }
        let (p, h) = (o.position_mm, o.head_mm);
        let reach = [(h[0] - p[0]) * k, (h[1] - p[1]) * k];
        let inside = [0.0, 1.0, -1.0]
            .iter()
            .all(|s| in_field([p[0] + s * reach[0], p[1] + s * reach[1]]));
        if !inside {
            o.visible = Visibility::Partly;
        }
    }
}

/// Restrict `truth` to the field the tracks in `table` could have found organisms in: where
/// two cameras see, when the summary beside the table (`summary.json`, written by
/// `mcam track`) says they were cut out of the height map (its `channel`), on the canvas of
/// the reconstruction it names; else every camera's field, and `truth` is left as it is.
/// Returns the reconstruction whose field was used.
pub fn restrict_to_tracked_field(
    truth: &mut OrganismRecord,
    table: &std::path::Path,
) -> Result<Option<std::path::PathBuf>, crate::reconstruction::ReconError> {
    let summary = table.parent().map(|d| d.join("summary.json"));
    let recon = summary
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .filter(|v| v["channel"] == "height")
        .and_then(|v| v["recon"].as_str().map(std::path::PathBuf::from));
    let Some(recon) = recon else {
        return Ok(None);
    };
    let store = crate::reconstruction::store::ReconStore::open(&recon)?;
    let c = store.canvas;
    restrict_to_field(truth, |p| {
        let (x, y) = c.to_canvas(p[0], p[1]);
        x >= 0.0
            && y >= 0.0
            && (x as usize) < c.width
            && (y as usize) < c.height
            && store.views[y as usize * c.width + x as usize] >= 2
    });
    Ok(Some(recon))
}

/// How far a row cut off at the field's edge may be from an organism partly in view and
/// still be that organism (its centre is then far from the visible part's): a body length.
pub const EDGE_MM: f64 = 4.0;

fn wrap180(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 { 180.0 } else { w }
}

/// Score `rows` against `truth` (snapshot `frame` of the rows is snapshot `frame` of the
/// truth), matching within `match_mm`, with the frames aligned first if `align`.
pub fn score(rows: &[Row], truth: &OrganismRecord, match_mm: f64, align: bool) -> Scores {
    let first = score_with(rows, truth, match_mm, [0.0, 0.0]);
    if !align || first.matches == 0 {
        return first;
    }
    score_with(rows, truth, match_mm, first.offset_mm)
}

/// [`score`] with `offset` (mm) taken off the rows' positions; the result's `offset_mm` is
/// `offset` plus the mean remaining error.
fn score_with(rows: &[Row], truth: &OrganismRecord, match_mm: f64, offset: [f64; 2]) -> Scores {
    let shifted: Vec<Row> = rows
        .iter()
        .map(|r| Row {
            x_mm: r.x_mm - offset[0],
            y_mm: r.y_mm - offset[1],
            head_x_mm: r.head_x_mm - offset[0],
            head_y_mm: r.head_y_mm - offset[1],
            ..*r
        })
        .collect();
    let rows = &shifted[..];
    let mut residual = [0.0f64; 2];
    let mut by_frame: BTreeMap<u64, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        by_frame.entry(r.frame).or_default().push(r);
    }
    let (mut gt, mut hyp, mut tp, mut fp, mut misses, mut switches) = (0, 0, 0, 0, 0, 0);
    let mut last_track: BTreeMap<usize, u32> = BTreeMap::new();
    let mut co: BTreeMap<(usize, u32), usize> = BTreeMap::new();
    let mut seen_organisms = std::collections::BTreeSet::new();
    let (mut pos, mut head, mut heading, mut elev, mut verg) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut snapshots = 0;
    let mut covered = 0;
    for (f, organisms) in truth.snapshots.iter().enumerate() {
        let Some(here) = by_frame.get(&(f as u64)) else {
            continue;
        };
        snapshots += 1;
        let d = |r: &Row, o: usize| {
            let t = &organisms[o];
            (r.x_mm - t.position_mm[0]).hypot(r.y_mm - t.position_mm[1])
        };
        let present: Vec<usize> = (0..organisms.len())
            .filter(|&o| organisms[o].visible != Visibility::Out)
            .collect();
        let links = super::lap::assign(
            here.len(),
            present.len(),
            |i, j| {
                let dist = d(here[i], present[j]);
                (dist <= match_mm).then_some(dist * dist)
            },
            match_mm * match_mm,
        )
        .unwrap_or_else(|_| vec![None; here.len()]);
        let mut matched = vec![false; present.len()];
        for (i, j) in links.iter().enumerate() {
            let r = here[i];
            match j {
                Some(j) => {
                    matched[*j] = true;
                    let o = present[*j];
                    let t = &organisms[o];
                    if t.visible == Visibility::Partly {
                        continue;
                    }
                    hyp += 1;
                    tp += 1;
                    if last_track
                        .insert(o, r.track)
                        .is_some_and(|prev| prev != r.track)
                    {
                        switches += 1;
                    }
                    pos.push(d(r, o) * 1e3);
                    residual[0] += r.x_mm - t.position_mm[0];
                    residual[1] += r.y_mm - t.position_mm[1];
                    if t.head_covered {
                        covered += 1;
                    } else {
                        head.push((r.head_height_mm - t.head_height_mm) * 1e3);
                    }
                    heading.push(wrap180(r.heading_deg - t.heading_rad.to_degrees()));
                    elev.push(r.elevation_deg - t.elevation_rad.to_degrees());
                    verg.push(r.vergence_deg - t.vergence_rad.to_degrees());
                }
                None => {
                    let cut_off = r.at_edge
                        && present.iter().any(|&o| {
                            organisms[o].visible == Visibility::Partly && d(r, o) <= EDGE_MM
                        });
                    if !cut_off {
                        hyp += 1;
                        fp += 1;
                    }
                }
            }
        }
        for (j, &o) in present.iter().enumerate() {
            if organisms[o].visible != Visibility::Whole {
                continue;
            }
            gt += 1;
            seen_organisms.insert(o);
            if !matched[j] {
                misses += 1;
            }
            // Co-occurrences for IDF1: every row within reach, not only the matched one.
            for r in here.iter().filter(|r| d(r, o) <= match_mm) {
                *co.entry((o, r.track)).or_default() += 1;
            }
        }
    }
    // IDF1: the one-to-one pairing of organisms and tracks with the most co-occurrences.
    let organisms: Vec<usize> = seen_organisms.iter().copied().collect();
    let track_ids: Vec<u32> = {
        let mut t: Vec<u32> = rows.iter().map(|r| r.track).collect();
        t.sort_unstable();
        t.dedup();
        t
    };
    let most = co.values().copied().max().unwrap_or(0) as f64 + 1.0;
    let pairing = super::lap::assign(
        organisms.len(),
        track_ids.len(),
        |i, j| {
            co.get(&(organisms[i], track_ids[j]))
                .map(|&c| (most - c as f64) / most)
        },
        1.0,
    )
    .unwrap_or_default();
    let idtp: usize = pairing
        .iter()
        .enumerate()
        .filter_map(|(i, j)| j.and_then(|j| co.get(&(organisms[i], track_ids[j])).copied()))
        .sum();
    let ratio = |a: usize, b: usize| {
        if b == 0 {
            f64::NAN
        } else {
            a as f64 / b as f64
        }
    };
    Scores {
        kinds: {
            let mut k = truth.kinds.clone();
            k.sort();
            k.dedup();
            k
        },
        snapshots,
        ground_truth: gt,
        hypotheses: hyp,
        matches: tp,
        false_positives: fp,
        misses,
        id_switches: switches,
        precision: ratio(tp, tp + fp),
        recall: ratio(tp, tp + misses),
        mota: if gt == 0 {
            f64::NAN
        } else {
            1.0 - (misses + fp + switches) as f64 / gt as f64
        },
        idf1: ratio(2 * idtp, gt + hyp),
        offset_mm: if tp == 0 {
            offset
        } else {
            [
                offset[0] + residual[0] / tp as f64,
                offset[1] + residual[1] / tp as f64,
            ]
        },
        organisms: organisms.len(),
        tracks: track_ids.len(),
        position_um: ErrorStats::of(pos),
        head_height_um: ErrorStats::of(head),
        heads_covered: covered,
        heading_deg: ErrorStats::of(heading),
        elevation_deg: ErrorStats::of(elev),
        vergence_deg: ErrorStats::of(verg),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::store::truth::OrganismTruth;

    fn truth_at(x: f64, y: f64, visible: Visibility) -> OrganismTruth {
        OrganismTruth {
            time_s: 0.0,
            visible,
            camera: Some(0),
            position_mm: [x, y],
            heading_rad: 0.0,
            elevation_rad: 0.1,
            height_mm: 0.3,
            head_mm: [x + 1.0, y],
            head_height_mm: 0.8,
            eyes_rad: [0.3, 0.3],
            vergence_rad: 0.6,
            head_covered: false,
        }
    }

    fn row(frame: u64, track: u32, x: f64, y: f64) -> Row {
        Row {
            frame,
            time_s: frame as f64 / 60.0,
            track,
            x_mm: x,
            y_mm: y,
            head_x_mm: x + 1.0,
            head_y_mm: y,
            head_height_mm: 0.81,
            heading_deg: 1.0,
            elevation_deg: 0.1f64.to_degrees(),
            vergence_deg: 0.6f64.to_degrees() + 2.0,
            area_mm2: 2.0,
            length_mm: 4.0,
            confidence: 1.0,
            at_edge: false,
            coasting: false,
        }
    }

    /// Two organisms over ten snapshots; the tracker swaps them at snapshot 5, invents one
    /// false row, misses one organism once, and sees a third that is only partly in view.
    #[test]
    fn the_scores_count_what_went_wrong() {
        let truth = OrganismRecord {
            kinds: vec!["zebrafish".into(); 3],
            snapshots: (0..10)
                .map(|t| {
                    let x = t as f64 * 0.1;
                    vec![
                        truth_at(x, 0.0, Visibility::Whole),
                        truth_at(x, 5.0, Visibility::Whole),
                        truth_at(20.0, 0.0, Visibility::Partly),
                    ]
                })
                .collect(),
        };
        let mut rows = Vec::new();
        for t in 0..10u64 {
            let x = t as f64 * 0.1;
            let (a, b) = if t < 5 { (0, 1) } else { (1, 0) };
            if t != 7 {
                rows.push(row(t, a, x + 0.01, 0.0));
            }
            rows.push(row(t, b, x, 5.0));
            // A row on the partly visible one: neither right nor wrong.
            rows.push(row(t, 5, 20.0, 0.0));
        }
        rows.push(row(3, 9, 50.0, 50.0));
        // Cut off at the field's edge 2 mm from the partly visible one: the same animal, not
        // a false positive; the same row not at an edge is one.
        let cut = Row {
            at_edge: true,
            ..row(4, 6, 22.0, 0.0)
        };
        rows.push(cut);
        let mut with_false = rows.clone();
        with_false.push(Row {
            at_edge: false,
            ..cut
        });
        assert_eq!(score(&with_false, &truth, 1.0, false).false_positives, 2);
        let s = score(&rows, &truth, 1.0, false);
        assert_eq!(s.ground_truth, 20);
        assert_eq!(s.matches, 19);
        assert_eq!(s.misses, 1);
        assert_eq!(s.false_positives, 1);
        assert_eq!(s.id_switches, 2);
        assert_eq!(s.hypotheses, 20);
        assert!((s.mota - (1.0 - 4.0 / 20.0)).abs() < 1e-12, "{}", s.mota);
        // The best pairing keeps 5 of each organism's frames on one track: IDTP = 10 (the
        // second half of each pairs with the other's track, 4 or 5 frames, and loses).
        assert!((s.idf1 - 2.0 * 10.0 / 40.0).abs() < 1e-12, "{}", s.idf1);
        assert!((s.precision - 19.0 / 20.0).abs() < 1e-12);
        assert!((s.recall - 19.0 / 20.0).abs() < 1e-12);
        // Errors: 10 um on half the matches, 10 um too high at the head, 2 degrees of vergence.
        assert!(
            (s.position_um.p95_abs - 10.0).abs() < 1e-6,
            "{:?}",
            s.position_um
        );
        assert!((s.head_height_um.mean - 10.0).abs() < 1e-6);
        assert_eq!(s.heads_covered, 0);
        // A head another larva swims over: matched and scored in every other way, but its
        // height (the top surface there is the other body's) is left out and counted.
        let mut covered = truth.clone();
        covered.snapshots[2][0].head_covered = true;
        covered.snapshots[2][0].head_height_mm = 0.3;
        let c = score(&rows, &covered, 1.0, false);
        assert_eq!((c.heads_covered, c.matches), (1, s.matches));
        assert_eq!(c.head_height_um.n + 1, s.head_height_um.n);
        assert!(
            (c.head_height_um.mean - 10.0).abs() < 1e-6,
            "{:?}",
            c.head_height_um
        );
        assert!((s.vergence_deg.mean - 2.0).abs() < 1e-9);
        assert!((s.heading_deg.mean - 1.0).abs() < 1e-9);
        assert!(s.elevation_deg.rmse < 1e-9);
        // Every row 0.3 mm off: aligned, the offset is found and taken off, and the errors
        // are those of the rows before.
        let moved: Vec<Row> = rows
            .iter()
            .map(|r| Row {
                x_mm: r.x_mm + 0.3,
                y_mm: r.y_mm - 0.2,
                ..*r
            })
            .collect();
        let raw = score(&moved, &truth, 1.0, false);
        assert!(raw.position_um.median_abs > 300.0, "{:?}", raw.position_um);
        let aligned = score(&moved, &truth, 1.0, true);
        assert!(
            (aligned.offset_mm[0] - 0.3 - 0.01 * 9.0 / 19.0).abs() < 1e-9,
            "{:?}",
            aligned.offset_mm
        );
        assert!((aligned.offset_mm[1] + 0.2).abs() < 1e-9);
        assert!(
            aligned.position_um.p95_abs < 11.0,
            "{:?}",
            aligned.position_um
        );
        assert_eq!(aligned.matches, s.matches);
    }

    /// Only organisms whose whole body is in the field stay wholly in view.
    #[test]
    fn organisms_outside_the_field_are_not_asked_for() {
        let mut truth = OrganismRecord {
            kinds: vec!["fly".into(); 2],
            snapshots: vec![vec![
                truth_at(0.0, 0.0, Visibility::Whole),
                truth_at(9.0, 0.0, Visibility::Whole),
            ]],
        };
        // The field ends at x = 10; the second body's head end reaches 9 + 1 / 0.72.
        restrict_to_field(&mut truth, |p| p[0] < 10.0);
        assert_eq!(truth.snapshots[0][0].visible, Visibility::Whole);
        assert_eq!(truth.snapshots[0][1].visible, Visibility::Partly);
    }
}
