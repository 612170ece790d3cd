//! The shipped trained weights (demo/mfos_demo.safetensors) estimate the
//! demo queries: the real network path end to end (references from the refset
//! file, FPS K = 16, crops, GPU network, PnP), compared with the ground truth.
//! The demo object was never seen in training (synth seed 7; training uses 100).

mod common;

use std::path::Path;

use image::RgbImage;
use mfos::data::{load_rgb, BopDataset, RefSet};
use mfos::estimator::eval::{object_views, BopView, BoxSource};
use mfos::estimator::{Estimator, EstimatorOptions, Query};
use mfos::geometry::{rotation_error_deg, translation_error};
use mfos::model::{Checkpoint, Mfos};

/// Stated bounds (measured with the shipped weights, stage 5 = the average of
/// stages 4 and 5, on lavapipe: query 0 5.57 deg / 2.12 cm, query 1 15.31 deg /
/// 3.45 cm; see demo/MODEL.md). Query 0 is the `estimate` demo's query and
/// must be "close" by the demo's verdict (15 deg / 3 cm). Query 1 was 11.83
/// deg / 2.95 cm with the synthetic-only stage 2; the real-photograph
/// fine-tunes moved it to 18.4 (stage 3), 19.5 (stage 4) and 15.3 deg.
const MAX_ROT_DEG: [f64; 2] = [15.0, 25.0];
const MAX_TRANS_CM: [f64; 2] = [2.5, 5.0];

/// The real-capture check below: at least this many of the 6 queries get a
/// pose, and the third best rotation error stays under this (measured with
/// the shipped weights: see `shipped_weights_on_a_real_capture`'s output and
/// demo/MODEL.md; a regression guard, not the bar of the real-photograph issue).
/// Measured (stage 5, shipped): all 6 posed, errors 6.3, 7.2, 7.8, 8.9, 13.0,
/// 18.2 deg, ADD(S)-0.1d 83.3 % (stage 4: 7.5, 8.6, 10.2, 11.1, 15.1, 18.4 deg,
/// 66.7 %; stage 3: 5.3, 9.3, 10.5, 13.6, 14.7, 16.7 deg, 50 %); the
/// synthetic-only stage-2 weights gave no pose on 5 of 16 of these frames and
/// a median of 23 deg.
const REAL_CAPTURE_MIN_POSED: usize = 5;
const REAL_CAPTURE_MAX_3RD_ROT_DEG: f64 = 12.5;

/// The demo object's test views (`demo/test`, object 1) and their images.
fn demo_test_views(root: &Path) -> (Vec<BopView>, Vec<RgbImage>) {
    let ds = BopDataset::open(root).unwrap();
    let views = object_views(&ds, "test", 1).unwrap();
    let images = views.iter().map(|v| load_rgb(&v.rgb_path).unwrap()).collect();
    (views, images)
}

/// One query per view, boxed by its ground-truth `bbox_obj`.
fn gt_box_queries<'a>(views: &[BopView], images: &'a [RgbImage]) -> Vec<Query<'a>> {
    views.iter().zip(images).map(|(v, img)| Query { image: img, k: v.k, bbox: v.bbox_obj.unwrap() }).collect()
}

#[test]
fn shipped_weights_estimate_the_demo_queries() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let weights = root.join("mfos_demo.safetensors");
    let ckpt = Checkpoint::from_file(&weights).unwrap_or_else(|e| panic!("{}: {e}", weights.display()));
    let model = Mfos::load(common::gpu(), &ckpt).unwrap_or_else(|e| panic!("{e}"));
    let est = Estimator::new(model, EstimatorOptions::default()).unwrap();
    let set = RefSet::load(root.join("refsets/obj_000001.json")).unwrap();
    let refs = est.references_from_refset(&set).unwrap();
    let (views, images) = demo_test_views(&root);
    let queries = gt_box_queries(&views, &images);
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

/// The shipped weights on a real capture, CI-sized: `ethiopian_head` (every
/// 4th frame held out, the first 6 of them, K = 16 FPS references, query
/// box = the projected box clipped to the image), imported with the
/// project's capture import; the full four-capture table is demo/MODEL.md's
/// (`scripts/eval_captures.sh`).
#[test]
fn shipped_weights_on_a_real_capture() {
    let Some(out) = import_real_capture("demo_weights_capture") else { return };
    // The network alone: keypoints off (`auto` would turn them on for these photos).
    use mfos::estimator::{KeypointOptions, KeypointSwitch};
    let opts = EstimatorOptions {
        keypoints: KeypointOptions { enabled: KeypointSwitch::Off, ..Default::default() },
        ..Default::default()
    };
    let (r, rot) = evaluate_real_capture(&out, opts, BoxSource::Obj);
    let m = &r.summary.mean;
    eprintln!(
        "ethiopian_head, 6 held-out frames: ADD(S)-0.1d {:.1} %, no pose {}, rotation errors {:?} deg",
        m.add_01d,
        m.failures,
        rot.iter().map(|x| (x * 10.0).round() / 10.0).collect::<Vec<_>>()
    );
    assert_eq!(m.queries, 6);
    // Bound from the measurement (demo/MODEL.md): see REAL_CAPTURE_* above.
    let posed = rot.iter().filter(|x| x.is_finite()).count();
    assert!(posed >= REAL_CAPTURE_MIN_POSED, "{posed} of 6 queries got a pose");
    assert!(rot[2] <= REAL_CAPTURE_MAX_3RD_ROT_DEG, "3rd best rotation error {:.1} deg", rot[2]);
    let _ = std::fs::remove_dir_all(&out);
}

/// Keypoint localization (EstimatorOptions::keypoints) on a real capture:
/// the held-out frames of ethiopian_head against its reference photos'
/// keypoints replace the network's pose where PnP finds enough inliers, from
/// the ground-truth box and with no box at all (detection localizes the
/// whole image first, `keypoints.detect`). On this capture every held-out
/// frame was localized within 0.5 deg (demo/MODEL.md, 16 frames) both ways,
/// where the network alone has a median of 11 deg from the ground-truth box
/// (and its candidate grid detects 1 of 30 photos of the validation capture,
/// demo/MODEL.md); the test asks for
/// 5 of 6 localized and within 2 deg / 2 cm each way (measured from the
/// ground-truth box: at most 0.11 deg / 1.28 cm with the default `min_side`
/// 512, 0.08 deg / 0.36 cm with 0; ADD(S)'s threshold on this capture is 23
/// cm), and for those detections an IoU of at least 0.8 with `bbox_obj`. It
/// prints the inliers and errors.
#[test]
fn keypoint_localization_on_a_real_capture() {
    use mfos::estimator::DetectOptions;
    let Some(out) = import_real_capture("demo_weights_keypoints") else { return };
    // The default options: `keypoints.enabled` auto turns them on for these
    // 512 px photos (the localized counts below fail if it does not).
    let opts = EstimatorOptions::default();
    for boxes in [BoxSource::Obj, BoxSource::Detect(DetectOptions::default())] {
        let detect = matches!(boxes, BoxSource::Detect(_));
        let (r, _) = evaluate_real_capture(&out, opts.clone(), boxes);
        let mut localized = 0;
        for q in &r.records {
            let m = q.metrics.as_ref().expect("every frame gets a pose");
            eprintln!(
                "{} frame {}: keypoint inliers {:?}, IoU {:?}, rotation {:.2} deg, translation {:.2} cm",
                if detect { "detection" } else { "gt box" },
                q.im_id,
                q.keypoint_inliers,
                q.detect_iou,
                m.rotation_error_deg,
                m.translation_error_cm
            );
            if q.keypoint_inliers.is_some() {
                assert!(m.rotation_error_deg < 2.0 && m.translation_error_cm < 2.0, "frame {}: {m:?}", q.im_id);
                if detect {
                    assert!(q.detect_iou.is_some_and(|iou| iou >= 0.8), "frame {}: IoU {:?}", q.im_id, q.detect_iou);
                }
                localized += 1;
            }
        }
        assert!(localized >= 5, "{localized} of 6 frames localized by keypoints (detection: {detect})");
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// Small objects in clutter (`keypoints.min_side`): the first 4 held-out
/// frames of ethiopian_head shrunk to a third (the 512 px photos at about
/// 170 px, as a photo taken from three times as far) and pasted in the
/// middle of a 512 px background photo (BSDS500, as the validation set of
/// demo/MODEL.md), estimated from their box with the default options and
/// with `min_side` 0, against the same references. The default upscales the
/// crop region 2x before extraction; the test asks it to localize at least
/// 3 of the 4, each within 2 deg / 5 cm (a third of the resolution: about
/// 3x the full-size depth error), and to find more inliers in total than
/// without. On the validation capture shrunk into cluttered mosaics it took
/// the localized photos from 18 to 26 of 30 (demo/MODEL.md). It prints the
/// inliers.
#[test]
fn upscaled_keypoints_localize_a_small_object_in_clutter() {
    use mfos::estimator::KeypointOptions;
    let Some((out, ds, frames, scenes)) = small_in_clutter("ethiopian_head", "demo_weights_small", None) else {
        return;
    };
    let est = common::demo_estimator(EstimatorOptions::default());
    assert_eq!(est.options().keypoints.min_side, 512);
    let plain = common::demo_estimator(EstimatorOptions {
        keypoints: KeypointOptions { min_side: 0, ..Default::default() },
        ..Default::default()
    });
    let refs = common::bop_references(&est, &ds, "train", 1);
    let queries: Vec<Query<'_>> = scenes.iter().map(|(image, k, bbox)| Query { image, k: *k, bbox: *bbox }).collect();
    let mut totals = Vec::new();
    for (name, e) in [("min_side 512", &est), ("min_side 0", &plain)] {
        let (mut localized, mut total) = (0, 0);
        for (f, r) in frames.iter().zip(pollster::block_on(e.estimate(&refs, &queries)).unwrap()) {
            let Ok(p) = r.result else {
                eprintln!("{name}: frame {}: no pose", f.im_id);
                continue;
            };
            let (deg, cm) = (rotation_error_deg(&f.pose, &p.pose), 100.0 * translation_error(&f.pose, &p.pose));
            let inliers = p.keypoints.as_ref().map(|k| k.inliers);
            eprintln!("{name}: frame {}: keypoint inliers {inliers:?}, {deg:.2} deg, {cm:.2} cm", f.im_id);
            if let Some(n) = inliers {
                total += n;
                if e.options().keypoints.min_side > 0 {
                    assert!(deg < 2.0 && cm < 5.0, "frame {} localized at {deg:.2} deg, {cm:.2} cm", f.im_id);
                }
                localized += 1;
            }
        }
        if e.options().keypoints.min_side > 0 {
            assert!(localized >= 3, "{localized} of 4 small frames localized");
        }
        totals.push(total);
    }
    eprintln!("total keypoint inliers: {} upscaled, {} as they are", totals[0], totals[1]);
    assert!(totals[0] > totals[1], "inliers upscaled / plain: {totals:?}");
    let _ = std::fs::remove_dir_all(&out);
}

/// A shrunk photo in clutter: the image, its intrinsics and the object's box.
type Scene = (RgbImage, mfos::geometry::Intrinsics, [f64; 4]);

/// Small objects in clutter: `capture` imported ([`import_capture`] into
/// `dir`), and its first 4 held-out frames, each photo shrunk to a third
/// (the scale per axis after rounding) and pasted at the centre of a
/// BSDS500 background photo resized to `canvas` (the photo's own size when
/// `None`): the import, its dataset, the frames and per frame the scene,
/// its intrinsics and the shrunk `bbox_obj`. `None` (reported absent)
/// without the shared data.
fn small_in_clutter(
    capture: &str,
    dir: &str,
    canvas: Option<(u32, u32)>,
) -> Option<(std::path::PathBuf, BopDataset, Vec<BopView>, Vec<Scene>)> {
    let background = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/backgrounds/bsds500/train/100075.jpg");
    if !background.is_file() {
        common::absent(&format!("{} is not there", background.display()));
        return None;
    }
    let out = import_capture(capture, dir)?;
    let ds = BopDataset::open(out.join("bop")).unwrap();
    let frames: Vec<BopView> = object_views(&ds, "test", 1).unwrap().into_iter().take(4).collect();
    let bg = load_rgb(&background).unwrap();
    let scenes = frames
        .iter()
        .map(|f| {
            let img = load_rgb(&f.rgb_path).unwrap();
            let (w, h) = ((img.width() as f64 / 3.0).round() as u32, (img.height() as f64 / 3.0).round() as u32);
            let small = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
            let (cw, ch) = canvas.unwrap_or((img.width(), img.height()));
            let mut scene = image::imageops::resize(&bg, cw, ch, image::imageops::FilterType::Triangle);
            let (ox, oy) = ((cw - w) / 2, (ch - h) / 2);
            image::imageops::replace(&mut scene, &small, ox as i64, oy as i64);
            let (sx, sy, ox, oy) =
                (w as f64 / img.width() as f64, h as f64 / img.height() as f64, ox as f64, oy as f64);
            // Pixel centres: u' + 0.5 = s (u + 0.5) + o.
            let k = mfos::geometry::Intrinsics::new(
                f.k.fx * sx,
                f.k.fy * sy,
                sx * (f.k.cx + 0.5) - 0.5 + ox,
                sy * (f.k.cy + 0.5) - 0.5 + oy,
            );
            let b = f.bbox_obj.unwrap();
            (scene, k, [b[0] * sx + ox, b[1] * sy + oy, b[2] * sx, b[3] * sy])
        })
        .collect();
    Some((out, ds, frames, scenes))
}

/// Detection of a small object in a wide cluttered image
/// (`keypoints.detect_upscale`): the first 4 held-out frames of beer_can
/// (a printed label, fine texture; its box about 180 px at 512 px) shrunk
/// to a third and pasted in the middle of a 962 x 642 background photo (BSDS500, the
/// validation mosaics' size), detected with no box, with the default
/// options and with `detect_upscale` 1, against the same references (a
/// one-scale network grid, which runs only where the keypoints find
/// nothing). At the image's own scale the label's print lies below SIFT's
/// first octave; the default extracts the image again at 2x where the first
/// pass finds no pose. The test asks the default to detect at least 3 of
/// the 4 by keypoints, each with IoU >= 0.5 against the shrunk `bbox_obj`
/// and within 5 deg (a third of the resolution; measured 2.4-3.9 deg), and
/// to detect more by keypoints than without the second pass (measured: 3
/// against 1). On the validation capture's mosaics it took ADD(S)-0.1d from
/// 63 to 97 % (demo/MODEL.md). It prints what each found.
#[test]
fn upscaled_detection_finds_a_small_object_in_a_wide_image() {
    use mfos::estimator::{box_iou, DetectOptions, KeypointOptions};
    let Some((out, ds, frames, scenes)) = small_in_clutter("beer_can", "demo_weights_small_detect", Some((962, 642)))
    else {
        return;
    };
    let est = common::demo_estimator(EstimatorOptions::default());
    assert_eq!(est.options().keypoints.detect_upscale, 2.0);
    let single = common::demo_estimator(EstimatorOptions {
        keypoints: KeypointOptions { detect_upscale: 1.0, ..Default::default() },
        ..Default::default()
    });
    let refs = common::bop_references(&est, &ds, "train", 1);
    let grid = DetectOptions { scales: vec![0.5], ..Default::default() };
    let (mut found, mut imprecise) = (Vec::new(), Vec::new());
    for (name, e) in [("detect_upscale 2", &est), ("detect_upscale 1", &single)] {
        let mut by_keypoints = 0;
        for (f, (image, k, bbox)) in frames.iter().zip(&scenes) {
            let d = pollster::block_on(e.detect(&refs, image, *k, &grid)).unwrap();
            let Some(best) = d.first() else {
                eprintln!("{name}: frame {}: nothing detected", f.im_id);
                continue;
            };
            let iou = box_iou(&best.bbox, bbox);
            let keypoints = best.estimate.result.as_ref().ok().and_then(|p| p.keypoints.as_ref()).map(|k| k.inliers);
            let (deg, cm) = best.estimate.pose().map_or((f64::INFINITY, f64::INFINITY), |p| {
                (rotation_error_deg(&f.pose, p), 100.0 * translation_error(&f.pose, p))
            });
            eprintln!(
                "{name}: frame {}: keypoint inliers {keypoints:?}, IoU {iou:.2}, {deg:.2} deg, {cm:.2} cm",
                f.im_id
            );
            if keypoints.is_some() {
                by_keypoints += 1;
                if e.options().keypoints.detect_upscale > 1.0 && !(iou >= 0.5 && deg < 5.0) {
                    imprecise.push(f.im_id);
                }
            }
        }
        found.push(by_keypoints);
    }
    eprintln!("detected by keypoints: {} with the second pass, {} without", found[0], found[1]);
    assert!(imprecise.is_empty(), "frames off the object or its pose with the second pass: {imprecise:?}");
    assert!(found[0] >= 3 && found[0] > found[1], "detected by keypoints (2x pass, none): {found:?}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Tracking a real sequence with keyframes (TrackOptions::keyframes): the
/// first 16 frames of ethiopian_head in capture order (imported with
/// `--every 4 --invert`: 16 references, the other frames the sequence),
/// tracked from the first frame's box with the default options, then with
/// keyframes off. Frames localized with at least 30 inliers join the
/// reference keypoints, so later frames are matched against their
/// neighbours: in the 50-frame run (demo/MODEL.md) every frame from the
/// 5th retrieved a keyframe and frames 4-43 were within 0.5 deg. The test asks
/// for keyframes to be kept and retrieved, for each frame that retrieved
/// one to be within 1 deg / 2 cm, and for the median keypoint inliers of
/// frames 4-15 to be at least 1.15 times those without keyframes (measured:
/// 364 against 278).
#[test]
fn tracking_a_real_sequence_with_keyframes() {
    use mfos::capture::{import, ImportOptions};
    use mfos::estimator::{TrackOptions, Tracker};
    let capture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/captures/ethiopian_head");
    if !capture.is_dir() {
        common::absent("../shared/data/captures/ethiopian_head is not there");
        return;
    }
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("demo_weights_sequence");
    let _ = std::fs::remove_dir_all(&out);
    let opts = ImportOptions {
        every: Some(4),
        invert: true,
        max_side: Some(512),
        bop: Some(out.join("bop")),
        ..Default::default()
    };
    import(&capture, &out.join("refset.json"), &opts, &mut |_, _, _| {}).unwrap_or_else(|e| panic!("{e}"));
    let ds = BopDataset::open(out.join("bop")).unwrap();
    let est = common::demo_estimator(EstimatorOptions::default());
    let refs = common::bop_references(&est, &ds, "train", 1);
    assert!(refs.keypoints.len() >= 2, "keypoints auto should be on: {:?}", refs.keypoint_summary());
    let frames: Vec<BopView> = object_views(&ds, "test", 1).unwrap().into_iter().take(16).collect();
    let images: Vec<RgbImage> = frames.iter().map(|f| load_rgb(&f.rgb_path).unwrap()).collect();
    let mut inliers = Vec::new();
    for keyframes in [16, 0] {
        let topts = TrackOptions { keyframes, ..TrackOptions::default() };
        let mut tracker = Tracker::new(&est, &refs, frames[0].bbox_obj, topts);
        let mut run = Vec::new();
        for (f, img) in frames.iter().zip(&images) {
            let t = pollster::block_on(tracker.next(img, f.k)).unwrap();
            let p = t.estimate.result.as_ref().expect("a pose");
            let (deg, cm) = (rotation_error_deg(&f.pose, &p.pose), 100.0 * translation_error(&f.pose, &p.pose));
            let kp = p.keypoints.as_ref();
            eprintln!(
                "keyframes {keyframes}: frame {}: keypoint inliers {:?}, keyframes retrieved {:?}, {deg:.2} deg, {cm:.2} cm",
                t.index,
                kp.map(|k| k.inliers),
                kp.map(|k| &k.keyframes)
            );
            if kp.is_some_and(|k| !k.keyframes.is_empty()) {
                assert!(keyframes > 0);
                assert!(deg < 1.0 && cm < 2.0, "frame {} matched against keyframes: {deg:.2} deg, {cm:.2} cm", t.index);
            }
            run.push((kp.map_or(0, |k| k.inliers), kp.is_some_and(|k| !k.keyframes.is_empty())));
        }
        if keyframes > 0 {
            assert!(tracker.keyframes() > 0, "no keyframe kept");
            let used = run.iter().filter(|r| r.1).count();
            assert!(used >= 8, "{used} of 16 frames retrieved a keyframe");
        }
        let mut mid: Vec<usize> = run[4..].iter().map(|r| r.0).collect();
        mid.sort();
        inliers.push(mid[mid.len() / 2]);
    }
    eprintln!("median keypoint inliers of frames 4-15: {} with keyframes, {} without", inliers[0], inliers[1]);
    assert!(20 * inliers[0] >= 23 * inliers[1], "keyframes: {inliers:?}");
    let _ = std::fs::remove_dir_all(&out);
}

/// `ethiopian_head` imported with the project's capture import (every 4th
/// frame held out, 512 px) into a fresh folder of the test's temp dir;
/// `None` (reported absent) without the shared captures.
fn import_real_capture(name: &str) -> Option<std::path::PathBuf> {
    import_capture("ethiopian_head", name)
}

/// [`import_real_capture`] of the shared capture `capture`.
fn import_capture(capture: &str, name: &str) -> Option<std::path::PathBuf> {
    use mfos::capture::{import, ImportOptions};
    let capture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/captures").join(capture);
    if !capture.is_dir() {
        common::absent(&format!("{} is not there", capture.display()));
        return None;
    }
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&out);
    let opts = ImportOptions { every: Some(4), max_side: Some(512), bop: Some(out.join("bop")), ..Default::default() };
    import(&capture, &out.join("refset.json"), &opts, &mut |_, _, _| {}).unwrap_or_else(|e| panic!("{e}"));
    Some(out)
}

/// The shipped weights with `opts` on the first 6 held-out frames of an
/// [`import_real_capture`] (K = 16 FPS references, query boxes from `boxes`;
/// `bbox_obj` is the projected box clipped to the image): the report and the
/// sorted rotation errors (infinite without a pose).
fn evaluate_real_capture(
    out: &Path,
    opts: EstimatorOptions,
    boxes: BoxSource,
) -> (mfos::estimator::eval::EvalReport, Vec<f64>) {
    use mfos::estimator::eval::{evaluate, EvalConfig, SplitMode};
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo/mfos_demo.safetensors");
    let ckpt = Checkpoint::from_file(&weights).unwrap_or_else(|e| panic!("{}: {e}", weights.display()));
    let est = Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), opts).unwrap();
    let split = SplitMode::Splits { references: "train".into(), queries: "test".into() };
    let method = weights.to_string_lossy().into_owned();
    let cfg =
        EvalConfig { max_queries: Some(6), boxes, ..EvalConfig::for_estimator(out.join("bop"), split, method, &est) };
    let r = pollster::block_on(evaluate(&cfg, Some(&est), None, |_, _| {})).unwrap_or_else(|e| panic!("{e}"));
    let mut rot: Vec<f64> =
        r.records.iter().map(|q| q.metrics.as_ref().map_or(f64::INFINITY, |m| m.rotation_error_deg)).collect();
    rot.sort_by(f64::total_cmp);
    (r, rot)
}

/// Re-cropping (EstimatorOptions::recrop_rounds) does what it says: from a
/// loose box (1.5x the object, centre off by 20 % of the box on both axes),
/// one round crops again around the proxy box projected at the first pose,
/// and its result is exactly the estimate of that box (the same with
/// `recrop_box = footprint` and the first estimate's confident footprint, and
/// with `blend`, the mean of that footprint and the projected box shrunk by
/// `silhouette_scale`);
/// without rounds nothing changes. (Whether it helps is measured on the synthetic test set, see
/// demo/MODEL.md; it prints how far each crop is from the ideal one.)
#[test]
fn recropping_estimates_again_around_the_projected_box() {
    use mfos::estimator::{footprint_box, projected_proxy_box, silhouette_box, RecropBox};
    use mfos::geometry::CropBox;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let ckpt = Checkpoint::from_file(&root.join("mfos_demo.safetensors")).unwrap_or_else(|e| panic!("{e}"));
    let opts = |rounds| EstimatorOptions {
        recrop_rounds: rounds,
        recrop_tolerance: 0.0,
        recrop_box: RecropBox::Proxy,
        ..Default::default()
    };
    let plain = Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), opts(0)).unwrap();
    let recrop = Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), opts(1)).unwrap();
    let set = RefSet::load(root.join("refsets/obj_000001.json")).unwrap();
    let refs = recrop.references_from_refset(&set).unwrap();
    let (views, images) = demo_test_views(&root);
    let loose = |b: [f64; 4]| {
        let [x, y, w, h] = b;
        let (cx, cy) = (x + 0.7 * w, y + 0.3 * h);
        [cx - 0.75 * w, cy - 0.75 * h, 1.5 * w, 1.5 * h]
    };
    let queries: Vec<Query<'_>> = views
        .iter()
        .zip(&images)
        .map(|(v, img)| Query { image: img, k: v.k, bbox: loose(v.bbox_obj.unwrap()) })
        .collect();
    let a = pollster::block_on(plain.estimate(&refs, &queries)).unwrap();
    let b = pollster::block_on(recrop.estimate(&refs, &queries)).unwrap();
    let foot_opts = EstimatorOptions { recrop_box: RecropBox::Footprint, ..opts(1) };
    let foot = Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), foot_opts).unwrap();
    let f = pollster::block_on(foot.estimate(&refs, &queries)).unwrap();
    let blend_opts = EstimatorOptions { recrop_box: RecropBox::Blend, ..opts(1) };
    let blend = Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), blend_opts).unwrap();
    let bl = pollster::block_on(blend.estimate(&refs, &queries)).unwrap();
    let dist = |c: &CropBox, d: &CropBox| {
        let (dx, dy) = (c.x0 + 0.5 * c.side - d.x0 - 0.5 * d.side, c.y0 + 0.5 * c.side - d.y0 - 0.5 * d.side);
        dx.abs().max(dy.abs()).max((c.side - d.side).abs()) / d.side
    };
    for (i, ((ea, eb), v)) in a.iter().zip(&b).zip(&views).enumerate() {
        assert_eq!(ea.recrops, 0);
        let p0 = ea.pose().expect("the demo queries get a pose from the loose box");
        assert_eq!(eb.recrops, 1, "query {i}: one round");
        // The round's box is the proxy box projected at the first pose...
        let bbox = projected_proxy_box(&v.k, p0, &refs.proxy).unwrap();
        let want = CropBox::from_bbox(bbox, plain.options().crop_scale).unwrap();
        assert_eq!(eb.crop.unwrap().crop, want, "query {i}");
        // ...and its result is that box's estimate, bit for bit.
        let direct = pollster::block_on(plain.estimate(&refs, &[Query { bbox, ..queries[i] }])).unwrap();
        assert_eq!(eb.pose(), direct[0].pose(), "query {i}");
        // With recrop_box = footprint the round's box is the first estimate's
        // confident footprint, and again its result is that box's estimate.
        let (c0, m0) = (ea.crop.unwrap(), ea.maps.as_ref().unwrap());
        let fbox = footprint_box(&c0, m0, plain.options().tau_min, plain.options().min_points).unwrap();
        let ef = &f[i];
        assert_eq!(ef.recrops, 1, "query {i}: one footprint round");
        assert_eq!(ef.crop.unwrap().crop, CropBox::from_bbox(fbox, plain.options().crop_scale).unwrap(), "query {i}");
        let direct = pollster::block_on(plain.estimate(&refs, &[Query { bbox: fbox, ..queries[i] }])).unwrap();
        assert_eq!(ef.pose(), direct[0].pose(), "query {i}");
        // With blend: the mean of that footprint and the shrunk projected box.
        let sbox = silhouette_box(&v.k, p0, &refs.proxy, plain.options().silhouette_scale).unwrap();
        let s = plain.options().silhouette_scale;
        for a in 0..2 {
            // Same centre, sides times silhouette_scale.
            assert!((sbox[a] + 0.5 * sbox[a + 2] - bbox[a] - 0.5 * bbox[a + 2]).abs() < 1e-9, "query {i}");
            assert!((sbox[a + 2] - s * bbox[a + 2]).abs() < 1e-9, "query {i}");
        }
        let bbox_blend: [f64; 4] = std::array::from_fn(|j| 0.5 * (fbox[j] + sbox[j]));
        assert_eq!(bl[i].recrops, 1, "query {i}: one blend round");
        assert_eq!(
            bl[i].crop.unwrap().crop,
            CropBox::from_bbox(bbox_blend, plain.options().crop_scale).unwrap(),
            "query {i}"
        );
        let ideal = CropBox::for_proxy(&v.k, &v.pose, &refs.proxy, plain.options().crop_scale).unwrap();
        let err = |e: &mfos::estimator::Estimate| e.pose().map_or(f64::INFINITY, |p| rotation_error_deg(&v.pose, p));
        eprintln!(
            "query {i}: loose crop {:.1} % off the ideal, re-cropped {:.1} % off (footprint {:.1} %, blend {:.1} %); \
             rotation error {:.2} -> {:.2} deg (footprint {:.2}, blend {:.2})",
            100.0 * dist(&ea.crop.unwrap().crop, &ideal),
            100.0 * dist(&eb.crop.unwrap().crop, &ideal),
            100.0 * dist(&ef.crop.unwrap().crop, &ideal),
            100.0 * dist(&bl[i].crop.unwrap().crop, &ideal),
            err(ea),
            err(eb),
            err(ef),
            err(&bl[i])
        );
    }
}

/// The local pass (`local_refs`) on the demo queries: the first pass is the
/// plain estimator's (the pool's first `num_refs` views are the FPS
/// selection); the local pass's references are the `local_refs` pool views
/// nearest the first pose's viewing direction, then the FPS order; and its
/// maps are the ones a plain estimator gives with exactly those references
/// encoded on their own, from the first pass's crop.
#[test]
fn local_pass_uses_the_references_around_the_first_pose() {
    use mfos::estimator::ReferenceCandidate;
    use mfos::geometry::viewing_direction;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let ckpt = Checkpoint::from_file(&root.join("mfos_demo.safetensors")).unwrap_or_else(|e| panic!("{e}"));
    let load = |o: EstimatorOptions| Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), o).unwrap();
    let plain = load(EstimatorOptions::default());
    let local = load(EstimatorOptions { local_refs: 12, ref_pool: 40, ..Default::default() });
    let set = RefSet::load(root.join("refsets/obj_000001.json")).unwrap();
    let (prefs, lrefs) = (plain.references_from_refset(&set).unwrap(), local.references_from_refset(&set).unwrap());
    let pool = lrefs.pool.as_ref().expect("a pool of 40 of the 64 views");
    let src = |v: &[mfos::estimator::EncodedView]| v.iter().map(|v| v.source_index).collect::<Vec<_>>();
    let fps = src(&pool.views);
    assert_eq!(fps.len(), 40);
    assert_eq!(src(&lrefs.views), src(&prefs.views), "the first pass's references are the FPS selection");
    assert_eq!(fps[..16], src(&prefs.views)[..], "the pool starts with them");
    assert!(plain.references_from_refset(&set).unwrap().pool.is_none(), "no pool without local_refs");
    let (views, images) = demo_test_views(&root);
    let queries = gt_box_queries(&views, &images);
    let first = pollster::block_on(plain.estimate(&prefs, &queries)).unwrap();
    let second = pollster::block_on(local.estimate(&lrefs, &queries)).unwrap();
    let centre = glam::DVec3::from_array(set.proxy.centre);
    for (i, (a, b)) in first.iter().zip(&second).enumerate() {
        let p0 = a.pose().expect("the demo queries get a pose");
        assert!(a.local_refs.is_none());
        let chosen = b.local_refs.clone().unwrap_or_else(|| panic!("query {i}: the local pass gave no pose"));
        assert_eq!(chosen.len(), 16, "query {i}");
        // The 12 pool views nearest the first pose's view, then the FPS order.
        let d = viewing_direction(p0, centre).unwrap();
        let angle = |j: usize| viewing_direction(&set.views[j].pose, centre).unwrap().dot(d).clamp(-1.0, 1.0).acos();
        let mut by_angle = fps.clone();
        by_angle.sort_by(|&x, &y| angle(x).total_cmp(&angle(y)));
        assert_eq!(chosen[..12], by_angle[..12], "query {i}");
        let fill: Vec<usize> = fps.iter().copied().filter(|j| !chosen[..12].contains(j)).take(4).collect();
        assert_eq!(chosen[12..], fill[..], "query {i}");
        // Those references encoded on their own give the same maps from the same crop.
        let cands: Vec<ReferenceCandidate> = chosen.iter().map(|&j| ReferenceCandidate::from(&set.views[j])).collect();
        let alone = plain
            .build_references_with(&cands, set.proxy, set.kind, |k| Ok(set.views[chosen[k]].load_image().unwrap()))
            .unwrap();
        let mut alone_src: Vec<usize> = alone.views.iter().map(|v| chosen[v.source_index]).collect();
        alone_src.sort();
        let mut want = chosen.clone();
        want.sort();
        assert_eq!(alone_src, want, "query {i}: all 16 encoded");
        let bbox = a.crop.unwrap().crop.square_box(plain.options().crop_scale);
        let direct = pollster::block_on(plain.estimate(&alone, &[Query { bbox, ..queries[i] }])).unwrap().remove(0);
        assert_eq!(direct.crop.unwrap().crop, b.crop.unwrap().crop, "query {i}: the first pass's crop");
        let (mb, md) = (b.maps.as_ref().unwrap(), direct.maps.as_ref().unwrap());
        let diff = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
        let (dc, dt) = (diff(&mb.coords, &md.coords), diff(&mb.conf, &md.conf));
        let v = &views[i];
        let err = |e: &mfos::estimator::Estimate| e.pose().map_or(f64::INFINITY, |p| rotation_error_deg(&v.pose, p));
        eprintln!(
            "query {i}: |coords - alone| {dc:.2e}, |conf - alone| {dt:.2e}; rotation error {:.2} -> {:.2} deg \
             (alone {:.2}), nearest reference {:.1} deg from the first pose",
            err(a),
            err(b),
            err(&direct),
            angle(chosen[0]).to_degrees()
        );
        assert!(dc <= 1e-4 && dt <= 1e-4, "query {i}: the pool's subset is not those references' own memory");
    }
}

/// Detection without a box (`Estimator::detect`) on the demo queries: the
/// best detection's box overlaps `bbox_obj` (IoU >= 0.5), and its estimate is
/// what `estimate` gives for the crop it came from (the detector is the
/// estimator's own path, not a second one). Prints the boxes, scores and
/// rotation errors.
#[test]
fn detection_finds_the_demo_object_without_a_box() {
    use mfos::estimator::{box_iou, candidate_boxes, footprint_box, silhouette_box, CandidateFeatures, DetectOptions};
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let ckpt = Checkpoint::from_file(&root.join("mfos_demo.safetensors")).unwrap_or_else(|e| panic!("{e}"));
    let est = Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), EstimatorOptions::default()).unwrap();
    let set = RefSet::load(root.join("refsets/obj_000001.json")).unwrap();
    let refs = est.references_from_refset(&set).unwrap();
    let ds = BopDataset::open(&root).unwrap();
    let opts = DetectOptions::default();
    for (i, v) in object_views(&ds, "test", 1).unwrap().iter().enumerate() {
        let img = load_rgb(&v.rgb_path).unwrap();
        let n = candidate_boxes(img.width(), img.height(), &opts, est.options().crop_scale).len();
        let report = pollster::block_on(est.detect_report(&refs, &img, v.k, &opts)).unwrap();
        let found = &report.detections;
        let best = found.first().unwrap_or_else(|| panic!("query {i}: nothing detected"));
        // Every grid box is a scored candidate; the refined ones are the detections.
        assert_eq!(report.candidates.len(), n, "query {i}");
        assert_eq!(report.refined.len(), found.len(), "query {i}");
        for (c, d) in report.refined.iter().zip(found) {
            // An unrefined proposal reports the objectness map's box.
            assert!(c.bbox == d.bbox && c.score == d.score && c.proposal == d.proposal, "query {i}");
            assert!(c.target == Some(d.bbox) || (d.proposal && d.estimate.recrops == 0), "query {i}");
        }
        // The grid's best and the objectness map's proposal are refined.
        assert!(found.len() <= opts.refine + opts.proposals, "query {i}");
        for (j, c) in report.candidates.iter().chain(&report.refined).enumerate() {
            let f = &c.features;
            // The shipped weights have the objectness head: a grid candidate's
            // score is kept share x inlier share x box objectness, a refined
            // one's kept share x inlier share; every feature in its range.
            let o = if j < report.candidates.len() { f.objectness } else { 1.0 };
            assert!((c.score - f.kept * f.inliers * o).abs() < 1e-12, "query {i}: {c:?}");
            assert!(f.objectness > 0.0 && f.objectness < 1.0, "query {i}: {c:?}");
            assert!((0.0..=1.0).contains(&f.colour) && f.scale > 0.0 && f.spread >= 0.0, "query {i}: {c:?}");
            assert_eq!(c.target.is_some(), f.fit > 0.0, "query {i}: {c:?}");
        }
        // The object's own crop looks more like the references than the
        // average grid box does (the demo queries have a plain background).
        // So does the objectness head: the detection's box is more "object"
        // than the average grid box.
        let mean = |f: fn(&CandidateFeatures) -> f64| {
            report.candidates.iter().map(|c| f(&c.features)).sum::<f64>() / report.candidates.len() as f64
        };
        let (mean_colour, mean_objectness) = (mean(|f| f.colour), mean(|f| f.objectness));
        let top = &report.refined[0].features;
        assert!(top.colour > mean_colour, "query {i}: colour {top:?} vs {mean_colour}");
        assert!(top.objectness > 2.0 * mean_objectness, "query {i}: objectness {top:?} vs {mean_objectness}");
        let gt = v.bbox_obj.unwrap();
        let iou = box_iou(&best.bbox, &gt);
        let err = best.estimate.pose().map_or(f64::INFINITY, |p| rotation_error_deg(&v.pose, p));
        eprintln!(
            "demo query {i}: {n} candidates, {} detections, best box {:.1?} (bbox_obj {gt:.1?}, IoU {iou:.2}), \
             score {:.3}, {} refinement rounds, rotation error {err:.2} deg",
            found.len(),
            best.bbox,
            best.score,
            best.estimate.recrops
        );
        assert!(iou >= 0.5, "query {i}: IoU {iou:.2}");
        assert!(found.windows(2).all(|w| w[0].score >= w[1].score), "best first");
        // The reported box is the blend (refine_box) of the last estimate: the
        // mean of its confident footprint and its shrunk projected proxy box
        // (an unrefined proposal's is the objectness map's box it was cropped from).
        let o = est.options();
        let (qc, maps, pose) =
            (best.estimate.crop.unwrap(), best.estimate.maps.as_ref().unwrap(), best.estimate.pose().unwrap());
        let f = footprint_box(&qc, maps, o.tau_min, o.min_points).unwrap();
        let s = silhouette_box(&v.k, pose, &refs.proxy, o.silhouette_scale).unwrap();
        let c = qc.crop;
        let crop_box = [c.x0 + 0.5 * c.side, c.y0 + 0.5 * c.side, c.side / o.crop_scale];
        for j in 0..4 {
            if best.proposal && best.estimate.recrops == 0 {
                // Its crop is the crop rule's square around that box.
                let centre = [best.bbox[0] + 0.5 * best.bbox[2], best.bbox[1] + 0.5 * best.bbox[3]];
                assert!((centre[j % 2] - crop_box[j % 2]).abs() < 1e-6, "query {i}: {:?} vs {c:?}", best.bbox);
                assert!((best.bbox[2].max(best.bbox[3]) - crop_box[2]).abs() < 1e-6, "query {i}");
                continue;
            }
            assert!(
                (best.bbox[j] - 0.5 * (f[j] + s[j])).abs() < 1e-9,
                "query {i}: box {:?} vs {f:?} / {s:?}",
                best.bbox
            );
        }
        // The detection's estimate is the estimator's for its crop.
        let crop = best.estimate.crop.unwrap().crop;
        let b = crop.side / est.options().crop_scale;
        let bbox = [crop.x0 + 0.5 * (crop.side - b), crop.y0 + 0.5 * (crop.side - b), b, b];
        let direct = pollster::block_on(est.estimate(&refs, &[Query { image: &img, k: v.k, bbox }])).unwrap();
        // (The box is rebuilt from the crop, so equal up to rounding.)
        let c = direct[0].crop.unwrap().crop;
        assert!((c.x0 - crop.x0).abs() + (c.y0 - crop.y0).abs() + (c.side - crop.side).abs() < 1e-9, "query {i}");
        let (p, q) = (direct[0].pose().unwrap(), best.estimate.pose().unwrap());
        assert!(rotation_error_deg(p, q) < 0.01 && translation_error(p, q) < 1e-5, "query {i}: the same pose");
    }
}

/// A tracker started without a box detects the object in the first frame
/// (a two-scale grid here to keep the test short), and the next frame is
/// cropped around the projected proxy box of that pose without detecting
/// again. Both demo queries, each as a two-frame sequence of itself.
#[test]
fn tracker_without_a_box_detects_the_first_frame() {
    use mfos::estimator::{box_iou, DetectOptions, TrackOptions, Tracker};
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let ckpt = Checkpoint::from_file(&root.join("mfos_demo.safetensors")).unwrap_or_else(|e| panic!("{e}"));
    let est = Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), EstimatorOptions::default()).unwrap();
    let refs = est.references_from_refset(&RefSet::load(root.join("refsets/obj_000001.json")).unwrap()).unwrap();
    let ds = BopDataset::open(&root).unwrap();
    let opts = TrackOptions {
        detect: DetectOptions { scales: vec![0.9, 0.6], ..DetectOptions::default() },
        ..TrackOptions::default()
    };
    for (i, v) in object_views(&ds, "test", 1).unwrap().iter().enumerate() {
        let img = load_rgb(&v.rgb_path).unwrap();
        let mut tracker = Tracker::new(&est, &refs, None, opts.clone());
        let first = pollster::block_on(tracker.next(&img, v.k)).unwrap();
        let second = pollster::block_on(tracker.next(&img, v.k)).unwrap();
        let gt = v.bbox_obj.unwrap();
        let err = |e: &mfos::estimator::Estimate| e.pose().map_or(f64::INFINITY, |p| rotation_error_deg(&v.pose, p));
        eprintln!(
            "demo query {i}: frame 0 detected box {:.1?} (IoU {:.2} with bbox_obj), {:.2} deg; \
             frame 1 from box {:.1?}, redetected {}, {:.2} deg",
            first.bbox,
            box_iou(&first.bbox, &gt),
            err(&first.estimate),
            second.bbox,
            second.redetected,
            err(&second.estimate)
        );
        assert!(first.redetected && !first.lost, "query {i}: frame 0 must come from a detection");
        assert!(box_iou(&first.bbox, &gt) >= 0.5, "query {i}: detected box");
        assert!(!second.redetected && !second.lost, "query {i}: frame 1 is tracked, not detected");
        assert!(box_iou(&second.bbox, &gt) >= 0.5, "query {i}: tracked box");
        assert!(err(&second.estimate) < 30.0, "query {i}: frame 1's pose");
    }
}

/// An evaluation with detection keeps every candidate of a query in its
/// record: one per grid box and one per refined candidate, each with its IoU
/// with `bbox_obj`, and the best refined one is the detection the record
/// reports (`detect_iou`, the same pose and metrics).
#[test]
fn detection_records_keep_every_candidate() {
    use mfos::estimator::eval::{evaluate, BoxSource, EvalConfig, SplitMode};
    use mfos::estimator::{box_iou, candidate_boxes, DetectOptions};
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let weights = root.join("mfos_demo.safetensors");
    let ckpt = Checkpoint::from_file(&weights).unwrap_or_else(|e| panic!("{e}"));
    let est = Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), EstimatorOptions::default()).unwrap();
    let split = SplitMode::Splits { references: "train".into(), queries: "test".into() };
    let opts = DetectOptions { scales: vec![0.9, 0.6], refine: 3, ..DetectOptions::default() };
    let cfg = EvalConfig {
        max_queries: Some(1),
        boxes: BoxSource::Detect(opts.clone()),
        keep_candidates: true,
        ..EvalConfig::for_estimator(&root, split, weights.to_string_lossy(), &est)
    };
    let r = pollster::block_on(evaluate(&cfg, Some(&est), None, |_, _| {})).unwrap_or_else(|e| panic!("{e}"));
    let q = &r.records[0];
    let views = object_views(&BopDataset::open(&root).unwrap(), "test", 1).unwrap();
    let v = views.iter().find(|v| v.scene_id == q.scene_id && v.im_id == q.im_id).unwrap();
    let (gt, img) = (v.bbox_obj.unwrap(), load_rgb(&v.rgb_path).unwrap());
    let grid = candidate_boxes(img.width(), img.height(), &opts, est.options().crop_scale);
    let (first, refined): (Vec<_>, Vec<_>) = q.candidates.iter().partition(|c| !c.refined);
    eprintln!(
        "demo query 0: {} grid candidates (best IoU {:.2}), {} refined (IoUs {:.2?}), detect_iou {:.2?}",
        first.len(),
        first.iter().filter_map(|c| c.iou).fold(0.0, f64::max),
        refined.len(),
        refined.iter().map(|c| c.iou.unwrap()).collect::<Vec<_>>(),
        q.detect_iou
    );
    assert_eq!(first.len(), grid.len());
    assert!(!refined.is_empty() && refined.len() <= opts.refine + opts.proposals);
    for (c, b) in first.iter().zip(&grid) {
        assert_eq!(c.bbox, *b);
        assert!((c.iou.unwrap() - box_iou(b, &gt)).abs() < 1e-12);
        assert_eq!(c.target_iou.is_some(), c.features.fit > 0.0);
    }
    // Best first: the record's box and IoU are the first refined candidate's.
    assert!(refined.windows(2).all(|w| w[0].score >= w[1].score));
    assert_eq!(q.bbox, Some(refined[0].bbox));
    assert_eq!(q.detect_iou, refined[0].iou);
    // Refined candidates carry their pose's metrics (the first one's are the
    // record's own); grid candidates none.
    assert!(first.iter().all(|c| c.metrics.is_none()));
    assert_eq!(refined[0].metrics, q.metrics);
    // Without keep_candidates the record is the same, less the candidates.
    let lean = EvalConfig { keep_candidates: false, ..cfg };
    let r2 = pollster::block_on(evaluate(&lean, Some(&est), None, |_, _| {})).unwrap_or_else(|e| panic!("{e}"));
    let q2 = &r2.records[0];
    assert!(q2.candidates.is_empty());
    assert_eq!((q2.bbox, q2.detect_iou, &q2.pose, &q2.metrics), (q.bbox, q.detect_iou, &q.pose, &q.metrics));
}

/// Depth self-calibration (`depth_calibration`) on the demo references: the
/// calibration views are the FPS order's next views after the first pass's
/// 16, and each one's log depth ratio is the one a plain estimate gives for
/// that reference image as a query (its projected proxy box x 0.88, the
/// first pass's memory); the scale is the median of those within 45 deg, and
/// the calibrated estimator's poses are the plain ones with the translation
/// divided by it.
#[test]
fn depth_calibration_estimates_the_next_references_as_queries() {
    use mfos::estimator::{select_reference_views, silhouette_box, CALIBRATION_MAX_ROTATION_DEG};
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo");
    let ckpt = Checkpoint::from_file(&root.join("mfos_demo.safetensors")).unwrap_or_else(|e| panic!("{e}"));
    let load = |o: EstimatorOptions| Estimator::new(Mfos::load(common::gpu(), &ckpt).unwrap(), o).unwrap();
    const M: usize = 6;
    let plain = load(EstimatorOptions::default());
    let cal = load(EstimatorOptions { depth_calibration: M, ..Default::default() });
    let set = RefSet::load(root.join("refsets/obj_000001.json")).unwrap();
    let (prefs, crefs) = (plain.references_from_refset(&set).unwrap(), cal.references_from_refset(&set).unwrap());
    assert!(prefs.calibration_views.is_empty(), "off by default");
    let off = pollster::block_on(plain.depth_calibration(&prefs)).unwrap();
    assert_eq!((off.scale, off.views), (1.0, 0));
    let c = pollster::block_on(cal.depth_calibration(&crefs)).unwrap().clone();
    assert_eq!(c.views, M);
    let poses: Vec<_> = set.views.iter().map(|v| v.pose).collect();
    let order = select_reference_views(&poses, &set.proxy, 16 + M, 0).unwrap();
    let src: Vec<usize> = crefs.calibration_views.iter().map(|v| v.source_index).collect();
    assert_eq!(src, order[16..], "the FPS order's next views");
    let mut want = Vec::new();
    for &j in &src {
        let v = &set.views[j];
        let image = v.load_image().unwrap();
        let bbox = silhouette_box(&v.k, &v.pose, &set.proxy, cal.options().depth_calibration_box).unwrap();
        let e = pollster::block_on(plain.estimate(&prefs, &[Query { image: &image, k: v.k, bbox }])).unwrap();
        let Some(p) = e[0].pose() else { continue };
        let rot = rotation_error_deg(&v.pose, p);
        let ratio = (p.t.z / v.pose.t.z).ln();
        eprintln!("reference view {j}: rotation error {rot:.2} deg, ln(depth ratio) {ratio:+.4}");
        if rot < CALIBRATION_MAX_ROTATION_DEG {
            want.push(ratio);
        }
    }
    eprintln!("depth scale {:.4} from {} of {M} views, ln ratios {:?}", c.scale, c.used(), c.log_ratios);
    assert_eq!(c.log_ratios.len(), want.len(), "{:?} vs {want:?}", c.log_ratios);
    let worst = c.log_ratios.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f64, f64::max);
    eprintln!("max |ln ratio - the same view as a plain query| = {worst:.2e}");
    assert!(worst < 1e-3, "the calibration's views are not estimated as queries: {worst:.2e}");
    assert!(c.used() >= 3 && c.scale != 1.0, "the demo references calibrate: {c:?}");
    // Every pose of the calibrated estimator is the plain one with t / scale.
    let (views, images) = demo_test_views(&root);
    let queries = gt_box_queries(&views, &images);
    let a = pollster::block_on(plain.estimate(&prefs, &queries)).unwrap();
    let b = pollster::block_on(cal.estimate(&crefs, &queries)).unwrap();
    for (i, ((a, b), v)) in a.iter().zip(&b).zip(&views).enumerate() {
        let (pa, pb) = (a.pose().unwrap(), b.pose().unwrap());
        assert!((pa.r - pb.r).abs().to_cols_array().iter().all(|d| *d < 1e-12), "query {i}: same rotation");
        assert!((pa.t / c.scale - pb.t).length() < 1e-12, "query {i}: t / scale");
        eprintln!(
            "demo query {i}: depth {:.4} -> {:.4} m (true {:.4}), translation error {:.2} -> {:.2} cm",
            pa.t.z,
            pb.t.z,
            v.pose.t.z,
            translation_error(&v.pose, pa) * 100.0,
            translation_error(&v.pose, pb) * 100.0
        );
    }
}
