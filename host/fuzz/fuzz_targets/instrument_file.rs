//! The instrument-file parser (`mcam import --instrument FILE`) on arbitrary text. Nothing may
//! panic, and whatever it accepts must be an instrument the reconstruction accepts too: one
//! that validates, one starting pose per camera, each within a mounted lens's range, and a
//! composite of a size that can be allocated.
#![no_main]

use std::path::Path;

use host::import::instrument_file::InstrumentDescription;
use libfuzzer_sys::fuzz_target;
use recon::calibration::check::{MAX_COMPOSITE_SIDE, check_camera};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(d) = InstrumentDescription::parse(text, Path::new("fuzz.toml")) else {
        return;
    };
    let ins = &d.instrument;
    ins.validate().expect("an accepted instrument file is a valid instrument");
    assert_eq!(d.initial.len(), ins.rows * ins.cols);
    for p in &d.initial {
        check_camera(p, ins.pitch_mm).expect("an accepted starting pose is a possible one");
    }
    let cameras: Vec<_> = d
        .initial
        .iter()
        .enumerate()
        .map(|(i, p)| recon::camera::Camera::new(*ins, i / ins.cols, i % ins.cols, *p))
        .collect();
    let canvas = recon::canvas::Canvas::covering(&cameras);
    assert!(
        (canvas.width as f64) <= 2.0 * MAX_COMPOSITE_SIDE
            && (canvas.height as f64) <= 2.0 * MAX_COMPOSITE_SIDE,
        "composite {}x{}",
        canvas.width,
        canvas.height
    );
});
