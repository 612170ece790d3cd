//! PnP (SPEC 6): SQPnP on noise-free problems (planar and non-planar, 4 to
//! 5000 points), RANSAC with 0-60 % outliers, input errors, and the
//! comparison with OpenCV (`solvePnP(SOLVEPNP_SQPNP)` and `solvePnPRansac`)
//! on committed fixtures.
mod geometry_common;

use geometry_common::{random_pose, rng, Fixture};
use glam::{DMat3, DVec2, DVec3};
use mfos::geometry::{
    normalize_points, refine_lm, rotation_error, solve_pnp, solve_pnp_ransac, sqpnp, GeometryError, Intrinsics, Pose,
    RansacOptions,
};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

fn k0() -> Intrinsics {
    Intrinsics::new(600.0, 590.0, 320.0, 240.0)
}

/// Random object points (planar: z = 0 in a random object plane) and their projections.
fn problem(r: &mut ChaCha8Rng, n: usize, planar: bool, noise: f64) -> (Pose, Vec<DVec3>, Vec<DVec2>) {
    let pose = random_pose(r, 1.0);
    let tilt = geometry_common::random_rotation(r);
    let off = DVec3::new(r.random_range(-0.05..0.05), r.random_range(-0.05..0.05), r.random_range(-0.05..0.05));
    let k = k0();
    let mut obj = Vec::new();
    let mut img = Vec::new();
    while obj.len() < n {
        let mut p = DVec3::new(r.random_range(-0.15..0.15), r.random_range(-0.15..0.15), r.random_range(-0.15..0.15));
        if planar {
            p.z = 0.0;
            p = tilt * p;
        }
        p += off;
        let Some((u, v)) = k.project(pose.apply(p)) else {
            continue;
        };
        obj.push(p);
        img.push(DVec2::new(u + noise * gauss(r), v + noise * gauss(r)));
    }
    (pose, obj, img)
}

fn gauss(r: &mut ChaCha8Rng) -> f64 {
    r.sample(rand_distr::StandardNormal)
}

#[test]
fn sqpnp_noise_free_exact() {
    let mut r = rng(1);
    let mut worst = 0.0f64;
    for &n in &[4usize, 5, 6, 7, 10, 30, 100, 1000, 5000] {
        let reps = if n >= 1000 { 3 } else { 25 };
        for planar in [false, true] {
            for _ in 0..reps {
                let (gt, obj, img) = problem(&mut r, n, planar, 0.0);
                let est = solve_pnp(&obj, &img, &k0(), None).unwrap();
                let re = rotation_error(&gt, &est);
                let te = (est.t - gt.t).length() / gt.t.length();
                worst = worst.max(re);
                assert!(re < 1e-6, "n={n} planar={planar}: rotation error {re:e} rad");
                assert!(te < 1e-6, "n={n} planar={planar}: relative translation error {te:e}");
            }
        }
    }
    println!("noise-free worst rotation error: {worst:.2e} rad");
}

#[test]
fn sqpnp_weights_ignore_zero_weight_outliers() {
    let mut r = rng(2);
    let (gt, obj, mut img) = problem(&mut r, 40, false, 0.0);
    let mut w = vec![1.0; 40];
    for i in 0..10 {
        img[i] += DVec2::new(50.0, -30.0);
        w[i] = 0.0;
    }
    let est = solve_pnp(&obj, &img, &k0(), Some(&w)).unwrap();
    assert!(rotation_error(&gt, &est) < 1e-6);
    // Normalized-coordinate entry point gives the same pose.
    let sol = sqpnp(&obj, &normalize_points(&k0(), &img), Some(&w)).unwrap();
    assert!(rotation_error(&est, &sol.pose) < 1e-12 && sol.cost < 1e-12);
}

#[test]
fn ransac_with_outliers() {
    let mut r = rng(3);
    let k = k0();
    for (case, &ratio) in [0.0, 0.1, 0.3, 0.5, 0.6].iter().enumerate() {
        for planar in [false, true] {
            let n = 300;
            let (gt, obj, mut img) = problem(&mut r, n, planar, 1.0);
            let n_out = (ratio * n as f64) as usize;
            for p in img.iter_mut().take(n_out) {
                *p = DVec2::new(r.random_range(0.0..640.0), r.random_range(0.0..480.0));
            }
            let opts = RansacOptions { seed: case as u64, ..Default::default() };
            let res = solve_pnp_ransac(&obj, &img, &k, None, &opts).unwrap();
            let re = rotation_error(&gt, &res.pose).to_degrees();
            let te = (res.pose.t - gt.t).length();
            let true_in = res.inliers.iter().filter(|&&i| i >= n_out).count();
            println!(
                "outliers {:>3.0}% planar={planar:5}: rot err {re:.4} deg, t err {:.2} mm, {} inliers ({} true), {} iterations",
                ratio * 100.0,
                te * 1000.0,
                res.inliers.len(),
                true_in,
                res.iterations
            );
            assert!(re < 0.5, "rotation error {re} deg");
            assert!(te < 0.01, "translation error {te} m");
            assert!(true_in as f64 >= 0.97 * (n - n_out) as f64);
            assert!(res.iterations <= 1000);
            assert!(res.inliers.windows(2).all(|w| w[0] < w[1]));
            // Deterministic for a seed.
            let again = solve_pnp_ransac(&obj, &img, &k, None, &opts).unwrap();
            assert_eq!(again, res);
        }
    }
}

#[test]
fn lm_polish_reduces_reprojection_error() {
    let mut r = rng(4);
    let (_gt, obj, img) = problem(&mut r, 100, false, 2.0);
    let k = k0();
    let p0 = solve_pnp(&obj, &img, &k, None).unwrap();
    let p1 = refine_lm(&obj, &img, &k, None, &p0, 20).unwrap();
    let err = |p: &Pose| mfos::geometry::reprojection_errors(&obj, &img, &k, p).iter().map(|e| e * e).sum::<f64>();
    assert!(err(&p1) <= err(&p0) + 1e-9, "{} > {}", err(&p1), err(&p0));
}

#[test]
fn pnp_input_errors() {
    let k = k0();
    let mut r = rng(5);
    let (_, obj, img) = problem(&mut r, 10, false, 0.0);
    let opts = RansacOptions::default();
    let e = solve_pnp(&obj[..3], &img[..3], &k, None).unwrap_err();
    assert_eq!(e, GeometryError::TooFewPoints(3));
    assert_eq!(e.to_string(), "pnp: need at least 4 correspondences, got 3");
    assert!(matches!(solve_pnp_ransac(&obj[..3], &img[..3], &k, None, &opts), Err(GeometryError::TooFewPoints(3))));
    assert!(matches!(solve_pnp(&obj, &img[..9], &k, None), Err(GeometryError::LengthMismatch { .. })));
    let mut bad = obj.clone();
    bad[4].y = f64::NAN;
    assert!(matches!(
        solve_pnp(&bad, &img, &k, None),
        Err(GeometryError::NonFiniteInput { what: "object point", index: 4 })
    ));
    let mut badi = img.clone();
    badi[2].x = f64::INFINITY;
    assert!(matches!(
        solve_pnp_ransac(&obj, &badi, &k, None, &opts),
        Err(GeometryError::NonFiniteInput { what: "image point", index: 2 })
    ));
    assert!(matches!(solve_pnp(&obj, &img, &k, Some(&[1.0; 3])), Err(GeometryError::WeightLengthMismatch { .. })));
    let mut w = vec![1.0; 10];
    w[1] = -1.0;
    assert!(matches!(solve_pnp(&obj, &img, &k, Some(&w)), Err(GeometryError::BadWeight { index: 1, .. })));
    assert!(matches!(solve_pnp(&obj, &img, &k, Some(&[0.0; 10])), Err(GeometryError::Degenerate(_))));
    // Collinear and identical object points.
    let line: Vec<DVec3> = (0..10).map(|i| DVec3::new(0.01 * i as f64, 0.02 * i as f64, 0.5)).collect();
    assert!(matches!(solve_pnp(&line, &img, &k, None), Err(GeometryError::Degenerate(m)) if m.contains("collinear")));
    assert!(matches!(solve_pnp_ransac(&line, &img, &k, None, &opts), Err(GeometryError::Degenerate(_))));
    let same = vec![DVec3::new(0.1, 0.2, 0.3); 10];
    assert!(matches!(solve_pnp(&same, &img, &k, None), Err(GeometryError::Degenerate(m)) if m.contains("identical")));
    let same_img = vec![DVec2::new(100.0, 100.0); 10];
    assert!(matches!(solve_pnp(&obj, &same_img, &k, None), Err(GeometryError::Degenerate(m)) if m.contains("image")));
    // Non-invertible intrinsics.
    for bk in [Intrinsics::new(0.0, 500.0, 320.0, 240.0), Intrinsics::new(500.0, f64::NAN, 320.0, 240.0)] {
        assert!(matches!(solve_pnp(&obj, &img, &bk, None), Err(GeometryError::InvalidIntrinsics { .. })));
        assert!(matches!(solve_pnp_ransac(&obj, &img, &bk, None, &opts), Err(GeometryError::InvalidIntrinsics { .. })));
    }
    // Bad options.
    for o in [
        RansacOptions { threshold_px: 0.0, ..opts },
        RansacOptions { confidence: 1.0, ..opts },
        RansacOptions { max_iterations: 0, ..opts },
    ] {
        assert!(matches!(solve_pnp_ransac(&obj, &img, &k, None, &o), Err(GeometryError::InvalidOption { .. })));
    }
    // Pure garbage: error or a pose, never a panic.
    let mut r = rng(6);
    let junk_o: Vec<DVec3> = (0..50).map(|_| DVec3::new(r.random(), r.random(), r.random())).collect();
    let junk_i: Vec<DVec2> =
        (0..50).map(|_| DVec2::new(r.random_range(0.0..640.0), r.random_range(0.0..480.0))).collect();
    let _ = solve_pnp_ransac(&junk_o, &junk_i, &k, None, &RansacOptions { threshold_px: 0.5, ..opts });
}

struct Set {
    fx: Fixture,
}

struct Problem {
    k: Intrinsics,
    gt: Pose,
    cv: Pose,
    cv_ok: bool,
    obj: Vec<DVec3>,
    img: Vec<DVec2>,
}

impl Set {
    fn problems(&self) -> Vec<Problem> {
        let f = &self.fx;
        let (k, gr, gt, cr, ct, st, off, obj, img) = (
            f.f64("k"),
            f.f64("gt_r"),
            f.f64("gt_t"),
            f.f64("cv_r"),
            f.f64("cv_t"),
            f.f64("cv_status"),
            f.f64("offsets"),
            f.f64("object"),
            f.f64("image"),
        );
        let pose = |r: &[f64], t: &[f64]| Pose::from_row_major(r.try_into().unwrap(), t.try_into().unwrap());
        (0..off.len() - 1)
            .map(|i| {
                let (a, b) = (off[i] as usize, off[i + 1] as usize);
                Problem {
                    k: Intrinsics::from_row_major(k[9 * i..9 * i + 9].try_into().unwrap()),
                    gt: pose(&gr[9 * i..9 * i + 9], &gt[3 * i..3 * i + 3]),
                    cv: pose(&cr[9 * i..9 * i + 9], &ct[3 * i..3 * i + 3]),
                    cv_ok: st[2 * i] > 0.5,
                    obj: (a..b).map(|j| DVec3::new(obj[3 * j], obj[3 * j + 1], obj[3 * j + 2])).collect(),
                    img: (a..b).map(|j| DVec2::new(img[2 * j], img[2 * j + 1])).collect(),
                }
            })
            .collect()
    }
}

fn pct(v: &[f64], p: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    s[((s.len() - 1) as f64 * p).round() as usize]
}

fn summary(name: &str, v: &[f64]) {
    println!(
        "  {name:<22} median {:.4}  p90 {:.4}  p99 {:.4}  max {:.4}  mean {:.4}",
        pct(v, 0.5),
        pct(v, 0.9),
        pct(v, 0.99),
        pct(v, 1.0),
        v.iter().sum::<f64>() / v.len() as f64
    );
}

/// Compare per case: ours "no worse" than OpenCV when our rotation error is
/// at most OpenCV's + tol and the same holds for the translation error.
fn compare_with_opencv(label: &str, cases: &[(f64, f64, f64, f64)]) -> f64 {
    let tol_r = 1e-7; // rad, ties
    let tol_t = 1e-6; // m
    let mut ok = 0;
    for &(our_r, our_t, cv_r, cv_t) in cases {
        if our_r <= cv_r + tol_r + 1e-6 * cv_r && our_t <= cv_t + tol_t + 1e-6 * cv_t {
            ok += 1;
        }
    }
    let frac = ok as f64 / cases.len() as f64;
    println!("{label}: ours no worse than OpenCV on {ok}/{} cases ({:.1}%)", cases.len(), 100.0 * frac);
    let col = |i: usize, s: f64| cases.iter().map(|c| [c.0, c.1, c.2, c.3][i] * s).collect::<Vec<_>>();
    summary("ours rot err (deg)", &col(0, 180.0 / std::f64::consts::PI));
    summary("opencv rot err (deg)", &col(2, 180.0 / std::f64::consts::PI));
    summary("ours t err (mm)", &col(1, 1000.0));
    summary("opencv t err (mm)", &col(3, 1000.0));
    frac
}

#[test]
fn sqpnp_vs_opencv_fixtures() {
    let set = Set { fx: Fixture::load("pnp_sqpnp.safetensors") };
    let mut cases = Vec::new();
    for p in set.problems() {
        let est = solve_pnp(&p.obj, &p.img, &p.k, None).unwrap();
        let cv_err = if p.cv_ok {
            (rotation_error(&p.gt, &p.cv), (p.cv.t - p.gt.t).length())
        } else {
            (f64::INFINITY, f64::INFINITY)
        };
        cases.push((rotation_error(&p.gt, &est), (est.t - p.gt.t).length(), cv_err.0, cv_err.1));
    }
    let frac = compare_with_opencv("solvePnP(SQPNP), no RANSAC", &cases);
    assert!(frac >= 0.95, "ours worse than OpenCV on more than 5% of the cases");
}

/// RANSAC vs `cv2.solvePnPRansac(..., iterationsCount=1000, reprojectionError=5,
/// flags=SOLVEPNP_SQPNP)`. OpenCV scores hypotheses from EPnP on 5-point
/// samples and refits SQPnP on that hypothesis' inliers; we refit on the
/// inliers of the refit pose. Where both end with the same inlier set the
/// poses are identical (ties); where OpenCV keeps fewer inliers, ours uses
/// more data and is better on average but not in every single case, so the
/// per-case criterion is asserted on the cases with equal inlier counts and
/// the distributions (mean, median, p90 of rotation error, translation error
/// and ADD) are asserted overall.
#[test]
fn ransac_vs_opencv_fixtures() {
    let set = Set { fx: Fixture::load("pnp_ransac.safetensors") };
    let status = set.fx.f64("cv_status");
    let problems = set.problems();
    for lm in [false, true] {
        let mut cases = Vec::new();
        let mut same_set = Vec::new();
        let (mut add_ours, mut add_cv) = (Vec::new(), Vec::new());
        for (i, p) in problems.iter().enumerate() {
            let opts = RansacOptions { seed: i as u64, refine_lm: lm, ..Default::default() };
            let res = solve_pnp_ransac(&p.obj, &p.img, &p.k, None, &opts).unwrap();
            assert!(p.cv_ok, "OpenCV failed on fixture {i}");
            let c = (
                rotation_error(&p.gt, &res.pose),
                (res.pose.t - p.gt.t).length(),
                rotation_error(&p.gt, &p.cv),
                (p.cv.t - p.gt.t).length(),
            );
            cases.push(c);
            if res.inliers.len() == status[2 * i + 1] as usize {
                same_set.push(c);
            }
            add_ours.push(mfos::geometry::add(&p.obj, &p.gt, &res.pose).unwrap() * 1e3);
            add_cv.push(mfos::geometry::add(&p.obj, &p.gt, &p.cv).unwrap() * 1e3);
        }
        let label = format!("solvePnPRansac(SQPNP) vs ours, LM polish {lm}");
        let all = compare_with_opencv(&format!("{label}, all cases"), &cases);
        summary("ours ADD (mm)", &add_ours);
        summary("opencv ADD (mm)", &add_cv);
        let same = compare_with_opencv(&format!("{label}, cases with equal inlier counts"), &same_set);
        println!("{label}: per-case no worse on {:.1}% of all cases", 100.0 * all);
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let col = |i: usize| cases.iter().map(|c| [c.0, c.1, c.2, c.3][i]).collect::<Vec<_>>();
        for (ours, cv, what) in
            [(col(0), col(2), "rotation"), (col(1), col(3), "translation"), (add_ours.clone(), add_cv.clone(), "ADD")]
        {
            assert!(mean(&ours) <= mean(&cv), "{label}: mean {what} error worse than OpenCV");
            assert!(pct(&ours, 0.5) <= pct(&cv, 0.5) * 1.02, "{label}: median {what} error worse than OpenCV");
            assert!(pct(&ours, 0.9) <= pct(&cv, 0.9) * 1.02, "{label}: p90 {what} error worse than OpenCV");
        }
        if !lm {
            assert!(same_set.len() >= 50, "too few comparable cases");
            assert!(same >= 0.95, "ours worse than OpenCV on more than 5% of the equal-inlier cases");
        }
    }
}

#[test]
fn sqpnp_rotation_only_sanity() {
    // Identity pose, object in front: exact.
    let k = k0();
    let pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1.0));
    let obj: Vec<DVec3> = [(0.1, 0.1, 0.0), (-0.1, 0.1, 0.05), (0.1, -0.1, -0.05), (-0.1, -0.1, 0.0), (0.0, 0.05, 0.1)]
        .iter()
        .map(|&(x, y, z)| DVec3::new(x, y, z))
        .collect();
    let img: Vec<DVec2> = obj
        .iter()
        .map(|p| {
            let (u, v) = k.project(pose.apply(*p)).unwrap();
            DVec2::new(u, v)
        })
        .collect();
    let est = solve_pnp(&obj, &img, &k, None).unwrap();
    assert!(rotation_error(&pose, &est) < 1e-9 && (est.t - pose.t).length() < 1e-9);
}
