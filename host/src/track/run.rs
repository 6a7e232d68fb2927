//! `mcam track`'s work: a reconstruction in; the organisms of every snapshot found, linked and
//! measured; the tracks table and its summary out.

use std::path::Path;

use serde::Serialize;

use super::link::LinkError;
use super::segment::{self, Channel, Detection, SegmentConfig, Snapshot};
use super::tracks::{self, LinkConfig, Row};
use crate::reconstruction::ReconError;
use crate::reconstruction::store::ReconStore;

/// The animals tracked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// Zebrafish larvae under transmitted light: dark on a bright floor, eyes sought.
    Zebrafish,
    /// Fruit flies on a patterned floor: cut out by their height, outlined against the floor.
    Fly,
    /// Ants on a patterned floor: cut out by their height, outlined against the floor.
    Ant,
}

impl Kind {
    /// What the threshold cuts, by default.
    pub fn channel(self) -> Channel {
        match self {
            Self::Zebrafish => Channel::Darkness,
            Self::Fly | Self::Ant => Channel::Height,
        }
    }

    /// The smallest region taken for one of these animals, mm^2 (a third of a small adult's
    /// or larva's outline).
    pub fn min_area_mm2(self) -> f64 {
        match self {
            Self::Zebrafish => 0.8,
            Self::Fly => 0.6,
            Self::Ant => 0.3,
        }
    }
}

/// How `mcam track` works.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackOptions {
    /// The animals.
    pub kind: Kind,
    /// What the threshold cuts (default: the kind's).
    pub channel: Option<Channel>,
    /// The high threshold (default: Otsu's, from the data).
    pub threshold: Option<f64>,
    /// The low threshold, the organisms' outline (default: just above the background's
    /// spread, from the data; see [`segment`]).
    pub low_threshold: Option<f64>,
    /// The smallest organism, mm^2 (default: the kind's).
    pub min_area_mm2: Option<f64>,
    /// Linking.
    pub link: LinkConfig,
    /// Split regions that hold several organisms ([`super::split`]).
    pub split: bool,
    /// Outline regions cut from the heights by their colour against the floor learned from
    /// the video ([`super::floor`]; the `height` channel only).
    pub floor: bool,
}

/// Why tracking failed.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The reconstruction could not be read.
    #[error(transparent)]
    Recon(#[from] ReconError),
    /// The detections could not be linked.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The reconstruction has no finished snapshot to track.
    #[error("{0} has no snapshot marked done: nothing to track")]
    Empty(String),
    /// No threshold could be chosen from the data.
    #[error("the cameras saw too little of {0} to choose a threshold: give --threshold")]
    NoThreshold(String),
    /// A table could not be written.
    #[error(transparent)]
    Table(#[from] super::table::TableError),
    /// A figure could not be drawn.
    #[error(transparent)]
    Figure(#[from] super::figures::FigureError),
    /// The output folder or a file in it.
    #[error("{}", path.display())]
    Io {
        /// The path.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The figures' elevation limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FigureOptions {
    /// The water's depth, mm.
    pub depth_mm: f64,
    /// A larva's length, mm.
    pub length_mm: f64,
}

/// Write `tracked` into the folder `out` (made if missing): `tracks.csv`, `tracks.parquet`,
/// `detections.csv`, and with `figures` the figures under `figures/`. Returns the figures'
/// paths.
pub fn write(
    out: &Path,
    tracked: &Tracked,
    figures: Option<FigureOptions>,
) -> Result<Vec<String>, TrackError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| TrackError::Io { path, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    super::table::write_csv(&out.join("tracks.csv"), &tracked.rows)?;
    super::table::write_parquet(&out.join("tracks.parquet"), &tracked.rows)?;
    let det = out.join("detections.csv");
    let csv_err = |source| super::table::TableError::Csv {
        path: det.clone(),
        source,
    };
    let mut w = csv::Writer::from_path(&det).map_err(csv_err)?;
    for r in &tracked.detections {
        w.serialize(r).map_err(csv_err)?;
    }
    w.flush().map_err(io(&det))?;
    let mut written = Vec::new();
    let Some(f) = figures else {
        return Ok(written);
    };
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    for t in &tracked.summary.per_track {
        let rows: Vec<&Row> = tracked.rows.iter().filter(|r| r.track == t.track).collect();
        if rows.len() < 2 {
            continue;
        }
        let path = dir.join(format!("track-{:03}.png", t.track));
        super::figures::track_plot(&path, t.track, &rows)?;
        written.push(path.display().to_string());
    }
    if tracked.summary.kind == Kind::Zebrafish {
        let path = dir.join("height-elevation.png");
        super::figures::height_elevation(&path, &tracked.rows, f.depth_mm, f.length_mm)?;
        written.push(path.display().to_string());
    }
    Ok(written)
}

/// One track's account.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackSummary {
    /// Its id.
    pub track: u32,
    /// Its first and last snapshot.
    pub frames: [u64; 2],
    /// Snapshots with a detection of its own.
    pub detected: usize,
    /// Snapshots it coasted through (hidden in a merged region).
    pub coasting: usize,
    /// Mean head height, mm.
    pub mean_head_height_mm: f64,
    /// Mean elevation, degrees.
    pub mean_elevation_deg: f64,
    /// Mean eye vergence, degrees (NaN: none measured).
    pub mean_vergence_deg: f64,
    /// Path length, mm.
    pub path_mm: f64,
}

/// What `mcam track` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The reconstruction tracked.
    pub recon: String,
    /// The animals.
    pub kind: Kind,
    /// The linker.
    pub method: tracks::Method,
    /// Search radius, mm.
    pub search_mm: f64,
    /// Largest gap closed, snapshots.
    pub max_gap: usize,
    /// What the threshold cut.
    pub channel: Channel,
    /// The threshold.
    pub threshold: f64,
    /// `otsu` (chosen from the data) or `given`.
    pub threshold_from: &'static str,
    /// The low threshold (the outline).
    pub low_threshold: f64,
    /// Smallest organism, mm^2.
    pub min_area_mm2: f64,
    /// One organism's usual area (regions of [`segment::MERGED`] times it or more are split), mm^2.
    pub single_area_mm2: Option<f64>,
    /// The floor the outlines were cut against, where one was learned ([`super::floor`]).
    pub floor: Option<FloorSummary>,
    /// Snapshots tracked.
    pub snapshots: usize,
    /// The share of the seen pixels above the threshold (median of the sample snapshots):
    /// organisms cover a small part of a field, so a large share says the threshold cut the
    /// background.
    pub foreground: f64,
    /// Regions refused as far larger than a group of organisms ([`segment::GROUP_MAX`]).
    pub refused_regions: usize,
    /// The largest of them, mm^2.
    pub largest_refused_mm2: Option<f64>,
    /// What the user should look at (a threshold that cut the background, refused regions).
    pub warnings: Vec<String>,
    /// Detections (regions) found.
    pub detections: usize,
    /// Table rows (detections on tracks, and coasted points).
    pub rows: usize,
    /// Tracks.
    pub tracks: usize,
    /// Each track.
    pub per_track: Vec<TrackSummary>,
}

/// The floor learned from a video.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FloorSummary {
    /// The share of the pixels whose floor is known (seen bare often enough).
    pub known: f64,
    /// Its typical standard deviation between snapshots, 0..1 of full scale.
    pub spread: f64,
    /// The height above which a pixel is near an animal, mm.
    pub gate_mm: f64,
}

/// One detection before linking: a row of `detections.csv` (what a peer linker such as
/// trackpy links on its own).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct DetectionRow {
    /// The snapshot.
    pub frame: u64,
    /// Its time since the first, s.
    pub time_s: f64,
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
    /// Heading, degrees (its own sign: the weighted centroid's).
    pub heading_deg: f64,
    /// Elevation, degrees, for that heading.
    pub elevation_deg: f64,
    /// Eye vergence, degrees (NaN: none).
    pub vergence_deg: f64,
    /// Area, mm^2.
    pub area_mm2: f64,
    /// Length, mm.
    pub length_mm: f64,
    /// 0..1.
    pub confidence: f64,
    /// At the edge of the view.
    pub at_edge: bool,
}

impl DetectionRow {
    fn of(frame: u64, time_s: f64, d: &Detection) -> Self {
        Self {
            frame,
            time_s,
            x_mm: d.position_mm[0],
            y_mm: d.position_mm[1],
            head_x_mm: d.head_mm[0],
            head_y_mm: d.head_mm[1],
            head_height_mm: d.head_height_mm,
            heading_deg: d.heading_rad.to_degrees(),
            elevation_deg: d.elevation_rad.to_degrees(),
            vergence_deg: d.vergence_rad.map_or(f64::NAN, f64::to_degrees),
            area_mm2: d.area_mm2,
            length_mm: d.length_mm,
            confidence: d.confidence,
            at_edge: d.at_edge,
        }
    }
}

/// The result of tracking: the table and its account.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracked {
    /// One row per organism per snapshot, by frame then track.
    pub rows: Vec<Row>,
    /// Every detection, before linking.
    pub detections: Vec<DetectionRow>,
    /// The account.
    pub summary: Summary,
}

/// A share of the field above the threshold beyond which the threshold cut the background
/// (measured: 12 larvae on a 2x3 field 1.4 %, 11 flies 1.0 %, 12 larvae on a 9x6 field 0.2 %).
const FOREGROUND_WARN: f64 = 0.25;

/// Track the organisms of the reconstruction at `path`.
pub fn track(path: &Path, options: &TrackOptions) -> Result<Tracked, TrackError> {
    let store = ReconStore::open(path)?;
    let frames = store.done.clone();
    if frames.is_empty() {
        return Err(TrackError::Empty(path.display().to_string()));
    }
    let canvas = store.canvas;
    let channel = options.channel.unwrap_or(options.kind.channel());
    let read = |f: u64| -> Result<(Vec<f32>, Vec<f32>), ReconError> {
        Ok((store.composite(f)?, store.height(f)?.data))
    };
    // The thresholds: given, or from up to five snapshots spread through the video.
    let k = frames.len().min(5);
    let picks: Vec<u64> = (0..k)
        .map(|i| frames[i * (frames.len() - 1) / (k - 1).max(1)])
        .collect();
    // The third: the data's outline level (the background's spread above its median), where
    // it was computed, the floor's gate ([`super::floor`]).
    let (threshold, low_threshold, outline) = match (options.threshold, options.low_threshold) {
        (Some(t), Some(l)) => (t, l.min(t), l.min(t)),
        // A plain cut at a given threshold needs nothing from the data.
        (Some(t), None) if !channel.outline_by_default() => (t, t, t / 2.0),
        (given, low) => {
            let mut levels = Vec::new();
            for &f in &picks {
                let (rgb, height) = read(f)?;
                let snap = Snapshot {
                    canvas: &canvas,
                    rgb: &rgb,
                    height: &height,
                    views: &store.views,
                    floor: None,
                };
                levels.extend(segment::levels_of(&snap, channel, given));
            }
            match (segment::thresholds_of(&levels), given) {
                (Some((t, l)), _) => {
                    let cut = if channel.outline_by_default() { l } else { t };
                    (t, low.unwrap_or(cut).min(t), l)
                }
                // Too little seen for the background's spread: a plain cut at the given one.
                (None, Some(t)) => (t, low.unwrap_or(t).min(t), t / 2.0),
                (None, None) => return Err(TrackError::NoThreshold(path.display().to_string())),
            }
        }
    };
    let threshold_from = if options.threshold.is_some() {
        "given"
    } else {
        "otsu"
    };
    let mut config = SegmentConfig {
        channel,
        threshold,
        low_threshold,
        min_area_mm2: options.min_area_mm2.unwrap_or(options.kind.min_area_mm2()),
        eyes: options.kind == Kind::Zebrafish,
        single_area_mm2: None,
        single_length_mm: None,
    };
    // The floor under animals cut from their heights: every snapshot's bare pixels, those
    // with no height above the outline level within the reach.
    let floor = if options.floor && channel == Channel::Height {
        let reach = (super::floor::REACH_MM / canvas.pixel_mm).round().max(1.0) as usize;
        let mut learning =
            super::floor::Learning::new(canvas.width * canvas.height, outline, reach);
        for &f in &frames {
            let (rgb, height) = read(f)?;
            learning.add(&Snapshot {
                canvas: &canvas,
                rgb: &rgb,
                height: &height,
                views: &store.views,
                floor: None,
            });
        }
        learning.finish()
    } else {
        None
    };
    // One organism's usual area: the median region of up to five snapshots (most regions
    // are one animal), so that merged regions can be told and split.
    let mut areas: Vec<(f64, f64)> = Vec::new();
    let mut foregrounds: Vec<f64> = Vec::new();
    for &f in &picks {
        let (rgb, height) = read(f)?;
        let snap = Snapshot {
            canvas: &canvas,
            rgb: &rgb,
            height: &height,
            views: &store.views,
            floor: floor.as_ref(),
        };
        let found = segment::detect(&snap, &config);
        foregrounds.push(found.foreground);
        for d in found.detections {
            areas.push((d.area_mm2, d.length_mm));
        }
    }
    let foreground = segment::median(&mut foregrounds).unwrap_or(0.0);
    if !options.split {
        areas.clear();
    }
    // The median area and the median length.
    let (mut area, mut length): (Vec<f64>, Vec<f64>) = areas.into_iter().unzip();
    config.single_area_mm2 = segment::median(&mut area);
    config.single_length_mm = segment::median(&mut length);
    use rayon::prelude::*;
    let found: Vec<segment::Segmented> = frames
        .par_iter()
        .map(|&f| {
            let (rgb, height) = read(f)?;
            Ok(segment::detect(
                &Snapshot {
                    canvas: &canvas,
                    rgb: &rgb,
                    height: &height,
                    views: &store.views,
                    floor: floor.as_ref(),
                },
                &config,
            ))
        })
        .collect::<Result<_, ReconError>>()?;
    let refused: Vec<f64> = found
        .iter()
        .flat_map(|f| f.refused_mm2.iter().copied())
        .collect();
    let largest_refused_mm2 = refused.iter().copied().reduce(f64::max);
    let detections: Vec<Vec<Detection>> = found.into_iter().map(|f| f.detections).collect();
    let mut warnings = Vec::new();
    if foreground > FOREGROUND_WARN {
        warnings.push(format!(
            "the threshold {threshold:.3} leaves {:.0} % of the field above it on {channel:?}: \
             it cut the background, not the organisms (flatten the background with `calibrate \
             --photometric-only`, or pass --threshold)",
            100.0 * foreground
        ));
    }
    if let Some(largest) = largest_refused_mm2 {
        warnings.push(format!(
            "{} regions over {} times one organism's area were refused (the largest \
             {largest:.1} mm^2 against {:.2} mm^2 for one)",
            refused.len(),
            segment::GROUP_MAX,
            config.single_area_mm2.unwrap_or(f64::NAN)
        ));
    }
    let times = snapshot_times(&store, &frames);
    let rows = tracks::rows(&detections, &frames, &times, &options.link)?;
    let summary = Summary {
        recon: path.display().to_string(),
        kind: options.kind,
        method: options.link.method,
        search_mm: options.link.search_mm,
        max_gap: options.link.max_gap,
        channel,
        threshold,
        threshold_from,
        low_threshold,
        min_area_mm2: config.min_area_mm2,
        single_area_mm2: config.single_area_mm2,
        floor: floor.as_ref().map(|f| FloorSummary {
            known: f.known(),
            spread: f.spread(),
            gate_mm: outline,
        }),
        snapshots: frames.len(),
        foreground,
        refused_regions: refused.len(),
        largest_refused_mm2,
        warnings,
        detections: detections.iter().map(Vec::len).sum(),
        rows: rows.len(),
        tracks: rows.iter().map(|r| r.track as usize + 1).max().unwrap_or(0),
        per_track: per_track(&rows),
    };
    let detections = detections
        .iter()
        .zip(frames.iter().zip(&times))
        .flat_map(|(ds, (&f, &t))| ds.iter().map(move |d| DetectionRow::of(f, t, d)))
        .collect();
    Ok(Tracked {
        rows,
        detections,
        summary,
    })
}

/// Each snapshot's time since the first, s: from the source run's timestamps where it can be
/// opened and has them, else NaN.
fn snapshot_times(store: &ReconStore, frames: &[u64]) -> Vec<f64> {
    let run = crate::store::reader::RunReader::open(Path::new(&store.attributes.source)).ok();
    let starts: Vec<Option<f64>> = frames
        .iter()
        .map(|&f| run.as_ref().and_then(|r| r.start_s(f).ok().flatten()))
        .collect();
    let first = starts.iter().flatten().copied().reduce(f64::min);
    starts
        .iter()
        .map(|s| match (s, first) {
            (Some(s), Some(f)) => s - f,
            _ => f64::NAN,
        })
        .collect()
}

/// The account of each track in `rows`.
fn per_track(rows: &[Row]) -> Vec<TrackSummary> {
    let n = rows.iter().map(|r| r.track as usize + 1).max().unwrap_or(0);
    let mean = |v: Vec<f64>| {
        let v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    (0..n as u32)
        .map(|id| {
            let mine: Vec<&Row> = rows.iter().filter(|r| r.track == id).collect();
            let path = mine
                .windows(2)
                .map(|w| (w[1].x_mm - w[0].x_mm).hypot(w[1].y_mm - w[0].y_mm))
                .sum();
            TrackSummary {
                track: id,
                frames: [
                    mine.first().map_or(0, |r| r.frame),
                    mine.last().map_or(0, |r| r.frame),
                ],
                detected: mine.iter().filter(|r| !r.coasting).count(),
                coasting: mine.iter().filter(|r| r.coasting).count(),
                mean_head_height_mm: mean(mine.iter().map(|r| r.head_height_mm).collect()),
                mean_elevation_deg: mean(mine.iter().map(|r| r.elevation_deg).collect()),
                mean_vergence_deg: mean(mine.iter().map(|r| r.vergence_deg).collect()),
                path_mm: path,
            }
        })
        .collect()
}
