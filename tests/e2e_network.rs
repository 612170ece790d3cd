//! End to end through the network with the tiny random-weight golden model:
//! references built from a synthetic refset file, all queries of the object
//! decoded in one packed call. The poses are meaningless; what is tested is
//! that every query yields a finite pose or a "no pose" with a reason, never
//! a panic, and that a bad query does not disturb the others.

mod common;

use std::path::PathBuf;

use mfos::data::{load_rgb, BopDataset, RefSet};
use mfos::estimator::eval::object_views;
use mfos::estimator::{Estimate, Estimator, EstimatorOptions, NoPose, Query};
use mfos::model::{Checkpoint, Mfos};

fn dataset() -> PathBuf {
    common::synth_dataset("e2e_network", &common::small_synth(5, 1, 14, 6))
}

fn estimator(opts: EstimatorOptions) -> Estimator {
    let ckpt = Checkpoint::from_file(&common::golden_dir().join("tiny.safetensors")).unwrap_or_else(|e| panic!("{e}"));
    let model = Mfos::load(common::gpu(), &ckpt).unwrap_or_else(|e| panic!("{e}"));
    Estimator::new(model, opts).unwrap_or_else(|e| panic!("{e}"))
}

fn check_valid(i: usize, e: &Estimate, n: usize) {
    match &e.result {
        Ok(p) => {
            assert!(p.pose.r.is_finite() && p.pose.t.is_finite(), "query {i}: non-finite pose");
            let rtr = p.pose.r.transpose() * p.pose.r;
            assert!(
                (rtr - glam::DMat3::IDENTITY).to_cols_array().iter().all(|x| x.abs() < 1e-6),
                "query {i}: R not a rotation"
            );
            assert!(p.inliers >= 4 && p.inliers <= p.sampled_points, "query {i}: {} inliers", p.inliers);
            assert!(p.mean_confidence.is_finite(), "query {i}");
        }
        Err(why) => assert!(!why.to_string().is_empty(), "query {i}: empty reason"),
    }
    let maps = e.maps.as_ref().expect("a cropped query has maps");
    assert_eq!((maps.size, maps.coords.len(), maps.conf.len()), (n, 3 * n * n, n * n));
    assert!(maps.conf.iter().all(|c| c.is_finite() && *c > 0.0), "query {i}: confidence must be finite and > 0");
    assert!(e.timings.total_ms >= e.timings.network_ms);
}

#[test]
fn tiny_network_gives_a_pose_or_a_reason_for_every_query() {
    let dir = dataset();
    let set = RefSet::load(dir.join("refsets/obj_000001.json")).unwrap_or_else(|e| panic!("{e}"));
    // query_batch 3 with 8 queries + 1 bad one at index 2: chunks of 3, 3, 3 queries,
    // the first packing 2 for the network.
    let est = estimator(EstimatorOptions { num_refs: 4, query_batch: 3, ..EstimatorOptions::default() });
    let refs = est.references_from_refset(&set).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(refs.views.len(), 4, "FPS keeps num_refs views");
    assert!(refs.views.iter().all(|v| v.pointmap_pixels > 0), "each reference crop shows its proxy");

    let ds = BopDataset::open(&dir).unwrap_or_else(|e| panic!("{e}"));
    let views = object_views(&ds, "test", 1).unwrap_or_else(|e| panic!("{e}"));
    let images: Vec<_> = views.iter().map(|v| load_rgb(&v.rgb_path).unwrap_or_else(|e| panic!("{e}"))).collect();
    let mut queries: Vec<Query<'_>> = views
        .iter()
        .zip(&images)
        .map(|(v, img)| Query { image: img, k: v.k, bbox: v.bbox_obj.unwrap_or_default() })
        .collect();
    queries.insert(2, Query { image: &images[0], k: views[0].k, bbox: [1.0, 1.0, 0.0, 0.0] });

    let out = pollster::block_on(est.estimate(&refs, &queries)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(out.len(), queries.len());
    assert!(matches!(out[2].result, Err(NoPose::InvalidQuery(_))), "{:?}", out[2].result);
    let n = est.img_size();
    for (i, e) in out.iter().enumerate().filter(|(i, _)| *i != 2) {
        check_valid(i, e, n);
        match &e.result {
            Ok(p) => eprintln!(
                "query {i}: pose t {:?}, {} inliers / {} points, mean tau {:.2}",
                p.pose.t, p.inliers, p.sampled_points, p.mean_confidence
            ),
            Err(why) => eprintln!("query {i}: no pose ({why})"),
        }
    }

    // Packing does not change a query's network output: query 0 alone vs in the batch.
    let alone = pollster::block_on(est.estimate(&refs, &queries[..1])).unwrap_or_else(|e| panic!("{e}"));
    let (a, b) = (alone[0].maps.as_ref().unwrap(), out[0].maps.as_ref().unwrap());
    let diff = a.coords.iter().zip(&b.coords).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(diff < 1e-4, "packed vs single query coords differ by {diff}");
    let _ = std::fs::remove_dir_all(&dir);
}
