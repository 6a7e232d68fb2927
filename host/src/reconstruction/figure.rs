//! The height map as a figure a person reads, drawn with `plotters`: the map in a perceptual
//! colormap (`colorous`' turbo or viridis) on axes in millimetres with ticks, a title, a colour
//! bar in millimetres, a scale bar, and the points without a height in grey. The colour range
//! is fixed for a whole run (given with `--clim`, else the first frame's 1st..99th percentile),
//! so that a video of the previews does not flicker.

use std::path::Path;

use plotters::element::BitMapElement;
use plotters::prelude::*;
use recon::canvas::Canvas;
use recon::image::Gray;

use super::preview::PreviewError;

/// A colormap for heights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Colormap {
    /// Google's turbo (the reference code's choice for height maps).
    #[default]
    Turbo,
    /// Matplotlib's viridis.
    Viridis,
}

impl Colormap {
    /// The colour at `t` (0..1).
    pub fn at(self, t: f64) -> [u8; 3] {
        let c = match self {
            Self::Turbo => colorous::TURBO,
            Self::Viridis => colorous::VIRIDIS,
        }
        .eval_continuous(t.clamp(0.0, 1.0));
        [c.r, c.g, c.b]
    }
}

/// How height previews are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeightStyle {
    /// The colormap.
    pub cmap: Colormap,
    /// The height range the colormap spans, mm (default: the run's first frame's 1st..99th
    /// percentile).
    pub clim: Option<(f64, f64)>,
}

/// The grey of points without a height.
const UNSEEN: [u8; 3] = [90, 90, 90];

/// The 1st..99th percentile of the heights seen by two cameras or more (a display range,
/// never empty).
pub fn default_clim(heights: &Gray, views: &[u8]) -> (f64, f64) {
    let mut v: Vec<f32> = heights
        .data
        .iter()
        .zip(views)
        .filter(|(h, n)| h.is_finite() && **n >= 2)
        .map(|(h, _)| *h)
        .collect();
    if v.is_empty() {
        return (0.0, 1.0);
    }
    v.sort_by(f32::total_cmp);
    let pick = |q: f64| f64::from(v[((q * v.len() as f64) as usize).min(v.len() - 1)]);
    let (lo, hi) = (pick(0.01), pick(0.99));
    (lo, hi.max(lo + 1e-3))
}

/// Tick values over `lo..hi`: about `n` of them at 1, 2 or 5 times a power of ten.
fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let raw = (hi - lo) / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + step * 1e-9 {
        // Exactly zero where it rounds there (no "-0.00").
        out.push(if t.abs() < step * 1e-6 { 0.0 } else { t });
        t += step;
    }
    out
}

/// A scale bar's length: 1, 2 or 5 times a power of ten mm, about a fifth of `width_mm`.
fn scale_bar_mm(width_mm: f64) -> f64 {
    let target = width_mm / 5.0;
    let mag = 10f64.powf(target.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s <= target)
        .unwrap_or(mag)
}

/// Draw `heights` (on `canvas`; `views`: cameras per point) as a figure titled `title` into
/// `path` (PNG), the colormap spanning `clim` mm.
pub fn height_figure(
    path: &Path,
    heights: &Gray,
    views: &[u8],
    canvas: &Canvas,
    style: &HeightStyle,
    clim: (f64, f64),
    title: &str,
) -> Result<(), PreviewError> {
    let font = crate::track::figures::font();
    let e = |e: &dyn std::fmt::Display| PreviewError::Figure(format!("{}: {e}", path.display()));
    let (w, h) = (heights.width as u32, heights.height as u32);
    // Text and margins grow with the map, so that a 144-megapixel map stays legible.
    let px = (w.min(h) / 40).clamp(16, 120);
    let (left, right, top, bottom) = (px * 6, px * 9, px * 3, px * 4);
    let (width, height) = (w + left + right, h + top + bottom);
    let (lo, hi) = clim;
    let span = (hi - lo).max(1e-9);
    let mut rgb = vec![0u8; heights.data.len() * 3];
    for (k, v) in heights.data.iter().enumerate() {
        let c = if v.is_finite() && views.get(k).is_some_and(|n| *n >= 2) {
            style.cmap.at((f64::from(*v) - lo) / span)
        } else {
            UNSEEN
        };
        rgb[k * 3..k * 3 + 3].copy_from_slice(&c);
    }
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let text = |size: u32| TextStyle::from((font, size)).color(&BLACK);
    root.draw_text(title, &text(px * 3 / 2), (left as i32, (px / 2) as i32))
        .map_err(|x| e(&x))?;
    let (x0, x1) = (canvas.x0, canvas.x0 + canvas.width as f64 * canvas.pixel_mm);
    let (y0, y1) = (
        canvas.y0,
        canvas.y0 + canvas.height as f64 * canvas.pixel_mm,
    );
    // The map's plotting area is exactly its pixels: y grows downward, as the rows do.
    let mut chart = ChartBuilder::on(&root)
        .margin_top(top)
        .margin_right(right)
        .x_label_area_size(bottom)
        .y_label_area_size(left)
        .build_cartesian_2d(x0..x1, y1..y0)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (mm)")
        .y_desc("y (mm)")
        .label_style((font, px))
        .axis_desc_style((font, px))
        .draw()
        .map_err(|x| e(&x))?;
    let map = BitMapElement::with_owned_buffer((x0, y0), (w, h), rgb)
        .ok_or_else(|| PreviewError::Figure(format!("{}: the map's size", path.display())))?;
    chart.draw_series(std::iter::once(map)).map_err(|x| e(&x))?;
    // The scale bar: bottom left of the map, white with a black edge.
    let bar = scale_bar_mm(x1 - x0);
    let (bx, by) = (x0 + (x1 - x0) * 0.04, y0 + (y1 - y0) * 0.94);
    let thick = (y1 - y0) * 0.012;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(bx, by - thick), (bx + bar, by)],
            WHITE.filled(),
        )))
        .map_err(|x| e(&x))?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(bx, by - thick), (bx + bar, by)],
            BLACK.stroke_width(2),
        )))
        .map_err(|x| e(&x))?;
    chart
        .draw_series(std::iter::once(Text::new(
            format!("{bar} mm"),
            (bx, by - thick * 4.0),
            TextStyle::from((font, px)).color(&WHITE),
        )))
        .map_err(|x| e(&x))?;
    // The colour bar, right of the map, with ticks in mm.
    let (cx, cw) = ((left + w + px) as i32, px as i32);
    let (ct, cb) = (top as i32, (top + h) as i32);
    for y in ct..cb {
        let t = 1.0 - f64::from(y - ct) / f64::from((cb - ct).max(1));
        let [r, g, b] = style.cmap.at(t);
        root.draw(&Rectangle::new(
            [(cx, y), (cx + cw, y + 1)],
            RGBColor(r, g, b).filled(),
        ))
        .map_err(|x| e(&x))?;
    }
    root.draw(&Rectangle::new(
        [(cx, ct), (cx + cw, cb)],
        BLACK.stroke_width(1),
    ))
    .map_err(|x| e(&x))?;
    for t in ticks(lo, hi, 6) {
        let y = cb - ((t - lo) / span * f64::from(cb - ct)).round() as i32;
        root.draw(&PathElement::new(
            vec![(cx + cw, y), (cx + cw + px as i32 / 3, y)],
            BLACK.stroke_width(1),
        ))
        .map_err(|x| e(&x))?;
        root.draw_text(
            &format!("{t:.2}"),
            &text(px),
            (cx + cw + px as i32 / 2, y - px as i32 / 2),
        )
        .map_err(|x| e(&x))?;
    }
    root.draw_text("height (mm)", &text(px), (cx, ct - px as i32 * 3 / 2))
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_scale_bars_are_round_numbers() {
        assert_eq!(
            ticks(0.0, 1.0, 5),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(ticks(-0.13, 0.41, 5), vec![0.0, 0.2, 0.4]);
        assert!(ticks(-0.2, 1.6, 6).contains(&0.0));
        assert_eq!(scale_bar_mm(66.0), 10.0);
        assert_eq!(scale_bar_mm(4.0), 0.5);
    }

    #[test]
    fn the_figure_colours_heights_by_the_fixed_range_and_greys_the_unseen() {
        let canvas = Canvas {
            x0: -2.0,
            y0: -1.0,
            pixel_mm: 0.02,
            width: 200,
            height: 100,
        };
        let mut data = vec![f32::NAN; 200 * 100];
        let mut views = vec![0u8; 200 * 100];
        for y in 0..100 {
            for x in 100..200 {
                data[y * 200 + x] = 1.0;
                views[y * 200 + x] = 2;
            }
        }
        let heights = Gray {
            width: 200,
            height: 100,
            data,
        };
        let dir = std::env::temp_dir().join(format!("mcam-figure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("h.png");
        let style = HeightStyle::default();
        height_figure(
            &path,
            &heights,
            &views,
            &canvas,
            &style,
            (0.0, 2.0),
            "frame 0",
        )
        .unwrap();
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut data = vec![0u8; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut data).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        let px = 16u32;
        let (left, top) = (px * 6, px * 3);
        assert_eq!(info.width, 200 + px * 15);
        let at = |x: u32, y: u32| {
            let k = ((y * info.width + x) * 3) as usize;
            [data[k], data[k + 1], data[k + 2]]
        };
        // Unseen left half grey; seen right half the colormap's middle (1 mm of 0..2).
        assert_eq!(at(left + 50, top + 20), UNSEEN);
        assert_eq!(at(left + 150, top + 20), Colormap::Turbo.at(0.5));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
