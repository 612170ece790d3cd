//! The `nearest-ref` retrieval baseline (issue: "Baseline and evaluation").
//!
//! For a query, take the reference whose viewing direction (SPEC 7) is closest
//! to the query's, turn its rotation about the query camera's optical axis by
//! the angle that best aligns it with the ground truth, and use the
//! ground-truth translation. It is an oracle template matcher: the best that
//! any method which picks one of the K references and rotates it in the image
//! plane can do. A network that beats it interpolates between views.

use glam::{DMat3, DVec3};

use crate::geometry::{viewing_direction, Pose};

/// The baseline pose for a query with ground truth `gt`, given the selected
/// references' poses and the proxy centre (object frame). `None` without references.
pub fn nearest_ref_pose(refs: &[Pose], centre: DVec3, gt: &Pose) -> Option<Pose> {
    let q = viewing_direction(gt, centre)?;
    let best = refs
        .iter()
        .filter_map(|p| viewing_direction(p, centre).map(|d| (d.dot(q), p)))
        .max_by(|a, b| a.0.total_cmp(&b.0))?
        .1;
    Some(Pose::new(best_roll(&best.r, &gt.r) * best.r, gt.t))
}

/// The rotation `Rz` about the camera's z axis maximizing `tr(Rz R_ref R_gt^T)`,
/// i.e. minimizing the geodesic angle between `Rz R_ref` and `R_gt`.
fn best_roll(r_ref: &DMat3, r_gt: &DMat3) -> DMat3 {
    let m = *r_ref * r_gt.transpose();
    // tr(Rz M) = cos(a) (m00 + m11) + sin(a) (m01 - m10) + m22 (glam: col-major, m.col(j)[i] = m_ij).
    let at = |i: usize, j: usize| m.col(j)[i];
    let a = (at(0, 1) - at(1, 0)).atan2(at(0, 0) + at(1, 1));
    DMat3::from_rotation_z(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rot_err(a: &DMat3, b: &DMat3) -> f64 {
        let m = *a * b.transpose();
        ((m.col(0).x + m.col(1).y + m.col(2).z - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }

    #[test]
    fn a_pure_roll_is_undone_exactly_and_the_nearest_view_is_chosen() {
        let base = DMat3::from_rotation_x(0.3) * DMat3::from_rotation_y(-0.4);
        let t = DVec3::new(0.01, -0.02, 0.5);
        // Query = reference 1 rolled by 50 degrees about the optical axis.
        let gt = Pose::new(DMat3::from_rotation_z(50f64.to_radians()) * base, t);
        let refs = [
            Pose::new(DMat3::from_rotation_y(2.0) * base, t),
            Pose::new(base, t),
            Pose::new(DMat3::from_rotation_x(1.2) * base, t),
        ];
        let p = nearest_ref_pose(&refs, DVec3::ZERO, &gt).unwrap();
        assert!(rot_err(&p.r, &gt.r) < 1e-6, "{}", rot_err(&p.r, &gt.r));
        assert_eq!(p.t, gt.t);
        // Off-axis gap: the error is at most the angle between viewing directions.
        let gt2 = Pose::new(DMat3::from_rotation_y(0.2) * base, t);
        let p2 = nearest_ref_pose(&refs, DVec3::ZERO, &gt2).unwrap();
        let e = rot_err(&p2.r, &gt2.r);
        assert!(e > 0.0 && e <= 0.2 + 1e-9, "{e}");
        // Any other roll is worse.
        for a in [-0.1f64, 0.05, 0.3] {
            let other = DMat3::from_rotation_z(a) * p2.r;
            assert!(rot_err(&other, &gt2.r) >= e - 1e-12);
        }
    }
}
