//! The simulator's ground truth as a store keeps it, read for evaluation: its scene, gauge
//! blocks and true cameras. With the simulator backend ([`crate::device`]'s `sim`) and the demo
//! on it, the only place the host reads the simulator's types.

use super::*;

/// The simulated scene of a store with ground truth, in the simulator's scene format; `None`
/// for a store without (a real instrument's).
pub fn truth_scene(
    run: &RunReader,
    path: &Path,
) -> Result<Option<sensor_sim::scene::Scene>, ReconError> {
    let Some(scene) = run.truth_scene() else {
        return Ok(None);
    };
    crate::schema::parse(
        scene.clone(),
        &path.join("zarr.json"),
        "mcam.ground_truth.scene",
    )
    .map(Some)
    .map_err(ReconError::from)
}

/// The gauge blocks of a simulated scene, as the evaluation takes them.
pub fn truth_blocks(scene: &sensor_sim::scene::Scene) -> Vec<recon::evaluate::Block> {
    scene
        .blocks
        .iter()
        .map(|b| recon::evaluate::Block {
            center_mm: b.center_mm,
            size_mm: b.size_mm,
            nominal_mm: b.height_mm,
        })
        .collect()
}

pub(super) fn truth_cameras(run: &RunReader, ins: recon::Instrument) -> Option<Vec<recon::Camera>> {
    let cams = run.attributes.geometry.as_ref()?.cameras.as_ref()?;
    cams.iter()
        .map(|c| {
            let p = c.pose;
            Some(recon::Camera::new(
                ins,
                c.row,
                c.col,
                recon::CameraParams {
                    dx: p.dx,
                    dy: p.dy,
                    dz: p.dz,
                    roll: p.roll,
                    pitch: p.pitch,
                    yaw: p.yaw,
                    k1: c.k1,
                    k2: c.k2,
                    p1: 0.0,
                    p2: 0.0,
                    scale: 0.0,
                    photometric: [0.0; 6],
                },
            ))
        })
        .collect()
}
