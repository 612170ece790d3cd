//! The capture import on the four real captures of `../shared/data/captures/`
//! (LLFF with masks, LLFF with RGBA preview masks, NeRF with distortion,
//! COLMAP binary + LLFF), and its refusals of malformed files.
//!
//! Every number checked comes from running the import and the evaluation:
//! the held-out frames' oracle poses must equal the capture's poses
//! (5cm-5deg 100 %), the mask-based boxes must cover the masks (IoU bounds
//! from the measurement), and beer_can's COLMAP and LLFF files must give the
//! same camera centres.

mod common;

use std::path::{Path, PathBuf};

use mfos::capture::{import, BoxSource, ImportOptions, ImportReport, Role};
use mfos::data::capture::{Capture, CaptureFormat};
use mfos::estimator::eval::{evaluate, EvalConfig, SplitMode};
use mfos::estimator::EstimatorOptions;

fn captures() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/captures");
    if d.is_dir() {
        Some(d)
    } else {
        common::absent("../shared/data/captures is not there");
        None
    }
}

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("capture_import").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Import with every 4th frame held out into a BOP folder (images at most
/// 400 px: the test's time), and run the oracle on the held-out frames.
fn import_and_oracle(name: &str, opts: ImportOptions) -> (ImportReport, f64, f64, usize) {
    let root = captures().unwrap();
    let out = out_dir(name);
    let bop = out.join("bop");
    let opts = ImportOptions { every: Some(4), max_side: Some(400), bop: Some(bop.clone()), ..opts };
    let t0 = std::time::Instant::now();
    let report = import(&root.join(name), &out.join("refset.json"), &opts, &mut |_, _, _| {})
        .unwrap_or_else(|e| panic!("{name}: {}", mfos::error_chain(&e)));
    let b = report.object_box;
    eprintln!(
        "{name}: {} frames, {} in {:.1} s; box {} size {:.4} x {:.4} x {:.4}; mask IoU {:?}, coverage {:?}; notes {:?}",
        report.frames.len(),
        report.format.name(),
        t0.elapsed().as_secs_f64(),
        report.box_source.name(),
        b.size.x,
        b.size.y,
        b.size.z,
        report.mask_iou(),
        report.mask_coverage(),
        report.notes
    );
    check_masks(name, &report, &bop, opts.copy_task.is_none());
    let split = SplitMode::Splits { references: "train".into(), queries: "test".into() };
    let cfg = EvalConfig::new(bop, split, "oracle", EstimatorOptions::default(), 64);
    let r = pollster::block_on(evaluate(&cfg, None, None, |_, _| {})).unwrap_or_else(|e| panic!("{name}: {e}"));
    let m = &r.summary.mean;
    eprintln!(
        "{name}: oracle on {} held-out frames: 5cm-5deg {:.1} %, ADD(S)-0.1d {:.1} %, median rot {:?} deg",
        m.queries, m.cm_deg_5, m.add_01d, m.median_rotation_deg
    );
    let _ = std::fs::remove_dir_all(&out);
    (report, m.cm_deg_5, m.add_01d, m.queries)
}

/// The BOP folder holds one `mask_visib` PNG per frame with a mask (every
/// frame is in one split unless `--copy-task`), at its image's size, not empty.
fn check_masks(name: &str, report: &ImportReport, bop: &Path, one_split_each: bool) {
    let mut files = 0;
    for split in ["train", "test"] {
        let dir = bop.join(split).join("000001");
        let Ok(list) = std::fs::read_dir(dir.join("mask_visib")) else { continue };
        for entry in list {
            let path = entry.unwrap().path();
            let mask = image::open(&path).unwrap_or_else(|e| panic!("{name}: {}: {e}", path.display())).to_luma8();
            let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
            let (im, gt) = stem.split_once('_').unwrap_or_else(|| panic!("{name}: mask name {stem}"));
            assert_eq!(gt, "000000", "{name}: {stem}");
            let rgb = image::open(dir.join("rgb").join(format!("{im}.jpg"))).unwrap();
            assert_eq!(mask.dimensions(), (rgb.width(), rgb.height()), "{name}: {stem} against its image");
            let on = mask.pixels().filter(|p| p.0[0] == 255).count();
            assert!(on > 0 && mask.pixels().all(|p| p.0[0] == 0 || p.0[0] == 255), "{name}: {stem}: {on} pixels on");
            files += 1;
        }
    }
    eprintln!("{name}: {files} mask_visib PNGs ({} frames with a mask)", report.masks);
    if one_split_each {
        assert_eq!(files, report.masks, "{name}: a mask_visib per frame with a mask");
    }
}

fn check_common(name: &str, report: &ImportReport, frames: usize, cm5: f64, add: f64, queries: usize) {
    assert_eq!(report.frames.len(), frames, "{name}: frames");
    let held_out = report.frames.iter().filter(|f| f.role == Role::Query).count();
    assert_eq!(queries, held_out, "{name}: every held-out frame is a query");
    assert_eq!(held_out, (frames + 1) / 4, "{name}: every 4th frame from the 3rd");
    assert_eq!(cm5, 100.0, "{name}: oracle 5cm-5deg");
    assert_eq!(add, 100.0, "{name}: oracle ADD(S)-0.1d");
}

#[test]
fn ethiopian_head_llff_with_masks() {
    if captures().is_none() {
        return;
    }
    let (r, cm5, add, q) = import_and_oracle("ethiopian_head", ImportOptions::default());
    check_common("ethiopian_head", &r, 66, cm5, add, q);
    assert_eq!(r.box_source, BoxSource::Masks);
    assert_eq!(r.masks, 66);
    assert!(r.notes.iter().any(|n| n.contains("scaled by 0.2500")), "{:?}", r.notes);
    // Measured (512 px and 400 px imports): IoU mean 0.53-0.54, min 0.43; a
    // round head in a box: the box's projected corners stick out of the
    // silhouette's rectangle however tight the box is. Coverage: 99.95 % min.
    let (mean, min) = r.mask_iou().unwrap();
    assert!(mean >= 0.50 && min >= 0.40, "mask IoU mean {mean:.3} min {min:.3}");
    let (cmean, cmin) = r.mask_coverage().unwrap();
    assert!(cmin >= 0.995, "mask pixels inside the box: mean {cmean:.4} min {cmin:.4}");
}

#[test]
fn milk_llff_with_preview_masks() {
    if captures().is_none() {
        return;
    }
    let (r, cm5, add, q) = import_and_oracle("milk", ImportOptions::default());
    check_common("milk", &r, 43, cm5, add, q);
    assert_eq!(r.box_source, BoxSource::Masks);
    assert_eq!(r.masks, 43);
    // LLFF order is lexicographic: 1, 10, 11, ...
    assert_eq!(r.frames[0].name, "1.jpg");
    assert_eq!(r.frames[1].name, "10.jpg");
    // Measured: IoU mean 0.64-0.65, min 0.53-0.54 (the views cover one side
    // of the carton more than the other: the hull is deeper than the carton);
    // coverage 100 %.
    let (mean, min) = r.mask_iou().unwrap();
    assert!(mean >= 0.60 && min >= 0.50, "mask IoU mean {mean:.3} min {min:.3}");
    let (cmean, cmin) = r.mask_coverage().unwrap();
    assert!(cmin >= 0.995, "mask pixels inside the box: mean {cmean:.4} min {cmin:.4}");
}

#[test]
fn tensorf_nerf_with_distortion_triangulated_and_reproducible_with_box() {
    let Some(root) = captures() else { return };
    let cap = Capture::open(root.join("tensorf_mydata"), None).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(cap.format, CaptureFormat::Nerf);
    assert_eq!(cap.frames.len(), 110, "88 train + 22 val frames");
    assert!(!cap.frames[0].camera.distortion.is_zero());
    assert!(cap.points.is_empty());
    assert!(cap.notes.iter().any(|n| n.contains("another split folder")), "{:?}", cap.notes);
    // No masks, no sparse points: the box comes from triangulated corners.
    let (r, cm5, add, q) = import_and_oracle("tensorf_mydata", ImportOptions::default());
    check_common("tensorf_mydata", &r, 110, cm5, add, q);
    assert_eq!(r.box_source, BoxSource::Triangulated);
    // The figurine (checked by eye on the figure): about 1.6 x 0.95 x 1.85 capture units, standing on the table.
    let s = r.object_box.size;
    assert!(s.max_element() < 2.5 && s.min_element() > 0.5, "box size {s}");
    // The printed --box numbers give back the same object frame.
    let out = out_dir("tensorf_again");
    let again = ImportOptions {
        object_box: Some(r.object_box.params().to_vec()),
        max_side: Some(400),
        every: Some(4),
        ..Default::default()
    };
    let r2 = import(&root.join("tensorf_mydata"), &out.join("refset.json"), &again, &mut |_, _, _| {})
        .unwrap_or_else(|e| panic!("{}", mfos::error_chain(&e)));
    assert_eq!(r2.box_source, BoxSource::Given);
    let worst = r
        .frames
        .iter()
        .zip(&r2.frames)
        .map(|(a, b)| {
            (a.pose.r - b.pose.r)
                .abs()
                .to_cols_array()
                .iter()
                .copied()
                .fold(0.0, f64::max)
                .max((a.pose.t - b.pose.t).abs().max_element())
        })
        .fold(0.0, f64::max);
    eprintln!("tensorf_mydata: pose difference after --box round trip {worst:.2e}");
    assert!(worst < 1e-6, "the --box round trip moved the object frame by {worst:e}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn beer_can_colmap_binary_with_sparse_points() {
    if captures().is_none() {
        return;
    }
    let (r, cm5, add, q) = import_and_oracle("beer_can", ImportOptions::default());
    check_common("beer_can", &r, 71, cm5, add, q);
    assert_eq!(r.format, CaptureFormat::ColmapBinary);
    assert_eq!(r.box_source, BoxSource::Points);
}

#[test]
fn beer_can_colmap_and_llff_give_the_same_cameras() {
    let Some(root) = captures() else { return };
    let dir = root.join("beer_can");
    let colmap = Capture::open(&dir, Some(CaptureFormat::ColmapBinary)).unwrap_or_else(|e| panic!("{e}"));
    let llff = Capture::open(&dir, Some(CaptureFormat::Llff)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(colmap.frames.len(), 71);
    assert_eq!(llff.frames.len(), 71);
    assert_eq!(colmap.points.len(), 4414);
    let centres: Vec<_> = colmap.frames.iter().map(|f| f.centre()).collect();
    let lo = centres.iter().fold(glam::DVec3::splat(f64::MAX), |a, c| a.min(*c));
    let hi = centres.iter().fold(glam::DVec3::splat(f64::MIN), |a, c| a.max(*c));
    let scene = (hi - lo).length();
    let (mut worst_c, mut worst_axis) = (0.0f64, 0.0f64);
    for (a, b) in colmap.frames.iter().zip(&llff.frames) {
        assert_eq!(a.name, b.name);
        worst_c = worst_c.max((a.centre() - b.centre()).length());
        worst_axis = worst_axis.max((a.axis() - b.axis()).length());
    }
    eprintln!("beer_can COLMAP vs LLFF: centres {worst_c:.2e} (scene {scene:.2}), axes {worst_axis:.2e}");
    assert!(worst_c <= 1e-6 * scene, "camera centres differ by {worst_c:e} (scene {scene})");
    assert!(worst_axis <= 1e-6, "viewing directions differ by {worst_axis:e}");
    // The same model as COLMAP text files (model_converter's layout) reads the same.
    let model = mfos::data::capture::colmap::ColmapModel::read(&dir.join("sparse/0"), true).unwrap();
    let text = out_dir("beer_can_text");
    std::fs::create_dir_all(text.join("sparse/0")).unwrap();
    let mut cams = String::from("# Camera list with one line of data per camera:\n");
    for c in &model.cameras {
        let p: Vec<String> = c.params.iter().map(|x| format!("{x:.17e}")).collect();
        cams.push_str(&format!("{} {} {} {} {}\n", c.id, c.model, c.width, c.height, p.join(" ")));
    }
    let mut ims = String::from("# Image list with two lines of data per image:\n");
    for im in &model.images {
        let q = im.qvec.map(|x| format!("{x:.17e}")).join(" ");
        let t = im.tvec.map(|x| format!("{x:.17e}")).join(" ");
        ims.push_str(&format!("{} {q} {t} {} {}\n1.5 2.5 -1\n", im.id, im.camera_id, im.name));
    }
    let pts: String =
        model.points.iter().enumerate().map(|(i, p)| format!("{i} {} {} {} 1 2 3 0.5 1 0\n", p.x, p.y, p.z)).collect();
    std::fs::write(text.join("sparse/0/cameras.txt"), cams).unwrap();
    std::fs::write(text.join("sparse/0/images.txt"), ims).unwrap();
    std::fs::write(text.join("sparse/0/points3D.txt"), pts).unwrap();
    std::os::unix::fs::symlink(dir.join("images"), text.join("images")).unwrap();
    let txt = Capture::open(&text, None).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(txt.format, CaptureFormat::ColmapText);
    assert_eq!(txt.points.len(), 4414);
    for (a, b) in colmap.frames.iter().zip(&txt.frames) {
        assert_eq!((&a.name, a.camera), (&b.name, b.camera));
        assert!((a.centre() - b.centre()).length() <= 1e-9 * scene, "{}: text and binary centres differ", a.name);
    }
    // COLMAP's principal point (360, 640) in its pixel convention is (359.5, 639.5) in ours, as LLFF's centre.
    assert_eq!(colmap.frames[0].camera.k.cx, 359.5);
    assert_eq!(llff.frames[0].camera.k.cx, 359.5);
}

// ---------------------------------------------------------------- refusals

/// A writable copy of beer_can's COLMAP model with a few images.
fn colmap_copy(name: &str) -> PathBuf {
    let root = captures().unwrap().join("beer_can");
    let d = out_dir(name);
    std::fs::create_dir_all(d.join("sparse/0")).unwrap();
    std::fs::create_dir_all(d.join("images")).unwrap();
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        std::fs::copy(root.join("sparse/0").join(f), d.join("sparse/0").join(f)).unwrap();
    }
    for e in std::fs::read_dir(root.join("images")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, d.join("images").join(p.file_name().unwrap())).unwrap();
    }
    d
}

/// Import must fail with a message containing `want`, writing nothing.
fn refused(capture: &Path, want: &str) {
    let out = capture.join("out");
    let err = import(capture, &out.join("refset.json"), &ImportOptions::default(), &mut |_, _, _| {})
        .err()
        .unwrap_or_else(|| panic!("{}: accepted, expected an error about {want:?}", capture.display()));
    let msg = mfos::error_chain(&err);
    eprintln!("refused: {msg}");
    assert!(msg.contains(want), "{msg:?} does not name {want:?}");
    let left: Vec<_> = std::fs::read_dir(&out).map(|r| r.map(|e| e.unwrap().path()).collect()).unwrap_or_default();
    assert!(left.is_empty(), "written half: {left:?}");
}

#[test]
fn malformed_captures_are_refused_by_name() {
    if captures().is_none() {
        return;
    }
    // Truncated binary.
    let d = colmap_copy("truncated");
    let p = d.join("sparse/0/images.bin");
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    refused(&d, "images.bin: byte");

    // A camera model not in the list (SIMPLE_RADIAL -> OPENCV_FISHEYE id 5 would need 8
    // params; use the text model for a clean case).
    let d = out_dir("fisheye");
    std::fs::create_dir_all(d.join("images")).unwrap();
    let img = image::RgbImage::from_pixel(64, 48, image::Rgb([90, 90, 90]));
    for n in ["a.png", "b.png"] {
        img.save(d.join("images").join(n)).unwrap();
    }
    std::fs::write(d.join("cameras.txt"), "# c\n1 OPENCV_FISHEYE 64 48 50 50 32 24 0.1 0 0 0\n").unwrap();
    std::fs::write(d.join("images.txt"), "1 1 0 0 0 0 0 1 1 a.png\n\n2 1 0 0 0 0.1 0 1 1 b.png\n\n").unwrap();
    refused(&d, "camera model OPENCV_FISHEYE is not supported");

    // A pose without an image.
    std::fs::write(d.join("cameras.txt"), "1 PINHOLE 64 48 50 50 32 24\n").unwrap();
    std::fs::write(d.join("images.txt"), "1 1 0 0 0 0 0 1 1 a.png\n\n2 1 0 0 0 0.1 0 1 1 missing.png\n\n").unwrap();
    refused(&d, "no image file");

    // NaN in a pose (text: the field is named).
    std::fs::write(d.join("images.txt"), "1 1 0 0 0 0 0 1 1 a.png\n\n2 1 0 0 0 nan 0 1 1 b.png\n\n").unwrap();
    refused(&d, "line 3, TX");

    // NaN in an LLFF row.
    let src = captures().unwrap().join("milk");
    let d = out_dir("llff_nan");
    std::fs::create_dir_all(d.join("images")).unwrap();
    for e in std::fs::read_dir(src.join("images")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, d.join("images").join(p.file_name().unwrap())).unwrap();
    }
    let mut b = std::fs::read(src.join("poses_bounds.npy")).unwrap();
    let at = b.len() - 17 * 8 * 3; // row 40, first value
    b[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    std::fs::write(d.join("poses_bounds.npy"), &b).unwrap();
    refused(&d, "row 40");
}

/// `invert`: the every-4th frames are the references and the others the
/// queries (a sequence to track through), the roles exactly the complement
/// of the plain import; `invert` without `every` is refused.
#[test]
fn inverted_split_makes_the_other_frames_the_queries() {
    let Some(root) = captures() else { return };
    let out = out_dir("milk_inverted");
    let opts = ImportOptions { every: Some(4), invert: true, max_side: Some(200), figure: false, ..Default::default() };
    let r = import(&root.join("milk"), &out.join("refset.json"), &opts, &mut |_, _, _| {})
        .unwrap_or_else(|e| panic!("{}", mfos::error_chain(&e)));
    for (i, f) in r.frames.iter().enumerate() {
        let want = if i % 4 == 2 { Role::Reference } else { Role::Query };
        assert_eq!(f.role, want, "frame {i}");
    }
    let refs = r.frames.iter().filter(|f| f.role == Role::Reference).count();
    assert_eq!(refs, (r.frames.len() + 1) / 4);
    let e = import(
        &root.join("milk"),
        &out.join("x.json"),
        &ImportOptions { invert: true, ..Default::default() },
        &mut |_, _, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--invert needs --every"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}
