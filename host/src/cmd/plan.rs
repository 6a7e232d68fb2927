//! `mcam plan`: one mode's timing table, its register values and the I2C time to apply them.

use clap::Args;

use super::mode_args::ModeArgs;
use super::modes::table;

/// Options of `mcam plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    #[command(flatten)]
    mode: ModeArgs,
    /// Print JSON (the timing table, `registers` and `i2c_time_s`).
    #[arg(long)]
    json: bool,
}

/// Run `mcam plan`.
pub fn run(args: &PlanArgs) -> anyhow::Result<()> {
    if args.mode.is_empty() {
        anyhow::bail!("give --mode NAME, or the options of a custom mode (see `mcam plan --help`)");
    }
    let plan = args.mode.plan()?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&plan)?);
        return Ok(());
    }
    out!("{}", table(std::slice::from_ref(&plan)));
    outln!(
        "limited by {:?}; skew {:.1} us needs >= {:.3} ms; {} bytes per snapshot ({:.2} of {:.2} GB/s)",
        plan.limited_by,
        plan.skew_s * 1e6,
        plan.required_exposure_s * 1e3,
        plan.bytes_per_snapshot,
        plan.link_bytes_per_s_used / 1e9,
        plan.link_bytes_per_s / 1e9
    );
    outln!(
        "readout burst: {:.1} MB waits in the FPGA at the end of each readout, of {:.1} MB its FIFOs ({} rows a camera) and frame buffer ({} MiB) hold",
        plan.readout_hold_bytes / 1e6,
        plan.buffer_capacity_bytes / 1e6,
        plan.fifo_rows,
        plan.frame_buffer_bytes >> 20
    );
    outln!(
        "registers ({} writes, {:.4} ms on I2C at 100 kHz):",
        plan.registers.len(),
        plan.i2c_time_s * 1e3
    );
    for r in &plan.registers {
        outln!("  0x{:04X} {:<28} = {}", r.addr, r.name, r.value);
    }
    Ok(())
}
