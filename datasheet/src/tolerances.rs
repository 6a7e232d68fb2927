//! The mechanical tolerances of each camera's mounting, plus or minus: how far a real camera
//! may sit from its nominal pose. Calibration starts from the nominal pose and never leaves
//! these bounds.

/// Lens position across the optical axis (x and y), mm.
pub const LENS_XY_MM: f64 = 0.2;
/// Lens position along the optical axis, mm.
pub const LENS_Z_MM: f64 = 0.3;
/// Tilt of the optical axis (about x and about y), degrees.
pub const TILT_DEG: f64 = 0.15;
/// Rotation about the optical axis, degrees.
pub const ROTATION_DEG: f64 = 0.3;
/// Lens-to-sensor distance (the lens's focus), percent of nominal.
pub const IMAGE_DISTANCE_PCT: f64 = 0.3;
