//! A verb's options from command-line words, through the verb's own clap parser: how Python
//! keywords and Rhai option maps reach `reconstruct`, `evaluate` and `track`, so that they
//! take and refuse exactly what the commands do.

use clap::{Args, FromArgMatches};

/// Parse `words` (`["--truth", "run.zarr", "--margin-mm=0.5"]`) as the options `T` of the
/// verb `verb`; the error is clap's message on one line, naming the option.
///
/// `--NAME=false` is how a keyword set to `False` arrives: dropped where `NAME` is one of the
/// verb's flags (it is off unless given), and refused by clap, naming it, where the verb has
/// no such flag, so that a misspelt or outdated option is never ignored in silence.
pub fn parse<T, I, S>(verb: &'static str, words: I) -> Result<T, String>
where
    T: Args + FromArgMatches,
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let command = T::augment_args(
        clap::Command::new(verb)
            .no_binary_name(true)
            .disable_help_flag(true),
    );
    let is_flag = |name: &str| {
        command.get_arguments().any(|a| {
            a.get_long() == Some(name) && matches!(a.get_action(), clap::ArgAction::SetTrue)
        })
    };
    let words: Vec<String> = words
        .into_iter()
        .map(|w| w.as_ref().to_string())
        .filter(|w| {
            let off = w.strip_prefix("--").and_then(|w| w.strip_suffix("=false"));
            !off.is_some_and(is_flag)
        })
        .collect();
    let matches = command
        .clone()
        .try_get_matches_from(words)
        .map_err(|e| one_line(&e.to_string()))?;
    T::from_arg_matches(&matches).map_err(|e| one_line(&e.to_string()))
}

/// A clap message without its usage and help hints (for a terminal), on one line.
fn one_line(message: &str) -> String {
    let words: Vec<&str> = message
        .lines()
        .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    let line = words.join(" ");
    line.strip_prefix("error: ").unwrap_or(&line).to_string()
}

#[cfg(test)]
mod tests {
    /// Options of a made-up verb.
    #[derive(Debug, clap::Args)]
    struct Options {
        /// A length.
        #[arg(long, default_value_t = 1.0)]
        length_mm: f64,
        /// A flag.
        #[arg(long)]
        quiet: bool,
    }

    #[test]
    fn words_parse_as_the_verb_s_options_and_errors_name_them() {
        let o: Options = super::parse("verb", ["--length-mm=2.5", "--quiet"]).unwrap();
        assert!(o.length_mm == 2.5 && o.quiet);
        let e = super::parse::<Options, _, _>("verb", ["--speed=2"]).unwrap_err();
        assert!(
            e.contains("--speed") && !e.contains('\n') && !e.contains("Usage"),
            "{e}"
        );
        let e = super::parse::<Options, _, _>("verb", ["--length-mm=x"]).unwrap_err();
        assert!(e.contains("--length-mm"), "{e}");
        // False: a known flag left off; an unknown one refused by name, never ignored.
        let o: Options = super::parse("verb", ["--quiet=false"]).unwrap();
        assert!(!o.quiet);
        let e = super::parse::<Options, _, _>("verb", ["--loud=false"]).unwrap_err();
        assert!(e.contains("--loud"), "{e}");
        // Asking for help is an unknown option here, not an empty error.
        let e = super::parse::<Options, _, _>("verb", ["--help"]).unwrap_err();
        assert!(e.contains("--help"), "{e}");
    }
}
