//! `mcam man --out DIR`: the manual pages, `mcam.1` and `mcam-VERB.1` for every verb, rendered
//! by clap_mangen from the clap definitions the command parses with.
//!
//! They are made by the built command rather than by a build script: a build script cannot see
//! the binary's own argument definitions, and the command's pages can then never disagree with
//! the command.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, CommandFactory};

/// Options of `mcam man`.
#[derive(Debug, Args)]
pub struct ManArgs {
    /// Folder to write the pages into (made if missing).
    #[arg(long)]
    out: PathBuf,
}

/// Run `mcam man`.
pub fn run(args: &ManArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot make {}", args.out.display()))?;
    let command = super::Cli::command().version(host::VERSION);
    let mut written = Vec::new();
    let mut page = |name: String, cmd: clap::Command| -> anyhow::Result<()> {
        let mut text = Vec::new();
        clap_mangen::Man::new(cmd).render(&mut text)?;
        let path = args.out.join(format!("{name}.1"));
        host::store::output::publish(&path, &text, host::store::output::Overwrite::Replace)
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
        Ok(())
    };
    page("mcam".into(), command.clone())?;
    for sub in command.get_subcommands() {
        // clap names commands by `&'static str` (without its `string` feature); a page's
        // name lives as long as this short process anyway.
        let name: &'static str = Box::leak(format!("mcam-{}", sub.get_name()).into_boxed_str());
        page(
            name.to_string(),
            sub.clone().name(name).version(host::VERSION),
        )?;
    }
    for p in &written {
        outln!("{}", p.display());
    }
    Ok(())
}
