//! `cargo bench -p fpga-proto --bench ingest`: the stream decoder against the bare CRC pass and
//! memcpy over the same bytes.
//!
//! The stream is one snapshot of 54 cameras at the 60 fps preset's row width (2048 RAW8 pixels),
//! 576 rows each in packets of the firmware's default rows (`DEFAULT_ROWS_PER_PACKET`, 32), about 64 MB, handed over in 4 MiB DMA buffers as the
//! PCIe ring delivers them. `decode_verify` checks every header and payload CRC, sequence
//! numbers included; `crc_only` is one CRC-32C pass over each buffer; `memcpy` copies them.

#![allow(clippy::unwrap_used)]

use std::hint::black_box;
use std::time::Duration;

use bytes::Bytes;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use fpga_proto::Decoder;
use fpga_proto::crc::crc32c;
use fpga_proto::synth::{self, SynthConfig};

const DMA_BUFFER: usize = 4 << 20;

fn stream() -> (Bytes, usize) {
    let config = SynthConfig {
        cameras: 54,
        width: 2048,
        height: 576,
        rows_per_packet: fpga_proto::wire::stream::DEFAULT_ROWS_PER_PACKET,
        frames: 1,
        line_cycles: 2400,
        seed: 42,
    };
    let s = synth::build(&config).unwrap();
    (Bytes::from(s.bytes), s.packets.len())
}

fn chunks(bytes: &Bytes) -> Vec<Bytes> {
    (0..bytes.len())
        .step_by(DMA_BUFFER)
        .map(|at| bytes.slice(at..(at + DMA_BUFFER).min(bytes.len())))
        .collect()
}

fn ingest(c: &mut Criterion) {
    let (bytes, packets) = stream();
    let buffers = chunks(&bytes);
    let mut group = c.benchmark_group("ingest");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(8));

    group.bench_function("decode_verify", |b| {
        b.iter(|| {
            let mut d = Decoder::new();
            let mut n = 0usize;
            let mut payload = 0usize;
            for buf in &buffers {
                d.feed(buf.clone(), &mut |p| {
                    n += 1;
                    payload += p.payload.len();
                });
            }
            d.finish(&mut |_| n += 1);
            assert_eq!(n, packets);
            assert_eq!(d.stats().problems(), 0);
            black_box(payload)
        })
    });

    group.bench_function("crc_only", |b| {
        b.iter(|| {
            let mut acc = 0u32;
            for buf in &buffers {
                acc ^= crc32c(buf);
            }
            black_box(acc)
        })
    });

    let mut dst = vec![0u8; bytes.len()];
    group.bench_function("memcpy", |b| {
        b.iter(|| {
            let mut at = 0;
            for buf in &buffers {
                dst[at..at + buf.len()].copy_from_slice(buf);
                at += buf.len();
            }
            black_box(&dst);
        })
    });
    group.finish();
}

criterion_group!(benches, ingest);
criterion_main!(benches);
