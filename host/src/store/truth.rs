//! The organisms' ground truth an acquisition from the simulator keeps, snapshot by snapshot:
//! the `organisms` array (frame, organism, field; float64, one chunk per snapshot), each row
//! one organism as the camera that saw it best saw it, at the instant that camera's rolling
//! shutter exposed it, with the fields [`FIELDS`] names (in the array's `fields` attribute,
//! the organisms' kinds in `kinds`). An organism no camera saw has `visible` 0 and its state
//! at the snapshot's middle instant; one only partly in view, `visible` 0.5 (evaluation
//! neither asks for it nor counts it against a tracker).

use serde::Serialize;

/// The fields of a row of the `organisms` array, in order.
pub const FIELDS: [&str; 15] = [
    "time_s",
    "visible",
    "camera",
    "x_mm",
    "y_mm",
    "heading_rad",
    "elevation_rad",
    "height_mm",
    "head_x_mm",
    "head_y_mm",
    "head_height_mm",
    "eye_left_rad",
    "eye_right_rad",
    "vergence_rad",
    "head_covered",
];

/// The fields of stores written before `head_covered` (read as uncovered).
pub const LEGACY_FIELDS: usize = 14;

/// How much of an organism the cameras saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Visibility {
    /// No camera saw its centre or its ends.
    Out,
    /// Some of it is in view, not the whole body.
    Partly,
    /// Its whole body is in some camera's view.
    Whole,
}

impl Visibility {
    fn code(self) -> f64 {
        match self {
            Self::Out => 0.0,
            Self::Partly => 0.5,
            Self::Whole => 1.0,
        }
    }

    fn of_code(v: f64) -> Self {
        if v >= 0.75 {
            Self::Whole
        } else if v >= 0.25 {
            Self::Partly
        } else {
            Self::Out
        }
    }
}

/// One organism in one snapshot, as the simulator knows it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OrganismTruth {
    /// The instant the camera that saw it best exposed its centre, simulated seconds.
    pub time_s: f64,
    /// How much of it was in view.
    pub visible: Visibility,
    /// That camera (`row * cols + col`), `None` where none saw it.
    pub camera: Option<u16>,
    /// Body centre on the focal plane, mm.
    pub position_mm: [f64; 2],
    /// Heading, radians from +x (toward the head).
    pub heading_rad: f64,
    /// Elevation of the body axis, radians (head up positive).
    pub elevation_rad: f64,
    /// Underside height at the body centre, mm.
    pub height_mm: f64,
    /// The head (between the eyes) on the focal plane, mm.
    pub head_mm: [f64; 2],
    /// The body's top at the head, mm: the head height.
    pub head_height_mm: f64,
    /// Each eye's angle to the body axis, radians (left, right).
    pub eyes_rad: [f64; 2],
    /// The angle between the eyes, radians.
    pub vergence_rad: f64,
    /// Another organism's body lies over the head (one swimming over another): the top
    /// surface there is not this organism's, and its head height cannot be seen.
    pub head_covered: bool,
}

impl OrganismTruth {
    /// The array row.
    pub fn to_row(&self) -> [f64; FIELDS.len()] {
        [
            self.time_s,
            self.visible.code(),
            self.camera.map_or(-1.0, f64::from),
            self.position_mm[0],
            self.position_mm[1],
            self.heading_rad,
            self.elevation_rad,
            self.height_mm,
            self.head_mm[0],
            self.head_mm[1],
            self.head_height_mm,
            self.eyes_rad[0],
            self.eyes_rad[1],
            self.vergence_rad,
            f64::from(u8::from(self.head_covered)),
        ]
    }

    /// From an array row of [`FIELDS`] or, from older stores, [`LEGACY_FIELDS`] (`None` for
    /// a row of another length).
    pub fn from_row(r: &[f64]) -> Option<Self> {
        if r.len() != FIELDS.len() && r.len() != LEGACY_FIELDS {
            return None;
        }
        Some(Self {
            time_s: r[0],
            visible: Visibility::of_code(r[1]),
            camera: (r[2] >= 0.0).then_some(r[2] as u16),
            position_mm: [r[3], r[4]],
            heading_rad: r[5],
            elevation_rad: r[6],
            height_mm: r[7],
            head_mm: [r[8], r[9]],
            head_height_mm: r[10],
            eyes_rad: [r[11], r[12]],
            vergence_rad: r[13],
            head_covered: r.get(14).is_some_and(|c| *c > 0.5),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_reads_back_as_written() {
        let t = OrganismTruth {
            time_s: 0.25,
            visible: Visibility::Partly,
            camera: Some(4),
            position_mm: [1.0, -2.0],
            heading_rad: 0.3,
            elevation_rad: -0.1,
            height_mm: 0.4,
            head_mm: [2.5, -1.5],
            head_height_mm: 0.9,
            eyes_rad: [0.2, 0.25],
            vergence_rad: 0.45,
            head_covered: true,
        };
        let row = t.to_row();
        // The fields are where their names say.
        let at = |name: &str| row[FIELDS.iter().position(|f| *f == name).unwrap()];
        assert_eq!(at("head_height_mm"), 0.9);
        assert_eq!(at("camera"), 4.0);
        assert_eq!(at("vergence_rad"), 0.45);
        assert_eq!(at("head_covered"), 1.0);
        assert_eq!(OrganismTruth::from_row(&row), Some(t));
        assert_eq!(OrganismTruth::from_row(&row[2..]), None);
        // A row of a store written before the flag reads as uncovered.
        let legacy = OrganismTruth::from_row(&row[..LEGACY_FIELDS]).expect("a legacy row");
        assert!(!legacy.head_covered);
        assert_eq!(legacy.head_height_mm, 0.9);
    }
}
