//! A snapshot sink that fills the arrays of an acquisition in memory, laid out as a store's,
//! for `Instrument.acquire_arrays`: each camera frame's pixels are copied once, into place.

use std::sync::{Arc, Mutex};

use host::acquire::{AcquireStats, SinkError, Snapshot, SnapshotSink};

/// What an in-memory acquisition holds (row-major, snapshot first).
#[derive(Debug, Default)]
pub struct Arrays {
    /// Pixels, snapshot x image_y x image_x x y x x.
    pub pixels: Vec<u8>,
    /// Whether each camera frame arrived whole.
    pub complete: Vec<bool>,
    /// Each camera frame's start on the FPGA's clock (0 where none came).
    pub timestamp_cycles: Vec<u64>,
    /// The exposure each camera frame used, seconds (NaN where unknown).
    pub exposure_s: Vec<f64>,
    /// The analogue gain each camera frame used (NaN where unknown).
    pub analogue_gain: Vec<f64>,
    /// Each snapshot's sensor frame counter.
    pub frame_id: Vec<u64>,
    /// Snapshots written.
    pub written: usize,
}

/// Fills [`Arrays`] of a fixed size.
pub struct ArraySink {
    arrays: Arc<Mutex<Arrays>>,
    grid: (usize, usize),
    size: (usize, usize),
    capacity: usize,
}

impl ArraySink {
    /// Room for `snapshots` snapshots of `grid` (rows, columns) cameras of `size` (width,
    /// height) pixels.
    pub fn new(snapshots: usize, grid: (usize, usize), size: (usize, usize)) -> Self {
        let cams = grid.0 * grid.1;
        let frames = snapshots * cams;
        Self {
            arrays: Arc::new(Mutex::new(Arrays {
                pixels: vec![0; frames * size.0 * size.1],
                complete: vec![false; frames],
                timestamp_cycles: vec![0; frames],
                exposure_s: vec![f64::NAN; frames],
                analogue_gain: vec![f64::NAN; frames],
                frame_id: vec![0; snapshots],
                written: 0,
            })),
            grid,
            size,
            capacity: snapshots,
        }
    }

    /// A handle on the arrays (kept after the sink is consumed).
    pub fn arrays(&self) -> Arc<Mutex<Arrays>> {
        self.arrays.clone()
    }
}

impl SnapshotSink for ArraySink {
    fn write(&mut self, index: u64, s: &Snapshot) -> Result<(), SinkError> {
        let mut a = self.arrays.lock().unwrap_or_else(|p| p.into_inner());
        let i = usize::try_from(index).unwrap_or(usize::MAX);
        if i != a.written || i >= self.capacity {
            return Err(SinkError::msg(format!(
                "snapshot {index} arrived when {} of {} were written",
                a.written, self.capacity
            )));
        }
        let cams = self.grid.0 * self.grid.1;
        let (w, h) = self.size;
        for (c, f) in s.frames.iter().enumerate().take(cams) {
            let Some(f) = f else { continue };
            if usize::from(f.width) != w || usize::from(f.height) != h {
                return Err(SinkError::msg(format!(
                    "camera {c} of snapshot {index} sends {}x{} frames; the plan says {w}x{h}",
                    f.width, f.height
                )));
            }
            let k = i * cams + c;
            let at = k * w * h;
            if let Some(out) = a.pixels.get_mut(at..at + w * h) {
                f.copy_into(out);
            }
            a.complete[k] = f.is_complete();
            a.timestamp_cycles[k] = f.start_cycle.unwrap_or(0);
            if let Some(Some(used)) = s.settings.get(c) {
                a.exposure_s[k] = used.exposure_s;
                a.analogue_gain[k] = used.analogue_gain;
            }
        }
        a.frame_id[i] = u64::from(s.frame_id);
        a.written = i + 1;
        Ok(())
    }

    fn finish(&mut self, _: &AcquireStats) -> Result<(), SinkError> {
        Ok(())
    }
}
