//! A verb's options from command-line words, through the verb's own clap parser: how Python
//! keywords and Rhai option maps reach `reconstruct`, `evaluate` and `track`, so that they
//! take and refuse exactly what the commands do.

use clap::{Args, FromArgMatches};

/// Parse `words` (`["--truth", "run.zarr", "--margin-mm=0.5"]`) as the options `T` of the
/// verb `verb`; the error is clap's message on one line, naming the option.
pub fn parse<T, I, S>(verb: &'static str, words: I) -> Result<T, String>
where
    T: Args + FromArgMatches,
    I: IntoIterator<Item = S>,
    S: Into<std::ffi::OsString> + Clone,
{
    let command = T::augment_args(clap::Command::new(verb).no_binary_name(true));
    let matches = command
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
    }
}
