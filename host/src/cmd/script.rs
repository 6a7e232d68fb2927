//! `mcam script`: run an acquisition script (Rhai) against the same API as the CLI.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use host::script::{self, ScriptConfig};

/// Options of `mcam script`.
#[derive(Debug, Args)]
pub struct ScriptArgs {
    /// The script (`.rhai`).
    file: PathBuf,
    /// Directory for the stores the script names by relative path.
    #[arg(long, default_value = ".")]
    out_dir: PathBuf,
    /// A value the script reads with `arg(name, default)`; repeatable.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// Print what the script did as JSON.
    #[arg(long)]
    json: bool,
    /// Exit 0 even if an acquisition did not get every snapshot whole.
    #[arg(long)]
    allow_incomplete: bool,
}

/// Run `mcam script`.
pub fn run(args: &ScriptArgs) -> anyhow::Result<()> {
    let mut values = BTreeMap::new();
    for kv in &args.set {
        let (k, v) = kv
            .split_once('=')
            .with_context(|| format!("--set `{kv}` is not NAME=VALUE"))?;
        values.insert(k.to_string(), v.to_string());
    }
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("cannot create {}", args.out_dir.display()))?;
    let report = script::run(
        &args.file,
        &ScriptConfig {
            out_dir: args.out_dir.clone(),
            args: values,
            echo: (!args.json).then_some(print_log as fn(&str)),
        },
    )?;
    if args.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "log": report.log,
                "out": args.out_dir,
                "stores": report.stores,
                "incomplete": report.incomplete,
            }))?
        );
    }
    if !report.incomplete.is_empty() && !args.allow_incomplete {
        anyhow::bail!(
            "{} acquisition(s) incomplete (--allow-incomplete accepts that): {}",
            report.incomplete.len(),
            report.incomplete.join("; ")
        );
    }
    Ok(())
}

/// A script's log line, as it happens, on stderr (stdout carries the results).
fn print_log(line: &str) {
    eprintln!("{line}");
}
