//! Estimate the pose of one query from posed reference views.
//!
//! ```text
//! cargo run --release --example estimate                      # the demo under demo/
//! cargo run --release --example estimate -- --weights mfos.safetensors \
//!     --refs refset.json --image query.png --k 600,600,320,240 --box 250,180,120,110 --out out.png
//! cargo run --release --example estimate -- --weights mfos.safetensors \
//!     --bop data/lm --scene 1 --obj 1 --split train --bop-image 42 --query-split test --out out.png
//! ```
//!
//! Prints the pose as JSON on stdout (R row-major, t metres; errors against
//! the ground truth when a BOP query gives one) and writes the figure.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use image::RgbImage;
use mfos::data::synth::{generate, SynthConfig, SynthStyle};
use mfos::data::{load_rgb, save_rgb, BopDataset, PlyFormat, RefSet};
use mfos::error_chain;
use mfos::estimator::eval::{candidates, query_metrics, scene_views, ObjectModel, PoseJson};
use mfos::estimator::{
    estimate_oracle, prepare_references, Context, DetectOptions, EncodedView, Estimate, Estimator, EstimatorError,
    EstimatorOptions, KeypointCache, KeypointSwitch, Query, ReferenceCandidate,
};
use mfos::geometry::{Intrinsics, Pose, ProxyBox, ProxyKind};
use mfos::viz::{self, EstimateParts, MapView, RefThumb};
use serde_json::{json, Value};

const DEMO_DIR: &str = "demo";
const DEMO_WEIGHTS: &str = "demo/mfos_demo.safetensors";
const TINY_WEIGHTS: &str = "tests/golden/tiny.safetensors";
const DEMO_OUT: &str = "out/estimate_demo.png";

#[derive(Parser, Debug)]
#[command(about = "MFOS: estimate an object pose from posed reference views (no arguments: run the demo in demo/)")]
struct Args {
    /// Network weights (safetensors).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Reference-set JSON (proxy box + posed views).
    #[arg(long, conflicts_with = "bop")]
    refs: Option<PathBuf>,
    /// BOP dataset root: references are the views of --obj in --split/--scene.
    #[arg(long)]
    bop: Option<PathBuf>,
    #[arg(long, requires = "bop")]
    scene: Option<u32>,
    #[arg(long, requires = "bop")]
    obj: Option<u32>,
    /// BOP split of the references.
    #[arg(long, default_value = "train")]
    split: String,
    /// Query image.
    #[arg(long, conflicts_with = "bop_image")]
    image: Option<PathBuf>,
    /// Query intrinsics: fx,fy,cx,cy or the 9 numbers of K row-major.
    #[arg(long)]
    k: Option<String>,
    /// Query 2D box x,y,w,h (pixels). Without it (or with --detect) the
    /// object is found from the references (`Estimator::detect`).
    #[arg(long = "box")]
    bbox: Option<String>,
    /// Ignore the box (a BOP query's too) and detect the object, optionally
    /// with DetectOptions JSON (e.g. '{"scales": [0.9, 0.6, 0.4]}').
    #[arg(long, value_name = "JSON", num_args = 0..=1, default_missing_value = "{}", conflicts_with = "oracle")]
    detect: Option<String>,
    /// Query = this image id of --query-split/--query-scene of the BOP dataset (gives K, box and the GT pose).
    #[arg(long, requires = "bop")]
    bop_image: Option<u32>,
    #[arg(long, default_value = "test")]
    query_split: String,
    /// Scene of the query (default: --scene).
    #[arg(long)]
    query_scene: Option<u32>,
    /// Use bbox_visib instead of bbox_obj for a BOP query.
    #[arg(long)]
    visib_box: bool,
    /// Use the ground-truth proxy pointmap of the query instead of the network (needs a BOP query).
    #[arg(long)]
    oracle: bool,
    /// Output figure.
    #[arg(long, default_value = "out/estimate.png")]
    out: PathBuf,
    /// Reference views kept by farthest-point sampling; default 16.
    #[arg(long)]
    num_refs: Option<usize>,
    /// Storage of the weight matrices: auto (f16 for an f16 checkpoint on an
    /// adapter with SHADER_F16; the default) | f32 | f16.
    #[arg(long)]
    weight_precision: Option<mfos::model::WeightPrecision>,
    /// Confidence threshold tau_min; default the estimator's (DEFAULT_TAU_MIN).
    #[arg(long)]
    tau_min: Option<f32>,
    /// Seed of view selection, sampling and RANSAC; default 0.
    #[arg(long)]
    seed: Option<u64>,
    /// Levenberg-Marquardt polish after RANSAC.
    #[arg(long)]
    lm: bool,
    /// Estimator options as JSON (`EstimatorOptions` fields, snake_case, any
    /// subset, e.g. '{"max_points": 512, "ransac": {"threshold_px": 8}}');
    /// the flags above override it.
    #[arg(long)]
    options: Option<String>,
    /// Proxy kind for BOP references (a refset file names its own).
    #[arg(long, value_enum, default_value_t = Kind::Cuboid)]
    proxy_kind: Kind,
    /// Crop side of the oracle path when no weights are loaded.
    #[arg(long, default_value_t = 224)]
    img_size: usize,
    /// Regenerate the demo data into demo/ and exit.
    #[arg(long)]
    write_demo: bool,
    /// Where the reference photos' SIFT keypoints are kept between runs: a
    /// folder, or `off`. Default `$XDG_CACHE_HOME/mfos/keypoints` (else
    /// `~/.cache/mfos/keypoints`).
    #[arg(long, value_name = "DIR|off")]
    keypoint_cache: Option<String>,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Kind {
    Cuboid,
    Ellipsoid,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let no_args = std::env::args().len() == 1;
    let result = if args.write_demo {
        write_demo(Path::new(DEMO_DIR))
    } else if no_args {
        run_demo()
    } else {
        run(&args)
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&*e));
            ExitCode::FAILURE
        }
    }
}

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

// ---------------------------------------------------------------- inputs

/// References as candidates with a loader, plus the proxy.
struct RefSource {
    proxy: ProxyBox,
    kind: ProxyKind,
    candidates: Vec<ReferenceCandidate>,
    paths: Vec<PathBuf>,
}

impl RefSource {
    fn from_refset(path: &Path) -> AnyResult<Self> {
        let set = RefSet::load(path)?;
        let candidates = set.views.iter().map(ReferenceCandidate::from).collect();
        let paths = set.views.iter().map(|v| v.image.clone()).collect();
        Ok(RefSource { proxy: set.proxy, kind: set.kind, candidates, paths })
    }

    fn from_bop(ds: &BopDataset, split: &str, scene: u32, obj: u32, kind: ProxyKind) -> AnyResult<Self> {
        let views = scene_views(ds, split, scene, obj)?;
        if views.is_empty() {
            return Err(format!("no view of object {obj} in {split}/{scene:06}").into());
        }
        let proxy = ds.proxy_box(obj)?;
        Ok(RefSource {
            proxy,
            kind,
            candidates: candidates(&views),
            paths: views.iter().map(|v| v.rgb_path.clone()).collect(),
        })
    }

    fn load(&self, i: usize) -> Result<RgbImage, EstimatorError> {
        load_rgb(&self.paths[i]).context(|| format!("reference view {i}"))
    }
}

/// The query: image, camera, box, and the ground truth when known.
struct QuerySource {
    image: RgbImage,
    k: Intrinsics,
    bbox: [f64; 4],
    gt: Option<Pose>,
    model: Option<ObjectModel>,
    label: String,
}

fn parse_numbers(s: &str, what: &str) -> AnyResult<Vec<f64>> {
    s.split(',').map(|x| x.trim().parse::<f64>().map_err(|e| format!("{what}: {x:?}: {e}").into())).collect()
}

fn parse_k(s: &str) -> AnyResult<Intrinsics> {
    let v = parse_numbers(s, "--k")?;
    match v.len() {
        4 => Ok(Intrinsics::new(v[0], v[1], v[2], v[3])),
        9 => Ok(Intrinsics::new(v[0], v[4], v[2], v[5])),
        n => Err(format!("--k: expected fx,fy,cx,cy or 9 numbers, got {n}").into()),
    }
}

fn parse_box(s: &str) -> AnyResult<[f64; 4]> {
    let v = parse_numbers(s, "--box")?;
    <[f64; 4]>::try_from(v.as_slice()).map_err(|_| "--box: expected x,y,w,h".into())
}

fn bop_query(ds: &BopDataset, split: &str, scene: u32, obj: u32, im_id: u32, visib: bool) -> AnyResult<QuerySource> {
    let views = scene_views(ds, split, scene, obj)?;
    let v = views
        .iter()
        .find(|v| v.im_id == im_id)
        .ok_or_else(|| format!("object {obj} is not annotated in image {im_id} of {split}/{scene:06}"))?;
    let bbox = if visib { v.bbox_visib } else { v.bbox_obj }
        .ok_or_else(|| format!("image {im_id}: no {} box", if visib { "bbox_visib" } else { "bbox_obj" }))?;
    Ok(QuerySource {
        image: load_rgb(&v.rgb_path)?,
        k: v.k,
        bbox,
        gt: Some(v.pose),
        model: ObjectModel::load(ds, obj).ok(),
        label: format!("{split}/{scene:06}/{im_id:06}"),
    })
}

// ---------------------------------------------------------------- running

/// The estimator options: `--options` JSON, then the flags given.
fn options(a: &Args) -> AnyResult<EstimatorOptions> {
    let mut o = match &a.options {
        Some(json) => EstimatorOptions::from_json(json)?,
        None => EstimatorOptions::default(),
    };
    o.num_refs = a.num_refs.unwrap_or(o.num_refs);
    o.tau_min = a.tau_min.unwrap_or(o.tau_min);
    o.seed = a.seed.unwrap_or(o.seed);
    o.weight_precision = a.weight_precision.unwrap_or(o.weight_precision);
    o.ransac.refine_lm |= a.lm;
    o.validate()?;
    Ok(o)
}

fn run(a: &Args) -> AnyResult<()> {
    let kind = match a.proxy_kind {
        Kind::Cuboid => ProxyKind::Cuboid,
        Kind::Ellipsoid => ProxyKind::Ellipsoid,
    };
    let ds = a.bop.as_ref().map(BopDataset::open).transpose()?;
    let refs = match (&a.refs, &ds) {
        (Some(p), _) => RefSource::from_refset(p)?,
        (None, Some(ds)) => {
            let (Some(scene), Some(obj)) = (a.scene, a.obj) else {
                return Err("--bop needs --scene and --obj".into());
            };
            RefSource::from_bop(ds, &a.split, scene, obj, kind)?
        }
        (None, None) => return Err("give references with --refs FILE or --bop DIR --scene ID --obj ID".into()),
    };
    let query = match (a.bop_image, &ds) {
        (Some(im), Some(ds)) => {
            let (Some(scene), Some(obj)) = (a.query_scene.or(a.scene), a.obj) else {
                return Err("--bop-image needs --obj and --scene (or --query-scene)".into());
            };
            bop_query(ds, &a.query_split, scene, obj, im, a.visib_box)?
        }
        _ => {
            let (Some(image), Some(k)) = (&a.image, &a.k) else {
                return Err(
                    "give the query with --image and --k (and --box, or detection finds it), or --bop-image ID".into(),
                );
            };
            if a.bbox.is_none() && a.oracle {
                return Err("--oracle needs the ground truth: use a BOP query (--bop-image)".into());
            }
            QuerySource {
                image: load_rgb(image)?,
                k: parse_k(k)?,
                bbox: a.bbox.as_deref().map(parse_box).transpose()?.unwrap_or_default(),
                gt: None,
                model: None,
                label: image.display().to_string(),
            }
        }
    };
    let opts = options(a)?;
    // Detection: asked for, or an image query without a box.
    let detect = match (&a.detect, a.bop_image.is_none() && a.bbox.is_none()) {
        (Some(j), _) => Some(DetectOptions::from_json(j)?),
        (None, true) => Some(DetectOptions::default()),
        (None, false) => None,
    };
    let mut query = query;
    let (report, figure) = if a.oracle {
        let gt = query.gt.ok_or("--oracle needs the ground-truth pose: use a BOP query (--bop-image)")?;
        let n = a.img_size;
        eprintln!("oracle: ground-truth proxy pointmap of {} ({n}x{n} crop) -> PnP", query.label);
        let e = estimate_oracle(&opts, &refs.proxy, refs.kind, &query_of(&query), &gt, n);
        let views = cpu_reference_crops(&opts, &refs, n)?;
        (describe(&e, &query, "oracle")?, figure(&e, &query, &refs, &views, &opts)?)
    } else {
        let weights = a.weights.clone().ok_or("--weights FILE is required (or --oracle)")?;
        let cache = KeypointCache::from_arg(a.keypoint_cache.as_deref());
        let (e, views, _) = network_estimate(&weights, &opts, cache, &refs, &mut query, detect.as_ref())?;
        let mut report = describe(&e, &query, "network")?;
        if detect.is_some() {
            report["detected"] = json!(true);
        }
        (report, figure(&e, &query, &refs, &views, &opts)?)
    };
    println!("{}", serde_json::to_string_pretty(&report)?);
    save_rgb(&figure, &a.out)?;
    eprintln!("figure: {}", a.out.display());
    Ok(())
}

fn query_of(q: &QuerySource) -> Query<'_> {
    Query { image: &q.image, k: q.k, bbox: q.bbox }
}

/// The network's estimate of `query`; with `detect`, the object is found
/// first and `query.bbox` becomes the detected box.
fn network_estimate(
    weights: &Path,
    opts: &EstimatorOptions,
    cache: Option<KeypointCache>,
    refs: &RefSource,
    query: &mut QuerySource,
    detect: Option<&DetectOptions>,
) -> AnyResult<(Estimate, Vec<EncodedView>, f64)> {
    eprintln!("starting the GPU...");
    let gpu = pollster::block_on(mfos::gpu::Gpu::new())?;
    eprintln!("device: {}", gpu.describe());
    eprintln!("loading {}...", weights.display());
    let est = Estimator::from_checkpoint(&gpu, weights, opts.clone())?.with_keypoint_cache(cache);
    eprintln!("encoding up to {} of {} reference views...", opts.num_refs, refs.candidates.len());
    if opts.keypoints.enabled.may_run() {
        let n = opts.keypoints.max_views.min(refs.candidates.len());
        let auto = match opts.keypoints.enabled {
            KeypointSwitch::Auto => format!(
                " if their boxes' median side is {} px or more (keypoints.enabled auto)",
                opts.keypoints.auto_min_side
            ),
            _ => String::new(),
        };
        eprintln!("  and extracting the SIFT keypoints of {n} views{auto} (about 0.5 s each at 512 px)...");
    }
    let encoded = est.build_references_with(&refs.candidates, refs.proxy, refs.kind, |i| refs.load(i))?;
    eprintln!("  {} views in {:.0} ms", encoded.views.len(), encoded.encode_ms);
    if let Some(k) = encoded.keypoint_summary() {
        eprintln!("  {k}");
    }
    let e = if let Some(d) = detect {
        let n = mfos::estimator::candidate_boxes(query.image.width(), query.image.height(), d, opts.crop_scale).len();
        let first = match !encoded.keypoints.is_empty() && opts.keypoints.detect {
            true => "the whole image's keypoints, else ",
            false => "",
        };
        eprintln!("detecting in {} ({first}{n} candidate crops, {} refined)...", query.label, d.refine);
        let best = pollster::block_on(est.detect(&encoded, &query.image, query.k, d))?.into_iter().next();
        let best = best.ok_or("detection: no candidate crop of the image gave a pose (is the object in it?)")?;
        let by = if best.estimate.result.as_ref().is_ok_and(|p| p.keypoints.is_some()) { " (keypoints)" } else { "" };
        eprintln!("  box {:.0?}, score {:.3}{by}", best.bbox, best.score);
        query.bbox = best.bbox;
        best.estimate
    } else {
        eprintln!("estimating {}...", query.label);
        let mut out = pollster::block_on(est.estimate(&encoded, &[query_of(query)]))?;
        out.pop().ok_or("no estimate returned")?
    };
    if let Some(c) = encoded.measured_depth_calibration().filter(|c| c.views > 0) {
        eprintln!("  depth scale {:.4} from {} of {} calibration views in {:.0} ms", c.scale, c.used(), c.views, c.ms);
    }
    Ok((e, encoded.views, encoded.encode_ms))
}

/// Reference crops for the figure without the GPU.
fn cpu_reference_crops(opts: &EstimatorOptions, refs: &RefSource, n: usize) -> AnyResult<Vec<EncodedView>> {
    let prepared = prepare_references(opts, &refs.candidates, &refs.proxy, refs.kind, n, |i| refs.load(i))?;
    Ok(prepared.into_iter().map(|p| p.view).collect())
}

// ---------------------------------------------------------------- output

/// Rotation / translation error of the demo estimate is "close" within these.
const CLOSE_DEG: f64 = 15.0;
const CLOSE_CM: f64 = 3.0;

/// One line for a person: the error against the ground truth and whether it is close.
fn verdict(e: &Estimate, q: &QuerySource, trained: bool) -> String {
    let what = if trained { "network" } else { "network (untrained tiny test weights)" };
    match (e.pose(), &q.gt) {
        (Some(est), Some(gt)) => {
            let deg = mfos::geometry::rotation_error_deg(gt, est);
            let cm = mfos::geometry::translation_error(gt, est) * 100.0;
            let close = deg < CLOSE_DEG && cm < CLOSE_CM;
            format!(
                "{what}: rotation error {deg:.1} deg, translation error {cm:.2} cm -> {}",
                if close {
                    format!("close to the ground truth (within {CLOSE_DEG} deg / {CLOSE_CM} cm)")
                } else {
                    format!("NOT close to the ground truth (more than {CLOSE_DEG} deg or {CLOSE_CM} cm off)")
                }
            )
        }
        (None, _) => format!("{what}: no pose ({})", e.result.as_ref().err().map_or(String::new(), |w| w.to_string())),
        (Some(_), None) => format!("{what}: pose found (no ground truth to compare)"),
    }
}

fn describe(e: &Estimate, q: &QuerySource, mode: &str) -> AnyResult<Value> {
    let t = &e.timings;
    let mut v = json!({
        "mode": mode,
        "query": q.label,
        "box": q.bbox,
        "timings_ms": {"crop": t.crop_ms, "network": t.network_ms, "pnp": t.pnp_ms, "total": t.total_ms},
    });
    match &e.result {
        Ok(p) => {
            v["pose"] = serde_json::to_value(PoseJson::from(&p.pose))?;
            v["inliers"] = json!(p.inliers);
            v["iterations"] = json!(p.iterations);
            v["kept_pixels"] = json!(p.kept_pixels);
            v["sampled_points"] = json!(p.sampled_points);
            v["mean_confidence"] = json!(p.mean_confidence);
            if let Some(kp) = &p.keypoints {
                v["keypoints"] = kp.summary_json();
            }
            if let Some(gt) = &q.gt {
                v["errors"] = errors(q, gt, &p.pose)?;
            }
        }
        Err(why) => {
            v["no_pose"] = json!(why.tag());
            v["reason"] = json!(why.to_string());
        }
    }
    Ok(v)
}

fn errors(q: &QuerySource, gt: &Pose, est: &Pose) -> AnyResult<Value> {
    let mut v = json!({
        "rotation_deg": mfos::geometry::rotation_error_deg(gt, est),
        "translation_cm": mfos::geometry::translation_error(gt, est) * 100.0,
    });
    if let Some(m) = &q.model {
        let qm = query_metrics(m, &q.k, gt, est)?;
        v["add_m"] = json!(qm.add);
        v["add_s_m"] = json!(qm.add_s);
        v["add_threshold_m"] = json!(0.1 * m.diameter);
        v["add_correct"] = json!(qm.add_correct);
        v["proj2d_px"] = json!(qm.proj2d_px);
        v["cm_deg_5"] = json!(qm.cm_deg[2]);
    }
    Ok(v)
}

fn figure(
    e: &Estimate,
    q: &QuerySource,
    refs: &RefSource,
    views: &[EncodedView],
    opts: &EstimatorOptions,
) -> AnyResult<RgbImage> {
    let mut parts = EstimateParts::new(&q.image, q.k, refs.proxy);
    parts.pred = e.pose().copied();
    parts.gt = q.gt;
    if let Some(m) = &e.maps {
        parts.coords = Some(MapView { data: &m.coords, width: m.size, height: m.size });
        parts.conf = Some(MapView { data: &m.conf, width: m.size, height: m.size });
        parts.conf_range = viz::confidence_range(&m.conf, opts.tau_min);
    }
    parts.conf_threshold = opts.tau_min;
    parts.refs = views.iter().map(|v| RefThumb { image: &v.image, k: v.k, pose: v.pose }).collect();
    Ok(viz::estimate_figure(&parts)?)
}

// ---------------------------------------------------------------- demo

fn demo_query(ds: &BopDataset) -> AnyResult<QuerySource> {
    bop_query(ds, "test", 1, 1, 0, false)
}

/// No arguments: references from demo/refsets, query = demo test image 0;
/// the network path (trained weights if shipped, else the tiny test network)
/// and the oracle path side by side.
fn run_demo() -> AnyResult<()> {
    let root = Path::new(DEMO_DIR);
    let ds = BopDataset::open(root).map_err(|e| format!("demo data missing ({e}); regenerate with --write-demo"))?;
    let refs = RefSource::from_refset(&root.join("refsets/obj_000001.json"))?;
    let mut query = demo_query(&ds)?;
    let opts = EstimatorOptions::default();
    let trained = Path::new(DEMO_WEIGHTS).is_file();
    let weights = if trained {
        PathBuf::from(DEMO_WEIGHTS)
    } else {
        eprintln!("note: {DEMO_WEIGHTS} (trained weights) is missing: no trained MFOS weights exist yet.");
        eprintln!("      The network estimate below uses the UNTRAINED tiny test network {TINY_WEIGHTS}:");
        eprintln!("      it exercises the full GPU path, but its pose is meaningless.");
        eprintln!("      The oracle estimate after it (ground-truth pointmap -> PnP) shows the correct pose.");
        PathBuf::from(TINY_WEIGHTS)
    };
    let net = network_estimate(&weights, &opts, None, &refs, &mut query, None);
    let mut report = json!({"weights": weights, "trained_weights": trained});
    let mut panels = Vec::new();
    let net_ok = match &net {
        Ok((e, views, encode_ms)) => {
            report["network"] = describe(e, &query, "network")?;
            report["network"]["encode_ms"] = json!(encode_ms);
            eprintln!("{}", verdict(e, &query, trained));
            panels.push(figure(e, &query, &refs, views, &opts)?);
            true
        }
        Err(err) => {
            eprintln!("error: network path failed: {}", error_chain(&**err));
            report["network"] = json!({"error": error_chain(&**err)});
            false
        }
    };
    eprintln!("oracle: ground-truth proxy pointmap of {} -> PnP", query.label);
    let n = 224;
    let oracle =
        estimate_oracle(&opts, &refs.proxy, refs.kind, &query_of(&query), &query.gt.ok_or("demo query has no GT")?, n);
    report["oracle"] = describe(&oracle, &query, "oracle")?;
    let views = cpu_reference_crops(&opts, &refs, n)?;
    panels.push(figure(&oracle, &query, &refs, &views, &opts)?);
    println!("{}", serde_json::to_string_pretty(&report)?);
    let out = viz::hstack(&panels, 12);
    save_rgb(&out, DEMO_OUT)?;
    eprintln!(
        "figure: {DEMO_OUT} (left: network{}, right: oracle)",
        if trained { "" } else { " with the untrained tiny network" }
    );
    if !net_ok {
        return Err("the network path failed (see above)".into());
    }
    Ok(())
}

/// The demo dataset: one synthetic object in the training style (rich,
/// seed 7: not among the training objects, which use seed 100), 64 reference
/// views (train) and 2 queries (test), 128x128 PNG like the training images.
fn write_demo(root: &Path) -> AnyResult<()> {
    let cfg = SynthConfig {
        seed: 7,
        objects: 1,
        views: 66,
        refs: 64,
        width: 128,
        height: 128,
        focal: 140.8,
        fill: (0.45, 0.85),
        ply_format: PlyFormat::BinaryLittleEndian,
        style: SynthStyle::Rich,
        npy: Default::default(),
        sequence: false,
        hdri: 0.0,
        scatter: false,
    };
    for sub in ["train", "test", "models", "refsets"] {
        let _ = std::fs::remove_dir_all(root.join(sub));
    }
    let summary = generate(root, &cfg, |_, _| {})?;
    // PNG, as the training images: a JPEG decoder differs between libraries
    // (cv2 vs the image crate: up to 2 grey levels), PNG is exact everywhere.
    eprintln!("demo data written to {} ({} images)", root.display(), summary.images);
    Ok(())
}
