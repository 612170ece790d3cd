//! End to end without the network: the ground-truth proxy pointmap of each
//! query, rendered in the query's crop camera, goes through the estimator's
//! PnP stage. Recovering the ground-truth pose proves the conventions (crop
//! camera, normalized coordinates, pose direction, units) agree from the
//! synthetic BOP files through the crop to the full-image pose.

mod common;

use mfos::data::synth::SynthConfig;
use mfos::data::{load_rgb, BopDataset, PlyFormat};
use mfos::estimator::eval::{object_views, query_metrics, ObjectModel};
use mfos::estimator::{estimate_oracle, EstimatorOptions, Query};
use mfos::geometry::{cm_deg, ProxyKind};

fn small_config() -> SynthConfig {
    SynthConfig {
        seed: 3,
        objects: 4,
        views: 10,
        refs: 2,
        width: 96,
        height: 96,
        focal: 110.0,
        fill: (0.4, 0.7),
        ply_format: PlyFormat::BinaryLittleEndian,
        style: Default::default(),
        npy: Default::default(),
        sequence: false,
        hdri: 0.0,
        scatter: false,
    }
}

/// Share of test queries with 5 cm - 5 deg and ADD-0.1d, for a proxy kind and crop size.
fn oracle_accuracy(ds: &BopDataset, kind: ProxyKind, n: usize) -> (usize, f64, f64, f64) {
    let opts = EstimatorOptions::default();
    let (mut total, mut ok_cm, mut ok_add, mut worst_t) = (0usize, 0usize, 0usize, 0.0f64);
    for obj in ds.object_ids() {
        let model = ObjectModel::load(ds, obj).unwrap_or_else(|e| panic!("{e}"));
        let proxy = ds.proxy_box(obj).unwrap_or_else(|e| panic!("{e}"));
        for v in object_views(ds, "test", obj).unwrap_or_else(|e| panic!("{e}")) {
            let image = load_rgb(&v.rgb_path).unwrap_or_else(|e| panic!("{e}"));
            let bbox = v.bbox_obj.expect("synthetic views have a bbox_obj");
            let q = Query { image: &image, k: v.k, bbox };
            let e = estimate_oracle(&opts, &proxy, kind, &q, &v.pose, n);
            total += 1;
            let Ok(p) = &e.result else {
                eprintln!("object {obj} image {}: no pose: {:?}", v.im_id, e.result);
                continue;
            };
            let m = query_metrics(&model, &v.k, &v.pose, &p.pose).unwrap_or_else(|e| panic!("{e}"));
            worst_t = worst_t.max(m.translation_error_cm);
            ok_cm += cm_deg(&v.pose, &p.pose, 5.0) as usize;
            ok_add += m.add_correct as usize;
        }
    }
    let pct = |k: usize| 100.0 * k as f64 / total.max(1) as f64;
    (total, pct(ok_cm), pct(ok_add), worst_t)
}

#[test]
fn oracle_pointmaps_recover_the_ground_truth_pose() {
    let dir = common::synth_dataset("e2e_oracle", &small_config());
    let ds = BopDataset::open(&dir).unwrap_or_else(|e| panic!("{e}"));
    for (kind, n) in [(ProxyKind::Cuboid, 64), (ProxyKind::Cuboid, 32), (ProxyKind::Ellipsoid, 64)] {
        let (total, cm5, add, worst_t) = oracle_accuracy(&ds, kind, n);
        eprintln!("oracle {kind:?} N={n}: {total} queries, 5cm-5deg {cm5:.1} %, ADD-0.1d {add:.1} %, worst |dt| {worst_t:.2e} cm");
        assert!(total >= 30, "{total} queries");
        assert!(cm5 >= 95.0 && add >= 95.0, "{kind:?} N={n}: 5cm-5deg {cm5:.1} %, ADD-0.1d {add:.1} %");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_query_box_is_a_no_pose_not_a_panic() {
    let opts = EstimatorOptions::default();
    let image = image::RgbImage::new(64, 64);
    let k = mfos::geometry::Intrinsics::new(80.0, 80.0, 31.5, 31.5);
    let proxy = mfos::geometry::ProxyBox { centre: [0.0; 3], size: [0.05; 3] };
    let gt = mfos::geometry::Pose::new(glam::DMat3::IDENTITY, glam::DVec3::new(0.0, 0.0, 0.3));
    for bbox in [[0.0, 0.0, 0.0, 0.0], [f64::NAN, 0.0, 10.0, 10.0], [10.0, 10.0, -5.0, 8.0]] {
        let e = estimate_oracle(&opts, &proxy, ProxyKind::Cuboid, &Query { image: &image, k, bbox }, &gt, 32);
        assert!(matches!(e.result, Err(mfos::estimator::NoPose::InvalidQuery(_))), "{bbox:?}: {:?}", e.result);
    }
    // A box far from the object: the oracle map is empty -> too few pixels.
    let e = estimate_oracle(
        &opts,
        &proxy,
        ProxyKind::Cuboid,
        &Query { image: &image, k, bbox: [0.0, 0.0, 4.0, 4.0] },
        &gt,
        32,
    );
    assert!(matches!(e.result, Err(mfos::estimator::NoPose::TooFewPixels { .. })), "{:?}", e.result);
}
