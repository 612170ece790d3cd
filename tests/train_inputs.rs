//! The training pipeline (weights_convert/train_data.py) feeds the network
//! exactly what the estimator feeds it: reference crops, reference proxy
//! pointmaps and query crops, normalized (SPEC 2-4). The fixture
//! tests/fixtures/train_inputs.safetensors is written by
//! `train_data.write_fixture` from demo/ (weights_convert/tests/test_train.py
//! checks that Python still writes the same bytes); here the estimator's own
//! functions recompute every tensor from the same views.
//!
//! Every other training source gets the same check on a pair the Python
//! tests generate under target/train_inputs/ (they run first in
//! scripts/test.sh): `photo` (synth --style photo), `scan` (synth --style
//! scan: the YCB scans), `capture_nerf_demo` (a
//! NeRF capture through the capture import) and `capture_real_milk` (real
//! photographs, a shared capture imported as the evaluation imports it). Those
//! sets are JPEG after the import, and JPEG decoders differ by a few grey
//! levels, so the pair also holds Python's decoded pixels: the crops are
//! compared on the same pixels (to float rounding) and the decoders'
//! difference is measured and bounded on its own.

mod common;

use std::path::{Path, PathBuf};

use common::{compare, load_golden, report, Golden};
use image::RgbImage;
use mfos::data::{load_rgb, BopDataset};
use mfos::estimator::eval::{candidates, object_views};
use mfos::estimator::{prepare_references, query_input, EstimatorOptions, Query};
use mfos::geometry::ProxyKind;
use serde_json::Value;

/// Largest per-channel difference (grey levels) between the image crate's and
/// OpenCV's (libjpeg-turbo) decoding of the same JPEG, and the largest mean
/// (measured: max 2-3, mean 0.003-0.013 on the imported captures; bounds 2x
/// the max and about 8x the mean). PNG sources must decode identically.
const JPEG_MAX_LEVELS: f32 = 6.0;
const JPEG_MEAN_LEVELS: f32 = 0.1;

/// The generated pairs CI must have (the Python tests write them).
const GENERATED: [&str; 4] = ["photo", "scan", "capture_nerf_demo", "capture_real_milk"];

fn image_from_fixture(fx: &Golden, j: usize) -> RgbImage {
    let a = fx.get(&format!("image{j}"));
    let (h, w) = (a.shape[0] as u32, a.shape[1] as u32);
    RgbImage::from_raw(w, h, a.f32().iter().map(|&v| v as u8).collect()).expect("image size")
}

/// Compare one fixture with the estimator's inputs; true when every tensor agrees.
/// `decoded`: the fixture carries Python's decoded images (generated pairs).
fn check(label: &str, dataset: &Path, fx: &Golden, decoded: bool) -> bool {
    let n: usize = fx.metadata["img_size"].parse().unwrap();
    let views: Vec<Value> = serde_json::from_str(&fx.metadata["views"]).unwrap();
    let ds = BopDataset::open(dataset).unwrap();
    let mut all_ok = true;
    let mut worst_px = 0.0f32;
    for (j, v) in views.iter().enumerate() {
        let obj = v["obj_id"].as_u64().unwrap() as u32;
        let idx = v["view"].as_u64().unwrap() as usize;
        let refs = object_views(&ds, "train", obj).unwrap();
        let proxy = ds.proxy_box(obj).unwrap();
        // The pixels both sides crop: Rust's decoding, or (generated pairs) Python's,
        // after measuring how far the two decoders are apart.
        let image = if decoded {
            let ours = load_rgb(&refs[idx].rgb_path).unwrap();
            let theirs = image_from_fixture(fx, j);
            assert_eq!(ours.dimensions(), theirs.dimensions(), "{label} view {j}: decoded sizes");
            let d: Vec<f32> =
                ours.as_raw().iter().zip(theirs.as_raw()).map(|(&a, &b)| (a as f32 - b as f32).abs()).collect();
            let max = d.iter().cloned().fold(0.0, f32::max);
            let mean = d.iter().sum::<f32>() / d.len() as f32;
            let jpeg = refs[idx].rgb_path.extension().is_some_and(|e| e.eq_ignore_ascii_case("jpg"));
            let (max_ok, mean_ok) = if jpeg { (JPEG_MAX_LEVELS, JPEG_MEAN_LEVELS) } else { (0.0, 0.0) };
            let ok = max <= max_ok && mean <= mean_ok;
            eprintln!(
                "{} {label} view {j}: image decoders ({}) differ by max {max} / mean {mean:.3} grey levels (bound {max_ok} / {mean_ok})",
                if ok { "ok  " } else { "FAIL" },
                if jpeg { "JPEG: image crate vs OpenCV" } else { "PNG" },
            );
            all_ok &= ok;
            theirs
        } else {
            load_rgb(&refs[idx].rgb_path).unwrap()
        };
        // Every view as a reference (K = all): the estimator's reference path.
        let opts = EstimatorOptions { num_refs: refs.len(), ..Default::default() };
        let cands = candidates(&refs);
        let prepared = prepare_references(&opts, &cands, &proxy, ProxyKind::Cuboid, n, |i| {
            Ok(if i == idx { image.clone() } else { load_rgb(&refs[i].rgb_path).unwrap() })
        })
        .unwrap();
        let r = prepared.iter().find(|p| p.view.source_index == idx).expect("view selected");
        let img = mfos::geometry::normalize_chw(&r.view.image);
        // Normalized pixels: 1/255/std ~ 0.0175 per grey level; crops must agree to float rounding.
        let s = compare(&img, fx.get(&format!("ref{j}_image")).f32(), 1e-5, 1e-5);
        worst_px = worst_px.max(s.max_abs);
        all_ok &= report(&format!("{label} view {j}: reference crop (normalized)"), &s, 1e-5, 1e-5);
        let s = compare(&r.pointmap, fx.get(&format!("ref{j}_pointmap")).f32(), 1e-5, 0.0);
        all_ok &= report(&format!("{label} view {j}: reference proxy pointmap"), &s, 1e-5, 0.0);
        // The query path: bbox_obj x 1.2 crop of the same image.
        let view = &refs[idx];
        let q = Query { image: &image, k: view.k, bbox: view.bbox_obj.unwrap() };
        let (crop, qimg) = query_input(&q, opts.crop_scale, n).unwrap();
        let s = compare(&qimg, fx.get(&format!("query{j}_image")).f32(), 1e-5, 1e-5);
        worst_px = worst_px.max(s.max_abs);
        all_ok &= report(&format!("{label} view {j}: query crop (normalized)"), &s, 1e-5, 1e-5);
        let pm = mfos::geometry::proxy_pointmap(&proxy, ProxyKind::Cuboid, &crop.k, &view.pose, n).unwrap();
        let s = compare(&pm.coords, fx.get(&format!("query{j}_pointmap")).f32(), 1e-5, 0.0);
        all_ok &= report(&format!("{label} view {j}: query target pointmap"), &s, 1e-5, 0.0);
        // The crop cameras too.
        let want: Vec<f64> = v["query_k"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let got = [crop.k.fx, crop.k.fy, crop.k.cx, crop.k.cy];
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-9, "{label}: query crop camera {got:?} vs {want:?}");
        }
    }
    eprintln!("{label}: max abs difference of normalized pixels: {worst_px:.3e}");
    all_ok
}

#[test]
fn training_inputs_equal_the_estimators() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fx = load_golden(&root.join("tests/fixtures/train_inputs.safetensors")).expect("fixture");
    assert!(check("demo", &root.join("demo"), &fx, false), "training inputs differ from the estimator's (see above)");
}

#[test]
fn training_inputs_of_every_source_equal_the_estimators() {
    let gen: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/train_inputs");
    let mut all_ok = true;
    let mut seen = 0;
    for name in GENERATED {
        let Some(fx) = load_golden(&gen.join(name).join("fixture.safetensors")) else {
            // The Python tests write these; under CI (scripts/test.sh) they must exist.
            assert!(
                std::env::var_os("CI").is_none(),
                "{}: missing (run the Python tests first)",
                gen.join(name).display()
            );
            eprintln!("skip {name}: no pair under {} (the Python tests write it)", gen.display());
            continue;
        };
        let dataset = PathBuf::from(&fx.metadata["dataset"]);
        all_ok &= check(name, &dataset, &fx, true);
        seen += 1;
    }
    eprintln!("{seen} generated sources checked");
    assert!(all_ok, "training inputs differ from the estimator's (see above)");
}
