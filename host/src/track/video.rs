//! `mcam track --video`: a video a person can watch, of the composite (top) and the height map
//! (below, turbo colours over a fixed range, with its scale) with the tracks drawn on: each
//! organism's trail, its heading to the head, and its id. MP4 (H.264) through the `ffmpeg`
//! command for a `.mp4` file; an animated PNG, written here, for `.png` / `.apng`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use plotters::prelude::*;

use super::tracks::Row;
use crate::reconstruction::store::ReconStore;

/// Why the video could not be written.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// The file name says neither MP4 nor PNG.
    #[error("{}: the video's name must end in .mp4 (ffmpeg) or .png / .apng (animated PNG)", .0.display())]
    Format(PathBuf),
    /// `ffmpeg` could not be run or failed.
    #[error("{}: ffmpeg {message} (install it, e.g. `apt-get install ffmpeg`, or write an animated .png)", path.display())]
    Ffmpeg {
        /// The video.
        path: PathBuf,
        /// What happened.
        message: String,
    },
    /// Writing the file.
    #[error("{}", path.display())]
    Io {
        /// The video.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Encoding the animated PNG.
    #[error("{}", path.display())]
    Png {
        /// The video.
        path: PathBuf,
        /// Why.
        #[source]
        source: png::EncodingError,
    },
    /// Drawing a frame.
    #[error("{}: drawing snapshot {frame}: {message}", path.display())]
    Draw {
        /// The video.
        path: PathBuf,
        /// The snapshot.
        frame: u64,
        /// Why.
        message: String,
    },
    /// Reading the reconstruction.
    #[error(transparent)]
    Recon(#[from] crate::reconstruction::ReconError),
}

/// How the video looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoOptions {
    /// Frames per second of playback.
    pub fps: u16,
    /// Widest frame, pixels (the composite is shrunk by a whole factor to fit).
    pub max_width: usize,
    /// Snapshots of trail drawn behind each organism.
    pub trail: usize,
}

/// What was written.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VideoInfo {
    /// The file.
    pub path: String,
    /// `mp4` or `apng`.
    pub format: &'static str,
    /// Frames.
    pub frames: usize,
    /// Frame size, pixels.
    pub size: [usize; 2],
    /// The height colours' range, mm.
    pub height_range_mm: [f64; 2],
}

/// Write the video of `store` with `rows` drawn on into `path`.
pub fn write(
    store: &ReconStore,
    rows: &[Row],
    path: &Path,
    options: &VideoOptions,
) -> Result<VideoInfo, VideoError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let mp4 = match ext.as_deref() {
        Some("mp4") => true,
        Some("png" | "apng") => false,
        _ => return Err(VideoError::Format(path.to_path_buf())),
    };
    let c = store.canvas;
    let scale = c.width.div_ceil(options.max_width.max(16)).max(1);
    // Even sizes, as H.264 wants.
    let (w, ph) = ((c.width / scale) & !1, (c.height / scale) & !1);
    let h = 2 * ph + 40;
    let frames = store.done.clone();
    let Some(&first) = frames.first() else {
        return Err(VideoError::Draw {
            path: path.to_path_buf(),
            frame: 0,
            message: "the reconstruction has no snapshot marked done".into(),
        });
    };
    // One height range for the whole video (a video's colours must not flicker).
    let mut sample: Vec<f32> = store
        .height(first)?
        .data
        .into_iter()
        .filter(|v| v.is_finite())
        .collect();
    sample.sort_by(f32::total_cmp);
    let q = |f: f64| {
        sample
            .get(((sample.len().max(1) - 1) as f64 * f) as usize)
            .copied()
    };
    let range = [
        f64::from(q(0.01).unwrap_or(0.0)).min(0.0),
        f64::from(q(0.999).unwrap_or(1.0)).max(0.5),
    ];
    let mut sink: Box<dyn FrameSink> = if mp4 {
        Box::new(Ffmpeg::start(path, w, h, options.fps)?)
    } else {
        Box::new(Apng::start(path, w, h, frames.len(), options.fps)?)
    };
    for &f in &frames {
        let rgb = store.composite(f)?;
        let height = store.height(f)?.data;
        let mut buf = vec![0u8; w * h * 3];
        // The composite, shrunk by block means.
        for y in 0..ph {
            for x in 0..w {
                let (mut s, mut hs, mut hn) = ([0f32; 3], 0f32, 0f32);
                for dy in 0..scale {
                    for dx in 0..scale {
                        let k = (y * scale + dy) * c.width + x * scale + dx;
                        for ch in 0..3 {
                            s[ch] += rgb[3 * k + ch];
                        }
                        if height[k].is_finite() {
                            hs += height[k];
                            hn += 1.0;
                        }
                    }
                }
                let n = (scale * scale) as f32;
                let o = 3 * (y * w + x);
                for ch in 0..3 {
                    buf[o + ch] = (s[ch] / n * 255.0).clamp(0.0, 255.0) as u8;
                }
                let o = 3 * ((ph + y) * w + x);
                let colour = if hn > 0.0 {
                    let t = (f64::from(hs / hn) - range[0]) / (range[1] - range[0]);
                    let c = colorous::TURBO.eval_continuous(t.clamp(0.0, 1.0));
                    [c.r, c.g, c.b]
                } else {
                    [40, 40, 40]
                };
                buf[o..o + 3].copy_from_slice(&colour);
            }
        }
        draw(&mut buf, (w, h, ph), scale, store, rows, f, range, options).map_err(|message| {
            VideoError::Draw {
                path: path.to_path_buf(),
                frame: f,
                message,
            }
        })?;
        sink.frame(&buf)?;
    }
    sink.finish()?;
    Ok(VideoInfo {
        path: path.display().to_string(),
        format: if mp4 { "mp4" } else { "apng" },
        frames: frames.len(),
        size: [w, h],
        height_range_mm: range,
    })
}

/// Draw snapshot `f`'s tracks, the labels and the height scale onto `buf`.
#[allow(clippy::too_many_arguments)]
fn draw(
    buf: &mut [u8],
    (w, h, ph): (usize, usize, usize),
    scale: usize,
    store: &ReconStore,
    rows: &[Row],
    f: u64,
    range: [f64; 2],
    options: &VideoOptions,
) -> Result<(), String> {
    let font = super::figures::font();
    let c = store.canvas;
    let root = BitMapBackend::with_buffer(buf, (w as u32, h as u32)).into_drawing_area();
    let px = |x: f64, y: f64, panel: usize| -> (i32, i32) {
        (
            ((x - c.x0) / c.pixel_mm / scale as f64) as i32,
            ((y - c.y0) / c.pixel_mm / scale as f64) as i32 + (panel * ph) as i32,
        )
    };
    let palette = colorous::TABLEAU10;
    let here: Vec<&Row> = rows.iter().filter(|r| r.frame == f).collect();
    for r in &here {
        let col = palette[r.track as usize % palette.len()];
        let colour = RGBColor(col.r, col.g, col.b);
        let trail: Vec<&Row> = rows
            .iter()
            .filter(|q| q.track == r.track && q.frame <= f && q.frame + options.trail as u64 > f)
            .collect();
        for panel in 0..2 {
            let line: Vec<(i32, i32)> = trail.iter().map(|q| px(q.x_mm, q.y_mm, panel)).collect();
            root.draw(&PathElement::new(line, colour.stroke_width(2)))
                .map_err(|e| e.to_string())?;
            let at = px(r.x_mm, r.y_mm, panel);
            root.draw(&Circle::new(at, 4, colour.stroke_width(2)))
                .map_err(|e| e.to_string())?;
            if r.head_x_mm.is_finite() {
                let head = px(r.head_x_mm, r.head_y_mm, panel);
                root.draw(&PathElement::new(vec![at, head], WHITE.stroke_width(2)))
                    .map_err(|e| e.to_string())?;
            }
            root.draw(&Text::new(
                format!("{}", r.track),
                (at.0 + 6, at.1 - 18),
                (font, 16).into_font().color(&colour),
            ))
            .map_err(|e| e.to_string())?;
        }
    }
    // The strip below: the time and the height colours' scale.
    let strip = (2 * ph) as i32;
    let time = here
        .first()
        .map_or(String::new(), |r| format!("  t = {:.3} s", r.time_s));
    root.draw(&Text::new(
        format!("snapshot {f}{time}   {} organisms", here.len()),
        (8, strip + 10),
        (font, 18).into_font().color(&WHITE),
    ))
    .map_err(|e| e.to_string())?;
    let (bar0, bar1) = ((w / 2) as i32, (w as i32 - 90).max((w / 2) as i32 + 10));
    for x in bar0..bar1 {
        let t = f64::from(x - bar0) / f64::from(bar1 - bar0);
        let col = colorous::TURBO.eval_continuous(t);
        root.draw(&PathElement::new(
            vec![(x, strip + 10), (x, strip + 28)],
            RGBColor(col.r, col.g, col.b),
        ))
        .map_err(|e| e.to_string())?;
    }
    for (x, v) in [(bar0 - 62, range[0]), (bar1 + 6, range[1])] {
        root.draw(&Text::new(
            format!("{v:.2} mm"),
            (x, strip + 10),
            (font, 16).into_font().color(&WHITE),
        ))
        .map_err(|e| e.to_string())?;
    }
    let _ = h;
    root.present().map_err(|e| e.to_string())
}

/// Where frames go.
trait FrameSink {
    fn frame(&mut self, rgb: &[u8]) -> Result<(), VideoError>;
    fn finish(self: Box<Self>) -> Result<(), VideoError>;
}

/// `ffmpeg` encoding raw RGB from its standard input.
struct Ffmpeg {
    path: PathBuf,
    child: std::process::Child,
}

impl Ffmpeg {
    fn start(path: &Path, w: usize, h: usize, fps: u16) -> Result<Self, VideoError> {
        let fail = |message: String| VideoError::Ffmpeg {
            path: path.to_path_buf(),
            message,
        };
        let child = Command::new("ffmpeg")
            .args([
                "-y",
                "-loglevel",
                "error",
                "-f",
                "rawvideo",
                "-pix_fmt",
                "rgb24",
            ])
            .args(["-s", &format!("{w}x{h}"), "-r", &fps.to_string(), "-i", "-"])
            .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "20"])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| fail(format!("could not be started: {e}")))?;
        Ok(Self {
            path: path.to_path_buf(),
            child,
        })
    }
}

impl FrameSink for Ffmpeg {
    fn frame(&mut self, rgb: &[u8]) -> Result<(), VideoError> {
        let path = self.path.clone();
        let stdin = self
            .child
            .stdin
            .as_mut()
            .ok_or_else(|| VideoError::Ffmpeg {
                path: path.clone(),
                message: "has no input".into(),
            })?;
        stdin.write_all(rgb).map_err(|e| VideoError::Ffmpeg {
            path,
            message: format!("stopped taking frames: {e}"),
        })
    }

    fn finish(mut self: Box<Self>) -> Result<(), VideoError> {
        drop(self.child.stdin.take());
        let out = self
            .child
            .wait_with_output()
            .map_err(|e| VideoError::Ffmpeg {
                path: self.path.clone(),
                message: e.to_string(),
            })?;
        if out.status.success() {
            Ok(())
        } else {
            Err(VideoError::Ffmpeg {
                path: self.path.clone(),
                message: format!(
                    "failed ({}): {}",
                    out.status,
                    String::from_utf8_lossy(&out.stderr).trim()
                ),
            })
        }
    }
}

/// An animated PNG.
struct Apng {
    path: PathBuf,
    writer: png::Writer<std::io::BufWriter<std::fs::File>>,
}

impl Apng {
    fn start(path: &Path, w: usize, h: usize, frames: usize, fps: u16) -> Result<Self, VideoError> {
        let png_err = |source| VideoError::Png {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::create(path).map_err(|source| VideoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut e = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Eight);
        e.set_animated(frames.max(1) as u32, 0).map_err(png_err)?;
        e.set_frame_delay(1, fps.max(1)).map_err(png_err)?;
        let writer = e.write_header().map_err(png_err)?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
        })
    }
}

impl FrameSink for Apng {
    fn frame(&mut self, rgb: &[u8]) -> Result<(), VideoError> {
        self.writer
            .write_image_data(rgb)
            .map_err(|source| VideoError::Png {
                path: self.path.clone(),
                source,
            })
    }

    fn finish(self: Box<Self>) -> Result<(), VideoError> {
        let path = self.path.clone();
        self.writer
            .finish()
            .map_err(|source| VideoError::Png { path, source })
    }
}
