//! Small robust statistics shared by the capture import and the estimator.

use glam::DVec3;

/// The upper median of `v` (the higher middle value of an even count); 0
/// when empty.
pub(crate) fn upper_median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(s.len() / 2).copied().unwrap_or(0.0)
}

/// The per-axis [`upper_median`] of `points`.
pub(crate) fn median_point(points: &[DVec3]) -> DVec3 {
    let axis = |f: fn(&DVec3) -> f64| upper_median(&points.iter().map(f).collect::<Vec<_>>());
    DVec3::new(axis(|p| p.x), axis(|p| p.y), axis(|p| p.z))
}
