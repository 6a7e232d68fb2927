//! `mcam track`'s options as one clap struct and the command's whole work (track, write the
//! tables and figures, the video, `summary.json`), shared by the command and the Python
//! package (`mcam.track(recon, out, **options)` passes its keywords through the same parser).

use std::path::{Path, PathBuf};

use clap::Args;

use super::run::{FigureOptions, Kind, TrackError, TrackOptions};
use super::segment::Channel;
use super::tracks::{LinkConfig, Method};
use super::video::{VideoError, VideoOptions};

/// The options of `mcam track` besides its input, `--out` and `--json`.
#[derive(Debug, Clone, Args)]
pub struct TrackFlags {
    /// The animals: sets what is thresholded and the smallest region taken.
    #[arg(long, value_enum, default_value_t = Kind::Zebrafish)]
    pub kind: Kind,
    /// The linker: `lap` (Jaqaman et al. 2008: motion prediction, merged regions coasted
    /// through, gaps closed) or `paper` (the nearest detection in the next snapshot, clashes
    /// resolved by the least total displacement).
    #[arg(long, value_enum, default_value_t = Method::Lap)]
    pub method: Method,
    /// How far an organism may move between snapshots (from its predicted position, for
    /// `lap`), mm.
    #[arg(long, default_value_t = 1.5)]
    pub search_mm: f64,
    /// Snapshots a track may miss and still continue (`lap`).
    #[arg(long, default_value_t = 5)]
    pub max_gap: usize,
    /// What is thresholded: `darkness` (zebrafish's default) or `height` (flies' and ants').
    #[arg(long, value_enum)]
    pub channel: Option<Channel>,
    /// The threshold (darkness 0..1, or height in mm) a region must reach somewhere; default:
    /// Otsu's, from the data.
    #[arg(long, allow_hyphen_values = true)]
    pub threshold: Option<f64>,
    /// The outline: a region is the pixels above this connected to one above `--threshold`
    /// (hysteresis); default: for `darkness` the background's median plus 5 robust standard
    /// deviations, for `height` the `--threshold` (a plain cut).
    #[arg(long, allow_hyphen_values = true)]
    pub low_threshold: Option<f64>,
    /// The smallest region taken for an organism, mm^2 (default: the kind's).
    #[arg(long)]
    pub min_area_mm2: Option<f64>,
    /// Also write a video of the composite and the height map with the tracks drawn on:
    /// `.mp4` (through the `ffmpeg` command) or `.png` / `.apng` (an animated PNG).
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// The video's playback rate, frames per second.
    #[arg(long, default_value_t = 15)]
    pub video_fps: u16,
    /// Widest video frame, pixels.
    #[arg(long, default_value_t = 1280)]
    pub video_width: usize,
    /// Skip the figures (per track, head height, elevation and vergence against time; all
    /// tracks' head height against elevation).
    #[arg(long)]
    pub no_figures: bool,
    /// The figures' elevation limits: the water's depth, mm (the paper's arena: 2.3).
    #[arg(long, default_value_t = 2.3)]
    pub depth_mm: f64,
    /// The figures' elevation limits: a larva's length, mm (the paper's: 4).
    #[arg(long, default_value_t = 4.0)]
    pub length_mm: f64,
    /// Never split a region into several organisms (two animals overlapping are then one
    /// detection, and the linker must bridge them).
    #[arg(long)]
    pub no_split: bool,
    /// Keep the height map's cut of each animal, without outlining it by its colour against
    /// the floor learned from the video (the `height` channel's default; see README).
    #[arg(long)]
    pub no_floor: bool,
    /// Replace the output folder's files if it exists.
    #[arg(long)]
    pub force: bool,
}

/// Why `track` did not finish.
#[derive(Debug, thiserror::Error)]
pub enum TrackRunError {
    /// An option cannot be used as given (the message names it).
    #[error("{0}")]
    Options(String),
    /// Tracking, or writing its tables and figures.
    #[error("tracking {}", recon.display())]
    Track {
        /// The reconstruction.
        recon: PathBuf,
        /// Why.
        #[source]
        source: TrackError,
    },
    /// The video.
    #[error(transparent)]
    Video(#[from] VideoError),
    /// Reading the reconstruction for the video, or writing `summary.json`.
    #[error("{what}")]
    Io {
        /// What was being done.
        what: String,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl TrackFlags {
    /// The options from command-line words (`["--kind", "fly", "--video", "v.mp4"]`), through
    /// the command's own parser.
    pub fn from_words<I, S>(words: I) -> Result<Self, TrackRunError>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<str>,
    {
        crate::words::parse("track", words).map_err(TrackRunError::Options)
    }

    /// The tracking options, or what is wrong with them.
    pub fn check(&self) -> Result<TrackOptions, TrackRunError> {
        let refuse = |m: String| Err(TrackRunError::Options(m));
        if !(self.depth_mm > 0.0 && self.length_mm > 0.0) {
            return refuse("--depth-mm and --length-mm must be positive".into());
        }
        if let Some(v) = &self.video {
            let ext = v
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if !matches!(ext.as_deref(), Some("mp4" | "png" | "apng")) {
                return refuse(format!(
                    "--video {}: the name must end in .mp4 (through ffmpeg) or .png / .apng (an animated PNG)",
                    v.display()
                ));
            }
        }
        if self.video_fps == 0 {
            return refuse("--video-fps must be at least 1".into());
        }
        if self.video_width < 16 {
            return refuse(format!(
                "--video-width must be at least 16 pixels, got {}",
                self.video_width
            ));
        }
        if !(self.search_mm > 0.0 && self.search_mm.is_finite()) {
            return refuse(format!(
                "--search-mm must be a positive length, got {}",
                self.search_mm
            ));
        }
        for (name, t) in [
            ("--threshold", self.threshold),
            ("--low-threshold", self.low_threshold),
        ] {
            if let Some(t) = t
                && !t.is_finite()
            {
                return refuse(format!("{name} must be a finite number, got {t}"));
            }
        }
        if let Some(a) = self.min_area_mm2
            && !(a > 0.0 && a.is_finite())
        {
            return refuse(format!("--min-area-mm2 must be a positive area, got {a}"));
        }
        Ok(TrackOptions {
            kind: self.kind,
            channel: self.channel,
            threshold: self.threshold,
            low_threshold: self.low_threshold,
            min_area_mm2: self.min_area_mm2,
            link: LinkConfig {
                method: self.method,
                search_mm: self.search_mm,
                max_gap: self.max_gap,
            },
            split: !self.no_split,
            floor: !self.no_floor,
        })
    }
}

/// What `track` did: the summary (also in `summary.json`, with the figures, the video, `out`
/// and the wall time), and the tracking's own summary for printing.
#[derive(Debug, Clone)]
pub struct TrackReport {
    /// `summary.json`'s content.
    pub json: serde_json::Value,
    /// The tracking's summary.
    pub summary: super::run::Summary,
}

/// Track `recon` into the folder `out` as `flags` say (`mcam track`'s work); `warn` hears the
/// tracking's warnings.
pub fn track(
    recon: &Path,
    out: &Path,
    flags: &TrackFlags,
    warn: &mut dyn FnMut(String),
) -> Result<TrackReport, TrackRunError> {
    let options = flags.check()?;
    if out.exists() && !flags.force {
        return Err(TrackRunError::Options(format!(
            "{} exists: choose a new folder, or --force to replace its tables",
            out.display()
        )));
    }
    let started = std::time::Instant::now();
    let fail = |source| TrackRunError::Track {
        recon: recon.to_path_buf(),
        source,
    };
    let tracked = super::run::track(recon, &options).map_err(fail)?;
    let wall_s = started.elapsed().as_secs_f64();
    for w in &tracked.summary.warnings {
        warn(w.clone());
    }
    let figures = super::run::write(
        out,
        &tracked,
        (!flags.no_figures).then_some(FigureOptions {
            depth_mm: flags.depth_mm,
            length_mm: flags.length_mm,
        }),
    )
    .map_err(fail)?;
    let video = match &flags.video {
        Some(path) => {
            let store = crate::reconstruction::store::ReconStore::open(recon).map_err(|e| {
                TrackRunError::Io {
                    what: format!("opening {}", recon.display()),
                    source: Box::new(e),
                }
            })?;
            Some(super::video::write(
                &store,
                &tracked.rows,
                path,
                &VideoOptions {
                    fps: flags.video_fps,
                    max_width: flags.video_width,
                    trail: 30,
                },
            )?)
        }
        None => None,
    };
    let mut json = serde_json::to_value(&tracked.summary).unwrap_or_default();
    json["figures"] = serde_json::json!(figures);
    json["video"] = serde_json::json!(video);
    json["out"] = serde_json::json!(out.display().to_string());
    json["wall_s"] = serde_json::json!(wall_s);
    let path = out.join("summary.json");
    let text = serde_json::to_string_pretty(&json).unwrap_or_default();
    std::fs::write(&path, format!("{text}\n")).map_err(|e| TrackRunError::Io {
        what: format!("writing {}", path.display()),
        source: Box::new(e),
    })?;
    Ok(TrackReport {
        json,
        summary: tracked.summary,
    })
}
