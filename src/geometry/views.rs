//! Reference view selection by farthest-point sampling of viewing directions (SPEC 7).
//!
//! The viewing direction of a view is the unit vector from the object centre
//! to the camera centre in the object frame, `normalize(-R^T t - centre)`.
//! Greedy FPS: start from one view, then repeatedly add the view whose minimum
//! angle to the selected set is largest (ties: lowest index), until `k` views
//! are selected (all views, in FPS order, when fewer are available).

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::camera::Pose;
use super::error::{GeometryError, Result};

/// How the first view is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FpsStart {
    /// The first view (index 0).
    First,
    /// A given index (clamped errors are reported as `DegenerateView`).
    Index(usize),
    /// A uniformly random view drawn with `ChaCha8Rng::seed_from_u64(seed)`.
    Seeded(u64),
}

/// Unit viewing direction of `pose` about the object-frame point `centre`.
pub fn viewing_direction(pose: &Pose, centre: DVec3) -> Option<DVec3> {
    let d = pose.camera_centre_in_object() - centre;
    let len = d.length();
    if len.is_finite() && len > 1e-12 {
        Some(d / len)
    } else {
        None
    }
}

/// Farthest-point sampling on unit vectors (angular distance). Returns indices
/// into `dirs` in selection order.
pub fn farthest_point_sampling(dirs: &[DVec3], k: usize, start: FpsStart) -> Result<Vec<usize>> {
    let n = dirs.len();
    if n == 0 || k == 0 {
        return Ok(Vec::new());
    }
    let mut unit = Vec::with_capacity(n);
    for (i, d) in dirs.iter().enumerate() {
        let len = d.length();
        if !(len.is_finite() && len > 1e-12) {
            return Err(GeometryError::DegenerateView(i));
        }
        unit.push(*d / len);
    }
    let first = match start {
        FpsStart::First => 0,
        FpsStart::Index(i) if i < n => i,
        FpsStart::Index(i) => return Err(GeometryError::DegenerateView(i)),
        FpsStart::Seeded(seed) => ChaCha8Rng::seed_from_u64(seed).random_range(0..n),
    };
    let k = k.min(n);
    let angle = |a: DVec3, b: DVec3| a.dot(b).clamp(-1.0, 1.0).acos();
    let mut selected = Vec::with_capacity(k);
    let mut taken = vec![false; n];
    let mut min_angle = vec![f64::INFINITY; n];
    let mut cur = first;
    loop {
        selected.push(cur);
        taken[cur] = true;
        if selected.len() == k {
            break;
        }
        let mut best = usize::MAX;
        let mut best_a = f64::NEG_INFINITY;
        for i in 0..n {
            if taken[i] {
                continue;
            }
            min_angle[i] = min_angle[i].min(angle(unit[i], unit[cur]));
            if min_angle[i] > best_a {
                best_a = min_angle[i];
                best = i;
            }
        }
        if best == usize::MAX {
            break;
        }
        cur = best;
    }
    Ok(selected)
}

/// Select `k` reference views out of `poses` (object-to-camera) by FPS of
/// their viewing directions about the object-frame point `centre` (usually
/// the proxy-box centre, or the origin as in SPEC 7's `-R^T t`).
pub fn select_views(poses: &[Pose], centre: DVec3, k: usize, start: FpsStart) -> Result<Vec<usize>> {
    let mut dirs = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        dirs.push(viewing_direction(p, centre).ok_or(GeometryError::DegenerateView(i))?);
    }
    farthest_point_sampling(&dirs, k, start)
}
