//! Figures people read, drawn with `plotters` in the embedded DejaVu Sans (titles, axes, ticks,
//! units): the gauge blocks' accuracy and precision beside the paper's Table S1 (`mcam
//! evaluate --png`), and an acquisition's timeline, every camera's frame starts with the
//! incomplete and missing frames marked (`mcam timeline`).

use std::path::Path;

use plotters::prelude::*;
use recon::evaluate::GaugeReport;

use crate::track::figures::{FigureError, font};

fn err(path: &Path, e: impl std::fmt::Display) -> FigureError {
    FigureError {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

const ACCURACY: RGBColor = RGBColor(31, 119, 180);
const PRECISION: RGBColor = RGBColor(255, 127, 14);

/// Table S1 as a chart: per block (background first) its accuracy and precision in um as
/// bars, the means in the title, and the paper's figures for the mode (`paper`: accuracy,
/// precision) as dashed lines, into the PNG `path`.
pub fn gauge_chart(
    path: &Path,
    report: &GaugeReport,
    paper: Option<(f64, f64)>,
    subtitle: &str,
) -> Result<(), FigureError> {
    let font = font();
    let blocks = &report.gauge_blocks;
    if blocks.is_empty() {
        return Err(err(path, "no gauge block to draw"));
    }
    let top = blocks
        .iter()
        .flat_map(|b| [b.accuracy_um, b.precision_um])
        .chain(paper.into_iter().flat_map(|(a, p)| [a, p]))
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        * 1.15;
    let root = BitMapBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let title = format!(
        "Gauge blocks: mean accuracy {:.1} um, mean precision {:.1} um",
        report.mean_accuracy_um, report.mean_precision_um
    );
    let n = blocks.len();
    let mut chart = ChartBuilder::on(&root)
        .caption(&title, (font, 24))
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(64)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), 0f64..top)
        .map_err(|e| err(path, e))?;
    let label = |x: &f64| {
        let i = x.round();
        if (x - i).abs() > 1e-6 || i < 0.0 {
            return String::new();
        }
        match blocks.get(i as usize) {
            Some(b) if b.nominal_mm == 0.0 => "background".into(),
            Some(b) => format!("{:.2} mm", b.nominal_mm),
            None => String::new(),
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(TRANSPARENT)
        .bold_line_style(BLACK.mix(0.12))
        .x_labels(n)
        .x_label_formatter(&label)
        .x_desc(format!("block (nominal height); {subtitle}"))
        .y_desc("error (um)")
        .label_style((font, 15))
        .axis_desc_style((font, 17))
        .draw()
        .map_err(|e| err(path, e))?;
    let w = 0.35;
    for (name, colour, offset, value) in [
        (
            "accuracy (|mean error|)",
            ACCURACY,
            -w / 2.0,
            (|b: &recon::evaluate::BlockResult| b.accuracy_um) as fn(&_) -> f64,
        ),
        (
            "precision (standard deviation)",
            PRECISION,
            w / 2.0,
            |b: &recon::evaluate::BlockResult| b.precision_um,
        ),
    ] {
        chart
            .draw_series(blocks.iter().enumerate().map(|(i, b)| {
                let x = i as f64 + offset;
                let v = value(b);
                let v = if v.is_finite() { v } else { 0.0 };
                Rectangle::new([(x - w / 2.0, 0.0), (x + w / 2.0, v)], colour.filled())
            }))
            .map_err(|e| err(path, e))?
            .label(name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], colour.filled()));
    }
    if let Some((a, p)) = paper {
        for (name, colour, v) in [
            ("the paper's accuracy (Table S1)", ACCURACY, a),
            ("the paper's precision (Table S1)", PRECISION, p),
        ] {
            chart
                .draw_series(DashedLineSeries::new(
                    [(-0.5, v), (n as f64 - 0.5, v)],
                    8,
                    5,
                    colour.stroke_width(2),
                ))
                .map_err(|e| err(path, e))?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 14, y)], colour.stroke_width(2))
                });
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((font, 14))
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// One camera frame on the timeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mark {
    /// It arrived whole, starting at this time (s).
    Whole(f64),
    /// It arrived incomplete, starting at this time (s; NaN where its start never came).
    Incomplete(f64),
    /// Nothing arrived.
    Missing,
}

/// An acquisition's timeline into the PNG `path`: for every camera (a row, `names[c]`) a tick
/// at each frame start, in ms from the first; incomplete frames as red ticks, missing ones as
/// red crosses where the camera's frame would have started (its neighbours' snapshot start).
pub fn timeline(
    path: &Path,
    marks: &[Vec<Mark>],
    names: &[String],
    title: &str,
) -> Result<(), FigureError> {
    let font = font();
    let cameras = names.len();
    if cameras == 0 || marks.is_empty() {
        return Err(err(path, "no frame to draw"));
    }
    let start = |m: &Mark| match *m {
        Mark::Whole(t) | Mark::Incomplete(t) if t.is_finite() => Some(t),
        _ => None,
    };
    let t_max = marks
        .iter()
        .flatten()
        .filter_map(start)
        .fold(0.0f64, f64::max)
        * 1e3;
    let pad = (t_max * 0.03).max(0.5);
    let height = (220 + 16 * cameras).min(1400) as u32;
    let root = BitMapBackend::new(path, (1100, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (font, 22))
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(-pad..(t_max + pad), -0.5f64..(cameras as f64 - 0.5))
        .map_err(|e| err(path, e))?;
    let label_every = cameras.div_ceil(27).max(1);
    let camera_label = |y: &f64| {
        let i = y.round();
        if (y - i).abs() > 1e-6 || i < 0.0 || !(i as usize).is_multiple_of(label_every) {
            return String::new();
        }
        names.get(i as usize).cloned().unwrap_or_default()
    };
    chart
        .configure_mesh()
        .disable_y_mesh()
        .x_labels(12)
        .light_line_style(TRANSPARENT)
        .bold_line_style(BLACK.mix(0.12))
        .y_labels(cameras.min(60))
        .y_label_formatter(&camera_label)
        .x_desc("frame start (ms from the first)")
        .y_desc("camera (row, column)")
        .label_style((font, 13))
        .axis_desc_style((font, 16))
        .draw()
        .map_err(|e| err(path, e))?;
    let tick = 0.38;
    let red = RGBColor(214, 39, 40);
    for snapshot in marks {
        // Where a missing frame would have started: the snapshot's earliest start.
        let expected = snapshot
            .iter()
            .filter_map(start)
            .fold(f64::INFINITY, f64::min);
        for (c, m) in snapshot.iter().enumerate().take(cameras) {
            let y = c as f64;
            match *m {
                Mark::Whole(t) => {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            [(t * 1e3, y - tick), (t * 1e3, y + tick)],
                            ACCURACY.stroke_width(2),
                        )))
                        .map_err(|e| err(path, e))?;
                }
                Mark::Incomplete(t) => {
                    let t = if t.is_finite() { t } else { expected };
                    if t.is_finite() {
                        chart
                            .draw_series(std::iter::once(PathElement::new(
                                [(t * 1e3, y - tick), (t * 1e3, y + tick)],
                                red.stroke_width(3),
                            )))
                            .map_err(|e| err(path, e))?;
                    }
                }
                Mark::Missing if expected.is_finite() => {
                    chart
                        .draw_series(std::iter::once(Cross::new(
                            (expected * 1e3, y),
                            5,
                            red.stroke_width(2),
                        )))
                        .map_err(|e| err(path, e))?;
                }
                Mark::Missing => {}
            }
        }
    }
    // The legend as drawn series without data.
    chart
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
        .map_err(|e| err(path, e))?
        .label("frame start, whole")
        .legend(|(x, y)| {
            PathElement::new([(x + 6, y - 6), (x + 6, y + 6)], ACCURACY.stroke_width(2))
        });
    chart
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
        .map_err(|e| err(path, e))?
        .label("incomplete (x: missing)")
        .legend(move |(x, y)| {
            PathElement::new([(x + 6, y - 6), (x + 6, y + 6)], red.stroke_width(3))
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((font, 13))
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// What [`run_timeline`] drew.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TimelineReport {
    /// Snapshots drawn.
    pub snapshots: u64,
    /// Cameras (rows of the figure).
    pub cameras: usize,
    /// Camera frames that arrived whole.
    pub whole: usize,
    /// Camera frames that arrived incomplete.
    pub incomplete: usize,
    /// Camera frames that never arrived.
    pub missing: usize,
    /// The widest spread of one snapshot's frame starts, us (the start skew).
    pub max_start_spread_us: f64,
    /// The median time between consecutive snapshot starts, ms (NaN for one snapshot).
    pub median_period_ms: f64,
}

/// Why a timeline could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum TimelineError {
    /// The store.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// The figure.
    #[error(transparent)]
    Figure(#[from] FigureError),
    /// The store cannot give a timeline.
    #[error("{0}")]
    Unusable(String),
}

/// The timeline of snapshots `frames` (default all, at most 2000) of the acquisition store at
/// `run` into the PNG `out`, on the store's own clock.
pub fn run_timeline(
    run: &Path,
    out: &Path,
    frames: Option<std::ops::Range<u64>>,
) -> Result<TimelineReport, TimelineError> {
    let reader = crate::store::reader::RunReader::open(run)?;
    let hz = reader.attributes.timestamp_hz;
    if hz.is_nan() || hz <= 0.0 {
        return Err(TimelineError::Unusable(format!(
            "{} records no timestamps (an import?): no timeline to draw",
            run.display()
        )));
    }
    let range = frames.unwrap_or(0..reader.frames);
    if range.start >= range.end || range.end > reader.frames {
        return Err(TimelineError::Unusable(format!(
            "frames {}..{} are not in its {} snapshots",
            range.start, range.end, reader.frames
        )));
    }
    if range.end - range.start > 2000 {
        return Err(TimelineError::Unusable(format!(
            "{} snapshots are too many to draw legibly: choose at most 2000 (--frames A..B)",
            range.end - range.start
        )));
    }
    let (rows, cols) = reader.grid;
    let mut cycles = Vec::new();
    let mut complete = Vec::new();
    for f in range.clone() {
        cycles.push(reader.start_cycles(f)?);
        complete.push(reader.complete(f)?);
    }
    let first = cycles
        .iter()
        .flatten()
        .copied()
        .filter(|&c| c > 0)
        .min()
        .unwrap_or(0);
    let mut report = TimelineReport {
        snapshots: range.end - range.start,
        cameras: rows * cols,
        whole: 0,
        incomplete: 0,
        missing: 0,
        max_start_spread_us: 0.0,
        median_period_ms: f64::NAN,
    };
    let mut marks = Vec::with_capacity(cycles.len());
    let mut snapshot_starts = Vec::new();
    for (starts, whole) in cycles.iter().zip(&complete) {
        let mut row = Vec::with_capacity(rows * cols);
        let seen: Vec<u64> = starts.iter().copied().filter(|&c| c > 0).collect();
        if let (Some(lo), Some(hi)) = (seen.iter().min(), seen.iter().max()) {
            report.max_start_spread_us =
                report.max_start_spread_us.max((hi - lo) as f64 / hz * 1e6);
            snapshot_starts.push((lo - first) as f64 / hz);
        }
        for c in 0..rows * cols {
            let start = starts.get(c).copied().unwrap_or(0);
            let t = if start > 0 {
                (start - first) as f64 / hz
            } else {
                f64::NAN
            };
            row.push(match (whole.get(c).copied().unwrap_or(false), start > 0) {
                (true, _) => {
                    report.whole += 1;
                    Mark::Whole(t)
                }
                (false, true) => {
                    report.incomplete += 1;
                    Mark::Incomplete(t)
                }
                (false, false) => {
                    report.missing += 1;
                    Mark::Missing
                }
            });
        }
        marks.push(row);
    }
    let mut periods: Vec<f64> = snapshot_starts
        .windows(2)
        .map(|w| (w[1] - w[0]) * 1e3)
        .collect();
    periods.sort_by(f64::total_cmp);
    if let Some(m) = periods.get(periods.len() / 2) {
        report.median_period_ms = *m;
    }
    let names: Vec<String> = (0..rows * cols)
        .map(|c| format!("({}, {})", c / cols, c % cols))
        .collect();
    let name = run.file_name().map_or_else(
        || run.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let title = format!(
        "{name}: {} snapshots of {} cameras, {} incomplete, {} missing; start spread up to {:.1} us",
        report.snapshots,
        report.cameras,
        report.incomplete,
        report.missing,
        report.max_start_spread_us
    );
    timeline(out, &marks, &names, &title)?;
    Ok(report)
}

/// The calibration's residual maps into the PNG `path`: one panel per camera, laid out as the
/// array (`rows` x `cols`), each pixel its measured grey level minus the other cameras'
/// composite (red brighter, blue darker, on one symmetric scale: the 99th percentile of every
/// |residual|; grey outside the overlaps), its RMS above it, and the colour bar in grey levels
/// of 255.
pub fn residual_figure(
    path: &Path,
    maps: &[recon::calibrate::residual::ResidualMap],
    grid: (usize, usize),
    title: &str,
) -> Result<(), FigureError> {
    let font = font();
    let (rows, cols) = grid;
    if maps.is_empty() || rows * cols == 0 {
        return Err(err(path, "no camera to draw"));
    }
    let mut all: Vec<f32> = maps
        .iter()
        .flat_map(|m| {
            m.residual
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .map(f32::abs)
        })
        .collect();
    all.sort_by(f32::total_cmp);
    let lim = all
        .get(all.len().saturating_sub(1) * 99 / 100)
        .copied()
        .unwrap_or(0.0)
        .max(1e-3);
    let aspect = maps[0].height.max(1) as f64 / maps[0].width.max(1) as f64;
    let width = 1200u32;
    let panel_w = (width as f64 - 150.0) / cols as f64;
    let panel_h = panel_w * aspect + 22.0;
    let height = (70.0 + panel_h * rows as f64).ceil().min(4000.0) as u32;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let root = root.titled(title, (font, 22)).map_err(|e| err(path, e))?;
    let (grid_area, bar_area) = root.split_horizontally(width - 150);
    let panels = grid_area.split_evenly((rows, cols));
    let colour = |v: f32| -> RGBColor {
        if !v.is_finite() {
            return RGBColor(190, 190, 190);
        }
        // colorous's RdBu runs red (0) to blue (1): brighter than the others red.
        let t = (0.5 - f64::from(v) / f64::from(lim) / 2.0).clamp(0.0, 1.0);
        let c = colorous::RED_BLUE.eval_continuous(t);
        RGBColor(c.r, c.g, c.b)
    };
    for m in maps {
        let Some(area) = panels.get(m.row * cols + m.col) else {
            continue;
        };
        let (aw, ah) = area.dim_in_pixel();
        area.draw(&Text::new(
            format!("({}, {}) rms {:.1}", m.row, m.col, m.rms * 255.0),
            (4, 2),
            (font, 13),
        ))
        .map_err(|e| err(path, e))?;
        let top = 18i32;
        let w = (aw as i32 - 8).max(1);
        let h = ((ah as i32 - top - 4).max(1)).min((f64::from(w) * aspect).round() as i32);
        for py in 0..h {
            let gy = (py as usize * m.height) / h.max(1) as usize;
            for px in 0..w {
                let gx = (px as usize * m.width) / w.max(1) as usize;
                let v = m
                    .residual
                    .get(gy * m.width + gx)
                    .copied()
                    .unwrap_or(f32::NAN);
                area.draw_pixel((4 + px, top + py), &colour(v))
                    .map_err(|e| err(path, e))?;
            }
        }
    }
    // The colour bar.
    let (_, bh) = bar_area.dim_in_pixel();
    let (y0, y1) = (40i32, (bh as i32 - 40).max(60));
    for y in y0..y1 {
        let v = lim * (1.0 - 2.0 * (y - y0) as f32 / (y1 - y0) as f32);
        for x in 20..44 {
            bar_area
                .draw_pixel((x, y), &colour(v))
                .map_err(|e| err(path, e))?;
        }
    }
    for (y, v) in [(y0, lim), ((y0 + y1) / 2, 0.0), (y1, -lim)] {
        bar_area
            .draw(&Text::new(
                format!("{:+.1}", v * 255.0),
                (50, y - 7),
                (font, 14),
            ))
            .map_err(|e| err(path, e))?;
    }
    bar_area
        .draw(&Text::new("grey levels", (10, y1 + 12), (font, 14)))
        .map_err(|e| err(path, e))?;
    bar_area
        .draw(&Text::new("measured - others", (4, y0 - 28), (font, 13)))
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}
