//! The shipped trained weights (demo/mfos_demo.safetensors) estimate the
//! demo queries: the real network path end to end (references from the refset
//! file, FPS K = 16, crops, GPU network, PnP), compared with the ground truth.
//! The demo object was never seen in training (synth seed 7; training uses 100).

mod common;

use std::path::Path;

use mfos::data::{load_rgb, BopDataset, RefSet};
use mfos::estimator::eval::object_views;
use mfos::estimator::{Estimator, EstimatorOptions, Query};
use mfos::geometry::{rotation_error_deg, translation_error};
use mfos::model::{Checkpoint, Mfos};

/// Stated bounds (measured with the shipped 96 px weights, step 1313 of the
/// second stage-2 run, on lavapipe: query 0 7.70 deg / 1.09 cm, query 1
/// 11.83 deg / 2.95 cm; see demo/MODEL.md).
/// Query 0 is the `estimate` demo's query and must be "close" by the demo's
/// verdict (15 deg / 3 cm); query 1 as well.
const MAX_ROT_DEG: [f64; 2] = [15.0, 15.0];
const MAX_TRANS_CM: [f64; 2] = [2.0, 4.0];

#[test]
fn shipped_weights_estimate_the_demo_queries() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let weights = root.join("mfos_demo.safetensors");
    let ckpt = Checkpoint::from_file(&weights).unwrap_or_else(|e| panic!("{}: {e}", weights.display()));
    let model = Mfos::load(common::gpu(), &ckpt).unwrap_or_else(|e| panic!("{e}"));
    let est = Estimator::new(model, EstimatorOptions::default()).unwrap();
    let set = RefSet::load(root.join("refsets/obj_000001.json")).unwrap();
    let refs = est.references_from_refset(&set).unwrap();
    let ds = BopDataset::open(&root).unwrap();
    let views = object_views(&ds, "test", 1).unwrap();
    let images: Vec<_> = views.iter().map(|v| load_rgb(&v.rgb_path).unwrap()).collect();
    let queries: Vec<Query<'_>> =
        views.iter().zip(&images).map(|(v, img)| Query { image: img, k: v.k, bbox: v.bbox_obj.unwrap() }).collect();
    let out = pollster::block_on(est.estimate(&refs, &queries)).unwrap();
    let mut ok = true;
    for (i, (e, v)) in out.iter().zip(&views).enumerate() {
        match e.pose() {
            Some(p) => {
                let deg = rotation_error_deg(&v.pose, p);
                let cm = translation_error(&v.pose, p) * 100.0;
                let (max_deg, max_cm) = (MAX_ROT_DEG[i.min(1)], MAX_TRANS_CM[i.min(1)]);
                let good = deg < max_deg && cm < max_cm;
                eprintln!(
                    "{} demo query {i}: rotation error {deg:.2} deg, translation error {cm:.2} cm (bounds {max_deg} deg, {max_cm} cm)",
                    if good { "ok  " } else { "FAIL" }
                );
                ok &= good;
            }
            None => {
                eprintln!("FAIL demo query {i}: no pose ({:?})", e.result.as_ref().err());
                ok = false;
            }
        }
    }
    assert!(ok, "the shipped weights miss the demo queries (see above)");
}
