//! The closed choices of the command line (the library's: [`host::reconstruction::choices`]).

pub use host::reconstruction::choices::*;
