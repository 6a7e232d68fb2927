//! `mcam modes`: the presets as a table (or JSON).

use clap::Args;
use host::plan::{self, Plan};

/// Options of `mcam modes`.
#[derive(Debug, Args)]
pub struct ModesArgs {
    /// Print a JSON array instead of the table.
    #[arg(long)]
    json: bool,
}

/// The timing table of plans as printed by `modes` and `plan`.
pub fn table(plans: &[Plan]) -> String {
    let mut t = super::out::table([
        "mode",
        "ds",
        "output WxH",
        "fps",
        "exposure ms",
        "line us",
        "sensor fps",
        "link fps",
        "overlap %",
        "raw GP/s",
        "composite WxH",
    ]);
    for p in plans {
        t.add_row([
            p.name.clone(),
            format!("{}x", p.downsample),
            format!("{}x{}", p.width, p.height),
            format!("{:.2}", p.fps),
            format!("{:.3}", p.exposure_s * 1e3),
            format!("{:.2}", p.line_time_s * 1e6),
            format!("{:.2}", p.sensor_limited_fps),
            format!("{:.2}", p.link_limited_fps),
            format!("{:.2}", p.exposure_overlap * 100.0),
            format!("{:.2}", p.raw_pixel_rate / 1e9),
            format!("{}x{}", p.composite_width, p.composite_height),
        ]);
    }
    format!("{t}\n")
}

/// Run `mcam modes`.
pub fn run(args: &ModesArgs) -> anyhow::Result<()> {
    let plans = plan::PRESETS
        .iter()
        .map(|n| plan::preset(n))
        .collect::<Result<Vec<_>, _>>()?;
    if args.json {
        let rows: Vec<serde_json::Value> = plans
            .iter()
            .map(|p| {
                let mut v = serde_json::to_value(p).unwrap_or_default();
                if let Some(o) = v.as_object_mut() {
                    o.remove("registers");
                }
                v
            })
            .collect();
        outln!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        out!("{}", table(&plans));
        outln!(
            "(54 cameras, link {:.2} GB/s, {} % exposure overlap; `mcam plan --mode NAME` for registers)",
            plan::DEFAULT_LINK_BYTES_PER_S / 1e9,
            plan::DEFAULT_OVERLAP * 100.0
        );
    }
    Ok(())
}
