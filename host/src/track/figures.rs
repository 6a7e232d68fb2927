//! The pictures of `mcam track`, drawn with `plotters`: per track, head height, elevation and
//! eye vergence against time (the paper's Fig. 3c); for all tracks, head height against
//! elevation with the limits the floor and the surface set (its Fig. 3g). PNG, with titles,
//! axes, ticks and units, in DejaVu Sans (embedded: the figures look the same everywhere).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::pose::elevation_limits;
use super::tracks::Row;

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("figure {}: {message}", path.display())]
pub struct FigureError {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub message: String,
}

/// The figures' font, registered with `plotters` once.
pub(crate) fn font() -> &'static str {
    static ONCE: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        // The bytes are the font shipped in the source tree; a failure is a broken build.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../assets/DejaVuSans.ttf"),
        );
    });
    "sans-serif"
}

fn err(path: &Path, e: impl std::fmt::Display) -> FigureError {
    FigureError {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The range of `values` (finite ones), padded by a tenth, never empty.
fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.1).max(1e-3);
    (lo - pad)..(hi + pad)
}

/// One panel: its axis label, what it plots, its colour.
type Series = (&'static str, fn(&Row) -> f64, RGBColor);

/// Head height, elevation and vergence of track `track` (its `rows`, in time order) against
/// time, three panels, into `path` (two where no vergence was measured: flies, ants).
pub fn track_plot(path: &Path, track: u32, rows: &[&Row]) -> Result<(), FigureError> {
    let font = font();
    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let root = root
        .titled(&format!("track {track}"), (font, 26))
        .map_err(|e| err(path, e))?;
    let eyes = rows.iter().any(|r| r.vergence_deg.is_finite());
    let panels = root.split_evenly((if eyes { 3 } else { 2 }, 1));
    let t = |r: &Row| {
        if r.time_s.is_finite() {
            r.time_s
        } else {
            r.frame as f64
        }
    };
    let time_label = if rows.iter().all(|r| r.time_s.is_finite()) {
        "time (s)"
    } else {
        "snapshot"
    };
    let mut series: Vec<Series> = vec![
        (
            "head height (mm)",
            |r| r.head_height_mm,
            RGBColor(31, 119, 180),
        ),
        (
            "elevation (deg)",
            |r| r.elevation_deg,
            RGBColor(214, 39, 40),
        ),
        (
            "eye vergence (deg)",
            |r| r.vergence_deg,
            RGBColor(44, 160, 44),
        ),
    ];
    series.truncate(panels.len());
    let xs = range(rows.iter().map(|r| t(r)));
    for (area, (label, get, colour)) in panels.iter().zip(series) {
        let ys = range(rows.iter().map(|r| get(r)));
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(xs.clone(), ys)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(time_label)
            .y_desc(label)
            .label_style((font, 15))
            .axis_desc_style((font, 17))
            .draw()
            .map_err(|e| err(path, e))?;
        // Lines break where a value is missing (coasting, eyes not found).
        let mut run: Vec<(f64, f64)> = Vec::new();
        let mut runs = Vec::new();
        for r in rows {
            let v = get(r);
            if v.is_finite() {
                run.push((t(r), v));
            } else if !run.is_empty() {
                runs.push(std::mem::take(&mut run));
            }
        }
        runs.push(run);
        for run in runs.into_iter().filter(|r| !r.is_empty()) {
            chart
                .draw_series(LineSeries::new(run.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| err(path, e))?;
            chart
                .draw_series(run.iter().map(|&p| Circle::new(p, 2, colour.filled())))
                .map_err(|e| err(path, e))?;
        }
    }
    root.present().map_err(|e| err(path, e))
}

/// Head height against elevation for every row with both, coloured by track, with the
/// elevation limits for a larva `length_mm` long in water `depth_mm` deep (the paper's
/// lines), into `path`.
pub fn height_elevation(
    path: &Path,
    rows: &[Row],
    depth_mm: f64,
    length_mm: f64,
) -> Result<(), FigureError> {
    let font = font();
    let root = BitMapBackend::new(path, (900, 750)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let points: Vec<&Row> = rows
        .iter()
        .filter(|r| r.head_height_mm.is_finite() && r.elevation_deg.is_finite())
        .collect();
    let hs = 0.0..depth_mm.max(range(points.iter().map(|r| r.head_height_mm)).end);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "head height and elevation, {} points of {} tracks",
                points.len(),
                {
                    let mut t: Vec<u32> = points.iter().map(|r| r.track).collect();
                    t.sort_unstable();
                    t.dedup();
                    t.len()
                }
            ),
            (font, 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(hs.clone(), -60.0f64..60.0)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("head height (mm)")
        .y_desc("elevation (deg)")
        .label_style((font, 15))
        .axis_desc_style((font, 17))
        .draw()
        .map_err(|e| err(path, e))?;
    let steps = 200;
    let limit = |pick: fn((f64, f64)) -> f64| {
        (0..=steps).map(move |i| {
            let h = depth_mm * f64::from(i) / f64::from(steps);
            (
                h,
                pick(elevation_limits(h, depth_mm, length_mm)).to_degrees(),
            )
        })
    };
    let grey = RGBColor(90, 90, 90);
    chart
        .draw_series(LineSeries::new(limit(|l| l.1), grey.stroke_width(2)))
        .map_err(|e| err(path, e))?
        .label(format!(
            "limits: asin(h / L), -asin((H - h) / L); L = {length_mm} mm, H = {depth_mm} mm"
        ))
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], grey.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(limit(|l| l.0), grey.stroke_width(2)))
        .map_err(|e| err(path, e))?;
    let palette = colorous::TABLEAU10;
    chart
        .draw_series(points.iter().map(|r| {
            let c = palette[r.track as usize % palette.len()];
            Circle::new(
                (r.head_height_mm, r.elevation_deg),
                3,
                RGBColor(c.r, c.g, c.b).filled(),
            )
        }))
        .map_err(|e| err(path, e))?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font((font, 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}
