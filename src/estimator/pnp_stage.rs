//! From coordinate and confidence maps to a pose (SPEC 6): threshold, weighted
//! sampling, SQPnP inside RANSAC in the crop camera.

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::clock::Clock;
use super::error::NoPose;
use super::options::EstimatorOptions;
use super::query::{Estimate, Maps, PoseEstimate, QueryCrop, Timings};
use crate::geometry::{solve_pnp_ransac, Intrinsics, ProxyBox};

/// Run the PnP stage on given maps (network output or an oracle) for a prepared crop.
pub fn estimate_from_maps(opts: &EstimatorOptions, proxy: &ProxyBox, crop: QueryCrop, maps: Maps) -> Estimate {
    let clock = Clock::start();
    let result = maps.check().and_then(|_| solve_from_maps(opts, proxy, &crop.k, &maps));
    let pnp_ms = clock.ms();
    Estimate {
        crop: Some(crop),
        maps: Some(maps),
        result,
        timings: Timings { pnp_ms, total_ms: pnp_ms, ..Timings::default() },
        recrops: 0,
        local_refs: None,
    }
}

/// Largest normalized proxy coordinate the PnP stage uses: the proxy spans
/// [-1, 1], so anything beyond 100 is a broken prediction, not a surface point.
pub const MAX_PROXY_COORD: f64 = 100.0;

/// Threshold, sample, and solve PnP in the crop camera `crop_k` (SPEC 6).
/// 2D points are crop pixel centres `(u', v')`, 3D points `proxy.denormalize(n)`.
pub fn solve_from_maps(
    opts: &EstimatorOptions,
    proxy: &ProxyBox,
    crop_k: &Intrinsics,
    maps: &Maps,
) -> std::result::Result<PoseEstimate, NoPose> {
    maps.check()?;
    let n = maps.size;
    let np = n * n;
    let coord =
        |p: usize| DVec3::new(maps.coords[p] as f64, maps.coords[np + p] as f64, maps.coords[2 * np + p] as f64);
    // Non-finite network outputs, and coordinates far off the proxy box
    // (which spans [-1, 1]), are treated as not confident.
    let on_proxy = |c: DVec3| c.is_finite() && c.abs().max_element() <= MAX_PROXY_COORD;
    let kept: Vec<usize> =
        (0..np).filter(|&p| maps.conf[p] > opts.tau_min && maps.conf[p].is_finite() && on_proxy(coord(p))).collect();
    let needed = opts.min_points.max(4);
    if kept.len() < needed {
        return Err(NoPose::TooFewPixels { kept: kept.len(), needed, tau_min: opts.tau_min });
    }
    let mean_confidence = kept.iter().map(|&p| maps.conf[p] as f64).sum::<f64>() / kept.len() as f64;
    let sampled = sample_by_weight(&kept, |p| maps.conf[p] as f64, opts.max_points, opts.seed);
    let object: Vec<DVec3> = sampled.iter().map(|&p| proxy.denormalize(coord(p))).collect();
    let image: Vec<DVec2> = sampled.iter().map(|&p| DVec2::new((p % n) as f64, (p / n) as f64)).collect();
    let weights: Vec<f64> = sampled.iter().map(|&p| maps.conf[p] as f64).collect();
    let r = solve_pnp_ransac(&object, &image, crop_k, Some(&weights), &opts.ransac()).map_err(NoPose::Pnp)?;
    Ok(PoseEstimate {
        pose: r.pose,
        inliers: r.inliers.len(),
        iterations: r.iterations,
        kept_pixels: kept.len(),
        sampled_points: sampled.len(),
        mean_confidence,
        keypoints: None,
    })
}

/// Up to `k` items drawn without replacement with probability proportional
/// to `weight` (Efraimidis-Spirakis keys `ln(u) / w`), returned in input order.
/// All items when there are at most `k`.
fn sample_by_weight(items: &[usize], weight: impl Fn(usize) -> f64, k: usize, seed: u64) -> Vec<usize> {
    if items.len() <= k {
        return items.to_vec();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut keyed: Vec<(f64, usize)> = items
        .iter()
        .map(|&it| {
            let u: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
            let w = weight(it).max(f64::MIN_POSITIVE);
            (u.ln() / w, it)
        })
        .collect();
    keyed.select_nth_unstable_by(k - 1, |a, b| b.0.total_cmp(&a.0));
    let mut out: Vec<usize> = keyed[..k].iter().map(|x| x.1).collect();
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighted_sampling_is_deterministic_and_bounded() {
        let items: Vec<usize> = (0..5000).collect();
        let a = sample_by_weight(&items, |i| 1.0 + i as f64, 1024, 7);
        let b = sample_by_weight(&items, |i| 1.0 + i as f64, 1024, 7);
        assert_eq!(a, b);
        assert_eq!(a.len(), 1024);
        assert!(a.windows(2).all(|w| w[0] < w[1]), "sorted, no duplicates");
        // Heavier items are drawn more often.
        let high = a.iter().filter(|&&i| i >= 2500).count();
        assert!(high > 1024 / 2, "{high}");
        assert_eq!(sample_by_weight(&items[..10], |_| 1.0, 1024, 7), items[..10].to_vec());
    }

    #[test]
    fn bad_maps_are_no_pose() {
        let opts = EstimatorOptions::default();
        let proxy = ProxyBox { centre: [0.0; 3], size: [0.1; 3] };
        let k = Intrinsics::new(100.0, 100.0, 16.0, 16.0);
        let maps = Maps { size: 32, coords: vec![0.0; 10], conf: vec![0.0; 1024], objectness: None };
        assert!(matches!(solve_from_maps(&opts, &proxy, &k, &maps), Err(NoPose::InvalidQuery(_))));
        let maps = Maps { size: 32, coords: vec![f32::NAN; 3 * 1024], conf: vec![5.0; 1024], objectness: None };
        assert!(matches!(solve_from_maps(&opts, &proxy, &k, &maps), Err(NoPose::TooFewPixels { kept: 0, .. })));
    }
}
