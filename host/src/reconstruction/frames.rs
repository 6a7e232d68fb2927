//! The frame loop of `mcam reconstruct`, as a pipeline of three threads: one reads and
//! demosaics frame `f + 1`, this one finds frame `f`'s heights, one backprojects frame `f - 1`'s
//! composite and writes it (with its previews) and marks it done. The stages hand frames on
//! from hand to hand (channels that hold none), so three frames at most are in memory whatever
//! the run's length, and the reading, writing and compositing (each mostly on one core) run
//! beside the height search (on every core) instead of after it. The height search gets only
//! what it reads (the direct method: the grey images); the writer reads the RGB planes itself
//! where the search had no use for them (at 1x, a 9 x 6 frame's planes are 4 GB).
//!
//! The first failure of any stage stops them all: frames already marked done stay done
//! (`--resume` continues from them), the frame that failed and those after it are not marked.

use std::sync::mpsc::{SyncSender, channel, sync_channel};

use super::*;

/// A frame read from the run: what the height method needs of its RGB planes and grey images.
struct Loaded {
    f: u64,
    planes: Option<Vec<Option<[Gray; 3]>>>,
    gray: Option<Vec<Option<Gray>>>,
}

/// A frame whose heights are found, for the writer (with its RGB planes where the height
/// method had them).
struct Found {
    f: u64,
    planes: Option<Vec<Option<[Gray; 3]>>>,
    heights: HeightMap,
}

/// The height method: a frame's height map from its RGB planes and grey images (each where it
/// asked for them: [`Job::needs_rgb`], [`Job::needs_gray`]).
pub(super) type FindHeights<'a> =
    dyn Fn(Option<&[Option<[Gray; 3]>]>, Option<&[Option<Gray>]>) -> HeightMap + 'a;

/// What the frame loop needs of a reconstruction.
pub(super) struct Job<'a> {
    /// The run.
    pub run: &'a RunReader,
    /// Its cameras.
    pub cameras: &'a [recon::Camera],
    /// The composite grid.
    pub canvas: &'a Canvas,
    /// Whether the height method reads the RGB planes.
    pub needs_rgb: bool,
    /// Whether the height method reads the grey images.
    pub needs_gray: bool,
    /// PNG previews go here, drawn so.
    pub png: Option<&'a super::preview::Previews>,
    /// The height previews' colour range, fixed by the first frame written where the style
    /// does not give one (so that the previews of a run share one scale).
    pub clim: std::sync::OnceLock<(f64, f64)>,
}

/// What the frame loop did.
pub(super) struct Done {
    /// The store, to finish.
    pub writer: ReconWriter,
    /// Frames written and marked done.
    pub frames: u32,
    /// Seconds of the height method, summed over the frames.
    pub height_seconds: f64,
    /// PNG previews written.
    pub previews: Vec<PathBuf>,
}

/// Reconstruct frames `todo` of `job.run` into `writer`: `heights` finds a frame's height map
/// from its planes and grey images (timing itself), `progress` hears of every frame marked
/// done.
pub(super) fn run(
    job: &Job<'_>,
    mut writer: ReconWriter,
    todo: &[u64],
    heights: &FindHeights<'_>,
    progress: &mut dyn FnMut(Progress),
) -> Result<Done, ReconError> {
    let total = todo.len() as u64;
    progress(Progress::Frame { done: 0, total });
    let (to_heights, loaded) = sync_channel::<Result<Loaded, ReconError>>(0);
    let (to_writer, found) = sync_channel::<Found>(0);
    let (to_main, written) = channel::<Result<Vec<PathBuf>, ReconError>>();
    std::thread::scope(|scope| {
        // The reader owns its sender: the loop below ends when it is done.
        scope.spawn(move || read(job, todo, &to_heights));
        let writing = scope.spawn(move || {
            for frame in found {
                let result = write(job, &mut writer, &frame);
                let failed = result.is_err();
                if to_main.send(result).is_err() || failed {
                    break;
                }
            }
            writer
        });
        let mut done = 0u32;
        let mut previews = Vec::new();
        let mut height_seconds = 0f64;
        let mut failure = None;
        let mut heard = |result: Result<Vec<PathBuf>, ReconError>,
                         failure: &mut Option<ReconError>| match result {
            Ok(files) => {
                done += 1;
                previews.extend(files);
                progress(Progress::Frame {
                    done: u64::from(done),
                    total,
                });
            }
            Err(e) => {
                failure.get_or_insert(e);
            }
        };
        for frame in &loaded {
            let frame = match frame {
                Ok(frame) => frame,
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            };
            let clock = std::time::Instant::now();
            let hm = heights(frame.planes.as_deref(), frame.gray.as_deref());
            let seconds = clock.elapsed().as_secs_f64();
            height_seconds += seconds;
            tracing::info!(frame = frame.f, seconds, "heights found");
            let found = Found {
                f: frame.f,
                planes: frame.planes,
                heights: hm,
            };
            // A writer that stopped has said why.
            if to_writer.send(found).is_err() {
                break;
            }
            while let Ok(result) = written.try_recv() {
                heard(result, &mut failure);
            }
            if failure.is_some() {
                break;
            }
        }
        // Stop the reader (it finds its channel closed) and let the writer finish what it
        // holds.
        drop(loaded);
        drop(to_writer);
        let writer = writing
            .join()
            .map_err(|_| ReconError::Input("the frame writer panicked".into()))?;
        for result in written.iter() {
            heard(result, &mut failure);
        }
        match failure {
            Some(e) => Err(e),
            None => Ok(Done {
                writer,
                frames: done,
                height_seconds,
                previews,
            }),
        }
    })
}

/// Read `todo`'s frames in order until one fails or the receiver hangs up.
fn read(job: &Job<'_>, todo: &[u64], out: &SyncSender<Result<Loaded, ReconError>>) {
    for &f in todo {
        let loaded = (|| {
            let planes = job.needs_rgb.then(|| job.run.rgb(f)).transpose()?;
            let gray = job.needs_gray.then(|| job.run.gray(f)).transpose()?;
            Ok::<_, StoreError>(Loaded { f, planes, gray })
        })()
        .map_err(ReconError::from);
        let failed = loaded.is_err();
        if out.send(loaded).is_err() || failed {
            return;
        }
    }
}

/// Backproject one frame's RGB composite through its heights (at the focal plane where it
/// has none), write it with its heights and previews, and mark it done (frame 0 writes the
/// views map too).
fn write(
    job: &Job<'_>,
    writer: &mut ReconWriter,
    frame: &Found,
) -> Result<Vec<PathBuf>, ReconError> {
    let hm = &frame.heights;
    let filled = hm.filled(0.0);
    let read;
    let planes = match &frame.planes {
        Some(planes) => planes,
        None => {
            read = job.run.rgb(frame.f)?;
            &read
        }
    };
    let comp = recon::stitch::composite_rgb(planes, job.cameras, job.canvas, Some(&filled));
    if frame.f == 0 {
        writer.views(&hm.views)?;
    }
    writer.frame(frame.f, &hm.height, &hm.confidence, &comp)?;
    let mut previews = Vec::new();
    if let Some(options) = job.png {
        let dir = &options.dir;
        std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
        let f = frame.f;
        let c = dir.join(format!("composite-{f:04}.png"));
        crate::reconstruction::preview::rgb_png(&c, &comp)?;
        let h = dir.join(format!("height-{f:04}.png"));
        let clim = *job.clim.get_or_init(|| {
            options
                .style
                .clim
                .unwrap_or_else(|| super::figure::default_clim(&hm.height, &hm.views))
        });
        super::figure::height_figure(
            &h,
            &hm.height,
            &hm.views,
            job.canvas,
            &options.style,
            clim,
            &format!("height, frame {f}"),
        )?;
        previews.extend([c, h]);
    }
    Ok(previews)
}
