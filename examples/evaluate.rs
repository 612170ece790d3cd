//! Evaluate on a BOP-format dataset: per-object and mean ADD(S)-0.1d,
//! Proj2D@5px, 1/3/5 cm-deg, median errors and per-query timing (SPEC 8).
//!
//! ```text
//! cargo run --release --example synth -- --out /tmp/synth --objects 3 --views 40 --refs 24
//! cargo run --release --example evaluate -- /tmp/synth --oracle --md out/eval.md --json out/eval.json
//! cargo run --release --example evaluate -- /tmp/synth --weights mfos.safetensors --k 16
//! cargo run --release --example evaluate -- /tmp/synth --baseline nearest-ref --k 16
//! cargo run --release --example evaluate -- /tmp/synth --weights mfos.safetensors --compare --md out/compare.md
//! cargo run --release --example evaluate -- data/lm --split test --every 10 --weights mfos.safetensors
//! cargo run --release --example evaluate -- /tmp/synth --oracle --shard 0/2 --json s0.json   # and 1/2
//! cargo run --release --example evaluate -- --merge s0.json s1.json --md out/eval.md
//! cargo run --release --example evaluate -- /tmp/synth --weights mfos.safetensors --json out/eval.json --resume   # after an interruption
//! ```

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use mfos::estimator::eval::{
    detection_rate, evaluate_journaled, markdown, merge_reports, BoxSource, EvalConfig, EvalReport, Journal, Method,
    Row, Shard, SplitMode,
};
use mfos::estimator::{DetectOptions, Estimator, EstimatorOptions, KeypointCache};
use mfos::geometry::ProxyKind;

#[derive(Parser, Debug)]
#[command(about = "MFOS evaluation on a BOP-format dataset (references: --ref-split or every n-th image)")]
struct Args {
    /// Dataset root (BOP layout).
    dataset: Option<PathBuf>,
    /// Split holding the reference views.
    #[arg(long, default_value = "train")]
    ref_split: String,
    /// Split holding the queries.
    #[arg(long, default_value = "test")]
    query_split: String,
    /// Instead: every N-th image of --split is a reference, the rest are queries.
    #[arg(long)]
    every: Option<usize>,
    /// The split of --every.
    #[arg(long, default_value = "test")]
    split: String,
    /// Object ids (comma separated); default all.
    #[arg(long, value_delimiter = ',')]
    obj: Vec<u32>,
    /// Reference views per object (farthest-point sampling); default 16.
    #[arg(long)]
    k: Option<usize>,
    /// Ground-truth box to crop queries around.
    #[arg(long = "box", value_enum, default_value_t = GtBox::Obj)]
    gt_box: GtBox,
    /// BOP detections file instead of ground-truth boxes.
    #[arg(long)]
    boxes: Option<PathBuf>,
    /// Loose user boxes: `bbox_obj` with both sides scaled by a factor in
    /// [MIN, MAX] and the centre moved by up to SHIFT of the box per axis,
    /// seeded by --seed per query, e.g. 0.7,1.5,0.25.
    #[arg(long, value_name = "MIN,MAX,SHIFT", value_delimiter = ',', conflicts_with = "boxes")]
    jitter_box: Vec<f64>,
    /// No box at all: find the object in the whole query image from the
    /// references (`Estimator::detect`), optionally with DetectOptions JSON
    /// (e.g. '{"scales": [0.9, 0.6, 0.4]}'); prints the detection rate
    /// (IoU >= 0.5 with bbox_obj).
    #[arg(long, value_name = "JSON", num_args = 0..=1, default_missing_value = "{}",
          conflicts_with_all = ["boxes", "jitter_box", "compare"])]
    detect: Option<String>,
    /// With --detect: keep every detection candidate of every query in the
    /// --json report (box, IoU with bbox_obj, score and the features of
    /// `CandidateFeatures`, and for the refined ones their pose's metrics;
    /// about 50 kB a query), to tune the detector on
    /// (weights_convert/fit_detect_score.py).
    #[arg(long, requires = "detect")]
    detect_candidates: bool,
    /// Network weights.
    #[arg(long, conflicts_with = "oracle")]
    weights: Option<PathBuf>,
    /// Ground-truth proxy pointmaps of the queries instead of the network.
    #[arg(long, conflicts_with = "baseline")]
    oracle: bool,
    /// A retrieval baseline instead of the network: `nearest-ref` = the closest
    /// FPS-selected reference by viewing direction, best in-plane roll, GT translation.
    #[arg(long, value_enum)]
    baseline: Option<Baseline>,
    /// With --weights: evaluate the network, the nearest-ref baseline and the
    /// oracle on the same queries and print one table of their mean rows.
    #[arg(long, requires = "weights")]
    compare: bool,
    /// Confidence threshold; default the estimator's (DEFAULT_TAU_MIN).
    #[arg(long)]
    tau_min: Option<f32>,
    /// RANSAC inlier threshold in crop pixels; default 5.
    #[arg(long)]
    ransac_px: Option<f64>,
    /// Seed of view selection, sampling and RANSAC; default 0.
    #[arg(long)]
    seed: Option<u64>,
    /// Estimator options as JSON (`EstimatorOptions` fields, snake_case, any
    /// subset, e.g. '{"max_points": 512, "ransac": {"refine_lm": true}}');
    /// the flags above override it.
    #[arg(long)]
    options: Option<String>,
    /// Crop side of the oracle (the network uses its own).
    #[arg(long, default_value_t = 224)]
    img_size: usize,
    #[arg(long, value_enum, default_value_t = Kind::Cuboid)]
    proxy_kind: Kind,
    /// Evaluate only the first N queries.
    #[arg(long)]
    max_queries: Option<usize>,
    /// Process the deterministic subset i of n (queries with index % n == i).
    #[arg(long)]
    shard: Option<String>,
    /// Merge shard reports into the final tables (no evaluation).
    #[arg(long, num_args = 1.., conflicts_with = "dataset")]
    merge: Vec<PathBuf>,
    /// Write the report (config, per-query records, tables) as JSON, atomically;
    /// while running, every finished query is appended to `<json>.journal.jsonl`.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Continue an interrupted run from the journal next to `--json` (same
    /// options required); without it an old journal is replaced.
    #[arg(long, requires = "json")]
    resume: bool,
    /// Write the Markdown table (it is also printed).
    #[arg(long)]
    md: Option<PathBuf>,
    /// Where the reference photos' SIFT keypoints are kept between runs: a
    /// folder, or `off`. Default `$XDG_CACHE_HOME/mfos/keypoints` (else
    /// `~/.cache/mfos/keypoints`).
    #[arg(long, value_name = "DIR|off")]
    keypoint_cache: Option<String>,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Baseline {
    NearestRef,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum GtBox {
    Obj,
    Visib,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Kind {
    Cuboid,
    Ellipsoid,
}

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let mut msg = e.to_string();
            let mut cur = e.source();
            while let Some(c) = cur {
                if !msg.contains(&c.to_string()) {
                    msg.push_str(&format!(": {c}"));
                }
                cur = c.source();
            }
            eprintln!("error: {msg}");
            ExitCode::FAILURE
        }
    }
}

fn run(a: &Args) -> AnyResult<()> {
    let report = if !a.merge.is_empty() {
        let parts = a.merge.iter().map(|p| EvalReport::load(p)).collect::<Result<Vec<_>, _>>()?;
        eprintln!("merging {} shard reports", parts.len());
        merge_reports(parts)?
    } else {
        evaluate_dataset(a)?
    };
    let md = markdown(&report.summary);
    println!("{md}");
    if let Some(p) = &a.json {
        report.save(p)?;
        eprintln!("report: {}", p.display());
    }
    if let Some(p) = &a.md {
        write_text(p, &md)?;
        eprintln!("table: {}", p.display());
    }
    print_failures(&report);
    Ok(())
}

/// The estimator options: `--options` JSON, then the flags given.
fn options(a: &Args) -> AnyResult<EstimatorOptions> {
    let mut o = match &a.options {
        Some(json) => EstimatorOptions::from_json(json)?,
        None => EstimatorOptions::default(),
    };
    o.num_refs = a.k.unwrap_or(o.num_refs);
    o.tau_min = a.tau_min.unwrap_or(o.tau_min);
    o.ransac.threshold_px = a.ransac_px.unwrap_or(o.ransac.threshold_px);
    o.seed = a.seed.unwrap_or(o.seed);
    o.validate()?;
    Ok(o)
}

/// `detect`: the parsed `--detect` options (boxes from detection when given).
fn config(
    a: &Args,
    dataset: &Path,
    opts: &EstimatorOptions,
    img_size: usize,
    detect: Option<DetectOptions>,
) -> EvalConfig {
    EvalConfig {
        dataset: dataset.to_path_buf(),
        split: match a.every {
            Some(n) => SplitMode::Every { split: a.split.clone(), n },
            None => SplitMode::Splits { references: a.ref_split.clone(), queries: a.query_split.clone() },
        },
        objects: a.obj.clone(),
        boxes: match (&a.boxes, a.gt_box, detect) {
            (_, _, Some(d)) => BoxSource::Detect(d),
            (Some(p), _, None) => BoxSource::Detections(p.clone()),
            (None, _, None) if a.jitter_box.len() == 3 => BoxSource::Jittered {
                scale_min: a.jitter_box[0],
                scale_max: a.jitter_box[1],
                shift: a.jitter_box[2],
                seed: opts.seed,
            },
            (None, GtBox::Obj, None) => BoxSource::Obj,
            (None, GtBox::Visib, None) => BoxSource::Visib,
        },
        method: match (&a.weights, a.baseline) {
            (Some(w), _) => w.display().to_string(),
            (None, Some(Baseline::NearestRef)) => "nearest-ref".into(),
            (None, None) => "oracle".into(),
        },
        options: opts.clone(),
        img_size,
        proxy_kind: match a.proxy_kind {
            Kind::Cuboid => ProxyKind::Cuboid,
            Kind::Ellipsoid => ProxyKind::Ellipsoid,
        },
        max_queries: a.max_queries,
        keep_candidates: a.detect_candidates,
    }
}

fn evaluate_dataset(a: &Args) -> AnyResult<EvalReport> {
    let dataset = a.dataset.as_ref().ok_or("give a dataset folder (or --merge reports)")?;
    if a.every == Some(0) {
        return Err("--every must be at least 1".into());
    }
    let shard = a.shard.as_deref().map(Shard::parse).transpose()?;
    let opts = options(a)?;
    if !a.jitter_box.is_empty() && a.jitter_box.len() != 3 {
        return Err(format!("--jitter-box: expected MIN,MAX,SHIFT, got {} numbers", a.jitter_box.len()).into());
    }
    if let [lo, hi, shift] = a.jitter_box[..] {
        if !(lo > 0.0 && hi >= lo && shift >= 0.0 && hi.is_finite() && shift.is_finite()) {
            return Err(format!("--jitter-box {lo},{hi},{shift}: need 0 < MIN <= MAX and SHIFT >= 0").into());
        }
    }
    let detect = a.detect.as_deref().map(DetectOptions::from_json).transpose()?;
    if detect.is_some() && a.weights.is_none() {
        return Err("--detect needs --weights (the network is the detector)".into());
    }
    let estimator = match (&a.weights, a.oracle || a.baseline.is_some()) {
        (Some(w), _) => {
            eprintln!("starting the GPU...");
            let gpu = pollster::block_on(mfos::gpu::Gpu::new())?;
            eprintln!("device: {}", gpu.describe());
            let cache = KeypointCache::from_arg(a.keypoint_cache.as_deref());
            Some(Estimator::from_checkpoint(&gpu, w, opts.clone())?.with_keypoint_cache(cache))
        }
        (None, true) => None,
        (None, false) => return Err("give --weights FILE, --oracle or --baseline nearest-ref".into()),
    };
    let img_size = estimator.as_ref().map_or(a.img_size, |e| e.img_size());
    let cfg = config(a, dataset, &opts, img_size, detect);
    let method = match (&estimator, a.baseline) {
        (Some(e), _) => Method::Network(e),
        (None, Some(Baseline::NearestRef)) => Method::NearestRef,
        (None, None) => Method::Oracle,
    };
    let report = match &a.json {
        Some(json) => {
            // The main method's run is journaled; the --compare runs are cheap and are not.
            let path = Journal::path_for(json);
            let mut journal = if a.resume {
                let j = Journal::resume(&path, &cfg, shard)?;
                eprintln!("resuming: {} queries already in {}", j.done().len(), path.display());
                j
            } else {
                Journal::create(&path, &cfg, shard)?
            };
            let r = run_method_journaled(&cfg, method, shard, Some(&mut journal))?;
            // Saved before the journal goes, so one of the two always holds the work.
            r.save(json)?;
            journal.finish()?;
            r
        }
        None => run_method(&cfg, method, shard)?,
    };
    if a.compare {
        let mut rows = vec![("network".to_string(), report.summary.mean.clone())];
        for (name, m) in [("nearest-ref baseline", Method::NearestRef), ("oracle", Method::Oracle)] {
            let c = EvalConfig { method: m.name().unwrap_or_default().into(), ..cfg.clone() };
            rows.push((name.to_string(), run_method(&c, m, shard)?.summary.mean));
        }
        let table = compare_table(&rows);
        println!("{table}");
        if let Some(p) = &a.md {
            write_text(&p.with_extension("compare.md"), &table)?;
        }
    }
    Ok(report)
}

fn run_method(cfg: &EvalConfig, method: Method<'_>, shard: Option<Shard>) -> AnyResult<EvalReport> {
    run_method_journaled(cfg, method, shard, None)
}

fn run_method_journaled(
    cfg: &EvalConfig,
    method: Method<'_>,
    shard: Option<Shard>,
    journal: Option<&mut Journal>,
) -> AnyResult<EvalReport> {
    let bar = ProgressBar::new(0);
    if let Ok(style) =
        ProgressStyle::with_template("{bar:40} {pos}/{len} queries {elapsed_precise} eta {eta} {per_sec}")
    {
        bar.set_style(style);
    }
    let report = pollster::block_on(evaluate_journaled(cfg, method, shard, journal, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    }))?;
    bar.finish_and_clear();
    let shard_note =
        shard.map_or(String::new(), |s| format!(" (shard {}/{} of {})", s.index, s.count, report.total_queries));
    eprintln!("{}: {} queries evaluated{shard_note}", method.name().unwrap_or("network"), report.records.len());
    if let Some((hit, n)) = detection_rate(&report.records, matches!(cfg.boxes, BoxSource::Detect(_))) {
        let pct = 100.0 * hit as f64 / n.max(1) as f64;
        println!("detection: {hit} of {n} queries with IoU >= 0.5 against bbox_obj ({pct:.1} %)");
    }
    Ok(report)
}

/// One Markdown table: a row per method (the mean over objects).
fn compare_table(rows: &[(String, Row)]) -> String {
    let mut out = String::from(
        "| method | queries | no pose | ADD(S)-0.1d | Proj2D@5px | 10deg-10cm | 5cm-5deg | 3cm-3deg | 1cm-1deg | med. rot (deg) | med. trans (cm) |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let opt = |v: Option<f64>| v.map_or("inf".to_string(), |x| format!("{x:.2}"));
    for (name, r) in rows {
        out.push_str(&format!(
            "| {name} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} |\n",
            r.queries,
            r.failures,
            r.add_01d,
            r.proj2d_5px,
            r.cm_deg_10,
            r.cm_deg_5,
            r.cm_deg_3,
            r.cm_deg_1,
            opt(r.median_rotation_deg),
            opt(r.median_translation_cm),
        ));
    }
    out
}

fn write_text(p: &Path, text: &str) -> AnyResult<()> {
    Ok(mfos::data::write_atomic(p, text.as_bytes())?)
}

/// Failure counts by reason on stderr.
fn print_failures(r: &EvalReport) {
    let mut counts = std::collections::BTreeMap::<&str, usize>::new();
    for rec in &r.records {
        if let Some(f) = &rec.failure {
            *counts.entry(f.as_str()).or_default() += 1;
        }
    }
    if !counts.is_empty() {
        let list: Vec<String> = counts.iter().map(|(k, v)| format!("{k}: {v}")).collect();
        eprintln!("no pose: {}", list.join(", "));
    }
}
