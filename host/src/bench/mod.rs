//! `mcam bench ingest`: host ingest throughput (decode, verify every CRC, frame and snapshot
//! assembly; no storage) on a synthetic 54-camera stream, against a bare CRC-32C pass and a
//! memcpy over the same bytes, measured in the same run, and each preset's required rate.
//!
//! The stream is handed over in 4 MiB buffers, as the DMA ring delivers them, on one thread
//! (one core). Each measurement is the best of `repeats` rounds, and each round runs the ingest
//! and every baseline once, one after another, so that the machine's slow spells fall on all
//! of them alike.

pub mod cnn;

use std::collections::BTreeMap;
use std::hint::black_box;
use std::time::Instant;

use bytes::Bytes;
use fpga_proto::crc::crc32c;
use fpga_proto::decoder::Decoder;
use fpga_proto::synth::{self, SynthConfig};
use serde::Serialize;

use crate::acquire::frame::Assembler;
use crate::plan;

/// DMA buffer size the stream is cut into.
pub const DMA_BUFFER: usize = 4 << 20;

/// What to measure.
#[derive(Debug, Clone, Copy)]
pub struct IngestConfig {
    /// Snapshots in the synthetic stream.
    pub snapshots: u32,
    /// Row width, pixels.
    pub width: u16,
    /// Rows per camera frame.
    pub height: u16,
    /// Passes per measurement (the best counts).
    pub repeats: u32,
    /// Rows per stream packet (the plan's `rows_per_packet`).
    pub rows_per_packet: u16,
}

impl Default for IngestConfig {
    /// Four snapshots of the 230fps preset's frames (54 x 1024 x 384), best of 20 rounds.
    fn default() -> Self {
        Self {
            snapshots: 4,
            width: 1024,
            height: 384,
            repeats: 20,
            rows_per_packet: plan::DEFAULT_ROWS_PER_PACKET,
        }
    }
}

/// The measurements.
#[derive(Debug, Clone, Serialize)]
pub struct IngestReport {
    /// Decode + verify + assembly, bytes per second.
    pub ingest_bytes_per_s: f64,
    /// CRC-32C over the same bytes, bytes per second.
    pub crc_bytes_per_s: f64,
    /// memcpy of the same bytes, bytes per second.
    pub memcpy_bytes_per_s: f64,
    /// Each preset's link rate (bytes per snapshot x frame rate), bytes per second.
    pub required: BTreeMap<String, f64>,
    /// The header and payload CRCs of each packet alone (no parsing, no assembly), bytes per
    /// second: what per-packet verification costs over the bare CRC pass.
    pub crc_packets_bytes_per_s: f64,
    /// Decode and verify alone (every packet delivered, none assembled), bytes per second.
    pub decode_bytes_per_s: f64,
    /// `ingest / crc` (target >= 0.8).
    pub ingest_vs_crc: f64,
    /// `decode / crc` (target >= 0.8).
    pub decode_vs_crc: f64,
    /// `ingest / required["230fps"]` (target >= 1).
    pub ingest_vs_230fps: f64,
    /// Bytes in the stream.
    pub bytes: u64,
    /// Packets in the stream.
    pub packets: u64,
    /// Rows per packet.
    pub rows_per_packet: u16,
    /// Snapshots assembled per pass (all complete, or the run is void).
    pub snapshots: u64,
    /// Whether this was an optimized build (debug numbers mean nothing).
    pub optimized: bool,
    /// The assembled snapshots written into an acquisition store as `mcam acquire` writes
    /// them, uncompressed, pixel bytes per second (best of three, the disk's share included).
    pub store_bytes_per_s: f64,
    /// The same with `--compress zstd` (level 1), pixel bytes per second.
    pub store_zstd_bytes_per_s: f64,
    /// `store_zstd / store`: what the compression costs the writer.
    pub zstd_vs_plain_store: f64,
    /// The raw frames' bytes on disk, uncompressed over zstd. The synthetic pixels are
    /// pseudo-random, the worst case (about 1); a simulated gauge-block run gives 1.11.
    pub zstd_size_ratio: f64,
}

/// Write `snapshots` into a new store at `dir` with `compression`, `repeats` times: the best
/// time and the raw array's bytes on disk.
fn store_pass(
    snapshots: &[crate::acquire::Snapshot],
    dir: &std::path::Path,
    compression: crate::store::Compression,
    repeats: u32,
) -> Result<(f64, u64), BenchError> {
    let Some(first) = snapshots
        .first()
        .and_then(|s| s.frames.iter().flatten().next())
    else {
        return Err(BenchError::Store("no snapshot to write".into()));
    };
    let (w, h) = (u32::from(first.width), u32::from(first.height));
    let cameras = snapshots[0].frames.len();
    let mut best = f64::INFINITY;
    let mut on_disk = 0;
    for _ in 0..repeats.max(1) {
        let _ = std::fs::remove_dir_all(dir);
        let started = Instant::now();
        let mut sink = crate::store::ZarrSink::create(crate::store::StoreConfig {
            path: dir.to_path_buf(),
            grid: (1, cameras),
            width: w,
            height: h,
            attributes: crate::schema::acquisition::Attributes::new(),
            overwrite: crate::store::output::Overwrite::Replace,
            compression,
        })
        .map_err(|e| BenchError::Store(crate::error_chain(&e)))?;
        use crate::acquire::SnapshotSink as _;
        for (i, s) in snapshots.iter().enumerate() {
            sink.write(i as u64, s)
                .map_err(|e| BenchError::Store(crate::error_chain(&e)))?;
        }
        sink.finish(&crate::acquire::AcquireStats::default())
            .map_err(|e| BenchError::Store(crate::error_chain(&e)))?;
        drop(sink);
        best = best.min(started.elapsed().as_secs_f64());
        on_disk = dir_bytes(&dir.join("raw"));
    }
    let _ = std::fs::remove_dir_all(dir);
    Ok((best, on_disk))
}

/// The bytes of the files under `dir`.
fn dir_bytes(dir: &std::path::Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_bytes(&e.path()),
            _ => e.metadata().map_or(0, |m| m.len()),
        })
        .sum()
}

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The synthetic stream could not be built.
    #[error("synthetic stream")]
    Synth(#[source] fpga_proto::WireError),
    /// The decoder did not deliver every packet it was given.
    #[error("the decoder delivered {got} packets of {want}: the measurement is void")]
    Undelivered {
        /// Packets delivered.
        got: u64,
        /// Packets in the stream.
        want: u64,
    },
    /// The store benchmark could not write.
    #[error("writing the benchmark's store: {0}")]
    Store(String),
    /// The pipeline did not assemble what it was given.
    #[error("ingest assembled {got} complete snapshots of {want}: the measurement is void")]
    Incomplete {
        /// Complete snapshots.
        got: u64,
        /// Expected.
        want: u64,
    },
}

/// The best time of each task over `rounds` rounds, the tasks run one after another within
/// each round, so that a slow spell of a shared machine falls on the subject and its
/// baselines alike. Each round starts one task further on (round `r` runs task `r mod n`
/// first): a task runs after a different one each round, so that none always inherits the
/// caches another left (the memcpy's 4 MiB of dirty lines cost whatever ran next 5-10 %).
fn best_interleaved(rounds: u32, tasks: &mut [&mut dyn FnMut()]) -> Vec<f64> {
    let n = tasks.len();
    let mut best = vec![f64::INFINITY; n];
    for round in 0..rounds.max(1) as usize {
        for k in 0..n {
            let i = (round + k) % n;
            let t = Instant::now();
            tasks[i]();
            best[i] = best[i].min(t.elapsed().as_secs_f64());
        }
    }
    best
}

/// Run the ingest benchmark.
pub fn ingest(config: &IngestConfig) -> Result<IngestReport, BenchError> {
    let cameras = 54u8;
    let s = synth::build(&SynthConfig {
        cameras,
        width: config.width,
        height: config.height,
        rows_per_packet: config.rows_per_packet,
        frames: config.snapshots,
        line_cycles: 2304,
        seed: 7,
    })
    .map_err(BenchError::Synth)?;
    let packets = s.packets.len() as u64;
    let bytes = Bytes::from(s.bytes);
    let buffers: Vec<Bytes> = (0..bytes.len())
        .step_by(DMA_BUFFER)
        .map(|at| bytes.slice(at..(at + DMA_BUFFER).min(bytes.len())))
        .collect();
    let n = bytes.len() as f64;
    let expected = (1u64 << cameras) - 1;
    let mut complete = 0u64;
    let mut ingest_pass = || {
        let mut d = Decoder::new();
        let mut a = Assembler::new(usize::from(cameras), expected, None);
        complete = 0;
        for b in &buffers {
            d.feed(b.clone(), &mut |p| a.push(p, 0));
            while let Some(snap) = a.pop() {
                complete += u64::from(snap.is_complete());
                black_box(&snap);
            }
        }
        d.finish(&mut |p| a.push(p, 0));
        a.finish();
        while let Some(snap) = a.pop() {
            complete += u64::from(snap.is_complete());
        }
    };
    let mut delivered = 0u64;
    let mut decode_pass = || {
        let mut d = Decoder::new();
        delivered = 0;
        for b in &buffers {
            d.feed(b.clone(), &mut |p| {
                delivered += 1;
                black_box(&p);
            });
        }
        d.finish(&mut |p| {
            delivered += 1;
            black_box(&p);
        });
    };
    let mut crc_pass = || {
        for b in &buffers {
            black_box(crc32c(b));
        }
    };
    // The verification alone, packet by packet: each packet's header CRC, then its payload CRC
    // continued from it, as the decoder checks them, without parsing or assembling.
    let spans: Vec<(usize, usize)> = s.packets.iter().map(|p| (p.offset, p.len)).collect();
    let mut crc_packets_pass = || {
        for &(at, len) in &spans {
            let Some(p) = bytes.get(at..at + len) else {
                continue;
            };
            if let Ok(p) = fpga_proto::wire::stream::Packet::new_checked(p) {
                black_box(p.compute_payload_crc());
            }
        }
    };
    let mut dst = vec![0u8; DMA_BUFFER];
    let mut memcpy_pass = || {
        for b in &buffers {
            dst[..b.len()].copy_from_slice(b);
            black_box(&dst);
        }
    };
    let times = best_interleaved(
        config.repeats,
        &mut [
            &mut ingest_pass,
            &mut decode_pass,
            &mut crc_pass,
            &mut crc_packets_pass,
            &mut memcpy_pass,
        ],
    );
    let [ingest_s, decode_s, crc_s, crc_packets_s, memcpy_s] = times[..] else {
        unreachable!("five tasks, five times");
    };
    if delivered != packets {
        return Err(BenchError::Undelivered {
            got: delivered,
            want: packets,
        });
    }
    if complete != u64::from(config.snapshots) {
        return Err(BenchError::Incomplete {
            got: complete,
            want: u64::from(config.snapshots),
        });
    }
    // The store: one pass's snapshots, written as an acquisition writes them.
    let mut kept = Vec::new();
    {
        let mut d = Decoder::new();
        let mut a = Assembler::new(usize::from(cameras), expected, None);
        for b in &buffers {
            d.feed(b.clone(), &mut |p| a.push(p, 0));
            while let Some(snap) = a.pop() {
                kept.push(snap);
            }
        }
        d.finish(&mut |p| a.push(p, 0));
        a.finish();
        while let Some(snap) = a.pop() {
            kept.push(snap);
        }
    }
    let dir = std::env::temp_dir().join(format!("mcam-bench-store-{}", std::process::id()));
    let pixels =
        kept.len() as f64 * f64::from(cameras) * f64::from(config.width) * f64::from(config.height);
    let (plain_s, plain_bytes) = store_pass(&kept, &dir, crate::store::Compression::None, 3)?;
    let (zstd_s, zstd_bytes) =
        store_pass(&kept, &dir, crate::store::Compression::Zstd { level: 1 }, 3)?;
    let mut required = BTreeMap::new();
    for name in plan::PRESETS {
        if let Ok(p) = plan::preset(name) {
            required.insert(name.to_string(), p.link_bytes_per_s_used);
        }
    }
    let ingest = n / ingest_s;
    let crc = n / crc_s;
    let need_230 = required.get("230fps").copied().unwrap_or(f64::NAN);
    Ok(IngestReport {
        ingest_bytes_per_s: ingest,
        crc_bytes_per_s: crc,
        memcpy_bytes_per_s: n / memcpy_s,
        crc_packets_bytes_per_s: n / crc_packets_s,
        decode_bytes_per_s: n / decode_s,
        ingest_vs_crc: ingest / crc,
        decode_vs_crc: n / decode_s / crc,
        ingest_vs_230fps: ingest / need_230,
        required,
        bytes: bytes.len() as u64,
        packets,
        rows_per_packet: config.rows_per_packet,
        snapshots: complete,
        optimized: !cfg!(debug_assertions),
        store_bytes_per_s: pixels / plain_s,
        store_zstd_bytes_per_s: pixels / zstd_s,
        zstd_vs_plain_store: plain_s / zstd_s,
        zstd_size_ratio: plain_bytes as f64 / zstd_bytes.max(1) as f64,
    })
}
