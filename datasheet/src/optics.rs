//! The lenses and their mounting: finite-conjugate lenses of f = 26.23 mm at magnification
//! 1.1 / 9.6 (one 1.1 um sensor pixel sees 9.6 um of the object), 13.5 mm apart.
//!
//! Thin-lens conjugates: object distance `u = f (1 + 1/M)`, image distance `v = f (1 + M)`.

/// Effective focal length, mm.
pub const FOCAL_MM: f64 = 26.23;
/// Linear magnification, image over object: a 1.1 um pixel over the 9.6 um it sees.
pub const MAGNIFICATION: f64 = 1.1 / 9.6;
/// Camera pitch (centre to centre, both directions), mm.
pub const CAMERA_PITCH_MM: f64 = 13.5;
/// Depth of field (2 z_R, where the blur has grown by sqrt 2), mm: the paper's 9.4 mm.
pub const DEPTH_OF_FIELD_MM: f64 = 9.4;
/// In-focus blur of the lens in object space, the standard deviation of a Gaussian PSF, mm
/// (a full-pitch resolution of about 25 um).
pub const PSF_SIGMA_MM: f64 = 0.008;

/// Object distance, lens to focal plane, mm.
pub const fn object_distance_mm() -> f64 {
    FOCAL_MM * (1.0 + 1.0 / MAGNIFICATION)
}

/// Image distance, lens to sensor, mm.
pub const fn image_distance_mm() -> f64 {
    FOCAL_MM * (1.0 + MAGNIFICATION)
}

/// The object-plane size of a frame pixel that spans `downsample` sensor pixels, mm.
pub const fn object_pixel_mm(downsample: u32) -> f64 {
    downsample as f64 * crate::sensor::PIXEL_PITCH_MM / MAGNIFICATION
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conjugates() {
        assert!((object_distance_mm() - 255.146_364).abs() < 1e-5);
        assert!((image_distance_mm() - 29.235_520).abs() < 1e-5);
        assert!((object_pixel_mm(1) - 0.0096).abs() < 1e-15);
        assert!((object_pixel_mm(4) - 0.0384).abs() < 1e-15);
    }
}
