//! `mcam replay`: rebuild the frames of a raw link recording offline into a Zarr store, with
//! the same counters as the acquisition.
//!
//! `mcam acquire --record-raw LINK.bin` writes `LINK.bin.json` beside it (grid, cameras, frame
//! size, plan); without it, give `--cameras RxC` and `--size WxH`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use fpga_proto::link::clock::SystemClock;
use host::acquire::{self, ReplayConfig};
use host::device::Mcam;
use host::plan::Plan;
use host::schema::sidecar::{self, Sidecar};
use host::store::{StoreConfig, ZarrSink};

use super::summary::{Summary, print_summary};

/// Options of `mcam replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The raw link recording.
    recording: PathBuf,
    /// Zarr store to write (a new directory).
    #[arg(long)]
    out: PathBuf,
    /// Camera grid `ROWSxCOLS` (default: from the recording's sidecar).
    #[arg(long, value_parser = datasheet::grid::parse)]
    cameras: Option<(usize, usize)>,
    /// Frame size `WIDTHxHEIGHT` (default: from the sidecar).
    #[arg(long)]
    size: Option<String>,
    /// Stop after this many snapshots (at least 1).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    frames: Option<u64>,
    /// Print the account as JSON.
    #[arg(long)]
    json: bool,
    /// Replace the output if it exists (only a store or an empty directory is replaced).
    #[arg(long)]
    force: bool,
}

/// Write the sidecar of a recording (its name claimed with the recording).
pub fn write_sidecar(
    claim: &host::store::output::RecordingClaim,
    mcam: &Mcam,
    plan: &Plan,
) -> anyhow::Result<()> {
    let s = Sidecar::new(mcam.grid(), mcam.present(), plan)?;
    claim
        .sidecar()
        .publish(serde_json::to_string_pretty(&s)?.as_bytes())?;
    Ok(())
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size `{s}` is not WIDTHxHEIGHT"))?;
    let n = |v: &str, max: u16| {
        v.parse::<u32>()
            .ok()
            .filter(|n| (1..=u32::from(max)).contains(n))
            .with_context(|| format!("--size `{s}`: `{v}` is not a frame dimension (1 to {max})"))
    };
    Ok((
        n(w, ccs::limits::PIXEL_ARRAY_WIDTH)?,
        n(h, ccs::limits::PIXEL_ARRAY_HEIGHT)?,
    ))
}

/// The size of the first frame whose start record is in the first MiB of `recording`.
fn first_frame_size(recording: &Path) -> anyhow::Result<Option<(u16, u16)>> {
    use std::io::Read;
    let mut head = Vec::new();
    std::fs::File::open(recording)
        .and_then(|f| f.take(1 << 20).read_to_end(&mut head))
        .with_context(|| format!("cannot read {}", recording.display()))?;
    let mut size = None;
    let mut decoder = fpga_proto::decoder::Decoder::new();
    decoder.feed(bytes::Bytes::from(head), &mut |p| {
        if size.is_none()
            && p.header.packet_type == fpga_proto::wire::stream::PacketType::FrameStart
        {
            size = Some((p.header.row_width, p.header.row_count));
        }
    });
    Ok(size)
}

/// Run `mcam replay`.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    if !args.recording.is_file() {
        bail!("no recording at {}", args.recording.display());
    }
    let side_path = sidecar::path_of(&args.recording);
    let sidecar = if side_path.is_file() {
        Some(Sidecar::read(&side_path)?)
    } else {
        None
    };
    let grid = args
        .cameras
        .or(sidecar.as_ref().map(|s| s.grid))
        .context("no sidecar beside the recording: give --cameras RxC and --size WxH")?;
    if !datasheet::grid::fits(grid) {
        bail!("--cameras {}x{} does not fit the 9x6 MCAM", grid.0, grid.1);
    }
    let (width, height) = match (&args.size, &sidecar) {
        (Some(s), _) => parse_size(s)?,
        (None, Some(s)) => (s.width, s.height),
        (None, None) => bail!("no sidecar beside the recording: give --size WxH"),
    };
    // The recording's own frames must be what the store will hold: checked on its first
    // frame-start record, before the store is made.
    if let Some((w, h)) = first_frame_size(&args.recording)?
        && (u32::from(w), u32::from(h)) != (width, height)
    {
        bail!(
            "{} holds {w}x{h} frames, not {width}x{height}{}",
            args.recording.display(),
            if args.size.is_some() {
                " (--size)"
            } else {
                " (its sidecar)"
            }
        );
    }
    let cameras = grid.0 * grid.1;
    // A recording of the MCAM: its plan (from the sidecar) and the nominal geometry.
    let plan = sidecar.as_ref().map(|s| s.plan.clone());
    let attributes = host::schema::acquisition::Attributes {
        replayed_from: Some(args.recording.display().to_string()),
        geometry: plan
            .is_some()
            .then(host::schema::acquisition::Geometry::nominal),
        bayer_pattern: plan.as_ref().map(|p| p.bayer_pattern().name().to_string()),
        plan,
        ..Default::default()
    };
    let sink = ZarrSink::create(StoreConfig {
        path: args.out.clone(),
        grid,
        width,
        height,
        attributes,
        overwrite: host::store::output::Overwrite::from_force(args.force),
        compression: host::store::Compression::None,
    })?;
    let stats = acquire::replay(
        &args.recording,
        &ReplayConfig {
            cameras,
            expected: sidecar.as_ref().map(|s| s.present),
            size: Some((width as u16, height as u16)),
            snapshots: args.frames,
        },
        Box::new(sink),
        Arc::new(SystemClock::new(Instant::now())),
    )
    .with_context(|| format!("replay of {}", args.recording.display()))?;
    print_summary(&Summary::new(&stats, None, &args.out), args.json)
}
