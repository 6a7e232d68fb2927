//! PNG previews for a person to look at: the grey composite, the RGB composite, the gauge
//! segmentation, and a camera's raw frame demosaiced by its Bayer pattern (the height maps are
//! figures: [`super::figure`]). The PNG writer and the demosaic are the project's
//! one each ([`imaging::write_png`], [`imaging::demosaic`]).

use std::path::Path;

use recon::image::{BayerPattern, Gray};

/// Why a preview was not written.
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    /// The PNG could not be written.
    #[error(transparent)]
    Png(#[from] imaging::PngError),
    /// An RGB preview was given other than three planes.
    #[error("an RGB preview needs three planes, not {0}")]
    Planes(usize),
    /// A figure could not be drawn.
    #[error("figure {0}")]
    Figure(String),
}

/// Where previews go, and how the height maps are drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct Previews {
    /// The folder.
    pub dir: std::path::PathBuf,
    /// The height maps' colormap and range.
    pub style: super::figure::HeightStyle,
}

impl Previews {
    /// Previews into `dir`, drawn the default way (turbo, the first frame's range).
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
            style: super::figure::HeightStyle::default(),
        }
    }
}

/// Write `rgb` (8-bit, `w x h`, interleaved) as a PNG at `path`.
pub fn write_rgb(path: &Path, w: usize, h: usize, rgb: &[u8]) -> Result<(), PreviewError> {
    Ok(imaging::write_png(path, w, h, imaging::Color::Rgb, rgb)?)
}

/// A camera's raw Bayer frame (`w x h`, 8-bit), demosaiced by `pattern`, as a PNG.
pub fn raw_png(
    path: &Path,
    raw: &[u8],
    w: usize,
    h: usize,
    pattern: BayerPattern,
) -> Result<(), PreviewError> {
    let [r, g, b] = imaging::demosaic(raw, w, h, pattern, 255.0);
    write_rgb(path, w, h, &imaging::to_rgb8([&r, &g, &b]))
}

/// The 1st and 99th percentiles of `values` (a display range; never empty).
fn stretch(mut values: Vec<f32>) -> (f32, f32) {
    values.sort_by(f32::total_cmp);
    let pick = |q: f64| {
        values
            .get((q * values.len() as f64) as usize)
            .copied()
            .unwrap_or(0.0)
    };
    (pick(0.01), pick(0.99).max(pick(0.01) + 1e-6))
}

/// The composite, grey, stretched to its 1st..99th percentile.
pub fn gray_png(path: &Path, img: &Gray) -> Result<(), PreviewError> {
    let (lo, hi) = stretch(img.data.iter().copied().filter(|v| *v > 0.0).collect());
    let rgb: Vec<u8> = img
        .data
        .iter()
        .flat_map(|v| {
            let g = (((v - lo) / (hi - lo)).clamp(0.0, 1.0) * 255.0) as u8;
            [g, g, g]
        })
        .collect();
    write_rgb(path, img.width, img.height, &rgb)
}

/// The RGB composite, all channels stretched together to their 1st..99th percentile.
pub fn rgb_png(path: &Path, planes: &[Gray]) -> Result<(), PreviewError> {
    let [r, g, b] = planes else {
        return Err(PreviewError::Planes(planes.len()));
    };
    let (lo, hi) = stretch(
        planes
            .iter()
            .flat_map(|p| p.data.iter().copied())
            .filter(|v| *v > 0.0)
            .collect(),
    );
    let s = |v: f32| (((v - lo) / (hi - lo)).clamp(0.0, 1.0) * 255.0) as u8;
    let rgb: Vec<u8> = (0..r.data.len())
        .flat_map(|k| [s(r.data[k]), s(g.data[k]), s(b.data[k])])
        .collect();
    write_rgb(path, r.width, r.height, &rgb)
}

/// The gauge-block segmentation for a person to check: the height map in grey, the background
/// tinted blue, each block in its own colour with its nominal height written on it, edges and
/// unevaluated points dark.
pub fn segmentation_png(
    path: &Path,
    heights: &Gray,
    seg: &recon::segment::Segmentation,
) -> Result<(), PreviewError> {
    use recon::segment::Label;
    const COLOURS: [[u8; 3]; 8] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
    ];
    let (w, h) = (seg.width, seg.height);
    let finite: Vec<f32> = heights
        .data
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    let (lo, hi) = stretch(finite);
    let hi = hi.max(lo + 1e-3);
    let mut rgb = vec![0u8; w * h * 3];
    let mut sums = vec![(0usize, 0usize, 0usize); seg.report.gauge_blocks.len()];
    for k in 0..w * h {
        let g = ((heights.data[k] - lo) / (hi - lo)).clamp(0.0, 1.0);
        let g = if g.is_finite() { g } else { 0.0 };
        let c = match seg.labels[k] {
            Label::None => [(g * 60.0) as u8; 3],
            Label::Background => [(g * 80.0) as u8, (g * 80.0) as u8, 90 + (g * 120.0) as u8],
            Label::Block(b) => {
                let s = &mut sums[b];
                *s = (s.0 + k % w, s.1 + k / w, s.2 + 1);
                let base = COLOURS[b % COLOURS.len()];
                base.map(|v| (f32::from(v) * (0.6 + 0.4 * g)) as u8)
            }
        };
        rgb[k * 3..k * 3 + 3].copy_from_slice(&c);
    }
    // Each block's nominal height on it, in the figures' font (plotters over the same pixels).
    {
        use plotters::prelude::*;
        let font = crate::track::figures::font();
        let size = (h / 40).clamp(12, 48) as u32;
        let root = BitMapBackend::with_buffer(&mut rgb, (w as u32, h as u32)).into_drawing_area();
        for (b, (sx, sy, n)) in sums.iter().enumerate() {
            if *n > 0 {
                let nominal = seg
                    .report
                    .gauge_blocks
                    .get(b + 1)
                    .map_or(0.0, |r| r.nominal_mm);
                let style = TextStyle::from((font, size).into_font()).color(&WHITE).pos(
                    plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Center,
                        plotters::style::text_anchor::VPos::Center,
                    ),
                );
                root.draw_text(
                    &format!("{nominal:.2} mm"),
                    &style,
                    ((sx / n) as i32, (sy / n) as i32),
                )
                .map_err(|e| PreviewError::Figure(e.to_string()))?;
            }
        }
        root.present()
            .map_err(|e| PreviewError::Figure(e.to_string()))?;
    }
    write_rgb(path, w, h, &rgb)
}
