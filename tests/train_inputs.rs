//! The training pipeline (weights_convert/train_data.py) feeds the network
//! exactly what the estimator feeds it: reference crops, reference proxy
//! pointmaps and query crops, normalized (SPEC 2-4). The fixture
//! tests/fixtures/train_inputs.safetensors is written by
//! `train_data.write_fixture` from demo/ (weights_convert/tests/test_train.py
//! checks that Python still writes the same bytes); here the estimator's own
//! functions recompute every tensor from the same views.

mod common;

use std::path::Path;

use common::{compare, load_golden, report};
use mfos::data::{load_rgb, BopDataset};
use mfos::estimator::eval::{candidates, object_views};
use mfos::estimator::{prepare_references, query_input, EstimatorOptions, Query};
use mfos::geometry::ProxyKind;
use serde_json::Value;

#[test]
fn training_inputs_equal_the_estimators() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fx = load_golden(&root.join("tests/fixtures/train_inputs.safetensors")).expect("fixture");
    let n: usize = fx.metadata["img_size"].parse().unwrap();
    let views: Vec<Value> = serde_json::from_str(&fx.metadata["views"]).unwrap();
    let ds = BopDataset::open(root.join("demo")).unwrap();
    let mut all_ok = true;
    let mut worst_px = 0.0f32;
    for (j, v) in views.iter().enumerate() {
        let obj = v["obj_id"].as_u64().unwrap() as u32;
        let idx = v["view"].as_u64().unwrap() as usize;
        let refs = object_views(&ds, "train", obj).unwrap();
        let proxy = ds.proxy_box(obj).unwrap();
        // Every view as a reference (K = all): the estimator's reference path.
        let opts = EstimatorOptions { num_refs: refs.len(), ..Default::default() };
        let cands = candidates(&refs);
        let prepared = prepare_references(&opts, &cands, &proxy, ProxyKind::Cuboid, n, |i| {
            Ok(load_rgb(&refs[i].rgb_path).unwrap())
        })
        .unwrap();
        let r = prepared.iter().find(|p| p.view.source_index == idx).expect("view selected");
        let img = mfos::geometry::normalize_chw(&r.view.image);
        // Normalized pixels: 1/255/std ~ 0.0175 per grey level; crops must agree to float rounding.
        let s = compare(&img, fx.get(&format!("ref{j}_image")).f32(), 1e-5, 1e-5);
        worst_px = worst_px.max(s.max_abs);
        all_ok &= report(&format!("view {j}: reference crop (normalized)"), &s, 1e-5, 1e-5);
        let s = compare(&r.pointmap, fx.get(&format!("ref{j}_pointmap")).f32(), 1e-5, 0.0);
        all_ok &= report(&format!("view {j}: reference proxy pointmap"), &s, 1e-5, 0.0);
        // The query path: bbox_obj x 1.2 crop of the same image.
        let view = &refs[idx];
        let image = load_rgb(&view.rgb_path).unwrap();
        let q = Query { image: &image, k: view.k, bbox: view.bbox_obj.unwrap() };
        let (crop, qimg) = query_input(&q, opts.crop_scale, n).unwrap();
        let s = compare(&qimg, fx.get(&format!("query{j}_image")).f32(), 1e-5, 1e-5);
        worst_px = worst_px.max(s.max_abs);
        all_ok &= report(&format!("view {j}: query crop (normalized)"), &s, 1e-5, 1e-5);
        let pm = mfos::geometry::proxy_pointmap(&proxy, ProxyKind::Cuboid, &crop.k, &view.pose, n).unwrap();
        let s = compare(&pm.coords, fx.get(&format!("query{j}_pointmap")).f32(), 1e-5, 0.0);
        all_ok &= report(&format!("view {j}: query target pointmap"), &s, 1e-5, 0.0);
        // The crop cameras too.
        let want: Vec<f64> = v["query_k"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let got = [crop.k.fx, crop.k.fy, crop.k.cx, crop.k.cy];
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-9, "query crop camera {got:?} vs {want:?}");
        }
    }
    eprintln!("max abs difference of normalized pixels: {worst_px:.3e}");
    assert!(all_ok, "training inputs differ from the estimator's (see above)");
}
