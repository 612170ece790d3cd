//! Small robust statistics shared by the capture import and the estimator.

use glam::DVec3;

/// The median of `v` (the mean of the two middle values of an even count);
/// `None` when empty.
pub(crate) fn median(v: &[f64]) -> Option<f64> {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    match s.len() {
        0 => None,
        n if n % 2 == 1 => Some(s[m]),
        _ => Some(0.5 * (s[m - 1] + s[m])),
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_of_odd_even_and_empty_sets() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(upper_median(&[4.0, 1.0, 3.0, 2.0]), 3.0);
        assert_eq!(upper_median(&[]), 0.0);
    }
}
