//! Perspective-n-Point (SPEC 6): SQPnP, RANSAC around it, and a
//! Levenberg-Marquardt polish of the reprojection error.
//!
//! Inputs are object points (object frame, metres), image points in **pixels**
//! (centre coordinates) and intrinsics, except for [`sqpnp`], which takes
//! normalized image coordinates. All functions validate their input and return
//! [`GeometryError`](super::GeometryError) instead of panicking.

pub mod ransac;
pub mod sqpnp;

use glam::{DMat3, DQuat, DVec2, DVec3};
use nalgebra::{Matrix6, Vector6};

use super::camera::{Intrinsics, Pose};
use super::error::{check_intrinsics, check_pose, GeometryError, Result};

pub use ransac::{solve_pnp_ransac, PnpResult, RansacOptions};
pub use sqpnp::{sqpnp, SqpnpSolution};

pub(crate) fn validate(object: &[DVec3], image: &[DVec2], weights: Option<&[f64]>) -> Result<()> {
    if object.len() != image.len() {
        return Err(GeometryError::LengthMismatch { object: object.len(), image: image.len() });
    }
    if object.len() < 4 {
        return Err(GeometryError::TooFewPoints(object.len()));
    }
    if let Some(i) = object.iter().position(|p| !p.is_finite()) {
        return Err(GeometryError::NonFiniteInput { what: "object point", index: i });
    }
    if let Some(i) = image.iter().position(|p| !p.is_finite()) {
        return Err(GeometryError::NonFiniteInput { what: "image point", index: i });
    }
    if let Some(w) = weights {
        if w.len() != object.len() {
            return Err(GeometryError::WeightLengthMismatch { got: w.len(), expected: object.len() });
        }
        if let Some(i) = w.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(GeometryError::BadWeight { index: i, value: w[i] });
        }
        // No point carries information: refuse rather than fall back to equal weights.
        if w.iter().all(|v| *v == 0.0) {
            return Err(GeometryError::Degenerate("all weights are zero"));
        }
    }
    Ok(())
}

/// Pixel -> normalized image coordinates.
pub fn normalize_points(k: &Intrinsics, image: &[DVec2]) -> Vec<DVec2> {
    image.iter().map(|p| DVec2::new((p.x - k.cx) / k.fx, (p.y - k.cy) / k.fy)).collect()
}

/// SQPnP on pixel coordinates (weighted), no RANSAC.
pub fn solve_pnp(object: &[DVec3], image: &[DVec2], k: &Intrinsics, weights: Option<&[f64]>) -> Result<Pose> {
    check_intrinsics(k)?;
    validate(object, image, weights)?;
    let norm = normalize_points(k, image);
    Ok(sqpnp::solve_unchecked(object, &norm, weights)?.pose)
}

/// Per-point reprojection error in pixels (`inf` for points not in front of the camera).
pub fn reprojection_errors(object: &[DVec3], image: &[DVec2], k: &Intrinsics, pose: &Pose) -> Vec<f64> {
    object
        .iter()
        .zip(image)
        .map(|(x, u)| match k.project(pose.apply(*x)) {
            Some((pu, pv)) => ((pu - u.x).powi(2) + (pv - u.y).powi(2)).sqrt(),
            None => f64::INFINITY,
        })
        .collect()
}

/// Levenberg-Marquardt on the weighted squared reprojection error (pixels),
/// starting from `pose`; rotation updated multiplicatively (`exp([w]x) R`).
/// Points not in front of the camera are ignored. Returns the refined pose
/// (the input pose if no step decreases the cost).
pub fn refine_lm(
    object: &[DVec3],
    image: &[DVec2],
    k: &Intrinsics,
    weights: Option<&[f64]>,
    pose: &Pose,
    max_iterations: usize,
) -> Result<Pose> {
    check_intrinsics(k)?;
    check_pose(pose)?;
    validate(object, image, weights)?;
    Ok(refine_lm_unchecked(object, image, k, weights, pose, max_iterations))
}

pub(crate) fn refine_lm_unchecked(
    object: &[DVec3],
    image: &[DVec2],
    k: &Intrinsics,
    weights: Option<&[f64]>,
    pose: &Pose,
    max_iterations: usize,
) -> Pose {
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let cost_of = |p: &Pose| -> f64 {
        let mut c = 0.0;
        for (i, (x, u)) in object.iter().zip(image).enumerate() {
            let q = p.apply(*x);
            if q.z <= 0.0 {
                continue;
            }
            let du = k.fx * q.x / q.z + k.cx - u.x;
            let dv = k.fy * q.y / q.z + k.cy - u.y;
            c += w(i) * (du * du + dv * dv);
        }
        c
    };
    let mut cur = *pose;
    let mut cost = cost_of(&cur);
    let mut lambda = 1e-3;
    for _ in 0..max_iterations {
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        for (i, (x, u)) in object.iter().zip(image).enumerate() {
            let wi = w(i);
            if wi == 0.0 {
                continue;
            }
            let rx = cur.r * *x;
            let q = rx + cur.t;
            if q.z <= 0.0 {
                continue;
            }
            let iz = 1.0 / q.z;
            let ru = k.fx * q.x * iz + k.cx - u.x;
            let rv = k.fy * q.y * iz + k.cy - u.y;
            // d(u,v)/dq
            let du = [k.fx * iz, 0.0, -k.fx * q.x * iz * iz];
            let dv = [0.0, k.fy * iz, -k.fy * q.y * iz * iz];
            // dq/dw = -[rx]x, dq/dt = I
            let skew = |d: [f64; 3]| -> [f64; 3] {
                // d^T (-[rx]x) = (rx x d)^T ... computed explicitly
                let c = DVec3::from_array(d);
                let v = rx.cross(c);
                [v.x, v.y, v.z]
            };
            let ju_w = skew(du);
            let jv_w = skew(dv);
            let ju = Vector6::new(ju_w[0], ju_w[1], ju_w[2], du[0], du[1], du[2]);
            let jv = Vector6::new(jv_w[0], jv_w[1], jv_w[2], dv[0], dv[1], dv[2]);
            jtj += (ju * ju.transpose() + jv * jv.transpose()) * wi;
            jtr += (ju * ru + jv * rv) * wi;
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut a = jtj;
            for d in 0..6 {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let step = match a.cholesky() {
                Some(ch) => ch.solve(&(-jtr)),
                None => {
                    lambda *= 10.0;
                    continue;
                }
            };
            let dw = DVec3::new(step[0], step[1], step[2]);
            let dt = DVec3::new(step[3], step[4], step[5]);
            let dr = DMat3::from_quat(DQuat::from_scaled_axis(dw));
            let cand = Pose::new(dr * cur.r, cur.t + dt);
            let c = cost_of(&cand);
            if c.is_finite() && c < cost {
                let rel = (cost - c) / cost.max(1e-300);
                cur = cand;
                cost = c;
                lambda = (lambda * 0.1).max(1e-12);
                improved = rel > 1e-12 && step.norm() > 1e-14;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    cur
}
