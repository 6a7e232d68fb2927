//! The epi-illumination each camera's field gets, and how surfaces reflect it toward a camera.
//!
//! The MCAM lights reflective samples with planar arrays of white LEDs behind diffusers, set
//! between and beside the cameras: each camera's field is lit mostly by the panels next to it,
//! from off the optical axis, and unevenly (the paper: "illumination variation across the FOV
//! due to off-axis LED panel geometry and anisotropic, non-Lambertian reflections, causing
//! different amounts of light entering each camera"). The simulator models this per camera
//! ([`CameraLight`], seeded with the array in [`crate::optics::Array::new`], a property of the
//! instrument):
//!
//! - a **light direction** at the camera's field, 3 to 15 deg off the optical axis at a random
//!   azimuth (at the [`crate::optics::ArrayConfig`] defaults): Lambertian shading relative to an
//!   on-axis light, `n . l / n_z` (a constant `cos` of the angle, 0.97..1.0, on flat surfaces;
//!   relief shading on the animals' curved bodies);
//! - an **unevenness**: a Gaussian hotspot (sigma 12 mm) displaced toward the panel by up to
//!   8 mm, `1 - A + A exp(-d^2 / 2 w^2)` with `A` 0.06..0.16, so the light falls 5-15 % across
//!   a 1x field. Not a quadratic: a second-order gain polynomial cannot absorb it exactly;
//! - a **specular lobe** (Blinn-Phong, [`blinn_phong`]: the half vector between the light
//!   direction and the direction toward the viewing camera's lens) whose strength is the
//!   surface's [`Material`]: strong on the machined gauge-block tops, moderate on insects'
//!   cuticle, none on the paper target. Two cameras see the same point with different
//!   brightness, differently on different materials: no per-camera gain can absorb it.
//!
//! With the per-camera directions switched off, the specular lobe of every camera sees one
//! common light, [`COMMON_LIGHT`].
//!
//! A point seen by two cameras is lit, for each, by that camera's light (the panel nearest
//! each camera dominates its field; the simulator does not mix panels in the overlaps). The
//! scene's `[illumination]` switches decide which of these the renderer applies
//! ([`crate::scene::Illumination`]); transmission-lit scenes (a diffuse back-light seen
//! directly) use none of them.

use crate::optics::Rng;

/// Width (Gaussian sigma) of each camera's illumination hotspot, object space, mm.
pub const HOTSPOT_WIDTH_MM: f64 = 12.0;
/// How far the hotspot sits from the camera's axis, toward its panel, at the largest
/// off-axis angle of the default range (15 deg), mm (in proportion below it).
pub const HOTSPOT_OFFSET_MM: f64 = 8.0;

/// The light direction every camera's specular lobe sees when the scene switches the
/// per-camera directions off: 10 deg off-axis toward +x (an LED panel beside the cameras).
pub const COMMON_LIGHT: [f64; 3] = [0.173_648_177_666_930_35, 0.0, 0.984_807_753_012_208];

/// The epi-illumination at one camera's field.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CameraLight {
    /// Unit vector from the object toward the light (`z` up toward the cameras).
    pub direction: [f64; 3],
    /// Depth of the unevenness: the light is `1 - unevenness` far from the hotspot, 1 at it.
    pub unevenness: f64,
    /// The hotspot's centre relative to the camera's nominal axis, mm.
    pub hotspot_mm: [f64; 2],
}

impl Default for CameraLight {
    /// On-axis and even.
    fn default() -> Self {
        Self {
            direction: [0.0, 0.0, 1.0],
            unevenness: 0.0,
            hotspot_mm: [0.0, 0.0],
        }
    }
}

impl CameraLight {
    /// A camera's light drawn from `rng`: off-axis angle uniform in `off_axis_deg`, a random
    /// azimuth, unevenness uniform in `unevenness`, the hotspot displaced toward the light by
    /// [`HOTSPOT_OFFSET_MM`] per 15 deg. Always three draws.
    pub fn seeded(rng: &mut Rng, off_axis_deg: [f64; 2], unevenness: [f64; 2]) -> Self {
        let theta =
            (off_axis_deg[0] + rng.uniform() * (off_axis_deg[1] - off_axis_deg[0])).to_radians();
        let phi = rng.uniform() * std::f64::consts::TAU;
        let depth = unevenness[0] + rng.uniform() * (unevenness[1] - unevenness[0]);
        let (st, ct) = theta.sin_cos();
        let (sp, cp) = phi.sin_cos();
        let offset = HOTSPOT_OFFSET_MM * theta / 15f64.to_radians();
        Self {
            direction: [st * cp, st * sp, ct],
            unevenness: depth,
            hotspot_mm: [offset * cp, offset * sp],
        }
    }

    /// Angle of the light off the optical axis, degrees.
    pub fn off_axis_deg(&self) -> f64 {
        self.direction[2].clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Relative irradiance at object point `(x, y)` of the field of a camera whose nominal
    /// axis is at `center`: 1 at the hotspot, `1 - unevenness` far from it.
    pub fn unevenness_at(&self, center: [f64; 2], x: f64, y: f64) -> f64 {
        if self.unevenness == 0.0 {
            return 1.0;
        }
        let dx = x - center[0] - self.hotspot_mm[0];
        let dy = y - center[1] - self.hotspot_mm[1];
        let g = (-(dx * dx + dy * dy) / (2.0 * HOTSPOT_WIDTH_MM * HOTSPOT_WIDTH_MM)).exp();
        1.0 - self.unevenness + self.unevenness * g
    }
}

/// How a surface reflects beyond its (Lambertian) pattern.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Peak specular reflectance (at the half vector along the normal), in units of the
    /// illumination.
    pub specular: f64,
    /// Blinn-Phong exponent: the lobe's narrowness.
    pub shininess: f64,
}

impl Material {
    /// The paper calibration target: matte.
    pub const PAPER: Self = Self {
        specular: 0.0,
        shininess: 1.0,
    };
    /// A gauge block's machined top under diffused LED panels: a strong, broad lobe (the
    /// reflection of an extended panel), 0.3 at its peak, half of it 8.7 deg off the peak.
    pub const MACHINED_METAL: Self = Self {
        specular: 0.3,
        shininess: 60.0,
    };
    /// Insect cuticle (flies, ants): moderate and broader.
    pub const CUTICLE: Self = Self {
        specular: 0.12,
        shininess: 25.0,
    };
}

/// The Blinn-Phong lobe `(n . h)^shininess`, `h` the half vector of the unit vectors toward
/// the light and toward the viewer; 0 where either is below the surface.
pub fn blinn_phong(normal: [f64; 3], light: [f64; 3], view: [f64; 3], shininess: f64) -> f64 {
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    if dot(normal, light) <= 0.0 || dot(normal, view) <= 0.0 {
        return 0.0;
    }
    let h = [light[0] + view[0], light[1] + view[1], light[2] + view[2]];
    let norm = dot(h, h).sqrt();
    if norm == 0.0 {
        return 0.0;
    }
    let cos = (dot(normal, h) / norm).max(0.0);
    // The materials' exponents are whole numbers: repeated squaring, not libm's pow.
    if shininess.fract() == 0.0 && (0.0..=1024.0).contains(&shininess) {
        cos.powi(shininess as i32)
    } else {
        cos.powf(shininess)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_lights_are_off_axis_and_uneven_as_configured() {
        let mut rng = Rng::new(3);
        for _ in 0..200 {
            let l = CameraLight::seeded(&mut rng, [3.0, 15.0], [0.06, 0.16]);
            let n = l.direction.iter().map(|c| c * c).sum::<f64>().sqrt();
            assert!((n - 1.0).abs() < 1e-12);
            assert!(
                (3.0..=15.0).contains(&l.off_axis_deg()),
                "{}",
                l.off_axis_deg()
            );
            assert!((0.06..=0.16).contains(&l.unevenness));
            // 1 at the hotspot, lower away from it.
            let c = [1.0, 2.0];
            let at = l.unevenness_at(c, c[0] + l.hotspot_mm[0], c[1] + l.hotspot_mm[1]);
            assert!((at - 1.0).abs() < 1e-12);
            assert!(l.unevenness_at(c, 30.0, 2.0) < 1.0 - 0.5 * l.unevenness);
        }
        assert_eq!(
            CameraLight::default().unevenness_at([0.0, 0.0], 20.0, 5.0),
            1.0
        );
    }

    #[test]
    fn blinn_phong_peaks_at_the_mirror_direction() {
        let n = [0.0, 0.0, 1.0];
        let t = 10f64.to_radians();
        let l = [t.sin(), 0.0, t.cos()];
        let mirror = [-t.sin(), 0.0, t.cos()];
        assert!((blinn_phong(n, l, mirror, 60.0) - 1.0).abs() < 1e-12);
        let off = [0.0, 0.0, 1.0];
        let half = (t / 2.0).cos().powf(60.0);
        assert!((blinn_phong(n, l, off, 60.0) - half).abs() < 1e-12);
        assert_eq!(blinn_phong(n, [0.0, 0.0, -1.0], off, 60.0), 0.0);
        let c = COMMON_LIGHT;
        assert!(((c[0] * c[0] + c[2] * c[2]).sqrt() - 1.0).abs() < 1e-15);
        assert!((c[2].acos().to_degrees() - 10.0).abs() < 1e-12);
    }
}
