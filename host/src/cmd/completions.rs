//! `mcam completions SHELL`: the shell's completion script for every verb and option, from the
//! same clap definitions the command parses with (never out of date).

use clap::{Args, CommandFactory};
use clap_complete::Shell;

/// Options of `mcam completions`.
#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell: bash, zsh, fish, elvish or powershell.
    #[arg(value_enum)]
    shell: Shell,
}

/// Run `mcam completions`.
pub fn run(args: &CompletionsArgs) -> anyhow::Result<()> {
    let mut command = super::Cli::command();
    let mut text = Vec::new();
    clap_complete::generate(args.shell, &mut command, "mcam", &mut text);
    out!("{}", String::from_utf8_lossy(&text));
    Ok(())
}
