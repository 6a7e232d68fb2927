//! The calibration reader (`mcam reconstruct --calibration calib.json`) on arbitrary text.
//! Nothing may panic; a calibration it accepts writes back to text it accepts again, and the
//! composite the reconstruction would size from it can be allocated.
#![no_main]

use libfuzzer_sys::fuzz_target;
use recon::calibration::Calibration;
use recon::calibration::check::MAX_COMPOSITE_SIDE;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cal) = Calibration::parse(text) else {
        return;
    };
    let again = serde_json::to_string(&cal).expect("an accepted calibration writes");
    Calibration::parse(&again).expect("what was accepted is accepted again");
    let canvas = recon::canvas::Canvas::covering(&cal.cameras());
    assert!(
        (canvas.width as f64) <= 2.0 * MAX_COMPOSITE_SIDE
            && (canvas.height as f64) <= 2.0 * MAX_COMPOSITE_SIDE,
        "composite {}x{}",
        canvas.width,
        canvas.height
    );
});
