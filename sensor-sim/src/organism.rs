//! The animals of a scene: how each one moves, its body and colours, and its ground truth.
//!
//! Motion is a closed-form function of time, so that any row of any frame renders without
//! integrating anything: a base path (a straight line, or a circle at a constant turning
//! rate) plus a seeded sideways meander (three sinusoids of incommensurate periods), so that
//! paths wander, cross one another and leave and re-enter the field. The heading is the
//! direction of travel of that path. Zebrafish also pitch: the elevation of the body axis
//! swings within what the arena's floor and the water's surface leave the body at its height
//! (the paper's limits, `phi <= asin(h / L)` and `phi >= -asin((H - h) / L)` for a head at
//! height `h` in water `H` deep), and their eyes converge and diverge between the two ends of
//! `vergence_deg`. [`OrganismState`] is what tracking must recover.

use serde::Deserialize;

use crate::optics::mix;

/// Kind of animal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum OrganismKind {
    /// Zebrafish larva, swimming.
    Zebrafish,
    /// Fruit fly, walking.
    Fly,
    /// Ant, walking.
    Ant,
}

impl OrganismKind {
    /// The kind's name in scene files (`zebrafish`, `fly`, `ant`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Zebrafish => "zebrafish",
            Self::Fly => "fly",
            Self::Ant => "ant",
        }
    }
}

/// One animal and its motion.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Organism {
    /// Kind.
    pub kind: OrganismKind,
    /// Body centre at t = 0 (of the base path; the meander moves it sideways), mm.
    pub start_mm: [f64; 2],
    /// Direction of travel at t = 0, degrees from +x.
    #[serde(default)]
    pub heading_deg: f64,
    /// Speed, mm/s.
    #[serde(default)]
    pub speed_mm_s: f64,
    /// Turning rate, degrees/s.
    #[serde(default)]
    pub turn_deg_s: f64,
    /// Body length, mm.
    pub length_mm: f64,
    /// Body width, mm.
    pub width_mm: f64,
    /// Body thickness, mm.
    pub thickness_mm: f64,
    /// Underside height at t = 0, mm.
    #[serde(default)]
    pub start_height_mm: f64,
    /// Rise rate, mm/s (zebrafish toward the surface).
    #[serde(default)]
    pub rise_mm_s: f64,
    /// Amplitude of the sideways meander about the base path, mm (0: the base path).
    #[serde(default)]
    pub meander_mm: f64,
    /// Longest period of the meander, s.
    #[serde(default = "default_meander_period")]
    pub meander_period_s: f64,
    /// Largest elevation of the body axis, degrees (0: level), reached only where the floor
    /// and the surface allow it.
    #[serde(default)]
    pub pitch_deg: f64,
    /// Period of the pitch's swing, s.
    #[serde(default = "default_pitch_period")]
    pub pitch_period_s: f64,
    /// Zebrafish eye vergence, degrees: the two ends of its swing (diverged, converged).
    #[serde(default = "default_vergence")]
    pub vergence_deg: [f64; 2],
    /// Period of the vergence swing, s.
    #[serde(default = "default_vergence_period")]
    pub vergence_period_s: f64,
}

fn default_meander_period() -> f64 {
    3.0
}

fn default_pitch_period() -> f64 {
    4.0
}

fn default_vergence() -> [f64; 2] {
    [25.0, 25.0]
}

fn default_vergence_period() -> f64 {
    2.5
}

impl Organism {
    /// What is wrong with this organism's description, if anything.
    pub fn check(&self) -> Result<(), String> {
        if !(self.length_mm > 0.0 && self.width_mm > 0.0 && self.thickness_mm > 0.0) {
            return Err("length, width and thickness must be positive".into());
        }
        if !(self.meander_mm >= 0.0 && self.meander_period_s > 0.0) {
            return Err("meander_mm must be >= 0 and meander_period_s positive".into());
        }
        if !((0.0..80.0).contains(&self.pitch_deg) && self.pitch_period_s > 0.0) {
            return Err("pitch_deg must be within 0..80 and pitch_period_s positive".into());
        }
        let [a, b] = self.vergence_deg;
        if !((0.0..=80.0).contains(&a) && (0.0..=80.0).contains(&b) && self.vergence_period_s > 0.0)
        {
            return Err("vergence_deg must be within 0..80 and vergence_period_s positive".into());
        }
        Ok(())
    }
}

/// Where an organism is at some time and how it holds itself: the ground truth of tracking.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct OrganismState {
    /// Kind.
    pub kind: OrganismKind,
    /// Body centre, mm.
    pub position_mm: [f64; 2],
    /// Heading (direction of travel, the body axis toward the head), radians from +x.
    pub heading_rad: f64,
    /// Elevation of the body axis, radians: positive with the head above the tail.
    pub elevation_rad: f64,
    /// Underside height at the body centre, mm.
    pub height_mm: f64,
    /// The highest the body reaches, mm (at most: the centre's top plus the pitch's rise).
    pub top_mm: f64,
    /// The head (between the eyes) on the focal plane, mm, and the body's top there, mm.
    pub head_mm: [f64; 3],
    /// Each eye's major axis against the body axis, radians, turned toward the midline at
    /// the front: left (the +90 degree side of the heading), right.
    pub eyes_rad: [f64; 2],
    /// The angle between the eyes' major axes, radians (their sum).
    pub vergence_rad: f64,
}

/// Where along the body (as a fraction of the half length, from the centre) the head is.
pub const HEAD_ALONG: f64 = 0.72;

/// A zebrafish eye: centred `EYE_ACROSS` of the half width off the axis at [`HEAD_ALONG`],
/// an ellipse `EYE_AXES_MM` (semi-major, semi-minor).
const EYE_ACROSS: f64 = 0.45;
const EYE_AXES_MM: [f64; 2] = [0.2, 0.11];

/// A number in [0, 1) from the organism's seed and a salt.
fn unit(seed: u64, salt: u64) -> f64 {
    (mix(seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15)) >> 11) as f64 / (1u64 << 53) as f64
}

/// The meander's periods (fractions of the longest) and weights.
const MEANDER: [(f64, f64); 3] = [(1.0, 0.6), (0.57, 0.3), (0.31, 0.1)];

/// The state of organism `o` (seeded by `seed`, the scene's and its index mixed) in `water`
/// at time `t`, seconds.
pub fn state(o: &Organism, seed: u64, water: Option<f64>, t: f64) -> OrganismState {
    use std::f64::consts::TAU;
    let theta0 = o.heading_deg.to_radians();
    let omega = o.turn_deg_s.to_radians();
    let v = o.speed_mm_s;
    let theta = theta0 + omega * t;
    let (bx, by) = if omega.abs() < 1e-9 {
        (v * t * theta0.cos(), v * t * theta0.sin())
    } else {
        let r = v / omega;
        (
            r * (theta.sin() - theta0.sin()),
            -r * (theta.cos() - theta0.cos()),
        )
    };
    // The sideways offset and its rate.
    let (mut off, mut rate) = (0.0, 0.0);
    if o.meander_mm > 0.0 {
        for (k, (period, weight)) in MEANDER.iter().enumerate() {
            let w = TAU / (o.meander_period_s * period);
            let phase = TAU * unit(seed, k as u64 + 1);
            off += o.meander_mm * weight * (w * t + phase).sin();
            rate += o.meander_mm * weight * w * (w * t + phase).cos();
        }
    }
    let (s, c) = theta.sin_cos();
    let position = [o.start_mm[0] + bx - off * s, o.start_mm[1] + by + off * c];
    // Velocity: (v - off omega) along the base heading, `rate` across it.
    let heading = if v.abs() < 1e-12 && rate.abs() < 1e-12 {
        theta
    } else {
        theta + rate.atan2(v - off * omega)
    };
    let ceiling = water.map_or(f64::INFINITY, |depth| depth - o.thickness_mm);
    let height = (o.start_height_mm + o.rise_mm_s * t).clamp(0.0, ceiling.max(0.0));
    // Pitch: the body's ends stay between the floor and the surface.
    let half = o.length_mm / 2.0;
    let room = height.min(ceiling - height).max(0.0) / half;
    let swing = (TAU * t / o.pitch_period_s + TAU * unit(seed, 11)).sin();
    let elevation = (o.pitch_deg.to_radians().sin().min(0.95 * room) * swing).asin();
    let [v0, v1] = o.vergence_deg.map(f64::to_radians);
    let vergence =
        v0 + (v1 - v0) * 0.5 * (1.0 - (TAU * t / o.vergence_period_s + TAU * unit(seed, 12)).cos());
    let left = vergence * (0.5 + 0.05 * (TAU * t / 1.3 + TAU * unit(seed, 13)).sin());
    let mut st = OrganismState {
        kind: o.kind,
        position_mm: position,
        heading_rad: heading,
        elevation_rad: elevation,
        height_mm: height,
        top_mm: height + o.thickness_mm + half * elevation.sin().abs(),
        head_mm: [0.0; 3],
        eyes_rad: [left, vergence - left],
        vergence_rad: vergence,
    };
    let reach = HEAD_ALONG * half * elevation.cos();
    let (hs, hc) = heading.sin_cos();
    let head = [position[0] + reach * hc, position[1] + reach * hs];
    let top = body_at(o, &st, head[0], head[1]).map_or(height + o.thickness_mm, |(top, _)| top);
    st.head_mm = [head[0], head[1], top];
    st
}

/// If `(x, y)` is on the body: its top height there and the body-frame point
/// `(along, across, rho)` (along and across as fractions of the half length and half width;
/// rho = 0 on the axis, 1 at the outline).
pub fn body_at(o: &Organism, st: &OrganismState, x: f64, y: f64) -> Option<(f64, (f64, f64, f64))> {
    let (s, c) = st.heading_rad.sin_cos();
    let (rx, ry) = (x - st.position_mm[0], y - st.position_mm[1]);
    if rx.abs().max(ry.abs()) > o.length_mm {
        return None;
    }
    // A pitched body is shorter on the focal plane.
    let half = o.length_mm / 2.0;
    let along = (rx * c + ry * s) / (half * st.elevation_rad.cos());
    let across = (-rx * s + ry * c) / (o.width_mm / 2.0);
    // Body plan: tapering toward the tail for fish, three segments for ants, a plain
    // ellipsoid (with wings) for flies.
    let half_width = match o.kind {
        // A wide head (eyes, yolk) and a tail tapering to a quarter of the head's width.
        OrganismKind::Zebrafish if along > 0.3 => {
            (1.0 - ((along - 0.3) / 0.7).powi(2)).max(0.0).sqrt()
        }
        OrganismKind::Zebrafish => 0.25 + 0.75 * (along + 1.0) / 1.3,
        OrganismKind::Ant => {
            let seg = |centre: f64, len: f64, w: f64| {
                (w * (1.0 - ((along - centre) / len).powi(2)).max(0.0).sqrt()).max(0.0)
            };
            seg(0.7, 0.3, 0.8)
                .max(seg(0.15, 0.3, 0.55))
                .max(seg(-0.5, 0.5, 1.0))
        }
        OrganismKind::Fly => (1.0 - along.powi(2)).max(0.0).sqrt(),
    };
    if along.abs() > 1.0 || half_width <= 0.0 || across.abs() > half_width {
        return None;
    }
    let rho = (across / half_width).abs();
    let underside = st.height_mm + along * half * st.elevation_rad.sin();
    let top = underside
        + o.thickness_mm
            * (0.5 + 0.5 * (1.0 - rho * rho).max(0.0).sqrt())
            * half_width.clamp(0.3, 1.0);
    Some((top, (along, across, rho)))
}

/// The slope `(dh/dx, dh/dy)` of an organism's top at `(x, y)` (where its top is `top`), by
/// differences over 10 um (one-sided at the outline), limited to 60 deg.
pub fn body_slope(o: &Organism, st: &OrganismState, x: f64, y: f64, top: f64) -> [f64; 2] {
    const E: f64 = 0.01;
    let at = |x: f64, y: f64| body_at(o, st, x, y).map(|(t, _)| t);
    let diff = |plus: Option<f64>, minus: Option<f64>| match (plus, minus) {
        (Some(p), Some(m)) => (p - m) / (2.0 * E),
        (Some(p), None) => (p - top) / E,
        (None, Some(m)) => (top - m) / E,
        (None, None) => 0.0,
    };
    let limit = 60f64.to_radians().tan();
    [
        diff(at(x + E, y), at(x - E, y)).clamp(-limit, limit),
        diff(at(x, y + E), at(x, y - E)).clamp(-limit, limit),
    ]
}

/// Whether the body-frame point `(along, across)` of a zebrafish lies in one of its eyes.
fn in_eye(o: &Organism, st: &OrganismState, along: f64, across: f64) -> bool {
    let du = (along - HEAD_ALONG) * o.length_mm / 2.0;
    let side = if across >= 0.0 { 1.0 } else { -1.0 };
    let dv = (across - side * EYE_ACROSS) * o.width_mm / 2.0;
    // The left eye's axis turns clockwise (its front toward the midline), the right's
    // anticlockwise.
    let alpha = if side > 0.0 {
        -st.eyes_rad[0]
    } else {
        st.eyes_rad[1]
    };
    let (s, c) = alpha.sin_cos();
    let (u, v) = (du * c + dv * s, -du * s + dv * c);
    (u / EYE_AXES_MM[0]).powi(2) + (v / EYE_AXES_MM[1]).powi(2) <= 1.0
}

/// Body colour (reflectance, or transmittance under transmitted light) at the body-frame
/// point `(along, across, rho)`, with the texture value `texture`.
pub fn colour(
    o: &Organism,
    st: &OrganismState,
    (along, across, _): (f64, f64, f64),
    texture: f64,
) -> [f64; 3] {
    let t = 0.85 + 0.3 * (texture - 0.5);
    match o.kind {
        OrganismKind::Zebrafish => {
            // Eyes: two dark ellipses at the head; pigment stripes along the body.
            if in_eye(o, st, along, across) {
                [0.04, 0.04, 0.05]
            } else {
                let stripe = if (across.abs() - 0.55).abs() < 0.12 {
                    0.55
                } else {
                    1.0
                };
                [0.32 * stripe * t, 0.3 * stripe * t, 0.27 * stripe * t]
            }
        }
        OrganismKind::Ant => [0.12 * t, 0.08 * t, 0.05 * t],
        OrganismKind::Fly => {
            // Large red compound eyes on the head; folded wings lighter over the abdomen.
            let eye = along > 0.55 && across.abs() > 0.35;
            let wing = along < 0.1 && across.abs() < 0.8;
            if eye {
                [0.6, 0.1, 0.06]
            } else if wing {
                [0.5 * t, 0.48 * t, 0.45 * t]
            } else {
                [0.22 * t, 0.19 * t, 0.15 * t]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn larva() -> Organism {
        Organism {
            kind: OrganismKind::Zebrafish,
            start_mm: [0.0, 0.0],
            heading_deg: 30.0,
            speed_mm_s: 3.0,
            turn_deg_s: 10.0,
            length_mm: 4.0,
            width_mm: 0.9,
            thickness_mm: 0.45,
            start_height_mm: 0.3,
            rise_mm_s: 0.1,
            meander_mm: 1.5,
            meander_period_s: 2.0,
            pitch_deg: 30.0,
            pitch_period_s: 3.0,
            vergence_deg: [20.0, 60.0],
            vergence_period_s: 2.0,
        }
    }

    #[test]
    fn the_heading_is_the_direction_of_travel() {
        let o = larva();
        for i in 0..200 {
            let t = i as f64 * 0.05;
            let (a, b) = (
                state(&o, 7, Some(2.3), t),
                state(&o, 7, Some(2.3), t + 1e-4),
            );
            let dir =
                (b.position_mm[1] - a.position_mm[1]).atan2(b.position_mm[0] - a.position_mm[0]);
            let d = (dir - a.heading_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(
                d.abs() < 1e-2,
                "t {t}: travel {dir}, heading {}",
                a.heading_rad
            );
        }
    }

    #[test]
    fn pitch_keeps_the_body_between_the_floor_and_the_surface() {
        let o = larva();
        let depth = 2.3;
        let (mut lo, mut hi) = (0f64, 0f64);
        for i in 0..400 {
            let t = i as f64 * 0.05;
            let s = state(&o, 3, Some(depth), t);
            let half = o.length_mm / 2.0;
            let (head, tail) = (
                s.height_mm + half * s.elevation_rad.sin(),
                s.height_mm - half * s.elevation_rad.sin(),
            );
            assert!(
                tail >= -1e-9 && head + o.thickness_mm <= depth + 1e-9,
                "t {t}: {s:?}"
            );
            // The paper's limits for the head's underside at h, body length L, depth H.
            let (h, l) = (head, o.length_mm);
            assert!(s.elevation_rad <= (h / l).asin() + 1e-9);
            assert!(s.elevation_rad >= -((depth - h) / l).asin() - 1e-9);
            lo = lo.min(s.elevation_rad);
            hi = hi.max(s.elevation_rad);
        }
        // It does pitch, both ways.
        assert!(lo < -0.1 && hi > 0.1, "{lo} {hi}");
    }

    #[test]
    fn the_eyes_verge_within_their_range_and_render_where_they_are() {
        let o = larva();
        let (mut lo, mut hi) = (f64::MAX, 0f64);
        for i in 0..100 {
            let s = state(&o, 5, Some(2.3), i as f64 * 0.05);
            assert!((s.eyes_rad[0] + s.eyes_rad[1] - s.vergence_rad).abs() < 1e-12);
            lo = lo.min(s.vergence_rad.to_degrees());
            hi = hi.max(s.vergence_rad.to_degrees());
        }
        assert!(
            lo >= 20.0 - 1e-9 && hi <= 60.0 + 1e-9 && hi - lo > 30.0,
            "{lo} {hi}"
        );
        // The head point lies between the eyes, and an eye is dark there.
        let s = state(&o, 5, Some(2.3), 0.4);
        let (hs, hc) = s.heading_rad.sin_cos();
        let off = EYE_ACROSS * o.width_mm / 2.0;
        let eye = [s.head_mm[0] - off * hs, s.head_mm[1] + off * hc];
        let (_, local) = body_at(&o, &s, eye[0], eye[1]).expect("the eye is on the body");
        assert!(colour(&o, &s, local, 0.5)[1] < 0.1);
        let (_, mid) = body_at(&o, &s, s.head_mm[0], s.head_mm[1]).expect("the head");
        assert!(colour(&o, &s, mid, 0.5)[1] > 0.2);
    }
}
