//! `mcam track`: the organisms of a reconstruction found in every snapshot, linked into
//! tracks and measured (position, head height, heading, elevation, eye vergence), written as
//! a table (CSV and Parquet) with every detection before linking and a JSON summary.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use host::track::run::{Kind, TrackOptions};
use host::track::segment::Channel;
use host::track::tracks::{LinkConfig, Method};

/// Options of `mcam track`.
#[derive(Debug, Args)]
#[command(
    after_help = "Writes into --out: tracks.csv and tracks.parquet (one row per \
    organism per snapshot: frame, time_s, track, x_mm, y_mm, head_x_mm, head_y_mm, \
    head_height_mm, heading_deg, elevation_deg, vergence_deg, area_mm2, length_mm, \
    confidence, at_edge, coasting), detections.csv (every region found, before linking) and \
    summary.json. Score them against a simulated run with `mcam evaluate TRACKS --truth RUN`."
)]
pub struct TrackArgs {
    /// The reconstruction (from `mcam reconstruct`).
    recon: PathBuf,
    /// Output folder (new, unless --force).
    #[arg(long)]
    out: PathBuf,
    /// The animals: sets what is thresholded and the smallest region taken.
    #[arg(long, value_enum, default_value_t = Kind::Zebrafish)]
    kind: Kind,
    /// The linker: `lap` (Jaqaman et al. 2008: motion prediction, merged regions coasted
    /// through, gaps closed) or `paper` (the nearest detection in the next snapshot, clashes
    /// resolved by the least total displacement).
    #[arg(long, value_enum, default_value_t = Method::Lap)]
    method: Method,
    /// How far an organism may move between snapshots (from its predicted position, for
    /// `lap`), mm.
    #[arg(long, default_value_t = 1.5)]
    search_mm: f64,
    /// Snapshots a track may miss and still continue (`lap`).
    #[arg(long, default_value_t = 5)]
    max_gap: usize,
    /// What is thresholded: `darkness` (zebrafish's default) or `height` (flies' and ants').
    #[arg(long, value_enum)]
    channel: Option<Channel>,
    /// The threshold (darkness 0..1, or height in mm) a region must reach somewhere; default:
    /// Otsu's, from the data.
    #[arg(long, allow_hyphen_values = true)]
    threshold: Option<f64>,
    /// The outline: a region is the pixels above this connected to one above `--threshold`
    /// (hysteresis); default: for `darkness` the background's median plus 5 robust standard
    /// deviations, for `height` the `--threshold` (a plain cut).
    #[arg(long, allow_hyphen_values = true)]
    low_threshold: Option<f64>,
    /// The smallest region taken for an organism, mm^2 (default: the kind's).
    #[arg(long)]
    min_area_mm2: Option<f64>,
    /// Also write a video of the composite and the height map with the tracks drawn on:
    /// `.mp4` (through the `ffmpeg` command) or `.png` / `.apng` (an animated PNG).
    #[arg(long)]
    video: Option<PathBuf>,
    /// The video's playback rate, frames per second.
    #[arg(long, default_value_t = 15)]
    video_fps: u16,
    /// Widest video frame, pixels.
    #[arg(long, default_value_t = 1280)]
    video_width: usize,
    /// Skip the figures (per track, head height, elevation and vergence against time; all
    /// tracks' head height against elevation).
    #[arg(long)]
    no_figures: bool,
    /// The figures' elevation limits: the water's depth, mm (the paper's arena: 2.3).
    #[arg(long, default_value_t = 2.3)]
    depth_mm: f64,
    /// The figures' elevation limits: a larva's length, mm (the paper's: 4).
    #[arg(long, default_value_t = 4.0)]
    length_mm: f64,
    /// Never split a region into several organisms (two animals overlapping are then one
    /// detection, and the linker must bridge them).
    #[arg(long)]
    no_split: bool,
    /// Replace the output folder's files if it exists.
    #[arg(long)]
    force: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mcam track`.
pub fn run(args: &TrackArgs) -> anyhow::Result<()> {
    if !(args.depth_mm > 0.0 && args.length_mm > 0.0) {
        bail!("--depth-mm and --length-mm must be positive");
    }
    if let Some(v) = &args.video {
        let ext = v
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if !matches!(ext.as_deref(), Some("mp4" | "png" | "apng")) {
            bail!(
                "--video {}: the name must end in .mp4 (through ffmpeg) or .png / .apng (an animated PNG)",
                v.display()
            );
        }
    }
    if args.video_fps == 0 {
        bail!("--video-fps must be at least 1");
    }
    if !(args.search_mm > 0.0 && args.search_mm.is_finite()) {
        bail!(
            "--search-mm must be a positive length, got {}",
            args.search_mm
        );
    }
    for (name, t) in [
        ("--threshold", args.threshold),
        ("--low-threshold", args.low_threshold),
    ] {
        if let Some(t) = t
            && !t.is_finite()
        {
            bail!("{name} must be a finite number, got {t}");
        }
    }
    if let Some(a) = args.min_area_mm2
        && !(a > 0.0 && a.is_finite())
    {
        bail!("--min-area-mm2 must be a positive area, got {a}");
    }
    if args.out.exists() && !args.force {
        bail!(
            "{} exists: choose a new folder, or --force to replace its tables",
            args.out.display()
        );
    }
    let options = TrackOptions {
        kind: args.kind,
        channel: args.channel,
        threshold: args.threshold,
        low_threshold: args.low_threshold,
        min_area_mm2: args.min_area_mm2,
        link: LinkConfig {
            method: args.method,
            search_mm: args.search_mm,
            max_gap: args.max_gap,
        },
        split: !args.no_split,
    };
    let started = std::time::Instant::now();
    let tracked = host::track::run::track(&args.recon, &options)
        .with_context(|| format!("tracking {}", args.recon.display()))?;
    let wall_s = started.elapsed().as_secs_f64();
    for w in &tracked.summary.warnings {
        eprintln!("warning: {w}");
    }
    let figures = host::track::run::write(
        &args.out,
        &tracked,
        (!args.no_figures).then_some(host::track::run::FigureOptions {
            depth_mm: args.depth_mm,
            length_mm: args.length_mm,
        }),
    )?;
    let video = match &args.video {
        Some(path) => {
            let store = host::reconstruction::store::ReconStore::open(&args.recon)?;
            Some(host::track::video::write(
                &store,
                &tracked.rows,
                path,
                &host::track::video::VideoOptions {
                    fps: args.video_fps,
                    max_width: args.video_width,
                    trail: 30,
                },
            )?)
        }
        None => None,
    };
    let mut summary = serde_json::to_value(&tracked.summary)?;
    summary["figures"] = serde_json::json!(figures);
    summary["video"] = serde_json::json!(video);
    summary["out"] = serde_json::json!(args.out.display().to_string());
    summary["wall_s"] = serde_json::json!(wall_s);
    let text = serde_json::to_string_pretty(&summary)?;
    std::fs::write(args.out.join("summary.json"), format!("{text}\n"))
        .with_context(|| format!("writing {}", args.out.join("summary.json").display()))?;
    if args.json {
        outln!("{text}");
        return Ok(());
    }
    let s = &tracked.summary;
    outln!(
        "{} snapshots, {} detections, {} tracks ({:?}, threshold {:.3} / {:.3} on {:?} from {}), {:.1} s -> {}",
        s.snapshots,
        s.detections,
        s.tracks,
        s.method,
        s.threshold,
        s.low_threshold,
        s.channel,
        s.threshold_from,
        wall_s,
        args.out.display()
    );
    let mut t = super::out::table([
        "track", "frames", "detected", "coasting", "head mm", "elev deg", "verg deg", "path mm",
    ]);
    for tr in &s.per_track {
        t.add_row([
            tr.track.to_string(),
            format!("{}-{}", tr.frames[0], tr.frames[1]),
            tr.detected.to_string(),
            tr.coasting.to_string(),
            format!("{:.3}", tr.mean_head_height_mm),
            format!("{:.1}", tr.mean_elevation_deg),
            format!("{:.1}", tr.mean_vergence_deg),
            format!("{:.1}", tr.path_mm),
        ]);
    }
    outln!("{t}");
    Ok(())
}
