//! SQPnP (Terzakis & Lourakis, ECCV 2020), implemented from the paper with nalgebra.
//!
//! With normalized image points `m_i = (x_i, y_i)`, object points `M_i` and
//! weights `w_i`, the cost is `sum_i w_i |A_i (R M_i + t)|^2` with
//! `A_i = [[1, 0, -x_i], [0, 1, -y_i]]`, i.e. `Q_i = w_i A_i^T A_i`.
//! Writing `R M_i = B_i r` (`r` = row-major `vec(R)`), the optimal translation
//! is `t = P r` with `P = -(sum Q_i)^-1 sum Q_i B_i`, and the cost becomes
//! `r^T Omega r` with the 9x9 PSD `Omega = sum (B_i + P)^T Q_i (B_i + P)`.
//!
//! The global minimum over rotations is found by sequential quadratic
//! programming on the 6 orthogonality constraints `h(r) = 0`, started from the
//! nearest rotations of `+-sqrt(3) e` for every eigenvector `e` of `Omega` in
//! its (numerical) null space, and from further eigenvectors (by increasing
//! eigenvalue `s_j`) while the best cost found is above `3 s_j` (the paper's
//! bound on the region of attraction). Each SQP step solves the linearized KKT
//! system by splitting `delta` into the row space of the constraint Jacobian
//! `H` (from `H^T delta = -h`) and its 3-dimensional null space (minimizing the
//! quadratic model there); it stops when `|delta|^2 < 1e-10` or after 15 steps.
//! The result is projected on SO(3) (SVD), and the lowest-cost solution with
//! the object in front of the camera (weighted majority of positive depths) wins.
//!
//! Numerical conditioning: object points are centred and scaled to unit RMS
//! radius and the weights to unit mean before `Omega` is built; this is an
//! exact reparametrisation (`R` unchanged, `t` mapped back).

use glam::{DMat3, DVec2, DVec3};
use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen, Vector3};

use super::super::camera::Pose;
use super::super::error::{GeometryError, Result};
use super::validate;

type M9 = SMatrix<f64, 9, 9>;
type V9 = SVector<f64, 9>;
type M39 = SMatrix<f64, 3, 9>;

const SQP_SQUARED_TOLERANCE: f64 = 1e-10;
const SQP_MAX_STEPS: usize = 15;
/// Eigenvalues below `RANK_TOLERANCE * n` (unit-mean weights, unit-RMS points)
/// count as null space.
const RANK_TOLERANCE: f64 = 1e-7;
const ORTHOGONALITY_SQ_THRESHOLD: f64 = 1e-8;

/// An SQPnP solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SqpnpSolution {
    pub pose: Pose,
    /// Weighted algebraic cost `r^T Omega r` (normalized units: unit-mean
    /// weights, object points scaled to unit RMS radius).
    pub cost: f64,
}

/// Solve PnP with SQPnP from normalized image points `(x, y) = K^-1 (u, v, 1)`.
/// `weights` (optional, `>= 0`) weight each correspondence's squared error.
pub fn sqpnp(object: &[DVec3], image_norm: &[DVec2], weights: Option<&[f64]>) -> Result<SqpnpSolution> {
    validate(object, image_norm, weights)?;
    solve_unchecked(object, image_norm, weights)
}

/// SQPnP without re-validating the inputs.
pub(crate) fn solve_unchecked(object: &[DVec3], image: &[DVec2], weights: Option<&[f64]>) -> Result<SqpnpSolution> {
    solve_with(object, image, weights, SQP_SQUARED_TOLERANCE)
}

/// SQPnP with a given SQP stopping tolerance on `|delta|^2`. RANSAC's minimal
/// solver uses a looser one (hypotheses only rank inliers; the final refit
/// uses the default `1e-10`).
pub(crate) fn solve_with(
    object: &[DVec3],
    image: &[DVec2],
    weights: Option<&[f64]>,
    sqp_tol: f64,
) -> Result<SqpnpSolution> {
    let n = object.len();
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let wsum: f64 = (0..n).map(w).sum();
    if !(wsum > 0.0) || !wsum.is_finite() {
        return Err(GeometryError::Degenerate("all weights are zero"));
    }
    let wscale = n as f64 / wsum;

    // Centre and scale the object points.
    let mut mean = DVec3::ZERO;
    for (i, p) in object.iter().enumerate() {
        mean += *p * w(i);
    }
    mean /= wsum;
    let mut var = 0.0;
    for (i, p) in object.iter().enumerate() {
        var += w(i) * p.distance_squared(mean);
    }
    var /= wsum;
    let scale = var.sqrt();
    if !(scale > 1e-12 * (1.0 + mean.length())) {
        return Err(GeometryError::Degenerate("all object points are identical"));
    }
    let inv_scale = 1.0 / scale;
    let pts: Vec<DVec3> = object.iter().map(|p| (*p - mean) * inv_scale).collect();

    // Collinearity: second eigenvalue of the weighted covariance (trace 1).
    let mut cov = Matrix3::<f64>::zeros();
    for (i, p) in pts.iter().enumerate() {
        let v = Vector3::new(p.x, p.y, p.z);
        cov += v * v.transpose() * (w(i) / wsum);
    }
    let mut ev: Vec<f64> = cov.symmetric_eigenvalues().iter().copied().collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    if !(ev[1] > 1e-10) {
        return Err(GeometryError::Degenerate("object points are collinear"));
    }

    // Build Omega and P.
    let mut qsum = Matrix3::<f64>::zeros();
    let mut qb = M39::zeros();
    let mut omega = M9::zeros();
    for i in 0..n {
        let wi = w(i) * wscale;
        if wi == 0.0 {
            continue;
        }
        let (x, y) = (image[i].x, image[i].y);
        let q = [[wi, 0.0, -wi * x], [0.0, wi, -wi * y], [-wi * x, -wi * y, wi * (x * x + y * y)]];
        let m = [pts[i].x, pts[i].y, pts[i].z];
        let mm = [
            [m[0] * m[0], m[0] * m[1], m[0] * m[2]],
            [m[1] * m[0], m[1] * m[1], m[1] * m[2]],
            [m[2] * m[0], m[2] * m[1], m[2] * m[2]],
        ];
        for a in 0..3 {
            for b in 0..3 {
                let qab = q[a][b];
                if qab == 0.0 {
                    continue;
                }
                qsum[(a, b)] += qab;
                for c in 0..3 {
                    qb[(a, 3 * b + c)] += qab * m[c];
                    for d in 0..3 {
                        omega[(3 * a + c, 3 * b + d)] += qab * mm[c][d];
                    }
                }
            }
        }
    }
    let qeig = qsum.symmetric_eigenvalues();
    let (qmin, qmax) = (qeig.min(), qeig.max());
    if !(qmin > 1e-12 * qmax) {
        return Err(GeometryError::Degenerate("image points are identical"));
    }
    let qinv = qsum.try_inverse().ok_or(GeometryError::Degenerate("image points are identical"))?;
    let p_mat: M39 = -(qinv * qb);
    omega += qb.transpose() * p_mat;
    // Symmetrize against rounding.
    omega = (omega + omega.transpose()) * 0.5;

    let eig = SymmetricEigen::new(omega);
    let mut order: Vec<usize> = (0..9).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let lambda: Vec<f64> = order.iter().map(|&j| eig.eigenvalues[j].max(0.0)).collect();
    let tol = RANK_TOLERANCE * n as f64;
    let null_dim = lambda.iter().take(6).filter(|&&l| l < tol).count().max(1);

    let mut best: Option<(f64, V9)> = None;
    let consider = |r: V9, best: &mut Option<(f64, V9)>| {
        let cost = (r.transpose() * omega * r)[(0, 0)];
        if !cost.is_finite() {
            return;
        }
        if best.as_ref().is_some_and(|(c, _)| *c <= cost) {
            return;
        }
        // Cheirality: weighted majority of points in front of the camera.
        let t = p_mat * r;
        let mut front = 0.0;
        for (i, p) in pts.iter().enumerate() {
            let z = r[6] * p.x + r[7] * p.y + r[8] * p.z + t[2];
            if z > 0.0 {
                front += w(i);
            }
        }
        if front > 0.5 * wsum {
            *best = Some((cost, r));
        }
    };
    let run_from = |e: V9, best: &mut Option<(f64, V9)>| {
        if orthogonality_sq_error(&e) < ORTHOGONALITY_SQ_THRESHOLD {
            let e = if det9(&e) < 0.0 { -e } else { e };
            // Nearly orthogonal is not a rotation (|R^T R - I| up to 1e-4): project it.
            consider(nearest_rotation(&e).unwrap_or(e), best);
            return;
        }
        for sign in [1.0, -1.0] {
            if let Some(r0) = nearest_rotation(&(e * sign)) {
                if let Some(r) = run_sqp(r0, &omega, sqp_tol) {
                    consider(r, best);
                }
            }
        }
    };
    let sqrt3 = 3f64.sqrt();
    for &j in order.iter().take(null_dim) {
        run_from(eig.eigenvectors.column(j).into_owned() * sqrt3, &mut best);
    }
    let mut c = null_dim;
    while c < 9 {
        let bound = 3.0 * lambda[c];
        match best {
            Some((cost, _)) if cost <= bound => break,
            _ => {}
        }
        run_from(eig.eigenvectors.column(order[c]).into_owned() * sqrt3, &mut best);
        c += 1;
    }

    let (cost, r) = best.ok_or(GeometryError::NoSolution)?;
    let t = p_mat * r;
    let rot =
        DMat3::from_cols(DVec3::new(r[0], r[3], r[6]), DVec3::new(r[1], r[4], r[7]), DVec3::new(r[2], r[5], r[8]));
    let t_norm = DVec3::new(t[0], t[1], t[2]);
    // X_cam = R M + t = scale (R M' + t'), M' = (M - mean)/scale.
    let t_full = t_norm * scale - rot * mean;
    Ok(SqpnpSolution { pose: Pose::new(rot, t_full), cost })
}

/// Whether the object points (unweighted) are all identical or collinear, and
/// the image points all identical: configurations no PnP solver can resolve.
pub(crate) fn check_configuration(object: &[DVec3], image: &[DVec2]) -> Result<()> {
    let n = object.len().max(1) as f64;
    let mean = object.iter().fold(DVec3::ZERO, |a, p| a + *p) / n;
    let mut cov = Matrix3::<f64>::zeros();
    for p in object {
        let d = *p - mean;
        let v = Vector3::new(d.x, d.y, d.z);
        cov += v * v.transpose() / n;
    }
    let tr = cov.trace();
    if !(tr.sqrt() > 1e-12 * (1.0 + mean.length())) {
        return Err(GeometryError::Degenerate("all object points are identical"));
    }
    let mut ev: Vec<f64> = cov.symmetric_eigenvalues().iter().copied().collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    if !(ev[1] > 1e-10 * tr) {
        return Err(GeometryError::Degenerate("object points are collinear"));
    }
    let m = image.iter().fold(DVec2::ZERO, |a, p| a + *p) / n;
    let spread = image.iter().map(|p| p.distance_squared(m)).fold(0.0, f64::max);
    if !(spread.sqrt() > 1e-12 * (1.0 + m.length())) {
        return Err(GeometryError::Degenerate("image points are identical"));
    }
    Ok(())
}

fn det9(r: &V9) -> f64 {
    r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) + r[2] * (r[3] * r[7] - r[4] * r[6])
}

/// `|R R^T - I|_F^2` for the row-major 3x3 `r`.
fn orthogonality_sq_error(r: &V9) -> f64 {
    let m = Matrix3::new(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]);
    (m * m.transpose() - Matrix3::identity()).norm_squared()
}

/// Solve the SPD system `a x = b` by an in-place Cholesky factorization
/// (small fixed sizes; `None` if `a` is not numerically positive definite).
#[inline]
#[allow(clippy::needless_range_loop)] // indices as in the textbook recurrence
fn chol_solve<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if !(d > 1e-300) {
            return None;
        }
        let d = d.sqrt();
        a[j][j] = d;
        for i in j + 1..N {
            let mut v = a[i][j];
            for k in 0..j {
                v -= a[i][k] * a[j][k];
            }
            a[i][j] = v / d;
        }
    }
    for i in 0..N {
        let mut v = b[i];
        for k in 0..i {
            v -= a[i][k] * b[k];
        }
        b[i] = v / a[i][i];
    }
    for i in (0..N).rev() {
        let mut v = b[i];
        for k in i + 1..N {
            v -= a[k][i] * b[k];
        }
        b[i] = v / a[i][i];
    }
    Some(b)
}

/// Row-major 3x3 cofactor matrix (`det(M) M^-T`) and determinant.
#[inline]
fn cofactor(m: &[f64; 9]) -> ([f64; 9], f64) {
    let c = [
        m[4] * m[8] - m[5] * m[7],
        m[5] * m[6] - m[3] * m[8],
        m[3] * m[7] - m[4] * m[6],
        m[2] * m[7] - m[1] * m[8],
        m[0] * m[8] - m[2] * m[6],
        m[1] * m[6] - m[0] * m[7],
        m[1] * m[5] - m[2] * m[4],
        m[2] * m[3] - m[0] * m[5],
        m[0] * m[4] - m[1] * m[3],
    ];
    let det = m[0] * c[0] + m[1] * c[1] + m[2] * c[2];
    (c, det)
}

/// Nearest rotation (Frobenius) of a row-major 3x3 matrix.
///
/// For `det > 0` this is the orthogonal polar factor, computed by the scaled
/// Newton iteration `X <- (g X + (g X)^-T) / 2`, `g = |det X|^(-1/3)`
/// (quadratic convergence, a few 3x3 cofactor evaluations); otherwise, or if
/// the iteration does not converge, by SVD (`U diag(1, 1, det(U V^T)) V^T`).
pub(crate) fn nearest_rotation(r: &V9) -> Option<V9> {
    if !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut x = [r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]];
    let (_, d0) = cofactor(&x);
    let n2 = r.norm_squared();
    if d0 > 1e-12 * n2 * n2.sqrt() {
        for _ in 0..20 {
            let (c, det) = cofactor(&x);
            if !(det > 0.0) {
                break;
            }
            let g = 1.0 / det.abs().cbrt();
            let mut diff = 0.0;
            for i in 0..9 {
                let nx = 0.5 * (g * x[i] + c[i] / (g * det));
                diff += (nx - x[i]) * (nx - x[i]);
                x[i] = nx;
            }
            if diff < 1e-26 {
                return Some(V9::from_column_slice(&x));
            }
        }
    }
    let m = Matrix3::new(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]);
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant();
    let mut dm = Matrix3::identity();
    if d < 0.0 {
        dm[(2, 2)] = -1.0;
    }
    let q = u * dm * vt;
    Some(V9::from_iterator((0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| q[(i, j)])))
}

/// Run SQP from `r0`; returns the projected rotation (row-major).
fn run_sqp(r0: V9, omega: &M9, tol: f64) -> Option<V9> {
    let mut r = r0;
    for _ in 0..SQP_MAX_STEPS {
        let delta = sqp_step(&r, omega)?;
        r += delta;
        if delta.norm_squared() < tol {
            break;
        }
    }
    if det9(&r) < 0.0 {
        r = -r;
    }
    nearest_rotation(&r)
}

/// One SQP step: minimize `(r + d)^T Omega (r + d)` s.t. `h(r) + H^T d = 0`,
/// where `h` are the 6 orthogonality constraints and `H = dh/dr` (9 x 6).
///
/// `d = d_p + N z`: `d_p = -H (H^T H)^-1 h` is the minimum-norm solution of the
/// linearized constraints (in the range of `H`), and `N` (9 x 3, orthonormal)
/// spans the null space of `H^T`, i.e. the `d` with `d_R R^T` skew-symmetric:
/// `d_R = S_k R^-T` for the three skew generators `S_k`. `z` minimizes the
/// quadratic model over that null space: `(N^T Omega N) z = -N^T Omega (r + d_p)`.
fn sqp_step(r: &V9, omega: &M9) -> Option<V9> {
    let row = |i: usize| [r[3 * i], r[3 * i + 1], r[3 * i + 2]];
    let (r1, r2, r3) = (row(0), row(1), row(2));
    let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (n11, n22, n33) = (dot(&r1, &r1), dot(&r2, &r2), dot(&r3, &r3));
    let (d12, d23, d13) = (dot(&r1, &r2), dot(&r2, &r3), dot(&r1, &r3));
    let h = [n11 - 1.0, n22 - 1.0, n33 - 1.0, d12, d23, d13];
    // H columns (as 3x3 row blocks [row1 | row2 | row3]):
    //   c0 = [2r1, 0, 0], c1 = [0, 2r2, 0], c2 = [0, 0, 2r3],
    //   c3 = [r2, r1, 0], c4 = [0, r3, r2], c5 = [r3, 0, r1].
    // Gram matrix H^T H from the row dot products.
    let g = [
        [4.0 * n11, 0.0, 0.0, 2.0 * d12, 0.0, 2.0 * d13],
        [0.0, 4.0 * n22, 0.0, 2.0 * d12, 2.0 * d23, 0.0],
        [0.0, 0.0, 4.0 * n33, 0.0, 2.0 * d23, 2.0 * d13],
        [2.0 * d12, 2.0 * d12, 0.0, n22 + n11, d13, d23],
        [0.0, 2.0 * d23, 2.0 * d23, d13, n33 + n22, d12],
        [2.0 * d13, 0.0, 2.0 * d13, d23, d12, n33 + n11],
    ];
    let y = chol_solve(g, h)?;
    // d_p = -H y
    let mut dp = V9::zeros();
    for k in 0..3 {
        dp[k] = -(2.0 * r1[k] * y[0] + r2[k] * y[3] + r3[k] * y[5]);
        dp[3 + k] = -(2.0 * r2[k] * y[1] + r1[k] * y[3] + r3[k] * y[4]);
        dp[6 + k] = -(2.0 * r3[k] * y[2] + r2[k] * y[4] + r1[k] * y[5]);
    }
    // Null space of H^T: rows of S_k C where C = R^-T up to scale (cofactor matrix).
    let (c, det) = cofactor(&[r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]]);
    if !(det.abs() > 1e-12) {
        return None;
    }
    let cr = |i: usize| [c[3 * i], c[3 * i + 1], c[3 * i + 2]];
    let (c1, c2, c3) = (cr(0), cr(1), cr(2));
    let z3 = [0.0; 3];
    let neg = |a: [f64; 3]| [-a[0], -a[1], -a[2]];
    // S_x = [[0,0,0],[0,0,-1],[0,1,0]] etc.: S C has rows (0, -c3, c2), (c3, 0, -c1), (-c2, c1, 0).
    let raw = [[z3, neg(c3), c2], [c3, z3, neg(c1)], [neg(c2), c1, z3]];
    let mut nmat = SMatrix::<f64, 9, 3>::zeros();
    for (j, blocks) in raw.iter().enumerate() {
        let mut v = V9::zeros();
        for b in 0..3 {
            for k in 0..3 {
                v[3 * b + k] = blocks[b][k];
            }
        }
        for _pass in 0..2 {
            for i in 0..j {
                let d = nmat.column(i).dot(&v);
                v -= nmat.column(i) * d;
            }
        }
        let nrm = v.norm();
        if !(nrm > 1e-12) {
            return None;
        }
        nmat.set_column(j, &(v / nrm));
    }
    let nt_omega = nmat.transpose() * omega;
    let wm: Matrix3<f64> = nt_omega * nmat;
    let rhs: Vector3<f64> = -(nt_omega * (r + dp));
    let wa = [
        [wm[(0, 0)], wm[(0, 1)], wm[(0, 2)]],
        [wm[(1, 0)], wm[(1, 1)], wm[(1, 2)]],
        [wm[(2, 0)], wm[(2, 1)], wm[(2, 2)]],
    ];
    let z = match chol_solve(wa, [rhs[0], rhs[1], rhs[2]]) {
        Some(z) => Vector3::new(z[0], z[1], z[2]),
        None => match wm.try_inverse() {
            Some(inv) => inv * rhs,
            None => Vector3::zeros(),
        },
    };
    let delta = dp + nmat * z;
    if delta.iter().all(|v| v.is_finite()) {
        Some(delta)
    } else {
        None
    }
}
