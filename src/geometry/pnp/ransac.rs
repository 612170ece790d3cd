//! RANSAC around SQPnP (SPEC 6.4).
//!
//! * Minimal solver: SQPnP on 4 distinct correspondences drawn uniformly with
//!   a seeded `ChaCha8Rng` (deterministic for a given seed).
//! * Inlier: reprojection error `<= threshold_px` (pixels of the given camera)
//!   with the point in front of the camera. Hypotheses are ranked by inlier
//!   count, ties broken by the truncated (MSAC) squared error.
//! * Adaptive stop: `N = log(1 - confidence) / log(1 - w^4)` with `w` the best
//!   inlier ratio so far, capped by `max_iterations`.
//! * Refit: SQPnP on all inliers weighted by the given confidences; inliers are
//!   re-evaluated with the refit pose and the refit repeated while the set
//!   grows (at most 3 times); then, optionally (off by default), Levenberg-Marquardt on the
//!   weighted reprojection error of the inliers. The reported inliers are
//!   those of the final pose.

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::super::camera::{Intrinsics, Pose};
use super::super::error::{check_intrinsics, GeometryError, Result};
use super::{
    normalize_points, refine_lm_unchecked, sqpnp::check_configuration, sqpnp::solve_unchecked, sqpnp::solve_with,
    validate,
};

/// SQP stopping tolerance (`|delta|^2`) of the minimal solver: `|delta| < 1e-4`
/// is ~0.05 px at f = 500 px, far below the inlier threshold.
const MINIMAL_SQP_TOLERANCE: f64 = 1e-8;

/// RANSAC options (defaults = SPEC 6). Serde: missing fields default,
/// unknown ones are an error (see `EstimatorOptions`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RansacOptions {
    /// Inlier threshold on the reprojection error, pixels. Default 5.
    pub threshold_px: f64,
    /// Maximum number of iterations (minimal samples). Default 1000.
    pub max_iterations: usize,
    /// Confidence for the adaptive stop. Default 0.999.
    pub confidence: f64,
    /// RNG seed. Default 0.
    pub seed: u64,
    /// Levenberg-Marquardt polish (weighted reprojection error) after the
    /// refit. Default false: on Gaussian pixel noise it changes the pose by
    /// less than the noise-induced error (same mean error on the OpenCV
    /// fixtures) at extra cost; enable it for strongly non-uniform depths.
    pub refine_lm: bool,
    /// Maximum LM iterations. Default 20.
    pub lm_iterations: usize,
}

impl Default for RansacOptions {
    fn default() -> Self {
        Self {
            threshold_px: 5.0,
            max_iterations: 1000,
            confidence: 0.999,
            seed: 0,
            refine_lm: false,
            lm_iterations: 20,
        }
    }
}

/// The result of [`solve_pnp_ransac`].
#[derive(Clone, Debug, PartialEq)]
pub struct PnpResult {
    /// Object-to-camera pose.
    pub pose: Pose,
    /// Indices of the inliers of `pose`, ascending.
    pub inliers: Vec<usize>,
    /// Number of RANSAC iterations (minimal samples drawn).
    pub iterations: usize,
}

struct Score {
    count: usize,
    msac: f64,
}

#[inline]
fn score(object: &[DVec3], image: &[DVec2], k: &Intrinsics, pose: &Pose, thr2: f64, stop_below: usize) -> Score {
    let n = object.len();
    let mut count = 0;
    let mut msac = 0.0;
    let mut outliers = 0;
    let max_out = n.saturating_sub(stop_below);
    let r = pose.r;
    for (x, u) in object.iter().zip(image) {
        let q = r * *x + pose.t;
        let mut e2 = f64::INFINITY;
        if q.z > 0.0 {
            let iz = 1.0 / q.z;
            let du = k.fx * q.x * iz + k.cx - u.x;
            let dv = k.fy * q.y * iz + k.cy - u.y;
            e2 = du * du + dv * dv;
        }
        if e2 <= thr2 {
            count += 1;
            msac += e2;
        } else {
            msac += thr2;
            outliers += 1;
            if outliers > max_out {
                // Cannot reach `stop_below` inliers any more.
                return Score { count: 0, msac: f64::INFINITY };
            }
        }
    }
    Score { count, msac }
}

fn inliers_of(object: &[DVec3], image: &[DVec2], k: &Intrinsics, pose: &Pose, thr2: f64) -> Vec<usize> {
    object
        .iter()
        .zip(image)
        .enumerate()
        .filter_map(|(i, (x, u))| {
            let q = pose.apply(*x);
            if q.z <= 0.0 {
                return None;
            }
            let du = k.fx * q.x / q.z + k.cx - u.x;
            let dv = k.fy * q.y / q.z + k.cy - u.y;
            (du * du + dv * dv <= thr2).then_some(i)
        })
        .collect()
}

fn required_iterations(inlier_ratio: f64, confidence: f64, sample: i32) -> f64 {
    let p = inlier_ratio.powi(sample);
    if p >= 1.0 - 1e-15 {
        return 1.0;
    }
    if p <= 0.0 {
        return f64::INFINITY;
    }
    ((1.0 - confidence).ln() / (1.0 - p).ln()).ceil()
}

/// Robust PnP: RANSAC with SQPnP on 4-point samples, refit on the inliers
/// (weighted by `weights`, e.g. network confidences), optional LM polish.
pub fn solve_pnp_ransac(
    object: &[DVec3],
    image: &[DVec2],
    k: &Intrinsics,
    weights: Option<&[f64]>,
    opts: &RansacOptions,
) -> Result<PnpResult> {
    check_intrinsics(k)?;
    validate(object, image, weights)?;
    if !(opts.threshold_px.is_finite() && opts.threshold_px > 0.0) {
        return Err(GeometryError::InvalidOption { name: "threshold_px", value: opts.threshold_px });
    }
    if !(opts.confidence > 0.0 && opts.confidence < 1.0) {
        return Err(GeometryError::InvalidOption { name: "confidence", value: opts.confidence });
    }
    if opts.max_iterations == 0 {
        return Err(GeometryError::InvalidOption { name: "max_iterations", value: 0.0 });
    }
    check_configuration(object, image)?;
    let n = object.len();
    let thr2 = opts.threshold_px * opts.threshold_px;
    let norm = normalize_points(k, image);
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);

    let mut best: Option<(Pose, Score)> = None;
    let mut needed = opts.max_iterations as f64;
    let mut iterations = 0;
    let mut sample_obj = [DVec3::ZERO; 4];
    let mut sample_img = [DVec2::ZERO; 4];
    while (iterations as f64) < needed.min(opts.max_iterations as f64) {
        iterations += 1;
        let mut idx = [0usize; 4];
        for s in 0..4 {
            loop {
                let c = rng.random_range(0..n);
                if !idx[..s].contains(&c) {
                    idx[s] = c;
                    break;
                }
            }
        }
        for s in 0..4 {
            sample_obj[s] = object[idx[s]];
            sample_img[s] = norm[idx[s]];
        }
        let Ok(sol) = solve_with(&sample_obj, &sample_img, None, MINIMAL_SQP_TOLERANCE) else {
            continue;
        };
        let best_count = best.as_ref().map_or(0, |b| b.1.count);
        let sc = score(object, image, k, &sol.pose, thr2, best_count);
        let better = match &best {
            None => sc.count > 0,
            Some((_, b)) => sc.count > b.count || (sc.count == b.count && sc.msac < b.msac),
        };
        if better {
            needed = required_iterations(sc.count as f64 / n as f64, opts.confidence, 4);
            best = Some((sol.pose, sc));
        }
    }
    let Some((mut pose, best_score)) = best else {
        return Err(GeometryError::RansacFailed(iterations));
    };
    if best_score.count < 4 {
        return Err(GeometryError::RansacFailed(iterations));
    }

    // Refit on the hypothesis' inliers (always kept: it uses all of them),
    // then re-evaluate and refit while the inlier set grows.
    let mut inliers = inliers_of(object, image, k, &pose, thr2);
    for round in 0..4 {
        if inliers.len() < 4 {
            break;
        }
        let obj: Vec<DVec3> = inliers.iter().map(|&i| object[i]).collect();
        let img: Vec<DVec2> = inliers.iter().map(|&i| norm[i]).collect();
        let wts: Option<Vec<f64>> = weights.map(|w| inliers.iter().map(|&i| w[i]).collect());
        let Ok(sol) = solve_unchecked(&obj, &img, wts.as_deref()) else {
            break;
        };
        let new_inliers = inliers_of(object, image, k, &sol.pose, thr2);
        if round > 0 && new_inliers.len() < inliers.len() {
            break;
        }
        pose = sol.pose;
        let same = new_inliers == inliers;
        inliers = new_inliers;
        if same {
            break;
        }
    }
    if opts.refine_lm && inliers.len() >= 4 {
        let obj: Vec<DVec3> = inliers.iter().map(|&i| object[i]).collect();
        let img: Vec<DVec2> = inliers.iter().map(|&i| image[i]).collect();
        let wts: Option<Vec<f64>> = weights.map(|w| inliers.iter().map(|&i| w[i]).collect());
        let refined = refine_lm_unchecked(&obj, &img, k, wts.as_deref(), &pose, opts.lm_iterations);
        let new_inliers = inliers_of(object, image, k, &refined, thr2);
        if new_inliers.len() >= 4 {
            pose = refined;
            inliers = new_inliers;
        }
    }
    if inliers.len() < 4 {
        return Err(GeometryError::RansacFailed(iterations));
    }
    Ok(PnpResult { pose, inliers, iterations })
}
