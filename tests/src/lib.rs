//! Integration tests of the whole MCAM instrument in simulation live in `tests/tests/`; this
//! library is empty.
