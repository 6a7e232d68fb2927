//! What a calibration could learn from its snapshots: per camera and parameter, the value
//! found, its uncertainty, and how much of what is known about it came from the data rather
//! than from the instrument's tolerances; one-line warnings where a parameter sits at its
//! tolerance bound or was left to the prior.
//!
//! The uncertainty is the Laplace approximation at the optimum: the information of the data
//! (`J^T J` of the stitching residuals over the residual variance, with the other cameras held
//! as they are) plus the prior's (`1 / sigma^2`), inverted. The data's share of a parameter
//! is `1 - var_posterior / var_prior`: 1 when the data alone pin it, 0 when it is the prior's
//! mean. Neighbouring samples are correlated, so the uncertainties are optimistic; the shares
//! still tell which directions the snapshots see at all.

use serde::{Deserialize, Serialize};

/// Where a parameter's value comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// The data hold at least 80 % of the information about it.
    Data,
    /// Data and prior both count.
    Both,
    /// The data hold under 20 %: it is the nominal value, within the tolerance.
    Prior,
}

impl Source {
    /// The class of a data share.
    pub fn of_share(share: f64) -> Self {
        if share >= 0.8 {
            Self::Data
        } else if share < 0.2 {
            Self::Prior
        } else {
            Self::Both
        }
    }
}

/// One parameter of one camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterReport {
    /// `dx`, `dy`, `dz`, `roll`, `pitch`, `yaw`, `k1`, `k2` or `scale`.
    pub name: String,
    /// Unit of `value`, `nominal`, `std` and `tolerance`: `mm`, `deg`, `%` or empty.
    pub unit: String,
    /// Value found.
    pub value: f64,
    /// Nominal value (the prior's mean).
    pub nominal: f64,
    /// Posterior standard deviation.
    pub std: f64,
    /// The tolerance bound (plus or minus about nominal), if the instrument states one.
    pub tolerance: Option<f64>,
    /// The data's share of the information, 0..1.
    pub data_share: f64,
    /// The share's class.
    pub source: Source,
    /// At its tolerance bound.
    pub at_bound: bool,
}

/// One camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraReport {
    /// Grid row.
    pub row: usize,
    /// Grid column.
    pub col: usize,
    /// The geometric parameters.
    pub parameters: Vec<ParameterReport>,
    /// Where the point straight below the lens is imaged, relative to the centre of the sensor
    /// array (the centre of the crop, for the centred crops of the presets), array pixels
    /// (x, y): the principal point the calibration found. Tilts move it; a crop origin in the
    /// instrument file that is wrong for one camera shows here (one wrong for every camera
    /// moves the whole composite, which no flat target can see).
    pub principal_point_px: [f64; 2],
    /// The furthest the tilt tolerance lets the principal point move, array pixels per axis.
    pub principal_point_tolerance_px: f64,
    /// RMS stitching residual against the other cameras (grey levels 0..1).
    pub residual_rms: f64,
}

/// The whole calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// Heights of the target snapshots used, mm (0 for the focal plane).
    pub snapshot_heights_mm: Vec<f64>,
    /// Per camera, row-major.
    pub cameras: Vec<CameraReport>,
    /// One line each: parameters at a bound or left to the prior.
    pub warnings: Vec<String>,
}

impl CalibrationReport {
    /// Build the warnings from the cameras' reports.
    pub fn with_warnings(snapshot_heights_mm: Vec<f64>, cameras: Vec<CameraReport>) -> Self {
        let mut warnings = Vec::new();
        let names: Vec<String> = cameras
            .first()
            .map(|c| c.parameters.iter().map(|p| p.name.clone()).collect())
            .unwrap_or_default();
        let n = cameras.len();
        let raised = snapshot_heights_mm.iter().any(|h| h.abs() > 1e-9);
        for (k, name) in names.iter().enumerate() {
            let prior: Vec<&CameraReport> = cameras
                .iter()
                .filter(|c| {
                    c.parameters
                        .get(k)
                        .is_some_and(|p| p.source == Source::Prior)
                })
                .collect();
            if !prior.is_empty() && cameras[0].parameters[k].tolerance.is_some() {
                let why = match (name.as_str(), raised) {
                    ("dz" | "scale", false) => {
                        "one flat target cannot tell the lens height from the image scale; \
                         acquire the target raised too (--raised)"
                    }
                    ("dx" | "dy" | "pitch" | "yaw", false) => {
                        "one flat target hardly tells a lateral lens offset from a tilt; a \
                         raised target does"
                    }
                    _ => "the snapshots do not constrain it",
                };
                warnings.push(format!(
                    "{name} of {} of {n} cameras is the nominal value within its tolerance, \
                     not measured: {why}",
                    prior.len()
                ));
            }
        }
        for c in &cameras {
            for p in c.parameters.iter().filter(|p| p.at_bound) {
                warnings.push(format!(
                    "camera ({}, {}): {} at its tolerance bound ({:+.3} {} from nominal, \
                     tolerance +-{:.3}): the camera is outside its tolerances, or the instrument \
                     file's crop origin or nominal offsets are wrong",
                    c.row,
                    c.col,
                    p.name,
                    p.value - p.nominal,
                    p.unit,
                    p.tolerance.unwrap_or(f64::NAN),
                ));
            }
            let [x, y] = c.principal_point_px;
            let tol = c.principal_point_tolerance_px;
            if x.abs() > 1.05 * tol || y.abs() > 1.05 * tol {
                warnings.push(format!(
                    "camera ({}, {}): principal point {x:+.0}, {y:+.0} array px from the sensor \
                     centre, beyond the {tol:.0} px the tilt tolerance allows: check the crop \
                     origin in the instrument file",
                    c.row, c.col
                ));
            }
        }
        Self {
            snapshot_heights_mm,
            cameras,
            warnings,
        }
    }

    /// The parameters every camera got from the data, and those some camera got from the
    /// prior: a summary line for people.
    pub fn summary(&self) -> String {
        let Some(first) = self.cameras.first() else {
            return "no cameras".into();
        };
        let mut data = Vec::new();
        let mut prior = Vec::new();
        let mut both = Vec::new();
        for (k, p) in first.parameters.iter().enumerate() {
            let count = |s: Source| {
                self.cameras
                    .iter()
                    .filter(|c| c.parameters.get(k).is_some_and(|q| q.source == s))
                    .count()
            };
            let n = self.cameras.len();
            let (d, r) = (count(Source::Data), count(Source::Prior));
            let name = p.name.as_str();
            if d == n {
                data.push(name.to_string());
            } else if r == n {
                prior.push(name.to_string());
            } else {
                both.push(format!("{name} ({d} data, {r} prior of {n})"));
            }
        }
        let list = |v: &[String]| {
            if v.is_empty() {
                "-".to_string()
            } else {
                v.join(", ")
            }
        };
        format!(
            "from the data: {}; from the priors: {}; mixed: {}",
            list(&data),
            list(&prior),
            list(&both)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn param(name: &str, share: f64, at_bound: bool) -> ParameterReport {
        ParameterReport {
            name: name.into(),
            unit: "mm".into(),
            value: if at_bound { 0.3 } else { 0.01 },
            nominal: 0.0,
            std: 0.1,
            tolerance: Some(0.3),
            data_share: share,
            source: Source::of_share(share),
            at_bound,
        }
    }

    fn camera(col: usize, dz_share: f64, dx_bound: bool) -> CameraReport {
        CameraReport {
            row: 0,
            col,
            parameters: vec![param("dx", 0.95, dx_bound), param("dz", dz_share, false)],
            principal_point_px: [3.0, -2.0],
            principal_point_tolerance_px: 70.0,
            residual_rms: 0.01,
        }
    }

    #[test]
    fn a_flat_target_says_the_lens_height_is_the_priors() {
        let r = CalibrationReport::with_warnings(vec![0.0], vec![camera(0, 0.05, false); 2]);
        assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
        assert!(
            r.warnings[0].contains("dz of 2 of 2 cameras"),
            "{}",
            r.warnings[0]
        );
        assert!(r.warnings[0].contains("--raised"), "{}", r.warnings[0]);
        assert!(
            r.summary().contains("from the priors: dz"),
            "{}",
            r.summary()
        );
        // Measured by the data: no warning.
        let r = CalibrationReport::with_warnings(vec![0.0, 3.0], vec![camera(0, 0.9, false); 2]);
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }

    #[test]
    fn a_parameter_at_its_bound_is_named() {
        let r = CalibrationReport::with_warnings(
            vec![0.0, 3.0],
            vec![camera(0, 0.9, false), camera(1, 0.9, true)],
        );
        assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
        assert!(r.warnings[0].starts_with("camera (0, 1): dx at its tolerance bound"));
    }

    #[test]
    fn a_far_principal_point_is_named() {
        let mut c = camera(0, 0.9, false);
        c.principal_point_px = [120.0, 0.0];
        let r = CalibrationReport::with_warnings(vec![0.0, 3.0], vec![c]);
        assert!(
            r.warnings
                .iter()
                .any(|w| w.contains("check the crop origin")),
            "{:?}",
            r.warnings
        );
    }
}
