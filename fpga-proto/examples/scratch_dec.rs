#![allow(missing_docs, clippy::unwrap_used)]
use bytes::Bytes;
use fpga_proto::synth::{self, SynthConfig};
use std::time::Instant;
fn main() {
    let rows: u16 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(8);
    let s = synth::build(&SynthConfig {
        cameras: 54,
        width: 2048,
        height: 576,
        rows_per_packet: rows,
        frames: 1,
        line_cycles: 2400,
        seed: 42,
    })
    .unwrap();
    let bytes = Bytes::from(s.bytes);
    let bufs: Vec<Bytes> = (0..bytes.len())
        .step_by(4 << 20)
        .map(|a| bytes.slice(a..(a + (4 << 20)).min(bytes.len())))
        .collect();
    let (mut bc, mut bd, mut bn) = (f64::MAX, f64::MAX, f64::MAX);
    for _ in 0..40 {
        let t = Instant::now();
        let mut a = 0;
        for b in &bufs {
            a ^= fpga_proto::crc::crc32c(b);
        }
        std::hint::black_box(a);
        bc = bc.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let mut d = fpga_proto::Decoder::new();
        let mut n = 0;
        for b in &bufs {
            d.feed(b.clone(), &mut |_| n += 1);
        }
        d.finish(&mut |_| n += 1);
        assert_eq!(n, s.packets.len());
        bd = bd.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let mut a = 0;
        for p in &s.packets {
            a ^= fpga_proto::crc::crc32c(&bytes[p.offset..p.offset + p.len]);
        }
        std::hint::black_box(a);
        bn = bn.min(t.elapsed().as_secs_f64());
    }
    let gb = |t: f64| bytes.len() as f64 / t / 1e9;
    println!(
        "rows {rows}: crc {:.2} GB/s, decode {:.2} GB/s, per-packet crc {:.2} GB/s, ratio {:.3}, overhead/packet {:.0} ns",
        gb(bc),
        gb(bd),
        gb(bn),
        bc / bd,
        (bd - bc) / s.packets.len() as f64 * 1e9
    );
}
