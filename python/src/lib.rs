//! `mcam._mcam`: the MCAM host library as a Python extension module, wrapped by the pure-Python
//! package `mcam` (python/mcam), which adds xarray datasets, progress bars and useq-schema
//! plans. Everything here is a thin layer over the `host` crate, the same calls the `mcam`
//! command makes:
//!
//! - `instrument`: `Instrument`, an open MCAM (or its simulator) by address: identify, plan,
//!   apply, change exposure and gain, counters, registers, acquisitions into a Zarr store or
//!   into numpy arrays.
//! - `analysis`: `calibrate`, `reconstruct`, `evaluate` and `track` (the last three with
//!   their keyword options parsed by the commands' own parsers).
//!
//! Errors: a failure of the instrument, a store or a computation raises `mcam.McamError` with
//! the whole chain of causes on one line (as the command prints it); an option the call cannot
//! use raises `ValueError` naming it.

use pyo3::prelude::*;
use serde::Serialize;

mod analysis;
mod instrument;
mod memory;

pyo3::create_exception!(
    _mcam,
    McamError,
    pyo3::exceptions::PyException,
    "An MCAM operation failed; the message names what failed and why, cause after cause."
);

/// `e` and its causes as a `McamError`.
pub(crate) fn failed(e: &dyn std::error::Error) -> PyErr {
    McamError::new_err(host::error_chain(e))
}

/// A `ValueError` saying what is wrong with an option.
pub(crate) fn bad_option(message: impl Into<String>) -> PyErr {
    pyo3::exceptions::PyValueError::new_err(message.into())
}

/// `value` as Python objects (dicts, lists, numbers, strings, `None`).
pub(crate) fn to_py<'py, T: Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, value).map_err(|e| McamError::new_err(e.to_string()))
}

/// The extension module.
#[pymodule]
fn _mcam(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("McamError", m.py().get_type::<McamError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("build", host::VERSION)?;
    m.add_class::<instrument::Instrument>()?;
    m.add_function(wrap_pyfunction!(instrument::modes, m)?)?;
    m.add_function(wrap_pyfunction!(instrument::plan, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::reconstruct_help, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::evaluate_help, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::track, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::track_help, m)?)?;
    Ok(())
}
