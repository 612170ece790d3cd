//! Conformance with the PyTorch reference in one place: the tolerance rule,
//! the project's tolerances, the error statistics and the per-tap report.
//! The Rust tests (tests/kernels.rs, tests/model.rs, tests/train_inputs.rs),
//! the browser smoke test (examples/webgpu_smoke.rs) and `conformance
//! --check` all measure with it.
//!
//! Rule, per element: `|got - want| <= atol + rtol |want|`; a non-finite value
//! on either side fails (a NaN golden is a broken golden, not a free pass).

use std::fmt;

use crate::model::HostTensor;

/// `|got - want| <= atol + rtol |want|`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    pub atol: f32,
    pub rtol: f32,
}

impl Tolerance {
    pub const fn new(atol: f32, rtol: f32) -> Self {
        Tolerance { atol, rtol }
    }

    /// One kernel on the committed small golden cases.
    pub const KERNEL: Tolerance = Tolerance::new(1e-5, 1e-4);
    /// One kernel on the generated ViT-B-width cases (reductions over 3072
    /// and 3136 terms).
    pub const KERNEL_LARGE: Tolerance = Tolerance::new(1e-4, 1e-4);
    /// Whole network, coordinates: the tiny config.
    pub const NETWORK_TINY_ATOL: f32 = 1e-4;
    /// Whole network, coordinates: the base-width config.
    pub const NETWORK_BASE_ATOL: f32 = 1e-3;

    /// A network tap: the coordinates (what the pose is computed from) are
    /// gated absolutely at `atol`; features pass through many layers and the
    /// confidence is an exponential, so they also get `rtol` 1e-3.
    pub fn tap(name: &str, atol: f32) -> Tolerance {
        Tolerance::new(atol, if name == "coords" { 0.0 } else { 1e-3 })
    }
}

/// Largest errors of one comparison.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrStats {
    pub max_abs: f32,
    pub max_rel: f32,
    /// Largest `|got - want| / (atol + rtol |want|)`: at most 1 passes.
    pub worst_ratio: f32,
    /// Elements where either side is not finite (each fails).
    pub nonfinite: usize,
    /// The lengths differed (nothing else was compared).
    pub length_mismatch: bool,
}

impl ErrStats {
    /// Compare `got` with `want` (f32 or f64 references) under `tol`.
    pub fn of<W: Copy + Into<f64>>(got: &[f32], want: &[W], tol: Tolerance) -> ErrStats {
        let mut s = ErrStats::default();
        if got.len() != want.len() {
            s.length_mismatch = true;
            return s;
        }
        let (mut abs, mut rel, mut worst) = (0f64, 0f64, 0f64);
        for (&a, &b) in got.iter().zip(want) {
            let (a, b) = (a as f64, b.into());
            if !a.is_finite() || !b.is_finite() {
                s.nonfinite += 1;
                continue;
            }
            let d = (a - b).abs();
            abs = abs.max(d);
            rel = rel.max(d / b.abs().max(1e-6));
            worst = worst.max(d / (tol.atol as f64 + tol.rtol as f64 * b.abs()));
        }
        s.max_abs = abs as f32;
        s.max_rel = rel as f32;
        s.worst_ratio = worst as f32;
        s
    }

    pub fn ok(&self) -> bool {
        !self.length_mismatch && self.nonfinite == 0 && self.worst_ratio <= 1.0
    }
}

/// One labelled comparison: what the tests and tools print, one line each.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    pub label: String,
    pub stats: ErrStats,
    pub tol: Tolerance,
}

impl Report {
    pub fn new<W: Copy + Into<f64>>(label: impl Into<String>, got: &[f32], want: &[W], tol: Tolerance) -> Report {
        Report { label: label.into(), stats: ErrStats::of(got, want, tol), tol }
    }

    pub fn ok(&self) -> bool {
        self.stats.ok()
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.stats;
        let status = if self.ok() { "ok  " } else { "FAIL" };
        if s.length_mismatch {
            return write!(f, "{status} {:<48} length mismatch", self.label);
        }
        write!(
            f,
            "{status} {:<48} max_abs {:.3e}  max_rel {:.3e}  (tol |a-b| <= {:.0e} + {:.0e}|b|, worst {:.2} of tol{})",
            self.label,
            s.max_abs,
            s.max_rel,
            self.tol.atol,
            self.tol.rtol,
            s.worst_ratio,
            if s.nonfinite > 0 { format!(", {} non-finite", s.nonfinite) } else { String::new() }
        )
    }
}

/// Every tap of `got` against the same-named tensor of `want`, in `got`'s
/// order, under `tol(name)`. A tap missing from `want` or of another shape is
/// an error naming it.
pub fn check_taps(
    got: &[(String, HostTensor)],
    want: &[(String, HostTensor)],
    tol: impl Fn(&str) -> Tolerance,
) -> Result<Vec<Report>, String> {
    got.iter()
        .map(|(name, g)| {
            let (_, w) =
                want.iter().find(|(n, _)| n == name).ok_or_else(|| format!("tap {name}: no reference tensor"))?;
            if w.shape != g.shape {
                return Err(format!("tap {name}: shape {:?}, reference {:?}", g.shape, w.shape));
            }
            Ok(Report::new(name.clone(), &g.data, &w.data, tol(name)))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule_passes_within_tolerance_and_fails_outside_or_on_nan() {
        let t = Tolerance::new(1e-3, 1e-2);
        assert!(ErrStats::of(&[1.0, 2.0], &[1.0005f32, 2.02], t).ok());
        let s = ErrStats::of(&[1.0, 2.0], &[1.0f64, 2.05], t);
        assert!(!s.ok() && (s.max_abs - 0.05).abs() < 1e-6, "{s:?}");
        assert!(!ErrStats::of(&[f32::NAN], &[0.0f32], t).ok());
        assert!(!ErrStats::of(&[0.0], &[f32::NAN], t).ok());
        assert!(!ErrStats::of(&[0.0, 1.0], &[0.0f32], t).ok());
        assert_eq!(Tolerance::tap("coords", 1e-4), Tolerance::new(1e-4, 0.0));
    }

    #[test]
    fn taps_are_matched_by_name_and_shape() {
        let h = |shape: Vec<usize>, data: Vec<f32>| HostTensor { shape, data };
        let got = vec![("coords".to_string(), h(vec![2], vec![1.0, 2.0]))];
        let want =
            vec![("other".to_string(), h(vec![1], vec![0.0])), ("coords".to_string(), h(vec![2], vec![1.0, 2.0]))];
        let r = check_taps(&got, &want, |n| Tolerance::tap(n, 1e-4)).unwrap();
        assert!(r[0].ok() && r[0].to_string().starts_with("ok"), "{}", r[0]);
        let bad = vec![("coords".to_string(), h(vec![1, 2], vec![1.0, 2.0]))];
        assert!(check_taps(&got, &bad, |n| Tolerance::tap(n, 1e-4)).unwrap_err().contains("shape"));
        assert!(check_taps(&got, &[], |n| Tolerance::tap(n, 1e-4)).unwrap_err().contains("coords"));
    }
}
