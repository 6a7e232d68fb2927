//! The frame-list argument shared by verbs: `A..B` (half open) or `a,b,c`.

/// Parse `s`, the value of `flag` (named in the errors).
pub fn parse_frames(s: &str, flag: &str) -> anyhow::Result<Vec<u64>> {
    Ok(host::reconstruction::options::parse_frames(s, flag)?)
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
