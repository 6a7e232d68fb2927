//! Scenes: what the array looks at, with its ground truth, described in TOML.
//!
//! ```toml
//! name = "gauge-blocks"
//! seed = 7                      # pattern and motion seed
//!
//! [surface]                     # the flat target, on the focal plane unless raised
//! pattern = "noise"             # "noise" (random speckle, for registration) or "uniform"
//! feature_mm = 0.08             # size of the finest pattern features
//! contrast = 0.8                # 0..1
//! brightness = 0.55             # mean reflectance (or transmittance)
//! height_mm = 0.0               # raised on a stage, -10..10 mm (a second calibration height)
//!
//! [illumination]
//! mode = "reflection"           # or "transmission" (light from below, organisms dark)
//! level = 1.0                   # 1.0: brightness 0.5 fills half the well at 20 ms
//! falloff = 0.15                # illumination drop at 60 mm from the centre (uneven lighting)
//! # Reflection only (see `lighting`); each camera's values are the instrument's, seeded with
//! # the array (optics::ArrayConfig), these switches say whether the renderer applies them:
//! per_camera_direction = true   # each camera's field lit from 3..15 deg off-axis
//! per_camera_unevenness = true  # a per-camera hotspot: 5-15 % across a field, not quadratic
//! specular = true               # Blinn-Phong lobe toward the viewing camera: gauge-block
//! #                               tops 0.3 (exponent 60), insects 0.12 (25), paper target none
//! specular_scale = 1.0          # multiplies every material's lobe, 0..4
//!
//! [optics]                      # the real lens beyond the ideal model (optics::LensErrors)
//! tangential_distortion = true  # decentering p1, p2: ~1.8 array px at the worst corner
//! radial_k3 = true              # sixth-order radial k3: ~0.7 array px at the worst corner
//! sensor_tilt = true            # sensor tilted ~0.2 deg: ~0.9 px keystone, focus tilts ~0.9 mm
//! defocus = true                # blur growing away from focus (DOF 9.4 mm); off: in focus
//!
//! [[blocks]]                    # gauge blocks: raised rectangles, patterned on top, 25 % brighter
//! center_mm = [-20.0, 0.0]
//! size_mm = [9.0, 9.0]
//! height_mm = 1.000
//!
//! [water]                       # optional: an arena filled to this depth (zebrafish)
//! depth_mm = 2.3
//!
//! [[organisms]]                 # optional: moving animals
//! kind = "zebrafish"            # "zebrafish", "fly" or "ant"
//! start_mm = [0.0, 5.0]         # body centre at t = 0
//! heading_deg = 30.0            # direction of travel at t = 0 (0 = +x)
//! speed_mm_s = 8.0
//! turn_deg_s = 20.0             # constant turning rate
//! length_mm = 4.0
//! width_mm = 0.8
//! thickness_mm = 0.6
//! start_height_mm = 0.3         # height of the body's underside at t = 0
//! rise_mm_s = 0.5               # zebrafish rise toward the surface (to depth - thickness)
//! meander_mm = 0.5              # seeded sideways meander about that path (crossings), mm
//! meander_period_s = 3.0        # its longest period
//! pitch_deg = 30.0              # largest elevation, where the floor and the surface allow it
//! pitch_period_s = 4.0
//! vergence_deg = [20.0, 60.0]   # zebrafish eye vergence, swinging between the two
//! vergence_period_s = 2.5
//! ```
//!
//! Everything has a default except `name`; unknown keys are errors. Every effect above is on
//! unless switched off; with all of `[optics]` but `defocus` and the three lighting switches
//! off, a scene renders exactly as the ideal model (pose, `k1`, `k2`, Lambertian) does. Ground truth: [`Scene::height`]
//! (top surface height at a point and time, mm), [`Scene::organisms_at`] (each organism's position,
//! heading, height, elevation and eyes over time; motion in [`crate::organism`]), [`Scene::height_map`] (a sampled grid).
//!
//! One file, long: the scene format and its evaluation (surfaces, procedural texture, organisms) are read together by the renderer and by the ground truth.

use serde::Deserialize;

use crate::lighting::{COMMON_LIGHT, Material, blinn_phong};
use crate::optics::{Camera, Effects, mix};
pub use crate::organism::{Organism, OrganismKind, OrganismState};
use crate::organism::{body_at, body_slope};

/// The built-in scenes, by name.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "calibration-target",
        include_str!("../scenes/calibration-target.toml"),
    ),
    (
        "calibration-target-raised",
        include_str!("../scenes/calibration-target-raised.toml"),
    ),
    ("gauge-blocks", include_str!("../scenes/gauge-blocks.toml")),
    ("zebrafish", include_str!("../scenes/zebrafish.toml")),
    (
        "zebrafish-tracking",
        include_str!("../scenes/zebrafish-tracking.toml"),
    ),
    ("flies", include_str!("../scenes/flies.toml")),
    (
        "flies-tracking",
        include_str!("../scenes/flies-tracking.toml"),
    ),
    ("ants", include_str!("../scenes/ants.toml")),
];

/// Why a scene could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// Not valid TOML, or not this format.
    #[error("scene {source_name}: {message}")]
    Parse {
        /// File name or preset.
        source_name: String,
        /// The parser's message (it names the line and key).
        message: String,
    },
    /// A value out of range.
    #[error("scene {source_name}: {message}")]
    Invalid {
        /// File name or preset.
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// Neither a preset nor a readable file.
    #[error(
        "no scene preset or file named `{0}` (presets: calibration-target, calibration-target-raised, gauge-blocks, zebrafish, flies, ants)"
    )]
    NotFound(String),
}

/// Target pattern.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Pattern {
    /// Random multi-scale speckle.
    #[default]
    Noise,
    /// Plain.
    Uniform,
}

/// The flat target.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Surface {
    /// Pattern.
    pub pattern: Pattern,
    /// Finest feature size, mm.
    pub feature_mm: f64,
    /// Pattern contrast, 0..1.
    pub contrast: f64,
    /// Mean reflectance or transmittance.
    pub brightness: f64,
    /// Height of the surface above the focal plane, mm (a target raised on a stage: 0 unless
    /// moved). Blocks and organisms stand on the focal plane's heights as given.
    pub height_mm: f64,
}

impl Default for Surface {
    fn default() -> Self {
        Self {
            pattern: Pattern::Noise,
            feature_mm: 0.08,
            contrast: 0.8,
            brightness: 0.55,
            height_mm: 0.0,
        }
    }
}

/// Lighting geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LightMode {
    /// Light from above; the target and animals reflect.
    #[default]
    Reflection,
    /// Light from below through the arena; animals absorb.
    Transmission,
}

/// Illumination.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Illumination {
    /// Reflection or transmission.
    pub mode: LightMode,
    /// Overall level.
    pub level: f64,
    /// Fractional drop at 60 mm from the centre.
    pub falloff: f64,
    /// Light each camera's field from its own direction (reflection only); off, every camera's
    /// specular lobe sees one common light ([`crate::lighting::COMMON_LIGHT`]) and flat
    /// surfaces are shaded as under the on-axis light.
    pub per_camera_direction: bool,
    /// Each camera's own uneven illumination (reflection only).
    pub per_camera_unevenness: bool,
    /// View-dependent specular reflection (reflection only).
    pub specular: bool,
    /// Factor on every material's specular lobe, 0..4.
    pub specular_scale: f64,
}

impl Default for Illumination {
    fn default() -> Self {
        Self {
            mode: LightMode::Reflection,
            level: 1.0,
            falloff: 0.15,
            per_camera_direction: true,
            per_camera_unevenness: true,
            specular: true,
            specular_scale: 1.0,
        }
    }
}

/// Which of the real lens's effects the renderer applies (the cameras' values are the
/// instrument's, [`crate::optics::LensErrors`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Optics {
    /// Decentering distortion `p1`, `p2`.
    pub tangential_distortion: bool,
    /// The sixth-order radial term `k3`.
    pub radial_k3: bool,
    /// The sensor's tilt against the lens (keystone; focus varies across the field).
    pub sensor_tilt: bool,
    /// Blur growing away from the plane of focus ([`crate::optics::blur_sigma_mm`], the paper's
    /// 9.4 mm depth of field); off, everything is as sharp as the focal plane.
    pub defocus: bool,
}

impl Default for Optics {
    fn default() -> Self {
        Self {
            tangential_distortion: true,
            radial_k3: true,
            sensor_tilt: true,
            defocus: true,
        }
    }
}

impl Optics {
    /// The projection effects these switches select.
    pub fn effects(&self) -> Effects {
        Effects {
            tangential: self.tangential_distortion,
            radial_k3: self.radial_k3,
            sensor_tilt: self.sensor_tilt,
        }
    }
}

/// What a point of the scene is, before the light and the camera: its colour (reflectance or
/// transmittance), the illumination there, the surface's slope and its material.
#[derive(Debug, Clone, Copy)]
struct Shade {
    albedo: [f64; 3],
    light: f64,
    slope: [f64; 2],
    material: Material,
}

/// A gauge block.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Block {
    /// Centre, mm.
    pub center_mm: [f64; 2],
    /// Width and depth, mm.
    pub size_mm: [f64; 2],
    /// Height, mm.
    pub height_mm: f64,
}

/// An arena filled with water.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Water {
    /// Water depth, mm.
    pub depth_mm: f64,
}

/// A scene.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Name.
    pub name: String,
    /// Seed of the pattern.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Target.
    #[serde(default)]
    pub surface: Surface,
    /// Lighting.
    #[serde(default)]
    pub illumination: Illumination,
    /// The real lens's effects.
    #[serde(default)]
    pub optics: Optics,
    /// Gauge blocks.
    #[serde(default)]
    pub blocks: Vec<Block>,
    /// Water.
    #[serde(default)]
    pub water: Option<Water>,
    /// Animals.
    #[serde(default)]
    pub organisms: Vec<Organism>,
}

fn default_seed() -> u64 {
    1
}

impl Scene {
    /// Parse a scene from TOML text; `source_name` names it in errors.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self, SceneError> {
        let scene: Self = toml::from_str(text).map_err(|e| SceneError::Parse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        scene.validate(source_name)?;
        Ok(scene)
    }

    /// A preset by name, or a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Self, SceneError> {
        if let Some((_, text)) = PRESETS.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_toml(text, name_or_path);
        }
        let text = std::fs::read_to_string(name_or_path)
            .map_err(|_| SceneError::NotFound(name_or_path.to_string()))?;
        Self::from_toml(&text, name_or_path)
    }

    fn validate(&self, source_name: &str) -> Result<(), SceneError> {
        let bad = |message: String| {
            Err(SceneError::Invalid {
                source_name: source_name.to_string(),
                message,
            })
        };
        let s = &self.surface;
        if !(s.feature_mm > 0.0 && s.feature_mm.is_finite()) {
            return bad(format!(
                "surface.feature_mm must be positive, got {}",
                s.feature_mm
            ));
        }
        if !(0.0..=1.0).contains(&s.contrast) || !(0.0..=1.0).contains(&s.brightness) {
            return bad("surface.contrast and surface.brightness must be within 0..1".into());
        }
        if !(s.height_mm.is_finite() && s.height_mm.abs() <= 10.0) {
            return bad(format!(
                "surface.height_mm must be within -10..10 mm, got {}",
                s.height_mm
            ));
        }
        if !(self.illumination.level >= 0.0 && self.illumination.level.is_finite()) {
            return bad(format!(
                "illumination.level must be >= 0, got {}",
                self.illumination.level
            ));
        }
        if !(0.0..=4.0).contains(&self.illumination.specular_scale) {
            return bad(format!(
                "illumination.specular_scale must be within 0..4, got {}",
                self.illumination.specular_scale
            ));
        }
        for (i, b) in self.blocks.iter().enumerate() {
            if !(b.size_mm[0] > 0.0
                && b.size_mm[1] > 0.0
                && b.height_mm >= 0.0
                && b.height_mm < 20.0)
            {
                return bad(format!(
                    "blocks[{i}]: size must be positive and height within 0..20 mm"
                ));
            }
        }
        for (i, o) in self.organisms.iter().enumerate() {
            if let Err(message) = o.check() {
                return bad(format!("organisms[{i}]: {message}"));
            }
        }
        Ok(())
    }

    /// Each organism's state at time `t` (seconds).
    pub fn organisms_at(&self, t: f64) -> Vec<OrganismState> {
        (0..self.organisms.len())
            .filter_map(|i| self.organism_at(i, t))
            .collect()
    }

    /// Organism `i`'s state at time `t` (seconds); `None` if there is no organism `i`.
    pub fn organism_at(&self, i: usize, t: f64) -> Option<OrganismState> {
        let o = self.organisms.get(i)?;
        let seed = mix(self.seed ^ (i as u64 + 1).wrapping_mul(0xA076_1D64_78BD_642F));
        Some(crate::organism::state(
            o,
            seed,
            self.water.as_ref().map(|w| w.depth_mm),
            t,
        ))
    }

    /// Organism `i` as a rolling-shutter camera saw it: the camera exposed the scene point
    /// `[x, y, h]` at `exposed_at(point)` (`None`: outside its field). From `t0`, the instant
    /// at which the camera exposed the organism's centre, found by following it (three
    /// rounds: the organism moves little within a frame), and its state then; `None` where
    /// the camera did not see its centre.
    pub fn organism_seen(
        &self,
        i: usize,
        t0: f64,
        exposed_at: impl Fn([f64; 3]) -> Option<f64>,
    ) -> Option<(f64, OrganismState)> {
        let mut t = t0;
        for _ in 0..3 {
            let st = self.organism_at(i, t)?;
            let mid = (st.height_mm + self.organisms[i].thickness_mm / 2.0).max(0.0);
            t = exposed_at([st.position_mm[0], st.position_mm[1], mid])?;
        }
        Some((t, self.organism_at(i, t)?))
    }

    /// Top-surface height at `(x, y)` and time `t`, mm: the ground truth height map.
    pub fn height(&self, x: f64, y: f64, t: f64) -> f64 {
        self.at(t).height(x, y)
    }

    /// The scene frozen at time `t`: where every organism is then, worked out once, for the
    /// many height and light lookups of one row.
    pub fn at(&self, t: f64) -> SceneAt<'_> {
        SceneAt {
            scene: self,
            t,
            states: self.organisms_at(t),
            cache: NoiseCache::default(),
        }
    }

    /// Height of the static scene (blocks only).
    pub fn block_height(&self, x: f64, y: f64) -> f64 {
        self.blocks
            .iter()
            .filter(|b| {
                (x - b.center_mm[0]).abs() <= b.size_mm[0] / 2.0
                    && (y - b.center_mm[1]).abs() <= b.size_mm[1] / 2.0
            })
            .map(|b| b.height_mm)
            .fold(self.surface.height_mm, f64::max)
    }

    /// Sampled height map over `[x0, x0 + nx step) x [y0, y0 + ny step)` at time `t`.
    pub fn height_map(
        &self,
        origin: [f64; 2],
        step_mm: f64,
        nx: usize,
        ny: usize,
        t: f64,
    ) -> Vec<f32> {
        let at = self.at(t);
        let mut out = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                out.push(at.height(
                    origin[0] + i as f64 * step_mm,
                    origin[1] + j as f64 * step_mm,
                ) as f32);
            }
        }
        out
    }

    /// Light reaching the sensor from object point `(x, y)` at height `h` and time `t`, RGB
    /// in units of the illumination (0..~1), seen through a blur of `sigma_mm`: the Lambertian
    /// value under on-axis, even light, the same for every camera (the ideal model's scene).
    /// The renderer uses [`Scene::radiance_seen_by`].
    pub fn radiance(&self, x: f64, y: f64, h: f64, t: f64, sigma_mm: f64) -> [f64; 3] {
        let s = self.shade(&self.at(t), x, y, h, sigma_mm);
        s.albedo.map(|c| c * s.light)
    }

    /// Light reaching `camera` from object point `(x, y)` at height `h` and time `t`, RGB in
    /// units of the illumination, seen through a blur of `sigma_mm`: in reflection, with the
    /// camera's own light direction and unevenness and the specular lobe toward its lens, as
    /// `[illumination]` switches them ([`crate::lighting`]); with all three off, or in
    /// transmission, [`Scene::radiance`].
    pub fn radiance_seen_by(
        &self,
        x: f64,
        y: f64,
        h: f64,
        t: f64,
        sigma_mm: f64,
        camera: &Camera,
    ) -> [f64; 3] {
        self.at(t).radiance_seen_by(x, y, h, sigma_mm, camera)
    }

    /// [`Scene::radiance_seen_by`] with the instant's organisms and pattern cache in `at`.
    fn radiance_among(
        &self,
        at: &SceneAt<'_>,
        x: f64,
        y: f64,
        h: f64,
        sigma_mm: f64,
        camera: &Camera,
    ) -> [f64; 3] {
        self.seen_by(self.shade(at, x, y, h, sigma_mm), x, y, h, camera)
    }

    /// The light of the shaded point `(x, y, h)` toward `camera`.
    fn seen_by(&self, s: Shade, x: f64, y: f64, h: f64, camera: &Camera) -> [f64; 3] {
        let ill = &self.illumination;
        if ill.mode == LightMode::Transmission
            || !(ill.per_camera_direction || ill.per_camera_unevenness || ill.specular)
        {
            return s.albedo.map(|c| c * s.light);
        }
        let (l, diffuse) = if ill.per_camera_direction {
            let l = camera.light.direction;
            // Lambertian shading relative to the on-axis light the colours are given for.
            (l, (l[2] - s.slope[0] * l[0] - s.slope[1] * l[1]).max(0.0))
        } else {
            (COMMON_LIGHT, 1.0)
        };
        let uneven = if ill.per_camera_unevenness {
            camera.light.unevenness_at(camera.center, x, y)
        } else {
            1.0
        };
        let spec = if ill.specular && s.material.specular > 0.0 {
            let c = camera.lens_position();
            let v = [c[0] - x, c[1] - y, c[2] - h];
            let nv = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let n = [-s.slope[0], -s.slope[1], 1.0];
            let nn = (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
            ill.specular_scale
                * s.material.specular
                * blinn_phong(
                    n.map(|a| a / nn),
                    l,
                    v.map(|a| a / nv),
                    s.material.shininess,
                )
        } else {
            0.0
        };
        let light = s.light * uneven;
        s.albedo.map(|a| (a * diffuse + spec) * light)
    }

    /// Which pattern the surface under the point `(x, y, h)` carries: a block top's or the
    /// target's.
    fn surface_layer(&self, x: f64, y: f64, h: f64) -> Layer {
        if h > self.surface.height_mm && (self.block_height(x, y) - h).abs() < 1e-9 {
            Layer::Block
        } else {
            Layer::Target
        }
    }

    /// The point's colour, illumination, slope and material.
    fn shade(&self, at: &SceneAt<'_>, x: f64, y: f64, h: f64, sigma_mm: f64) -> Shade {
        let layer = self.surface_layer(x, y, h);
        let pattern = self.pattern(x, y, sigma_mm, layer, &at.cache);
        self.shade_with(at, [x, y, h, sigma_mm], layer, pattern)
    }

    /// [`Scene::shade`] of `[x, y, h, sigma_mm]` on the surface `layer` whose pattern there is
    /// `pattern`.
    fn shade_with(&self, at: &SceneAt<'_>, point: [f64; 4], layer: Layer, pattern: f64) -> Shade {
        let [x, y, _, sigma_mm] = point;
        let cache = &at.cache;
        let ill = &self.illumination;
        let r2 = (x * x + y * y) / (60.0 * 60.0);
        let light = ill.level * (1.0 - ill.falloff * r2).max(0.0);
        let on_block = layer == Layer::Block;
        // Block tops carry their own pattern, a little brighter than the target (as the paper's
        // blocks stand out from their background).
        let lift = if on_block { 1.25 } else { 1.0 };
        let mut material = if on_block {
            Material::MACHINED_METAL
        } else {
            Material::PAPER
        };
        let mut slope = [0.0; 2];
        let base = (pattern * lift).min(1.0);
        let mut rgb = [base * 1.02, base, base * 0.96];
        for (o, st) in self.organisms.iter().zip(&at.states) {
            if let Some((top, local)) = body_at(o, st, x, y) {
                let body = crate::organism::colour(
                    o,
                    st,
                    local,
                    self.pattern(x, y, sigma_mm, Layer::Organism, cache),
                );
                let edge = (1.0 - local.2).clamp(0.0, 1.0);
                // Soft edges over the blur width: blend toward the body colour.
                let w = ((edge * o.width_mm / 2.0) / sigma_mm.max(1e-4)).clamp(0.0, 1.0);
                for c in 0..3 {
                    rgb[c] = match ill.mode {
                        LightMode::Transmission => rgb[c] * (1.0 - w + w * body[c]),
                        LightMode::Reflection => rgb[c] * (1.0 - w) + w * body[c],
                    };
                }
                if ill.mode == LightMode::Reflection && w > 0.0 {
                    let g = body_slope(o, st, x, y, top);
                    slope = [
                        slope[0] * (1.0 - w) + w * g[0],
                        slope[1] * (1.0 - w) + w * g[1],
                    ];
                    material = Material {
                        specular: material.specular * (1.0 - w) + w * Material::CUTICLE.specular,
                        shininess: if w > 0.5 {
                            Material::CUTICLE.shininess
                        } else {
                            material.shininess
                        },
                    };
                }
            }
        }
        Shade {
            albedo: rgb,
            light,
            slope,
            material,
        }
    }

    /// The target pattern, blurred by `sigma_mm` (each octave attenuated by the Gaussian's
    /// transfer function, so blur costs nothing to render). `cache` keeps the lattice corners
    /// last used per layer (target, block tops, organisms), which neighbouring pixels share, and
    /// the transfer function of the last blur.
    fn pattern(&self, x: f64, y: f64, sigma_mm: f64, layer: Layer, cache: &NoiseCache) -> f64 {
        let mut out = Vec::with_capacity(1);
        self.pattern_row(&[[x, y, 0.0, sigma_mm]], &[layer], cache, &mut out);
        out.first().copied().unwrap_or(self.surface.brightness)
    }

    /// The pattern at many points (`[x, y, h, sigma_mm]`, on the surfaces `layers`) into `out`,
    /// one octave at a time over all of them: the work of neighbouring points is independent,
    /// so the processor overlaps it. [`Scene::pattern`] is this for one point.
    fn pattern_row(
        &self,
        points: &[[f64; 4]],
        layers: &[Layer],
        cache: &NoiseCache,
        out: &mut Vec<f64>,
    ) {
        let s = &self.surface;
        out.clear();
        if s.pattern == Pattern::Uniform {
            out.resize(points.len(), s.brightness);
            return;
        }
        let mut cache = cache.inner.borrow_mut();
        let mtf: Vec<[f64; OCTAVES]> = points
            .iter()
            .map(|p| cache.mtf(p[3], s.feature_mm))
            .collect();
        let inv = 1.0 / s.feature_mm;
        out.resize(points.len(), 0.0);
        for k in 0..OCTAVES {
            for (((v, p), layer), m) in out.iter_mut().zip(points).zip(layers).zip(&mtf) {
                let n = cache.cells[*layer as usize][k].value_noise(
                    p[0] * inv * OCTAVE_SCALE[k],
                    p[1] * inv * OCTAVE_SCALE[k],
                    self.layer_seed(*layer).wrapping_add(k as u64),
                );
                *v += OCTAVE_AMP[k] * m[k] * n;
            }
        }
        for v in out.iter_mut() {
            *v = self.pattern_level(*v);
        }
    }

    /// The seed of a pattern layer.
    fn layer_seed(&self, layer: Layer) -> u64 {
        match layer {
            Layer::Target => self.seed,
            Layer::Block => self.seed ^ 0xB10C,
            Layer::Organism => self.seed ^ 0x0A61,
        }
    }

    /// The pattern's brightness from the octaves' weighted sum `v`.
    fn pattern_level(&self, v: f64) -> f64 {
        let s = &self.surface;
        (s.brightness + s.contrast * 0.5 * 1.6 * v / OCTAVE_NORM).clamp(0.02, 1.0)
    }
}

/// A scene at one instant ([`Scene::at`]): the organisms' positions are worked out once.
#[derive(Debug, Clone)]
pub struct SceneAt<'a> {
    scene: &'a Scene,
    t: f64,
    states: Vec<OrganismState>,
    cache: NoiseCache,
}

impl SceneAt<'_> {
    /// The instant, seconds.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Top-surface height at `(x, y)`, mm ([`Scene::height`] at this instant).
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let s = self.scene;
        let mut h = s.block_height(x, y);
        for (o, st) in s.organisms.iter().zip(&self.states) {
            if let Some((top, _)) = body_at(o, st, x, y) {
                h = h.max(top);
            }
        }
        h
    }

    /// Light reaching `camera` from `(x, y, h)` through a blur of `sigma_mm`
    /// ([`Scene::radiance_seen_by`] at this instant).
    pub fn radiance_seen_by(
        &self,
        x: f64,
        y: f64,
        h: f64,
        sigma_mm: f64,
        camera: &Camera,
    ) -> [f64; 3] {
        self.scene.radiance_among(self, x, y, h, sigma_mm, camera)
    }

    /// [`SceneAt::radiance_seen_by`] of many points `[x, y, h, sigma_mm]` into `out`, bit for
    /// bit the same, faster: the target's pattern is worked out for all of them together.
    pub fn radiance_row(&self, points: &[[f64; 4]], camera: &Camera, out: &mut Vec<[f64; 3]>) {
        let s = self.scene;
        let layers: Vec<Layer> = points
            .iter()
            .map(|p| s.surface_layer(p[0], p[1], p[2]))
            .collect();
        let mut patterns = Vec::with_capacity(points.len());
        s.pattern_row(points, &layers, &self.cache, &mut patterns);
        out.clear();
        out.extend(
            points
                .iter()
                .zip(&layers)
                .zip(&patterns)
                .map(|((p, layer), pattern)| {
                    s.seen_by(
                        s.shade_with(self, *p, *layer, *pattern),
                        p[0],
                        p[1],
                        p[2],
                        camera,
                    )
                }),
        );
    }
}

/// `x.floor()` without a libm call (the baseline x86-64 target has no rounding instruction),
/// exact for |x| < 2^63: scene coordinates in lattice units are far inside that.
fn floor(x: f64) -> f64 {
    let i = x as i64 as f64;
    if i > x { i - 1.0 } else { i }
}

/// Octaves of the target pattern.
const OCTAVES: usize = 5;

/// Amplitude of each octave: 1 / (1 + 0.35 k).
const OCTAVE_AMP: [f64; OCTAVES] = {
    let mut a = [0.0; OCTAVES];
    let mut k = 0;
    while k < OCTAVES {
        a[k] = 1.0 / (1.0 + 0.35 * k as f64);
        k += 1;
    }
    a
};

/// The amplitudes' sum.
const OCTAVE_NORM: f64 = {
    let (mut n, mut k) = (0.0, 0);
    while k < OCTAVES {
        n += OCTAVE_AMP[k];
        k += 1;
    }
    n
};

/// Lattice scale of each octave: 2^-k.
const OCTAVE_SCALE: [f64; OCTAVES] = [1.0, 0.5, 0.25, 0.125, 0.0625];

/// The pattern's layers, each with its own seed and cache.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layer {
    /// The target's surface.
    Target = 0,
    /// The gauge blocks' tops.
    Block = 1,
    /// The organisms' texture.
    Organism = 2,
}

/// What [`Scene::pattern`] keeps between neighbouring pixels: per layer and octave the lattice
/// cell of the value noise last used (neighbouring pixels mostly fall in the same cell, so most
/// lookups hash nothing), and the octaves' transfer functions for the last blur.
#[derive(Debug, Default)]
struct NoiseCache {
    inner: std::cell::RefCell<CacheInner>,
}

/// The contents of a [`NoiseCache`].
#[derive(Debug, Default)]
struct CacheInner {
    cells: [[Cell; OCTAVES]; 3],
    /// `(sigma_mm, feature_mm)` bits of `mtf`, if computed.
    mtf_key: Option<(u64, u64)>,
    mtf: [f64; OCTAVES],
}

/// One cached lattice cell: its seed and corner, and its four corner values.
#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    seed: u64,
    ix: i64,
    iy: i64,
    valid: bool,
    corners: [f64; 4],
}

impl Clone for NoiseCache {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl CacheInner {
    /// The octaves' Gaussian transfer functions for a blur of `sigma_mm`: octave k has features
    /// of feature_mm 2^k, frequency f0 / 2^k, so its exp(-2 pi^2 sigma^2 f0^2 / 4^k) is the
    /// coarsest octave's raised to 4^(4-k).
    fn mtf(&mut self, sigma_mm: f64, feature_mm: f64) -> [f64; OCTAVES] {
        let key = (sigma_mm.to_bits(), feature_mm.to_bits());
        if self.mtf_key != Some(key) {
            let f0 = 1.0 / (2.0 * feature_mm);
            let mut mtf = [0.0; OCTAVES];
            mtf[OCTAVES - 1] =
                (-2.0 * std::f64::consts::PI.powi(2) * sigma_mm * sigma_mm * f0 * f0
                    / 4f64.powi(OCTAVES as i32 - 1))
                .exp();
            for k in (0..OCTAVES - 1).rev() {
                let m = mtf[k + 1] * mtf[k + 1];
                mtf[k] = m * m;
            }
            self.mtf = mtf;
            self.mtf_key = Some(key);
        }
        self.mtf
    }
}

impl Cell {
    /// Smooth value noise in [-1, 1] on a unit lattice, from this cell if `(x, y)` and `seed`
    /// fall in it, else after refilling it.
    fn value_noise(&mut self, x: f64, y: f64, seed: u64) -> f64 {
        let (xf, yf) = (floor(x), floor(y));
        let (tx, ty) = (x - xf, y - yf);
        let (ix, iy) = (xf as i64, yf as i64);
        if !(self.valid && self.seed == seed && self.ix == ix && self.iy == iy) {
            *self = Cell {
                seed,
                ix,
                iy,
                valid: true,
                corners: [
                    lattice_value(seed, ix, iy),
                    lattice_value(seed, ix + 1, iy),
                    lattice_value(seed, ix, iy + 1),
                    lattice_value(seed, ix + 1, iy + 1),
                ],
            };
        }
        smooth_lerp(self.corners, tx, ty)
    }
}

/// The value noise's lattice value at corner `(ix, iy)`, in [-1, 1).
fn lattice_value(seed: u64, ix: i64, iy: i64) -> f64 {
    let h = mix(seed
        ^ (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// The value noise inside a lattice cell with corners `[c00, c10, c01, c11]` at `(tx, ty)` in
/// [0, 1)^2: bilinear in smoothstepped coordinates.
fn smooth_lerp([c00, c10, c01, c11]: [f64; 4], tx: f64, ty: f64) -> f64 {
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = c00 + sx * (c10 - c00);
    let b = c01 + sx * (c11 - c01);
    a + sy * (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_loads() {
        for (name, _) in PRESETS {
            let s = Scene::load(name).unwrap();
            assert_eq!(&s.name, name);
        }
    }

    #[test]
    fn gauge_blocks_have_the_papers_heights() {
        let s = Scene::load("gauge-blocks").unwrap();
        let heights: Vec<f64> = s.blocks.iter().map(|b| b.height_mm).collect();
        assert_eq!(heights, [1.000, 1.020, 1.050, 1.100, 1.200, 1.400]);
        for b in &s.blocks {
            assert_eq!(s.height(b.center_mm[0], b.center_mm[1], 0.0), b.height_mm);
        }
        assert_eq!(s.height(1000.0, 1000.0, 0.0), 0.0);
    }

    #[test]
    fn errors_name_the_problem() {
        let e = Scene::from_toml("name = \"x\"\n[surface]\nfeature = 1.0\n", "test.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("test.toml") && e.contains("feature"), "{e}");
        let e = Scene::from_toml("name = \"x\"\n[surface]\nfeature_mm = -1.0\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("feature_mm must be positive"), "{e}");
        let e = Scene::load("no-such-scene").unwrap_err().to_string();
        assert!(e.contains("presets"), "{e}");
    }

    #[test]
    fn zebrafish_swim_and_rise_to_the_surface() {
        let s = Scene::load("zebrafish").unwrap();
        let a = s.organisms_at(0.0);
        let b = s.organisms_at(10.0);
        let depth = s.water.as_ref().unwrap().depth_mm;
        for (x, y) in a.iter().zip(&b) {
            let moved = ((y.position_mm[0] - x.position_mm[0]).powi(2)
                + (y.position_mm[1] - x.position_mm[1]).powi(2))
            .sqrt();
            assert!(moved > 1.0, "{moved}");
            assert!(y.height_mm >= x.height_mm && y.top_mm <= depth + 1e-9);
        }
        // The height map sees the fish.
        let f = a[0];
        assert!(s.height(f.position_mm[0], f.position_mm[1], 0.0) > f.height_mm);
    }

    #[test]
    fn a_raised_target_is_flat_at_its_height_with_the_targets_pattern() {
        let s = Scene::load("calibration-target-raised").unwrap();
        assert_eq!(s.surface.height_mm, 3.0);
        for (x, y) in [(0.0, 0.0), (-30.0, 12.5), (55.0, -40.0)] {
            assert_eq!(s.height(x, y, 0.0), 3.0);
            // The surface's own pattern, not a block top's.
            let mut flat = s.clone();
            flat.surface.height_mm = 0.0;
            assert_eq!(
                s.radiance(x, y, 3.0, 0.0, 0.01),
                flat.radiance(x, y, 0.0, 0.0, 0.01)
            );
        }
        let e = Scene::from_toml("name = \"x\"\n[surface]\nheight_mm = 12.0\n", "t")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("surface.height_mm must be within -10..10"),
            "{e}"
        );
    }

    #[test]
    fn blur_reduces_pattern_contrast() {
        let s = Scene::load("calibration-target").unwrap();
        let spread = |sigma: f64| {
            let v: Vec<f64> = (0..2000)
                .map(|i| s.radiance(i as f64 * 0.013, 0.0, 0.0, 0.0, sigma)[1])
                .collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        assert!(spread(0.2) < 0.5 * spread(0.005));
    }
}
