//! The frame-list argument shared by verbs: `A..B` (half open) or `a,b,c`.

use anyhow::{Context, bail};

/// Parse `s`, the value of `flag` (named in the errors).
pub fn parse_frames(s: &str, flag: &str) -> anyhow::Result<Vec<u64>> {
    if let Some((a, b)) = s.split_once("..") {
        let a: u64 = a
            .trim()
            .parse()
            .with_context(|| format!("`{a}` in {flag} is not a frame number"))?;
        let b: u64 = b
            .trim()
            .parse()
            .with_context(|| format!("`{b}` in {flag} is not a frame number"))?;
        if b <= a {
            bail!("{flag} {s} is empty");
        }
        return Ok((a..b).collect());
    }
    s.split(',')
        .map(|f| {
            f.trim()
                .parse()
                .with_context(|| format!("`{f}` in {flag} is not a frame number"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::parse_frames;

    #[test]
    fn ranges_and_lists() {
        assert_eq!(parse_frames("2..5", "--f").unwrap(), vec![2, 3, 4]);
        assert_eq!(parse_frames("7, 1,3", "--f").unwrap(), vec![7, 1, 3]);
        let e = parse_frames("3..3", "--frames").unwrap_err().to_string();
        assert_eq!(e, "--frames 3..3 is empty");
        let e = parse_frames("1,x", "--frames").unwrap_err().to_string();
        assert!(e.contains("`x` in --frames"), "{e}");
    }
}
