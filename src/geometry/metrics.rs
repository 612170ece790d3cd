//! Pose metrics (SPEC 8), as in the BOP toolkit and OnePose++'s evaluation.
//!
//! * ADD: `mean_x |(R^ x + t^) - (R x + t)|`.
//! * ADD-S: `mean_x min_y |(R^ y + t^) - (R x + t)|`, with an **exact**
//!   nearest-neighbour search (k-d tree over the model vertices, built once in
//!   [`ModelIndex`]; `O(n log n)` for 10k-vertex models).
//! * Proj2D: mean pixel distance of the projected vertices (full-image `K`).
//! * rotation error `arccos((tr(R^ R^T) - 1) / 2)` (clamped), translation error
//!   `|t^ - t|`, and the n cm - n deg criterion.

use glam::DVec3;

use super::camera::{Intrinsics, Pose};
use super::error::{check_intrinsics, check_pose, GeometryError, Result};

/// Rotation error in radians: `arccos((tr(R^ R^T) - 1) / 2)`, trace clamped.
pub fn rotation_error(gt: &Pose, est: &Pose) -> f64 {
    let m = est.r * gt.r.transpose();
    let tr = m.x_axis.x + m.y_axis.y + m.z_axis.z;
    ((tr - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
}

/// Rotation error in degrees.
pub fn rotation_error_deg(gt: &Pose, est: &Pose) -> f64 {
    rotation_error(gt, est).to_degrees()
}

/// Translation error `|t^ - t|` (metres).
pub fn translation_error(gt: &Pose, est: &Pose) -> f64 {
    (est.t - gt.t).length()
}

/// The n cm - n deg criterion: `|t^ - t| < n cm` and rotation error `< n deg`.
pub fn cm_deg(gt: &Pose, est: &Pose, n: f64) -> bool {
    translation_error(gt, est) < n * 0.01 && rotation_error_deg(gt, est) < n
}

fn check_model(model: &[DVec3]) -> Result<()> {
    if model.is_empty() {
        return Err(GeometryError::EmptyModel);
    }
    if let Some(i) = model.iter().position(|v| !v.is_finite()) {
        return Err(GeometryError::NonFiniteModel(i));
    }
    Ok(())
}

/// ADD (metres).
pub fn add(model: &[DVec3], gt: &Pose, est: &Pose) -> Result<f64> {
    check_model(model)?;
    check_pose(gt)?;
    check_pose(est)?;
    let s: f64 = model.iter().map(|x| (est.apply(*x) - gt.apply(*x)).length()).sum();
    Ok(s / model.len() as f64)
}

/// ADD-S (metres), exact; builds a k-d tree each call (use [`ModelIndex`] to reuse it).
pub fn add_s(model: &[DVec3], gt: &Pose, est: &Pose) -> Result<f64> {
    ModelIndex::new(model)?.add_s(gt, est)
}

/// Proj2D (pixels): mean distance between the projections of the model under
/// both poses. A vertex behind the camera under either pose makes it infinite.
pub fn proj2d(model: &[DVec3], k: &Intrinsics, gt: &Pose, est: &Pose) -> Result<f64> {
    check_model(model)?;
    check_intrinsics(k)?;
    check_pose(gt)?;
    check_pose(est)?;
    let mut s = 0.0;
    for x in model {
        match (k.project(gt.apply(*x)), k.project(est.apply(*x))) {
            (Some(a), Some(b)) => s += ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt(),
            _ => return Ok(f64::INFINITY),
        }
    }
    Ok(s / model.len() as f64)
}

/// Model diameter: the largest distance between two vertices (exact, `O(n^2)`).
pub fn model_diameter(model: &[DVec3]) -> Result<f64> {
    check_model(model)?;
    let mut best = 0.0f64;
    for (i, a) in model.iter().enumerate() {
        for b in &model[i + 1..] {
            best = best.max(a.distance_squared(*b));
        }
    }
    Ok(best.sqrt())
}

/// ADD(-S) correctness: `err < frac * diameter` (BOP/LINEMOD uses `frac = 0.1`).
pub fn add_correct(err: f64, diameter: f64, frac: f64) -> bool {
    err < frac * diameter
}

/// A model with an exact nearest-neighbour index (k-d tree) for ADD-S.
#[derive(Clone, Debug)]
pub struct ModelIndex {
    /// Vertices, reordered into k-d tree order.
    points: Vec<DVec3>,
    /// Split axis of the node whose median is at this index.
    axis: Vec<u8>,
    original: Vec<DVec3>,
}

const LEAF: usize = 8;

impl ModelIndex {
    pub fn new(model: &[DVec3]) -> Result<Self> {
        check_model(model)?;
        let mut points = model.to_vec();
        let mut axis = vec![0u8; points.len()];
        build(&mut points, &mut axis);
        Ok(Self { points, axis, original: model.to_vec() })
    }

    pub fn vertices(&self) -> &[DVec3] {
        &self.original
    }

    /// Exact distance from `q` to the nearest model vertex.
    pub fn nearest_distance(&self, q: DVec3) -> f64 {
        let mut best = f64::INFINITY;
        search(&self.points, &self.axis, q, &mut best);
        best.sqrt()
    }

    /// ADD-S (metres).
    pub fn add_s(&self, gt: &Pose, est: &Pose) -> Result<f64> {
        check_pose(gt)?;
        check_pose(est)?;
        // |R^ y + t^ - (R x + t)| = |y - R^T^ (R x + t - t^)|: search in the model frame.
        let rt = est.r.transpose();
        let mut s = 0.0;
        for x in &self.original {
            let q = rt * (gt.apply(*x) - est.t);
            s += self.nearest_distance(q);
        }
        Ok(s / self.original.len() as f64)
    }

    pub fn add(&self, gt: &Pose, est: &Pose) -> Result<f64> {
        add(&self.original, gt, est)
    }
}

fn build(pts: &mut [DVec3], axis: &mut [u8]) {
    let n = pts.len();
    if n <= LEAF {
        return;
    }
    let (mut lo, mut hi) = (pts[0], pts[0]);
    for p in pts.iter() {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let ext = hi - lo;
    let ax = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = n / 2;
    pts.select_nth_unstable_by(mid, |a, b| a[ax].total_cmp(&b[ax]));
    axis[mid] = ax as u8;
    let (l, r) = pts.split_at_mut(mid);
    let (la, ra) = axis.split_at_mut(mid);
    build(l, la);
    build(&mut r[1..], &mut ra[1..]);
}

fn search(pts: &[DVec3], axis: &[u8], q: DVec3, best: &mut f64) {
    let n = pts.len();
    if n <= LEAF {
        for p in pts {
            let d = p.distance_squared(q);
            if d < *best {
                *best = d;
            }
        }
        return;
    }
    let mid = n / 2;
    let ax = axis[mid] as usize;
    let p = pts[mid];
    let d = p.distance_squared(q);
    if d < *best {
        *best = d;
    }
    let diff = q[ax] - p[ax];
    let (near, near_ax, far, far_ax) = if diff < 0.0 {
        (&pts[..mid], &axis[..mid], &pts[mid + 1..], &axis[mid + 1..])
    } else {
        (&pts[mid + 1..], &axis[mid + 1..], &pts[..mid], &axis[..mid])
    };
    search(near, near_ax, q, best);
    if diff * diff < *best {
        search(far, far_ax, q, best);
    }
}
