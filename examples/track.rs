//! Track an object through a sequence of frames: the first frame is cropped
//! around its box (or detected without one), every next frame around the
//! proxy box projected at the previous pose and shrunk to the object's own box
//! (`silhouette_scale`), and a lost frame is detected
//! again (`mfos::estimator::Tracker`).
//!
//! ```text
//! # frames of a BOP split in image order (ground truth gives per-frame errors
//! # and the first box; e.g. synth --sequence, or an imported capture's test split)
//! cargo run --release --example track -- --weights demo/mfos_demo.safetensors --bop /tmp/seq --obj 1
//! # your own frames (sorted by name), references from a reference-set file
//! cargo run --release --example track -- --weights mfos.safetensors --refs refset.json \
//!     --frames video_frames/ --k 600,600,320,240 --box 250,180,120,110
//! ```
//!
//! Stdout: one JSON line per frame (`frame`, `image`, `box`, `lost`, `redetected`, `recrops`,
//! `pose` or `no_pose`, and `errors` with ground truth). `--out-dir` gets the
//! annotated frames (box at the pose: green, lost: red) and, with ground
//! truth, `rotation_error.png` (per-frame rotation error, 10 deg line).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use glam::DVec2;
use image::{Rgb, RgbImage};
use mfos::data::{is_image_path, load_rgb, save_rgb, BopDataset, RefSet};
use mfos::error_chain;
use mfos::estimator::eval::{candidates, object_views, query_metrics, BopView, ObjectModel};
use mfos::estimator::{Context, Estimator, EstimatorOptions, KeypointCache, TrackOptions, Tracker};
use mfos::geometry::{Intrinsics, ProxyKind};
use mfos::viz;
use serde_json::json;

#[derive(Parser, Debug)]
#[command(about = "MFOS: track an object's pose through a sequence of frames")]
struct Args {
    /// Network weights (safetensors).
    #[arg(long, default_value = "demo/mfos_demo.safetensors")]
    weights: PathBuf,
    /// BOP dataset: references = --ref-split views of --obj, frames = its --split views in order.
    #[arg(long, conflicts_with_all = ["refs", "frames"])]
    bop: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    obj: u32,
    #[arg(long, default_value = "train")]
    ref_split: String,
    #[arg(long, default_value = "test")]
    split: String,
    /// Reference-set JSON (with --frames).
    #[arg(long, requires = "frames")]
    refs: Option<PathBuf>,
    /// Folder of frames (png/jpg, sorted by name).
    #[arg(long, requires = "refs")]
    frames: Option<PathBuf>,
    /// Intrinsics of the frames: fx,fy,cx,cy or 9 numbers row-major (with --frames).
    #[arg(long)]
    k: Option<String>,
    /// First frame's box x,y,w,h (default with --bop: its bbox_obj; otherwise
    /// the first frame is detected).
    #[arg(long = "box")]
    bbox: Option<String>,
    /// Detect the object in the first frame even where a box is known (--bop).
    #[arg(long, conflicts_with = "bbox")]
    detect_first: bool,
    /// Estimator options as JSON (`EstimatorOptions`, snake_case), e.g. '{"recrop_rounds": 1}'.
    #[arg(long)]
    options: Option<String>,
    /// Tracking options as JSON (`TrackOptions`: min_inliers, min_confidence,
    /// redetect, detect), e.g. '{"redetect": false}'.
    #[arg(long)]
    track: Option<String>,
    /// Annotated frames (and the error curve) go here.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// At most this many frames.
    #[arg(long)]
    max_frames: Option<usize>,
    /// Where the reference photos' SIFT keypoints are kept between runs: a
    /// folder, or `off`. Default `$XDG_CACHE_HOME/mfos/keypoints` (else
    /// `~/.cache/mfos/keypoints`).
    #[arg(long, value_name = "DIR|off")]
    keypoint_cache: Option<String>,
}

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

fn numbers(s: &str, what: &str) -> AnyResult<Vec<f64>> {
    s.split(',').map(|x| x.trim().parse::<f64>().map_err(|e| format!("{what} {s:?}: {e}").into())).collect()
}

fn intrinsics(s: &str) -> AnyResult<Intrinsics> {
    match numbers(s, "--k")?[..] {
        [fx, fy, cx, cy] => Ok(Intrinsics::new(fx, fy, cx, cy)),
        [fx, _, cx, _, fy, cy, _, _, _] => Ok(Intrinsics::new(fx, fy, cx, cy)),
        _ => Err(format!("--k {s:?}: expected fx,fy,cx,cy or 9 numbers").into()),
    }
}

fn parse_box(s: &str) -> AnyResult<[f64; 4]> {
    numbers(s, "--box")?.try_into().map_err(|_| format!("--box {s:?}: expected x,y,w,h").into())
}

/// One frame to track: the image path, its intrinsics and, for BOP, the ground truth.
struct Frame {
    path: PathBuf,
    k: Intrinsics,
    gt: Option<BopView>,
}

fn main() -> ExitCode {
    match run(&Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&*e));
            ExitCode::FAILURE
        }
    }
}

fn run(a: &Args) -> AnyResult<()> {
    let opts = match &a.options {
        Some(j) => EstimatorOptions::from_json(j)?,
        None => EstimatorOptions::default(),
    };
    let topts = match &a.track {
        Some(j) => TrackOptions::from_json(j)?,
        None => TrackOptions::default(),
    };
    let gpu = pollster::block_on(mfos::gpu::Gpu::new())?;
    eprintln!("device: {}", gpu.describe());
    let cache = KeypointCache::from_arg(a.keypoint_cache.as_deref());
    let est = Estimator::from_checkpoint(&gpu, &a.weights, opts)?.with_keypoint_cache(cache);
    if est.options().keypoints.enabled.may_run() {
        eprintln!(
            "extracting the references' SIFT keypoints where they are photos (about 0.5 s per view at 512 px on one core; the views run in parallel)..."
        );
    }
    let (refs, frames, model) = match (&a.bop, &a.refs, &a.frames) {
        (Some(root), _, _) => {
            let ds = BopDataset::open(root)?;
            let ref_views = object_views(&ds, &a.ref_split, a.obj)?;
            let proxy = ds.model_info(a.obj)?.proxy_box();
            let refs = est.build_references_with(&candidates(&ref_views), proxy, ProxyKind::Cuboid, |i| {
                load_rgb(&ref_views[i].rgb_path).context(|| format!("reference view {i}"))
            })?;
            let frames = object_views(&ds, &a.split, a.obj)?
                .into_iter()
                .map(|v| Frame { path: v.rgb_path.clone(), k: v.k, gt: Some(v) })
                .collect::<Vec<_>>();
            (refs, frames, Some(ObjectModel::load(&ds, a.obj)?))
        }
        (None, Some(refset), Some(dir)) => {
            let refs = est.references_from_refset(&RefSet::load(refset)?)?;
            let k = intrinsics(a.k.as_deref().ok_or("--frames needs --k")?)?;
            let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
                .map_err(|e| format!("{}: {e}", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| is_image_path(p))
                .collect();
            paths.sort();
            (refs, paths.into_iter().map(|path| Frame { path, k, gt: None }).collect(), None)
        }
        _ => return Err("give --bop DIR, or --refs REFSET.json --frames DIR --k ... --box ...".into()),
    };
    let frames = &frames[..frames.len().min(a.max_frames.unwrap_or(usize::MAX))];
    let first = frames.first().ok_or("no frames")?;
    let first_box = match (&a.bbox, first.gt.as_ref().and_then(|g| g.bbox_obj)) {
        (Some(s), _) => Some(parse_box(s)?),
        (None, Some(b)) if !a.detect_first => Some(b),
        _ => None,
    };
    if let Some(d) = &a.out_dir {
        std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    if let Some(k) = refs.keypoint_summary() {
        eprintln!("{k}");
    }
    match first_box {
        Some(b) => eprintln!("tracking {} frames from box {b:?}", frames.len()),
        None => eprintln!("tracking {} frames, the first one detected", frames.len()),
    }
    let mut tracker = Tracker::new(&est, &refs, first_box, topts);
    let (mut rot, mut within, mut lost, mut redetected) = (Vec::new(), 0usize, 0usize, 0usize);
    for f in frames {
        let img = load_rgb(&f.path)?;
        let t = pollster::block_on(tracker.next(&img, f.k))?;
        let mut line = json!({
            "frame": t.index, "image": f.path.display().to_string(), "box": t.bbox, "lost": t.lost,
            "redetected": t.redetected, "recrops": t.estimate.recrops, "timings_ms": {"total": t.estimate.timings.total_ms},
        });
        lost += t.lost as usize;
        redetected += t.redetected as usize;
        match &t.estimate.result {
            Ok(p) => {
                line["pose"] = json!({"R": p.pose.r_row_major(), "t": p.pose.t.to_array()});
                line["inliers"] = json!(p.inliers);
                line["mean_confidence"] = json!(p.mean_confidence);
                if let Some(kp) = &p.keypoints {
                    line["keypoint_inliers"] = json!(kp.inliers);
                    line["keypoint_keyframes"] = json!(kp.keyframes);
                    line["keypoint_view_angle_deg"] = json!(kp.view_angle_deg);
                    line["keypoint_orientation_error_deg"] = json!(kp.orientation_error_deg);
                }
            }
            Err(why) => {
                line["no_pose"] = json!(why.tag());
                line["reason"] = json!(why.to_string());
            }
        }
        if let (Some(gt), Some(m)) = (&f.gt, &model) {
            let e = t.estimate.pose().map(|p| query_metrics(m, &f.k, &gt.pose, p)).transpose()?;
            let r = e.as_ref().map_or(f64::INFINITY, |e| e.rotation_error_deg);
            let ok = e.as_ref().is_some_and(|e| e.rotation_error_deg <= 10.0 && e.translation_error_cm <= 10.0);
            within += ok as usize;
            rot.push(r);
            line["errors"] = json!({
                "rotation_deg": e.as_ref().map(|e| e.rotation_error_deg),
                "translation_cm": e.as_ref().map(|e| e.translation_error_cm),
                "add_correct": e.as_ref().map(|e| e.add_correct),
                "within_10deg_10cm": ok,
            });
        }
        println!("{line}");
        if let Some(d) = &a.out_dir {
            let mut out = img.clone();
            let [x, y, w, h] = t.bbox;
            let c = [(x, y), (x + w, y), (x + w, y + h), (x, y + h)].map(|(u, v)| DVec2::new(u - 0.5, v - 0.5));
            for i in 0..4 {
                viz::draw_line(&mut out, c[i], c[(i + 1) % 4], viz::YELLOW, 1.0);
            }
            if let Some(p) = t.estimate.pose() {
                viz::draw_box(&mut out, &f.k, p, &refs.proxy, if t.lost { viz::RED } else { viz::GREEN });
            }
            save_rgb(&out, d.join(format!("frame_{:05}.png", t.index)))?;
        }
    }
    let n = frames.len();
    if !rot.is_empty() {
        let mut sorted = rot.clone();
        sorted.sort_by(f64::total_cmp);
        eprintln!(
            "{n} frames: {within} ({:.1} %) within 10 deg / 10 cm, median rotation error {:.2} deg, {lost} lost, {redetected} re-detected, {} keyframes held",
            100.0 * within as f64 / n as f64,
            sorted[n / 2],
            tracker.keyframes()
        );
        if let Some(d) = &a.out_dir {
            let path = d.join("rotation_error.png");
            save_rgb(&error_curve(&rot, 45.0), &path)?;
            eprintln!("curve: {}", path.display());
        }
    } else {
        eprintln!("{n} frames, {lost} lost, {redetected} re-detected");
    }
    Ok(())
}

/// Per-frame rotation error as a line plot (y from 0 to `y_max` degrees,
/// clipped; a missing pose at the top in red; a grey line at 10 deg).
fn error_curve(deg: &[f64], y_max: f64) -> RgbImage {
    let (w, h, m) = (640u32, 240u32, 24.0);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let x = |i: usize| m + (w as f64 - 2.0 * m) * i as f64 / (deg.len().max(2) - 1) as f64;
    let y = |d: f64| h as f64 - m - (h as f64 - 2.0 * m) * (d.min(y_max) / y_max);
    let grey = Rgb([170, 170, 170]);
    viz::draw_line(&mut img, DVec2::new(m, y(0.0)), DVec2::new(w as f64 - m, y(0.0)), Rgb([0, 0, 0]), 1.0);
    viz::draw_line(&mut img, DVec2::new(m, y(0.0)), DVec2::new(m, y(y_max)), Rgb([0, 0, 0]), 1.0);
    viz::draw_line(&mut img, DVec2::new(m, y(10.0)), DVec2::new(w as f64 - m, y(10.0)), grey, 1.0);
    for i in 1..deg.len() {
        let (a, b) = (deg[i - 1], deg[i]);
        let c = if a.is_finite() && b.is_finite() { viz::BLUE } else { viz::RED };
        viz::draw_line(&mut img, DVec2::new(x(i - 1), y(a)), DVec2::new(x(i), y(b)), c, 1.5);
    }
    img
}
