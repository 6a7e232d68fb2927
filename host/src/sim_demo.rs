//! The end-to-end demonstration on the simulated instrument: the firmware (`firmware-shim`)
//! brings up a simulated array looking at a scene (`sensor-sim`), the host starts streaming with
//! a control request, decodes the stream, assembles every camera frame from its rows, checks it
//! against its frame-end record, and writes a debayered PNG preview per camera.
//!
//! This is what `mcam demo` runs until acquisition, storage and reconstruction join it.

use std::collections::BTreeMap;
use std::num::NonZeroU32;
use std::path::{Path, PathBuf};

use bytes::Bytes;
use firmware_shim::bringup::FaultPolicy;
use firmware_shim::instrument::{Instrument, InstrumentConfig, InstrumentError, Pixels};
use fpga_proto::decoder::{Decoder, DecoderStats};
use fpga_proto::wire::control::{Request, RequestFrame, ResponseFrame, Status, Target};
use fpga_proto::wire::stream::{FrameEnd, FrameStatus, PacketType};
use sensor_sim::SimTime;
use sensor_sim::pixels::debayer;
use sensor_sim::scene::Scene;
use serde::Serialize;

/// What to run.
#[derive(Debug, Clone)]
pub struct SimDemoConfig {
    /// Camera grid rows.
    pub rows: usize,
    /// Camera grid columns.
    pub cols: usize,
    /// Scene.
    pub scene: Scene,
    /// Sensor mode.
    pub mode: String,
    /// Snapshots to capture after the first (which starts integrating before streaming).
    pub snapshots: u32,
    /// Where to write the PNG previews (none if `None`).
    pub out: Option<PathBuf>,
    /// Instrument seed.
    pub seed: u64,
}

/// What happened.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimDemoReport {
    /// Cameras streaming.
    pub cameras: usize,
    /// Camera frames whose rows all arrived and whose end record said complete.
    pub frames_complete: u64,
    /// Camera frames missing rows or with a failure status.
    pub frames_incomplete: u64,
    /// Largest spread of the cameras' frame-start timestamps within one snapshot, seconds.
    pub start_skew_s: f64,
    /// Bytes received.
    pub bytes: u64,
    /// Simulated seconds streamed.
    pub simulated_s: f64,
    /// PNG previews written.
    pub previews: Vec<PathBuf>,
    /// Decoder counters.
    pub decoder: DecoderStats,
}

/// Why the demonstration failed.
#[derive(Debug, thiserror::Error)]
pub enum SimDemoError {
    /// The instrument did not come up.
    #[error(transparent)]
    Instrument(#[from] InstrumentError),
    /// The firmware refused a request.
    #[error("the firmware answered {opcode} with {status:?}")]
    Refused {
        /// What was asked.
        opcode: &'static str,
        /// Its answer.
        status: Status,
    },
    /// A preview could not be written.
    #[error("cannot write {path}: {message}")]
    Preview {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

#[derive(Debug, Default)]
struct CameraFrame {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
    rows: u32,
    start_cycle: Option<u64>,
    end: Option<FrameEnd>,
}

fn ask(
    inst: &mut Instrument,
    id: u32,
    request: Request,
    opcode: &'static str,
) -> Result<(), SimDemoError> {
    let mut bytes = Vec::new();
    let id = NonZeroU32::new(id).unwrap_or(NonZeroU32::MIN);
    // Encoding a well-formed request cannot fail.
    let _ = RequestFrame { id, request }.emit(&mut bytes);
    let status = inst
        .server()
        .handle(&bytes)
        .and_then(|r| ResponseFrame::parse(&r).ok())
        .map_or(Status::Internal, |r| r.status);
    if status != Status::Ok {
        return Err(SimDemoError::Refused { opcode, status });
    }
    Ok(())
}

/// Run the demonstration.
pub fn run(config: &SimDemoConfig) -> Result<SimDemoReport, SimDemoError> {
    let mut inst = Instrument::new(InstrumentConfig {
        rows: config.rows,
        cols: config.cols,
        scene: config.scene.clone(),
        mode: config.mode.clone(),
        pixels: Pixels::Scene,
        seed: config.seed,
        link_bytes_per_s: 5_250_000_000,
        fifo_rows: 256,
        on_fault: FaultPolicy::MaskOut,
        missing: None,
    })?;
    let cameras = config.rows * config.cols;
    ask(
        &mut inst,
        1,
        Request::StreamStart(Target::All),
        "StreamStart",
    )?;
    let start = inst.now();
    let mut decoder = Decoder::new();
    let mut frames: BTreeMap<(u32, u8), CameraFrame> = BTreeMap::new();
    let mut bytes_in = 0u64;
    let last_frame = config.snapshots;
    let done = |frames: &BTreeMap<(u32, u8), CameraFrame>| {
        (0..cameras).all(|c| {
            frames
                .get(&(last_frame, c as u8))
                .is_some_and(|f| f.end.is_some())
        })
    };
    // Bounded: a minute of simulated time is far more than any mode needs for a few frames.
    while !done(&frames) && inst.now().saturating_since(start) < SimTime::from_ms(60_000) {
        let chunk = inst.step(SimTime::from_ms(1));
        bytes_in += chunk.len() as u64;
        decoder.feed(Bytes::from(chunk), &mut |p| {
            let h = p.header;
            let f = frames.entry((h.frame_id, h.camera)).or_default();
            match h.packet_type {
                PacketType::FrameStart => {
                    f.width = usize::from(h.row_width);
                    f.height = usize::from(h.row_count);
                    f.pixels = vec![0; f.width * f.height];
                    f.start_cycle = Some(h.timestamp);
                }
                PacketType::Rows => {
                    let at = usize::from(h.first_row) * f.width;
                    if let Some(dst) = f.pixels.get_mut(at..at + p.payload.len()) {
                        dst.copy_from_slice(&p.payload);
                        f.rows += u32::from(h.row_count);
                    }
                }
                PacketType::FrameEnd => f.end = FrameEnd::parse(&p.payload).ok(),
            }
        });
    }
    ask(&mut inst, 2, Request::StreamStop(Target::All), "StreamStop")?;
    let simulated_s = inst.now().saturating_since(start).as_secs_f64();
    let complete = |f: &CameraFrame| {
        f.end
            .is_some_and(|e| e.status == FrameStatus::Complete && e.rows_sent == f.rows)
            && f.rows as usize == f.height
    };
    let counted: Vec<&CameraFrame> = frames.values().filter(|f| f.end.is_some()).collect();
    let frames_complete = counted.iter().filter(|f| complete(f)).count() as u64;
    let mut skew_cycles = 0u64;
    for snapshot in 0..=last_frame {
        let starts: Vec<u64> = (0..cameras)
            .filter_map(|c| frames.get(&(snapshot, c as u8)).and_then(|f| f.start_cycle))
            .collect();
        if let (Some(min), Some(max)) = (starts.iter().min(), starts.iter().max()) {
            skew_cycles = skew_cycles.max(max - min);
        }
    }
    let mut previews = Vec::new();
    if let Some(dir) = &config.out {
        std::fs::create_dir_all(dir).map_err(|e| SimDemoError::Preview {
            path: dir.clone(),
            message: e.to_string(),
        })?;
        for c in 0..cameras {
            let Some(f) = frames.get(&(last_frame, c as u8)) else {
                continue;
            };
            let path = dir.join(format!(
                "camera-{}-{}.png",
                c / config.cols,
                c % config.cols
            ));
            write_preview(&path, f)?;
            previews.push(path);
        }
    }
    Ok(SimDemoReport {
        cameras,
        frames_complete,
        frames_incomplete: counted.len() as u64 - frames_complete,
        start_skew_s: skew_cycles as f64 / 230.4e6,
        bytes: bytes_in,
        simulated_s,
        previews,
        decoder: *decoder.stats(),
    })
}

fn write_preview(path: &Path, f: &CameraFrame) -> Result<(), SimDemoError> {
    let err = |e: &dyn std::fmt::Display| SimDemoError::Preview {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let raw: Vec<u16> = f.pixels.iter().map(|&v| u16::from(v)).collect();
    let rgb = debayer(&raw, f.width, f.height, 255);
    let file = std::fs::File::create(path).map_err(|e| err(&e))?;
    let mut enc = png::Encoder::new(
        std::io::BufWriter::new(file),
        f.width as u32,
        f.height as u32,
    );
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .and_then(|mut w| w.write_image_data(&rgb))
        .map_err(|e| err(&e))
}
