//! Tracking (`mfos::estimator::Tracker`) with the shipped weights on a
//! synthetic sequence: an object never trained on (rich style, seed 8; the
//! training sets use seeds 100-600, the demo 7), 64 random reference views
//! and 60 frames (the length) on one smooth camera path
//! (`SynthConfig::sequence`), tracked from the first frame's ground-truth box
//! only. The bounds come from the measurement printed by the test (see
//! MIN_WITHIN), which also estimates every frame from its own ground-truth
//! box for comparison.

mod common;

use std::path::Path;

use mfos::data::synth::{generate, SynthConfig, SynthStyle};
use mfos::data::{load_rgb, BopDataset};
use mfos::estimator::eval::object_views;
use mfos::estimator::{EstimatorOptions, Query, TrackOptions, Tracker};
use mfos::geometry::{rotation_error_deg, translation_error};

/// Frames of the 60 within 10 deg / 10 cm, the most frames lost, and how
/// many fewer than from the frames' own ground-truth boxes tracking may get.
/// Measured with the shipped weights (the average of stages 4 and 5) and the
/// default options (silhouette next box): 17 of 60 within, 0 lost, 2
/// re-detected, 16 from the frames' ground-truth boxes: the model's accuracy
/// on this object, not the tracking, is the limit. (The 30-frame sequence
/// used before, `views: 94`: 8 within, 0 lost, 6 from ground-truth boxes.)
const MIN_WITHIN: usize = 12;
const MAX_LOST: usize = 6;
const MAX_BELOW_GT_BOXES: usize = 4;

#[test]
fn tracking_a_synthetic_sequence_from_the_first_box() {
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("tracking_seq");
    let _ = std::fs::remove_dir_all(&root);
    let cfg = SynthConfig {
        seed: 8,
        objects: 1,
        views: 124,
        refs: 64,
        width: 128,
        height: 128,
        focal: 140.8,
        fill: (0.45, 0.85),
        style: SynthStyle::Rich,
        sequence: true,
        ..SynthConfig::default()
    };
    generate(&root, &cfg, |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
    let ds = BopDataset::open(&root).unwrap();
    let est = common::demo_estimator(EstimatorOptions::default());
    let refs = common::bop_references(&est, &ds, "train", 1);
    let frames = object_views(&ds, "test", 1).unwrap();
    assert_eq!(frames.len(), 60);
    // The path is smooth: consecutive frames differ by a few degrees.
    let steps: Vec<f64> = frames.windows(2).map(|w| rotation_error_deg(&w[0].pose, &w[1].pose)).collect();
    assert!(steps.iter().all(|&d| d < 20.0), "frame-to-frame rotation: {steps:?}");

    // The default options (min_confidence 2.0, re-detection on: 2 weak
    // frames are detected again and none ends lost; see MAX_LOST).
    let mut tracker = Tracker::new(&est, &refs, frames[0].bbox_obj, TrackOptions::default());
    let (mut within, mut lost, mut redetected, mut curve) = (0, 0, 0, Vec::new());
    for f in &frames {
        let img = load_rgb(&f.rgb_path).unwrap();
        let t = pollster::block_on(tracker.next(&img, f.k)).unwrap();
        lost += t.lost as usize;
        redetected += t.redetected as usize;
        let (deg, cm) = t.estimate.pose().map_or((f64::INFINITY, f64::INFINITY), |p| {
            (rotation_error_deg(&f.pose, p), 100.0 * translation_error(&f.pose, p))
        });
        within += (deg <= 10.0 && cm <= 10.0) as usize;
        curve.push(format!("{deg:.1}"));
    }
    eprintln!("per-frame rotation error (deg): {}", curve.join(" "));
    // The same frames each from its own ground-truth box, for comparison.
    let images: Vec<_> = frames.iter().map(|f| load_rgb(&f.rgb_path).unwrap()).collect();
    let queries: Vec<Query<'_>> =
        frames.iter().zip(&images).map(|(f, image)| Query { image, k: f.k, bbox: f.bbox_obj.unwrap() }).collect();
    let gt_box = pollster::block_on(est.estimate(&refs, &queries)).unwrap();
    let gt_within = gt_box
        .iter()
        .zip(&frames)
        .filter(|(e, f)| {
            e.pose().is_some_and(|p| rotation_error_deg(&f.pose, p) <= 10.0 && translation_error(&f.pose, p) <= 0.1)
        })
        .count();
    eprintln!("the same frames from their ground-truth boxes: {gt_within} within 10 deg / 10 cm");
    eprintln!(
        "tracked {} frames: {within} within 10 deg / 10 cm (bound >= {MIN_WITHIN}), {lost} lost (bound <= {MAX_LOST}), \
         {redetected} re-detected",
        frames.len()
    );
    assert!(within >= MIN_WITHIN && lost <= MAX_LOST, "tracking regressed (see above)");
    assert!(
        within + MAX_BELOW_GT_BOXES >= gt_within,
        "tracking loses against ground-truth boxes: {within} vs {gt_within}"
    );
}
