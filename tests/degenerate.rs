//! Degenerate geometry and numbers through PnP and the estimator's CPU stages
//! (crops, reference selection, pointmaps, the PnP stage on injected network
//! maps), one table: each case must give a named error or `NoPose` reason, or
//! (where the input is merely unusual) a finite pose; never a panic, never a
//! non-finite pose reported as a pose.

use std::panic::{catch_unwind, AssertUnwindSafe};

use glam::{DMat3, DVec2, DVec3};
use image::RgbImage;
use mfos::estimator::{
    estimate_from_maps, estimate_oracle, prepare_query, prepare_references, select_reference_views, EstimatorOptions,
    Maps, Query, ReferenceCandidate,
};
use mfos::geometry::{solve_pnp_ransac, Intrinsics, Pose, ProxyBox, ProxyKind, RansacOptions};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Expect {
    /// A named error or NoPose reason.
    Refused,
    /// A finite pose (the input is unusual, not wrong).
    Pose,
}

/// The outcome of a case: `Ok(Some(pose))`, `Ok(None)` for a stage that
/// produces no pose but succeeded, or `Err(message)`.
type Outcome = Result<Option<Pose>, String>;

/// One table row: name, what must happen, the case.
type Case<'a> = (&'static str, Expect, Box<dyn Fn() -> Outcome + 'a>);

fn finite(p: &Pose) -> bool {
    p.r.to_cols_array().iter().chain(p.t.to_array().iter()).all(|v| v.is_finite())
}

fn k() -> Intrinsics {
    Intrinsics::new(600.0, 600.0, 320.0, 240.0)
}

fn truth() -> Pose {
    Pose::new(DMat3::from_euler(glam::EulerRot::XYZ, 0.3, -0.2, 0.1), DVec3::new(0.02, -0.01, 0.6))
}

/// Image points of `object` seen by `pose` through `k` (no visibility check).
fn project(object: &[DVec3], pose: &Pose, k: &Intrinsics) -> Vec<DVec2> {
    object
        .iter()
        .map(|&x| {
            let c = pose.apply(x);
            DVec2::new(k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy)
        })
        .collect()
}

fn grid(n: usize, planar: bool) -> Vec<DVec3> {
    (0..n)
        .map(|i| {
            let (a, b) = ((i % 7) as f64 / 7.0 - 0.5, (i / 7) as f64 / 7.0 - 0.5);
            DVec3::new(0.1 * a, 0.1 * b, if planar { 0.0 } else { 0.05 * ((i * 37 % 11) as f64 / 11.0 - 0.5) })
        })
        .collect()
}

fn pnp(object: Vec<DVec3>, image: Vec<DVec2>, k: Intrinsics, weights: Option<Vec<f64>>) -> Outcome {
    solve_pnp_ransac(&object, &image, &k, weights.as_deref(), &RansacOptions::default())
        .map(|r| Some(r.pose))
        .map_err(|e| e.to_string())
}

/// A query box around the object of [`truth`] in a 640 x 480 image.
const BOX: [f64; 4] = [280.0, 200.0, 80.0, 80.0];

/// The oracle on a valid 640 x 480 query with ground truth `gt`.
fn oracle_gt(gt: Pose) -> Outcome {
    oracle(&image(640, 480), k(), BOX, gt)
}

fn proxy() -> ProxyBox {
    ProxyBox { centre: [0.0, 0.0, 0.0], size: [0.1, 0.1, 0.1] }
}

fn image(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 3) as u8, (y * 5) as u8, 77]))
}

/// The oracle through the real crop and PnP stage, with a query that may be broken.
fn oracle(img: &RgbImage, k: Intrinsics, bbox: [f64; 4], gt: Pose) -> Outcome {
    let e = estimate_oracle(
        &EstimatorOptions::default(),
        &proxy(),
        ProxyKind::Cuboid,
        &Query { image: img, k, bbox },
        &gt,
        32,
    );
    e.result.map(|p| Some(p.pose)).map_err(|why| format!("{} ({why})", why.tag()))
}

/// The PnP stage on injected "network" maps for a valid query crop.
fn injected(coords: impl Fn(usize) -> f32, conf: impl Fn(usize) -> f32) -> Outcome {
    let img = image(640, 480);
    let q = Query { image: &img, k: k(), bbox: BOX };
    let opts = EstimatorOptions::default();
    let crop = prepare_query(&q, opts.crop_scale, 32).map_err(|e| e.to_string())?;
    let n2 = 32 * 32;
    let maps = Maps {
        size: 32,
        coords: (0..3 * n2).map(&coords).collect(),
        conf: (0..n2).map(&conf).collect(),
        objectness: None,
    };
    let e = estimate_from_maps(&opts, &proxy(), crop, maps);
    e.result.map(|p| Some(p.pose)).map_err(|why| format!("{} ({why})", why.tag()))
}

fn references(poses: Vec<Pose>, ks: Vec<Intrinsics>) -> Outcome {
    let cands: Vec<ReferenceCandidate> =
        poses.iter().zip(&ks).map(|(p, k)| ReferenceCandidate { k: *k, pose: *p, bbox: None }).collect();
    let img = image(640, 480);
    let opts = EstimatorOptions { num_refs: 4, ..EstimatorOptions::default() };
    let refs = prepare_references(&opts, &cands, &proxy(), ProxyKind::Cuboid, 32, |_| Ok(img.clone()))
        .map_err(|e| e.to_string())?;
    if refs.iter().any(|r| r.pointmap.iter().any(|v| !v.is_finite())) {
        return Err("NaN in a reference pointmap".into());
    }
    Ok(None)
}

#[test]
fn degenerate_inputs_give_named_failures_never_panics_or_nan_poses() {
    let (kk, gt) = (k(), truth());
    let pts = grid(40, false);
    let img_pts = project(&pts, &gt, &kk);
    let nan = f64::NAN;
    let cases: Vec<Case> = vec![
        ("pnp: 3 points", Expect::Refused, Box::new(|| pnp(pts[..3].to_vec(), img_pts[..3].to_vec(), k(), None))),
        ("pnp: 0 points", Expect::Refused, Box::new(|| pnp(vec![], vec![], k(), None))),
        (
            "pnp: object/image count mismatch",
            Expect::Refused,
            Box::new(|| pnp(pts.clone(), img_pts[..10].to_vec(), k(), None)),
        ),
        (
            "pnp: all points identical",
            Expect::Refused,
            Box::new(|| pnp(vec![pts[0]; 30], vec![img_pts[0]; 30], k(), None)),
        ),
        (
            "pnp: collinear object points",
            Expect::Refused,
            Box::new(|| {
                let line: Vec<DVec3> = (0..30).map(|i| DVec3::new(0.01 * i as f64, 0.0, 0.0)).collect();
                let im = project(&line, &truth(), &k());
                pnp(line, im, k(), None)
            }),
        ),
        (
            "pnp: coplanar object points (valid: the true pose)",
            Expect::Pose,
            Box::new(|| {
                let plane = grid(40, true);
                let im = project(&plane, &truth(), &k());
                pnp(plane, im, k(), None)
            }),
        ),
        (
            // Their projections are those of a (different) object in front:
            // a pose is fine if it puts every point in front of the camera.
            "pnp: points behind the camera",
            Expect::Pose,
            Box::new(|| {
                let behind = Pose::new(truth().r, DVec3::new(0.0, 0.0, -0.6));
                let im = project(&pts, &behind, &k());
                let out = pnp(pts.clone(), im, k(), None)?;
                match out {
                    Some(p) if pts.iter().any(|&x| p.apply(x).z <= 0.0) => {
                        Err("a pose with points behind the camera".into())
                    }
                    other => Ok(other),
                }
            }),
        ),
        (
            "pnp: NaN object point",
            Expect::Refused,
            Box::new(|| {
                let mut o = pts.clone();
                o[5].y = nan;
                pnp(o, img_pts.clone(), k(), None)
            }),
        ),
        (
            "pnp: Inf image point",
            Expect::Refused,
            Box::new(|| {
                let mut im = img_pts.clone();
                im[7].x = f64::INFINITY;
                pnp(pts.clone(), im, k(), None)
            }),
        ),
        (
            "pnp: NaN weight",
            Expect::Refused,
            Box::new(|| {
                let mut w = vec![1.0; pts.len()];
                w[3] = nan;
                pnp(pts.clone(), img_pts.clone(), k(), Some(w))
            }),
        ),
        (
            "pnp: all-zero weights",
            Expect::Refused,
            Box::new(|| pnp(pts.clone(), img_pts.clone(), k(), Some(vec![0.0; 40]))),
        ),
        (
            "pnp: NaN in K",
            Expect::Refused,
            Box::new(|| pnp(pts.clone(), img_pts.clone(), Intrinsics::new(nan, 600.0, 320.0, 240.0), None)),
        ),
        (
            "pnp: Inf in K",
            Expect::Refused,
            Box::new(|| pnp(pts.clone(), img_pts.clone(), Intrinsics::new(600.0, 600.0, f64::INFINITY, 240.0), None)),
        ),
        (
            "pnp: singular K (fx = 0)",
            Expect::Refused,
            Box::new(|| pnp(pts.clone(), img_pts.clone(), Intrinsics::new(0.0, 600.0, 320.0, 240.0), None)),
        ),
        (
            "query: NaN in K",
            Expect::Refused,
            Box::new(|| oracle(&image(640, 480), Intrinsics::new(600.0, nan, 320.0, 240.0), BOX, truth())),
        ),
        (
            "query: singular K",
            Expect::Refused,
            Box::new(|| oracle(&image(640, 480), Intrinsics::new(600.0, 0.0, 320.0, 240.0), BOX, truth())),
        ),
        (
            "query: NaN box",
            Expect::Refused,
            Box::new(|| oracle(&image(640, 480), k(), [nan, 200.0, 80.0, 80.0], truth())),
        ),
        (
            "query: zero-area box",
            Expect::Refused,
            Box::new(|| oracle(&image(640, 480), k(), [280.0, 200.0, 0.0, 80.0], truth())),
        ),
        (
            "query: negative box",
            Expect::Refused,
            Box::new(|| oracle(&image(640, 480), k(), [280.0, 200.0, -80.0, 80.0], truth())),
        ),
        (
            "query: box outside the image",
            Expect::Refused,
            Box::new(|| oracle(&image(640, 480), k(), [900.0, 700.0, 80.0, 80.0], truth())),
        ),
        (
            "query: huge box (object a speck in the crop)",
            Expect::Refused,
            Box::new(|| oracle(&image(640, 480), k(), [-1e6, -1e6, 2e6, 2e6], truth())),
        ),
        ("query: zero-size image", Expect::Refused, Box::new(|| oracle(&image(0, 0), k(), BOX, truth()))),
        (
            "oracle: NaN ground-truth pose",
            Expect::Refused,
            Box::new(|| oracle_gt(Pose::new(truth().r, DVec3::new(nan, 0.0, 0.6)))),
        ),
        (
            "oracle: object behind the camera",
            Expect::Refused,
            Box::new(|| oracle_gt(Pose::new(truth().r, DVec3::new(0.0, 0.0, -0.6)))),
        ),
        ("network: all-NaN output", Expect::Refused, Box::new(|| injected(|_| f32::NAN, |_| f32::NAN))),
        ("network: NaN coords, confident", Expect::Refused, Box::new(|| injected(|_| f32::NAN, |_| 5.0))),
        (
            "network: Inf confidence",
            Expect::Refused,
            Box::new(|| injected(|i| (i % 7) as f32 / 7.0 - 0.5, |_| f32::INFINITY)),
        ),
        ("network: one 3D point everywhere", Expect::Refused, Box::new(|| injected(|_| 0.25, |_| 5.0))),
        ("network: nothing confident", Expect::Refused, Box::new(|| injected(|i| (i % 5) as f32 / 5.0, |_| 0.0))),
        (
            "network: huge coordinates",
            Expect::Refused,
            Box::new(|| injected(|i| 1e30 * ((i % 3) as f32 - 1.0), |_| 5.0)),
        ),
        (
            "references: every view from one direction",
            Expect::Pose,
            Box::new(|| references(vec![truth(); 12], vec![k(); 12])),
        ),
        ("references: none", Expect::Refused, Box::new(|| references(vec![], vec![]))),
        (
            "references: NaN pose",
            Expect::Refused,
            Box::new(|| {
                let mut poses = vec![truth(); 6];
                poses[2].t.x = nan;
                references(poses, vec![k(); 6])
            }),
        ),
        (
            "references: singular K",
            Expect::Refused,
            Box::new(|| references(vec![truth(); 6], vec![Intrinsics::new(0.0, 0.0, 320.0, 240.0); 6])),
        ),
        (
            "references: behind the camera",
            Expect::Refused,
            Box::new(|| references(vec![Pose::new(truth().r, DVec3::new(0.0, 0.0, -0.6)); 6], vec![k(); 6])),
        ),
        (
            "references: selection of 4 among identical poses",
            Expect::Pose,
            Box::new(|| select_reference_views(&[truth(); 9], &proxy(), 4, 0).map(|_| None).map_err(|e| e.to_string())),
        ),
    ];

    let mut bad = Vec::new();
    eprintln!("{:<52} {:<8} outcome", "case", "expect");
    for (name, expect, case) in &cases {
        let out = catch_unwind(AssertUnwindSafe(case));
        let (ok, text) = match &out {
            Err(_) => (false, "PANIC".to_string()),
            Ok(Ok(Some(p))) if !finite(p) => (false, format!("NON-FINITE POSE {p:?}")),
            Ok(Ok(p)) => {
                (*expect == Expect::Pose, p.map_or("ok".into(), |p| format!("pose t = {:.4?}", p.t.to_array())))
            }
            Ok(Err(e)) => (*expect == Expect::Refused, format!("refused: {e}")),
        };
        eprintln!(
            "{} {name:<50} {:<8} {}",
            if ok { "ok  " } else { "FAIL" },
            format!("{expect:?}"),
            text.chars().take(140).collect::<String>()
        );
        if !ok {
            bad.push(*name);
        }
    }
    assert!(bad.is_empty(), "cases not handled as expected: {bad:?}");
}
