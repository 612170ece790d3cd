//! Checks of raw numbers from outside (files, bindings) before they become
//! geometry types. Each returns `None` when the value is usable, else the
//! problem in words; the caller adds which field it was.

use glam::DMat3;

use super::Intrinsics;

/// All three sizes positive (and finite).
pub fn check_size(s: &[f64; 3]) -> Option<String> {
    (!s.iter().all(|&x| x.is_finite() && x > 0.0)).then(|| format!("sizes must be positive, got {s:?}"))
}

/// A pinhole matrix `[fx, 0, cx, 0, fy, cy, 0, 0, 1]` that can be inverted.
pub fn check_intrinsics_matrix(k: &[f64; 9]) -> Option<String> {
    if k.iter().any(|x| !x.is_finite()) {
        return Some("not finite".into());
    }
    let bottom_ok = k[6].abs() < 1e-9 && k[7].abs() < 1e-9 && (k[8] - 1.0).abs() < 1e-9;
    if !bottom_ok || k[3].abs() > 1e-9 {
        return Some(format!("not a pinhole matrix [fx, 0, cx, 0, fy, cy, 0, 0, 1]: {k:?}"));
    }
    if k[1].abs() > 1e-9 * k[0].abs().max(1.0) {
        return Some(format!("non-zero skew {} is not supported", k[1]));
    }
    if !Intrinsics::from_row_major(k).is_valid() {
        return Some(format!("not invertible (fx = {}, fy = {})", k[0], k[4]));
    }
    None
}

/// Orthonormal within `tolerance` and a proper rotation (det +1).
pub fn check_rotation(r: &[f64; 9], tolerance: f64) -> Option<String> {
    if r.iter().any(|x| !x.is_finite()) {
        return Some("not finite".into());
    }
    let m = DMat3::from_cols_array(r).transpose();
    let e = m.transpose() * m - DMat3::IDENTITY;
    let err = e.to_cols_array().iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if err > tolerance {
        return Some(format!("not a rotation: max |R^T R - I| = {err:.3e} (tolerance {tolerance:e})"));
    }
    if m.determinant() < 0.0 {
        return Some("not a rotation: determinant is -1 (a reflection)".into());
    }
    None
}

pub fn check_box(b: &[f64; 4]) -> Option<String> {
    if b.iter().any(|x| !x.is_finite()) {
        return Some("not finite".into());
    }
    (b[2] <= 0.0 || b[3] <= 0.0).then(|| format!("width and height must be positive, got {b:?}"))
}
