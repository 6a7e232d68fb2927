//! `Instrument`: an open MCAM by address (`sim`, `sim:3x2`, `unix:PATH`, `serial:...`,
//! `usb:...`), with the calls of `mcam plan`, `apply` and `acquire`, and `modes()`, `plan()`.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use host::acquire::{self, AcquireOptions};
use host::device::Mcam;
use host::plan::custom::ModeOptions;
use host::store::output::Overwrite;
use host::store::{StoreConfig, ZarrSink};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};

use crate::memory::{ArraySink, Arrays};
use crate::{bad_option, failed, to_py};

/// A mode from `mode` and keyword changes (`crop`, `downsample`, `fps`, `exposure_ms`,
/// `overlap`, `gain`).
fn request(
    mode: Option<String>,
    changes: Option<&Bound<'_, PyDict>>,
) -> PyResult<host::plan::ModeRequest> {
    let mut options: ModeOptions = match changes {
        Some(d) => pythonize::depythonize(d.as_any())
            .map_err(|e| bad_option(format!("mode options: {e}")))?,
        None => ModeOptions::default(),
    };
    if mode.is_some() {
        options.mode = mode;
    }
    options.request().map_err(|e| bad_option(e.to_string()))
}

/// The preset modes' names, in the order of the paper's Table 1.
#[pyfunction]
pub fn modes() -> Vec<String> {
    host::plan::PRESETS.iter().map(|s| s.to_string()).collect()
}

/// The plan of a mode for the full 9x6 array, as a dict (nothing is written anywhere):
/// `plan("60fps")`, `plan("60fps", exposure_ms=2)`, `plan(crop="1024x768", downsample=2)`.
#[pyfunction]
#[pyo3(signature = (mode=None, **changes))]
pub fn plan<'py>(
    py: Python<'py>,
    mode: Option<String>,
    changes: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let p = host::plan::plan(&request(mode, changes)?).map_err(|e| bad_option(e.to_string()))?;
    to_py(py, &p)
}

/// An open MCAM (or its simulator).
///
/// `Instrument("sim")` opens the simulated 9x6 array, `Instrument("sim:3x2")` a smaller one;
/// `unix:PATH`, `serial:DEVICE`, `usb:BUS:ADDR` a real one (the addresses of `mcam --connect`).
#[pyclass(module = "mcam._mcam", unsendable)]
pub struct Instrument {
    mcam: Mcam,
}

impl Instrument {
    /// The plan of `mode` with `changes` for this instrument (refused: a `ValueError`).
    fn plan_of(
        &self,
        mode: Option<String>,
        changes: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<host::plan::Plan> {
        self.mcam
            .plan_for(&request(mode, changes)?)
            .map_err(|e| bad_option(host::error_chain(&e)))
    }
}

#[pymethods]
impl Instrument {
    /// Open the instrument at `address`.
    #[new]
    #[pyo3(signature = (address="sim"))]
    fn new(address: &str) -> PyResult<Self> {
        Mcam::open(address)
            .map(|mcam| Self { mcam })
            .map_err(|e| failed(&e))
    }

    /// The address it was opened with.
    #[getter]
    fn address(&self) -> String {
        self.mcam.uri().to_string()
    }

    /// The camera grid, (rows, columns).
    #[getter]
    fn grid(&self) -> (usize, usize) {
        self.mcam.grid()
    }

    /// The cameras present (indices, row by row).
    #[getter]
    fn present(&self) -> Vec<usize> {
        let mask = self.mcam.present();
        (0..64).filter(|c| mask >> c & 1 == 1).collect()
    }

    /// The plan applied last, as a dict (`None` before `apply`).
    #[getter]
    fn applied<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.mcam.plan().map(|p| to_py(py, p)).transpose()
    }

    /// The sensors' identity and the firmware's version.
    fn identify<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let identity = self.mcam.identify().map_err(|e| failed(&e))?;
        to_py(py, &identity)
    }

    /// The plan of a mode for this instrument (nothing applied).
    #[pyo3(signature = (mode=None, **changes))]
    fn plan<'py>(
        &self,
        py: Python<'py>,
        mode: Option<String>,
        changes: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let p = self.plan_of(mode, changes)?;
        to_py(py, &p)
    }

    /// Plan a mode for this instrument and apply it (every sensor's registers written over
    /// I2C); returns the plan.
    #[pyo3(signature = (mode=None, **changes))]
    fn apply<'py>(
        &mut self,
        py: Python<'py>,
        mode: Option<String>,
        changes: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let p = self.plan_of(mode, changes)?;
        self.mcam.apply(&p).map_err(|e| failed(&e))?;
        to_py(py, &p)
    }

    /// Change the applied mode's exposure (checked against its frame time); returns the plan.
    fn set_exposure_ms<'py>(&mut self, py: Python<'py>, ms: f64) -> PyResult<Bound<'py, PyAny>> {
        let p = self.mcam.set_exposure(ms * 1e-3).map_err(|e| failed(&e))?;
        to_py(py, &p)
    }

    /// Change the applied mode's analogue gain; returns the plan.
    fn set_gain<'py>(&mut self, py: Python<'py>, gain: f64) -> PyResult<Bound<'py, PyAny>> {
        let p = self.mcam.set_gain(gain).map_err(|e| failed(&e))?;
        to_py(py, &p)
    }

    /// Change exposure and gain so that both land in the same frame; returns the plan.
    fn set_exposure_and_gain<'py>(
        &mut self,
        py: Python<'py>,
        ms: f64,
        gain: f64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let p = self
            .mcam
            .set_exposure_and_gain(ms * 1e-3, gain)
            .map_err(|e| failed(&e))?;
        to_py(py, &p)
    }

    /// The firmware's counters (streaming, packets and bytes sent, rows dropped, FIFO
    /// overflows, I2C and CRC errors).
    fn counters<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = self.mcam.status().map_err(|e| failed(&e))?;
        let d = PyDict::new(py);
        for (k, v) in s.counters() {
            d.set_item(k, v)?;
        }
        Ok(d.into_any())
    }

    /// A CCS register (by its CCS name, e.g. `"coarse_integration_time"`) from every present
    /// sensor, as {camera: value}.
    fn read_register(&mut self, name: &str) -> PyResult<std::collections::BTreeMap<u8, u32>> {
        let Some(register) = ccs::by_name(name) else {
            return Err(bad_option(format!("no CCS register named `{name}`")));
        };
        let values = self.mcam.read_register(*register).map_err(|e| failed(&e))?;
        Ok(values.into_iter().collect())
    }

    /// Acquire `snapshots` snapshots in the applied mode into a new Zarr store at `store`
    /// (`force`: replace one); returns the account (complete and dropped frames, rates, start
    /// skew, warnings). The store is finished whatever happens, holding what arrived.
    /// `compress`: `"none"`, `"zstd"` or `"zstd:LEVEL"` for the raw frames.
    #[pyo3(signature = (snapshots, store, *, force=false, compress="none"))]
    fn acquire<'py>(
        &mut self,
        py: Python<'py>,
        snapshots: u64,
        store: PathBuf,
        force: bool,
        compress: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let compression = host::store::Compression::parse(compress).map_err(bad_option)?;
        if snapshots == 0 {
            return Err(bad_option("snapshots must be at least 1"));
        }
        let identity = self.mcam.identify().map_err(|e| failed(&e))?;
        let Some(plan) = self.mcam.plan().cloned() else {
            return Err(bad_option("no mode applied yet: call apply(...) first"));
        };
        let sink = ZarrSink::create(StoreConfig {
            overwrite: Overwrite::from_force(force),
            compression,
            ..StoreConfig::for_acquisition(store.clone(), &self.mcam, &identity, &plan)
        })
        .map_err(|e| failed(&e))?;
        let stats = run(&mut self.mcam, snapshots, Box::new(sink))?;
        let account = to_py(py, &stats)?;
        account.set_item("out", store)?;
        Ok(account)
    }

    /// Acquire `snapshots` snapshots in the applied mode into memory: a dict of numpy arrays
    /// laid out as a store's (`raw`: uint8 snapshot x image_y x image_x x y x x; `complete`,
    /// `timestamp_cycles`, `exposure_s`, `analogue_gain` per camera frame; `frame_id` per
    /// snapshot), the account (`account`), the plan (`plan`) and the timestamps' clock
    /// (`timestamp_hz`). Refused above `max_bytes` of pixels (acquire into a store instead).
    #[pyo3(signature = (snapshots, *, max_bytes=8 << 30))]
    fn acquire_arrays<'py>(
        &mut self,
        py: Python<'py>,
        snapshots: u64,
        max_bytes: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        if snapshots == 0 {
            return Err(bad_option("snapshots must be at least 1"));
        }
        let Some(plan) = self.mcam.plan().cloned() else {
            return Err(bad_option("no mode applied yet: call apply(...) first"));
        };
        let (rows, cols) = self.mcam.grid();
        let (w, h) = (plan.width as usize, plan.height as usize);
        let per_snapshot = (rows * cols * w * h) as u64;
        let bytes = per_snapshot.saturating_mul(snapshots);
        if bytes > max_bytes {
            return Err(bad_option(format!(
                "{snapshots} snapshots of {rows}x{cols} cameras at {w}x{h} are {:.1} GB, over \
                 max_bytes ({:.1} GB): acquire into a store (acquire(n, store=...)) or raise max_bytes",
                bytes as f64 / 1e9,
                max_bytes as f64 / 1e9
            )));
        }
        let sink = ArraySink::new(snapshots as usize, (rows, cols), (w, h));
        let arrays = sink.arrays();
        let stats = run(&mut self.mcam, snapshots, Box::new(sink))?;
        let Arrays {
            pixels,
            complete,
            timestamp_cycles,
            exposure_s,
            analogue_gain,
            frame_id,
            written,
            ..
        } = std::mem::take(&mut *arrays.lock().unwrap_or_else(|p| p.into_inner()));
        let n = written;
        let cams = rows * cols;
        let d = PyDict::new(py);
        let shape3 = [n, rows, cols];
        d.set_item(
            "raw",
            PyArray1::from_vec(py, truncated(pixels, n * cams * w * h))
                .reshape([n, rows, cols, h, w])?,
        )?;
        d.set_item(
            "complete",
            PyArray1::from_vec(py, truncated(complete, n * cams)).reshape(shape3)?,
        )?;
        d.set_item(
            "timestamp_cycles",
            PyArray1::from_vec(py, truncated(timestamp_cycles, n * cams)).reshape(shape3)?,
        )?;
        d.set_item(
            "exposure_s",
            PyArray1::from_vec(py, truncated(exposure_s, n * cams)).reshape(shape3)?,
        )?;
        d.set_item(
            "analogue_gain",
            PyArray1::from_vec(py, truncated(analogue_gain, n * cams)).reshape(shape3)?,
        )?;
        d.set_item("frame_id", PyArray1::from_vec(py, truncated(frame_id, n)))?;
        d.set_item("timestamp_hz", stats.timestamp_hz)?;
        d.set_item("account", to_py(py, &stats)?)?;
        d.set_item("plan", to_py(py, &plan)?)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let (rows, cols) = self.mcam.grid();
        let mode = self
            .mcam
            .plan()
            .map_or("no mode applied", |p| p.name.as_str());
        format!(
            "Instrument({:?}: {rows}x{cols} cameras, {} present, {mode})",
            self.mcam.uri(),
            self.mcam.present().count_ones()
        )
    }
}

/// The first `n` elements of `v` (an acquisition that ended early filled fewer snapshots).
fn truncated<T>(mut v: Vec<T>, n: usize) -> Vec<T> {
    v.truncate(n);
    v
}

/// Acquire into `sink`; a partial acquisition's error names how many snapshots it kept.
fn run(
    mcam: &mut Mcam,
    snapshots: u64,
    sink: Box<dyn acquire::SnapshotSink>,
) -> PyResult<acquire::AcquireStats> {
    let options = AcquireOptions {
        record_raw: None,
        progress: false,
        ctrl_c: false,
        clock: None,
    };
    match acquire::acquire(
        mcam,
        snapshots,
        sink,
        &options,
        Arc::new(AtomicBool::new(false)),
    ) {
        Ok(stats) => Ok(stats),
        Err(acquire::RunError::Partial { error, stats }) => {
            Err(crate::McamError::new_err(format!(
                "the acquisition failed after {} snapshots (what arrived is kept): {}",
                stats.snapshots,
                host::error_chain(&*error)
            )))
        }
        Err(e) => Err(failed(&e)),
    }
}
