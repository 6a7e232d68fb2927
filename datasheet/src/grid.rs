//! The camera grid: 9 rows (along object y, the sensors' short axis) by 6 columns (along
//! object x), and the `ROWSxCOLS` notation command lines and addresses write a grid in.
//! Sub-grids (a 2x3 corner, say) are read out of the same array.

use core::fmt;

/// Rows of cameras.
pub const ROWS: usize = 9;
/// Columns of cameras.
pub const COLS: usize = 6;
/// The whole array, `(rows, cols)`.
pub const GRID: (usize, usize) = (ROWS, COLS);
/// Cameras in the whole array.
pub const CAMERAS: usize = ROWS * COLS;

/// Whether a `(rows, cols)` grid of cameras fits the array: 1 to 9 rows, 1 to 6 columns.
pub const fn fits((rows, cols): (usize, usize)) -> bool {
    rows >= 1 && rows <= ROWS && cols >= 1 && cols <= COLS
}

/// Why a grid's text is not `ROWSxCOLS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridError {
    /// No `x` between the two numbers.
    NoSeparator,
    /// The rows are not a whole number.
    Rows,
    /// The columns are not a whole number.
    Cols,
}

impl fmt::Display for GridError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoSeparator => write!(f, "expected ROWSxCOLS, such as 9x6"),
            Self::Rows => write!(f, "the rows (before the x) are not a number of cameras"),
            Self::Cols => write!(f, "the columns (after the x) are not a number of cameras"),
        }
    }
}

impl core::error::Error for GridError {}

/// Parse a grid written `ROWSxCOLS` (`2x3`; spaces around the numbers are allowed). Whether it
/// [`fits`] the array is the caller's question: a simulator may model a smaller or larger one.
pub fn parse(s: &str) -> Result<(usize, usize), GridError> {
    let (r, c) = s.split_once('x').ok_or(GridError::NoSeparator)?;
    let rows = r.trim().parse::<usize>().map_err(|_| GridError::Rows)?;
    let cols = c.trim().parse::<usize>().map_err(|_| GridError::Cols)?;
    Ok((rows, cols))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_parse_and_fit() {
        assert_eq!(parse("9x6"), Ok(GRID));
        assert_eq!(parse(" 2 x 3 "), Ok((2, 3)));
        assert_eq!(parse("2,3"), Err(GridError::NoSeparator));
        assert_eq!(parse("ax3"), Err(GridError::Rows));
        assert_eq!(parse("2x-3"), Err(GridError::Cols));
        assert!(fits((9, 6)) && fits((1, 1)));
        assert!(!fits((10, 6)) && !fits((9, 7)) && !fits((0, 3)) && !fits((3, 0)));
        assert_eq!(CAMERAS, 54);
    }
}
