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

/// The timing-table row of a plan as printed by `modes` and `plan`.
pub fn table(plans: &[Plan]) -> String {
    let mut s = format!(
        "{:<8} {:>3} {:>11} {:>8} {:>9} {:>8} {:>10} {:>10} {:>8} {:>8} {:>13}\n",
        "mode",
        "ds",
        "output WxH",
        "fps",
        "exposure",
        "line",
        "sensor-fps",
        "link-fps",
        "overlap",
        "raw",
        "composite WxH"
    );
    for p in plans {
        s.push_str(&format!(
            "{:<8} {:>2}x {:>11} {:>8.2} {:>6.3} ms {:>5.2} us {:>10.2} {:>10.2} {:>7.2}% {:>3.2} GP/s {:>13}\n",
            p.name,
            p.downsample,
            format!("{}x{}", p.width, p.height),
            p.fps,
            p.exposure_s * 1e3,
            p.line_time_s * 1e6,
            p.sensor_limited_fps,
            p.link_limited_fps,
            p.exposure_overlap * 100.0,
            p.raw_pixel_rate / 1e9,
            format!("{}x{}", p.composite_width, p.composite_height),
        ));
    }
    s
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
