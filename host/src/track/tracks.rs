//! From the detections of every snapshot to the tidy table of trajectories: linking (the
//! paper's rule or the gap-closing tracker), the heading's sign made consistent along each
//! track, and one [`Row`] per organism per snapshot.

use super::lap::{self, Observation};
use super::link::{self, LinkError};
use super::segment::{Detection, Head};

/// How detections are linked into tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper's rule: the nearest detection in the next frame, clashes resolved by the
    /// least total displacement; no memory ([`link`]).
    Paper,
    /// Jaqaman et al. (2008): constant-velocity prediction, frame-to-frame assignment, merged
    /// regions coasted through, gaps closed ([`lap`]).
    Lap,
}

/// How tracks are made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkConfig {
    /// The linker.
    pub method: Method,
    /// How far an organism may move between snapshots (from its prediction, for `lap`), mm.
    pub search_mm: f64,
    /// Snapshots a track may miss and still continue (`lap`).
    pub max_gap: usize,
}

/// One organism in one snapshot: a row of the tracks table.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Row {
    /// The snapshot (the reconstruction's frame index).
    pub frame: u64,
    /// Its time since the first snapshot, s.
    pub time_s: f64,
    /// The track.
    pub track: u32,
    /// Body centre, mm.
    pub x_mm: f64,
    /// Body centre, mm.
    pub y_mm: f64,
    /// The head, mm.
    pub head_x_mm: f64,
    /// The head, mm.
    pub head_y_mm: f64,
    /// The height map at the head, mm.
    pub head_height_mm: f64,
    /// Heading, degrees from +x (toward the head).
    pub heading_deg: f64,
    /// Elevation of the body axis, degrees (head up positive).
    pub elevation_deg: f64,
    /// Eye vergence, degrees (NaN where the eyes were not found, or not sought).
    pub vergence_deg: f64,
    /// Area, mm^2.
    pub area_mm2: f64,
    /// Length along the body axis, mm.
    pub length_mm: f64,
    /// 0..1: the share of the region with a height, halved at the field's edge; 0 coasting.
    pub confidence: f64,
    /// The region touches the edge of what the cameras saw.
    pub at_edge: bool,
    /// Hidden in a merged region: the position is the track's prediction, the rest NaN.
    pub coasting: bool,
}

/// The tracks through `detections` (one list per snapshot; `frames` and `times` name each
/// snapshot), as table rows ordered by frame, then track.
pub fn rows(
    detections: &[Vec<Detection>],
    frames: &[u64],
    times: &[f64],
    config: &LinkConfig,
) -> Result<Vec<Row>, LinkError> {
    let tracks: Vec<lap::Track> = match config.method {
        Method::Lap => {
            let obs: Vec<Vec<Observation>> = detections
                .iter()
                .map(|f| {
                    f.iter()
                        .map(|d| Observation {
                            position_mm: d.position_mm,
                            area_mm2: d.area_mm2,
                            length_mm: d.length_mm,
                        })
                        .collect()
                })
                .collect();
            lap::link(&obs, config.search_mm, config.max_gap)?
        }
        Method::Paper => {
            let points: Vec<Vec<link::Point>> = detections
                .iter()
                .map(|f| f.iter().map(|d| d.position_mm).collect())
                .collect();
            let ids = link::link(&points, config.search_mm)?;
            let n = ids.iter().flatten().map(|&i| i + 1).max().unwrap_or(0);
            let mut tracks = vec![Vec::new(); n];
            for (f, row) in ids.iter().enumerate() {
                for (k, &id) in row.iter().enumerate() {
                    tracks[id].push(lap::Node {
                        frame: f,
                        detection: Some(k),
                        position_mm: detections[f][k].position_mm,
                    });
                }
            }
            tracks
        }
    };
    let mut out = Vec::new();
    for (id, track) in tracks.iter().enumerate() {
        let flips = consistent_signs(track, detections);
        let mut last_heading = f64::NAN;
        for (node, flip) in track.iter().zip(flips) {
            let f = node.frame;
            let (frame, time_s) = (
                frames.get(f).copied().unwrap_or(f as u64),
                times.get(f).copied().unwrap_or(f64::NAN),
            );
            let row = match node.detection {
                Some(k) => {
                    let d = &detections[f][k];
                    // Turned round, the head and what was measured at it are the other end's.
                    let (heading, elevation, head) = if flip {
                        (
                            d.heading_rad + std::f64::consts::PI,
                            -d.elevation_rad,
                            d.reversed,
                        )
                    } else {
                        (
                            d.heading_rad,
                            d.elevation_rad,
                            Head {
                                mm: d.head_mm,
                                height_mm: d.head_height_mm,
                                vergence_rad: d.vergence_rad,
                            },
                        )
                    };
                    last_heading = wrap_deg(heading.to_degrees());
                    Row {
                        frame,
                        time_s,
                        track: id as u32,
                        x_mm: d.position_mm[0],
                        y_mm: d.position_mm[1],
                        head_x_mm: head.mm[0],
                        head_y_mm: head.mm[1],
                        head_height_mm: head.height_mm,
                        heading_deg: last_heading,
                        elevation_deg: elevation.to_degrees(),
                        vergence_deg: head.vergence_rad.map_or(f64::NAN, f64::to_degrees),
                        area_mm2: d.area_mm2,
                        length_mm: d.length_mm,
                        confidence: if d.split {
                            d.confidence / 2.0
                        } else {
                            d.confidence
                        },
                        at_edge: d.at_edge,
                        coasting: false,
                    }
                }
                None => Row {
                    frame,
                    time_s,
                    track: id as u32,
                    x_mm: node.position_mm[0],
                    y_mm: node.position_mm[1],
                    head_x_mm: f64::NAN,
                    head_y_mm: f64::NAN,
                    head_height_mm: f64::NAN,
                    heading_deg: last_heading,
                    elevation_deg: f64::NAN,
                    vergence_deg: f64::NAN,
                    area_mm2: f64::NAN,
                    length_mm: f64::NAN,
                    confidence: 0.0,
                    at_edge: false,
                    coasting: true,
                },
            };
            out.push(row);
        }
    }
    out.sort_by_key(|r| (r.frame, r.track));
    Ok(out)
}

/// Which of a track's detections to turn around, so that its heading never reverses between
/// consecutive detections (the paper's first rule: consecutive axes have a positive dot
/// product) and, of the two ways the whole track can then point, the one most of its frames'
/// own signs (the weighted centroid, the paper's second rule) agree with, where they agree by
/// more than two to one; where they are split closer than that, the one the track travels
/// along ([`travel_against`]), if it travels far enough.
fn consistent_signs(track: &lap::Track, detections: &[Vec<Detection>]) -> Vec<bool> {
    let mut flips = Vec::with_capacity(track.len());
    let mut previous: Option<f64> = None;
    for node in track {
        let Some(k) = node.detection else {
            flips.push(false);
            continue;
        };
        let h = detections[node.frame][k].heading_rad;
        let flip = previous.is_some_and(|p| (h - p).cos() < 0.0);
        previous = Some(if flip { h + std::f64::consts::PI } else { h });
        flips.push(flip);
    }
    let detected = track.iter().filter(|n| n.detection.is_some()).count();
    let flipped = track
        .iter()
        .zip(&flips)
        .filter(|(n, f)| n.detection.is_some() && **f)
        .count();
    // Most frames' own signs say the chain points backwards: turn the whole track. Where
    // they are split (a body alike at both ends, such as a fly cut out of its heights, whose
    // weighted centroid sits at its middle), the direction of travel decides: animals move
    // head first.
    let backwards = if 3 * (2 * flipped).abs_diff(detected) >= detected {
        2 * flipped > detected
    } else {
        travel_against(track, detections, &flips).unwrap_or(2 * flipped > detected)
    };
    if backwards {
        for (n, f) in track.iter().zip(flips.iter_mut()) {
            if n.detection.is_some() {
                *f = !*f;
            }
        }
    }
    flips
}

/// Whether the chain's headings (the detections' turned by `flips`) point against the track's
/// travel: the sum, over the steps between consecutive detections, of each step's component
/// along the heading, negative; `None` where that sum is under [`MIN_TRAVEL_MM`] either way
/// (an animal at rest, whose steps are its positions' jitter).
fn travel_against(
    track: &lap::Track,
    detections: &[Vec<Detection>],
    flips: &[bool],
) -> Option<bool> {
    let mut along = 0.0;
    let mut last: Option<[f64; 2]> = None;
    for (node, flip) in track.iter().zip(flips) {
        let Some(k) = node.detection else {
            continue;
        };
        let d = &detections[node.frame][k];
        let h = d.heading_rad + if *flip { std::f64::consts::PI } else { 0.0 };
        if let Some(p) = last {
            let step = [d.position_mm[0] - p[0], d.position_mm[1] - p[1]];
            along += step[0] * h.cos() + step[1] * h.sin();
        }
        last = Some(d.position_mm);
    }
    (along.abs() >= MIN_TRAVEL_MM).then_some(along < 0.0)
}

/// The least distance a track must travel along its heading for its direction to set the
/// heading's sign, mm.
pub const MIN_TRAVEL_MM: f64 = 0.5;

/// An angle in degrees wrapped into (-180, 180].
fn wrap_deg(a: f64) -> f64 {
    let w = a.rem_euclid(360.0);
    if w > 180.0 { w - 360.0 } else { w }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn detection(x: f64, heading: f64, elevation: f64) -> Detection {
        let (s, c) = heading.sin_cos();
        Detection {
            position_mm: [x, 0.0],
            centroid_mm: [x, 0.0],
            area_mm2: 2.0,
            length_mm: 4.0,
            heading_rad: heading,
            elevation_rad: elevation,
            head_mm: [x + 1.4 * c, 1.4 * s],
            head_height_mm: 0.8,
            vergence_rad: Some(0.5),
            // The other end: lower (the body pitched), no eyes seen there.
            reversed: Head {
                mm: [x - 1.4 * c, -1.4 * s],
                height_mm: 0.3,
                vergence_rad: None,
            },
            at_edge: false,
            confidence: 1.0,
            split: false,
        }
    }

    /// A larva swimming along +x whose per-frame sign (from the weighted centroid) is wrong
    /// in a minority of frames: the track's heading stays along +x, its elevation and head
    /// turned with it, in every frame.
    #[test]
    fn a_tracks_heading_keeps_one_sign() {
        let pi = std::f64::consts::PI;
        let detections: Vec<Vec<Detection>> = (0..10)
            .map(|t| {
                let x = f64::from(t) * 0.1;
                // Frames 3, 4 and 7 point backwards, elevation with them.
                if [3, 4, 7].contains(&t) {
                    vec![detection(x, pi, -0.2)]
                } else {
                    vec![detection(x, 0.0, 0.2)]
                }
            })
            .collect();
        let frames: Vec<u64> = (0..10).collect();
        let times: Vec<f64> = (0..10).map(|t| f64::from(t) / 60.0).collect();
        for method in [Method::Paper, Method::Lap] {
            let config = LinkConfig {
                method,
                search_mm: 0.5,
                max_gap: 2,
            };
            let rows = rows(&detections, &frames, &times, &config).unwrap();
            assert_eq!(rows.len(), 10);
            for r in &rows {
                assert!(r.heading_deg.abs() < 1e-9, "{method:?} {r:?}");
                assert!(
                    (r.elevation_deg - 0.2f64.to_degrees()).abs() < 1e-9,
                    "{r:?}"
                );
                assert!(r.head_x_mm > r.x_mm, "{r:?}");
                // What was measured at the head goes with it: the turned frames' values are
                // those of their other end.
                let turned = [3, 4, 7].contains(&r.frame);
                let (height, vergence) = if turned {
                    (0.3, f64::NAN)
                } else {
                    (0.8, 0.5f64.to_degrees())
                };
                assert!((r.head_height_mm - height).abs() < 1e-12, "{r:?}");
                assert!(r.vergence_deg.total_cmp(&vergence).is_eq(), "{r:?}");
                assert_eq!(r.track, 0);
            }
        }
        // The majority decides: a track whose own signs mostly point backwards is turned.
        let mostly_back: Vec<Vec<Detection>> = (0..5)
            .map(|t| {
                let x = f64::from(t) * 0.1;
                vec![detection(x, if t == 0 { 0.0 } else { pi }, 0.0)]
            })
            .collect();
        let config = LinkConfig {
            method: Method::Lap,
            search_mm: 0.5,
            max_gap: 2,
        };
        let rows = rows(&mostly_back, &frames, &times, &config).unwrap();
        assert!(rows.iter().all(|r| r.heading_deg.abs() > 179.0), "{rows:?}");
        // A body alike at both ends (its own signs split half and half): the direction of
        // travel sets the sign, whichever way it moves; standing still, the first frame's.
        for (dir, want) in [(1.0, 0.0), (-1.0, 180.0), (0.0, 0.0)] {
            let split: Vec<Vec<Detection>> = (0..10)
                .map(|t| {
                    let x = dir * f64::from(t) * 0.1;
                    vec![detection(x, if t % 2 == 0 { 0.0 } else { pi }, 0.0)]
                })
                .collect();
            let turned = super::rows(&split, &frames, &times, &config).unwrap();
            assert!(
                turned
                    .iter()
                    .all(|r| (r.heading_deg.abs() - want).abs() < 1e-9),
                "moving {dir}: {:?}",
                turned.iter().map(|r| r.heading_deg).collect::<Vec<_>>()
            );
        }
    }
}
