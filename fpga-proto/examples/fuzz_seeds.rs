//! Write the `stream_decoder` fuzz target's seed inputs ([`fpga_proto::synth::fuzz_seeds`])
//! into `fpga-proto/fuzz/corpus/stream_decoder/`: `cargo run -p fpga-proto --example
//! fuzz_seeds`. The test `fuzz_seeds_are_the_corpus` checks the files against them.

use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/stream_decoder");
    std::fs::create_dir_all(&dir)?;
    for (name, bytes) in fpga_proto::synth::fuzz_seeds()? {
        let path = dir.join(name);
        std::fs::write(&path, &bytes)?;
        println!("{} ({} bytes)", path.display(), bytes.len());
    }
    Ok(())
}
