//! Evaluation on BOP-format datasets (SPEC 8): which images are references
//! and which are queries, per-query records, the paper's tables, shards.
//!
//! Records are the unit of everything: [`evaluate`] produces one
//! [`QueryRecord`] per (query image, object instance), [`summarize`] turns
//! any set of records into the tables, and shards are merged by
//! concatenating their records ([`merge_reports`]), so a merged evaluation
//! equals the unsharded one.
//!
//! Conventions of the tables:
//! * ADD(S)-0.1d: ADD, or ADD-S for objects whose `models_info` lists a
//!   symmetry, below 10 % of the diameter. Proj2D: below 5 px (full-image K).
//!   n cm - n deg for n = 1, 3, 5.
//! * A query without a pose counts as a failure for every criterion and as an
//!   infinite error in the medians (a median is `inf` when over half failed).
//! * The mean row is the unweighted mean over objects of the per-object
//!   accuracies; its medians and timings are over all queries pooled.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{estimate_oracle, Context, Estimate, EstimatorError, EstimatorOptions, Query, ReferenceCandidate, Result};
use crate::data::{load_rgb, BopDataset};
use crate::geometry::{
    add_correct, cm_deg, proj2d, rotation_error_deg, translation_error, Intrinsics, ModelIndex, Pose, ProxyKind,
};

mod journal;
mod records;
mod report;
mod tables;
mod views;

pub use journal::Journal;
pub use records::*;
pub use report::*;
pub use tables::*;
pub use views::*;

// ---------------------------------------------------------------- what to evaluate

/// How images are split into references and queries.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitMode {
    /// References from one split, queries from another (the synth generator
    /// writes `train` and `test`).
    Splits { references: String, queries: String },
    /// Every `n`-th image (in scene, image order) of one split is a
    /// reference, the others are queries.
    Every { split: String, n: usize },
}

/// Which 2D box a query is cropped around.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoxSource {
    /// `bbox_obj` of `scene_gt_info.json` (the whole silhouette).
    Obj,
    /// `bbox_visib` (the visible part).
    Visib,
    /// A BOP detections file (list of `{scene_id, image_id, category_id, bbox, score}`);
    /// the best-scoring box per image and object.
    Detections(PathBuf),
    /// `bbox_obj` made a user's loose box: both sides times one factor drawn
    /// from `[scale_min, scale_max]`, the centre moved by up to `shift` of the
    /// box's width / height per axis. Drawn per (seed, scene, image, object),
    /// so shards and reruns see the same boxes.
    Jittered { scale_min: f64, scale_max: f64, shift: f64, seed: u64 },
    /// No box: [`Estimator::detect`](crate::estimator::Estimator::detect) on
    /// the whole query image (keypoints first where they are enabled, SPEC
    /// 6.6e, else the network's candidate grid); the record keeps the detected
    /// box and its IoU with `bbox_obj` (`detect_iou`).
    Detect(crate::estimator::DetectOptions),
}

/// [`BoxSource::Jittered`] of one box.
pub fn jitter_box(b: [f64; 4], scale: [f64; 2], shift: f64, seed: u64, key: [u32; 3]) -> [f64; 4] {
    use rand::{Rng, SeedableRng};
    let mix = key
        .iter()
        .fold(seed ^ 0x9e37_79b9_7f4a_7c15, |h, &k| (h ^ u64::from(k)).wrapping_mul(0x0100_0000_01b3).rotate_left(29));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mix);
    let s = if scale[1] > scale[0] { rng.random_range(scale[0]..scale[1]) } else { scale[0] };
    let (dx, dy) =
        if shift > 0.0 { (rng.random_range(-shift..shift), rng.random_range(-shift..shift)) } else { (0.0, 0.0) };
    let [x, y, w, h] = b;
    let (cx, cy) = (x + 0.5 * w + dx * w, y + 0.5 * h + dy * h);
    [cx - 0.5 * s * w, cy - 0.5 * s * h, s * w, s * h]
}

/// Everything that determines the numbers of an evaluation (stored in the
/// report; shards merge only when it is equal).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    pub dataset: PathBuf,
    pub split: SplitMode,
    /// Object ids; empty = every object of the dataset.
    pub objects: Vec<u32>,
    pub boxes: BoxSource,
    /// `"oracle"` or the weights file.
    pub method: String,
    /// The estimator's options (for the network: equal to its own, checked).
    pub options: EstimatorOptions,
    pub img_size: usize,
    pub proxy_kind: ProxyKind,
    /// Stop after this many queries (before sharding); `None` = all.
    pub max_queries: Option<usize>,
    /// With [`BoxSource::Detect`]: every record keeps its detection's
    /// candidates (`QueryRecord::candidates`, with the refined ones' metrics).
    /// The numbers do not change, but the records do, so it is part of the
    /// config (shards merge only when it is equal).
    #[serde(default)]
    pub keep_candidates: bool,
}

impl EvalConfig {
    /// A config over every object, boxes from `bbox_obj`, cuboid proxy, all
    /// queries; change the rest with struct update syntax.
    pub fn new(
        dataset: impl Into<PathBuf>,
        split: SplitMode,
        method: impl Into<String>,
        options: EstimatorOptions,
        img_size: usize,
    ) -> Self {
        EvalConfig {
            dataset: dataset.into(),
            split,
            objects: Vec::new(),
            boxes: BoxSource::Obj,
            method: method.into(),
            options,
            img_size,
            proxy_kind: ProxyKind::Cuboid,
            max_queries: None,
            keep_candidates: false,
        }
    }

    /// The config of evaluating `e` (its options and crop size), named `method`.
    pub fn for_estimator(
        dataset: impl Into<PathBuf>,
        split: SplitMode,
        method: impl Into<String>,
        e: &super::Estimator,
    ) -> Self {
        Self::new(dataset, split, method, e.options().clone(), e.img_size())
    }
}

/// `index / count`: this process takes the queries whose global index `j`
/// (in object, split, scene, image order) has `j % count == index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parse `"i/n"` with `i < n`.
    pub fn parse(s: &str) -> std::result::Result<Shard, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("shard {s:?}: expected i/n, e.g. 0/4"))?;
        let index = i.trim().parse::<usize>().map_err(|e| format!("shard {s:?}: {e}"))?;
        let count = n.trim().parse::<usize>().map_err(|e| format!("shard {s:?}: {e}"))?;
        if count == 0 || index >= count {
            return Err(format!("shard {s:?}: need 0 <= i < n"));
        }
        Ok(Shard { index, count })
    }

    fn takes(&self, j: usize) -> bool {
        j % self.count == self.index
    }
}

// ---------------------------------------------------------------- running

/// The baseline's answer as an [`Estimate`] (no crop, no maps, zero PnP diagnostics).
fn nearest_ref_estimate(refs: &[Pose], proxy: &crate::geometry::ProxyBox, gt: &Pose) -> Estimate {
    let centre = glam::DVec3::from_array(proxy.centre);
    let result = super::baseline::nearest_ref_pose(refs, centre, gt)
        .map(|pose| super::PoseEstimate {
            pose,
            inliers: 0,
            iterations: 0,
            kept_pixels: 0,
            sampled_points: 0,
            mean_confidence: 0.0,
            keypoints: None,
        })
        .ok_or_else(|| super::NoPose::InvalidQuery("no reference views".into()));
    Estimate { crop: None, maps: None, result, timings: Default::default(), recrops: 0, local_refs: None }
}

/// The box of a query for a box source (`None` when it has none).
fn query_box(
    view: &BopView,
    obj_id: u32,
    boxes: &BoxSource,
    dets: &HashMap<(u32, u32, u32), [f64; 4]>,
) -> Option<[f64; 4]> {
    match boxes {
        BoxSource::Obj => view.bbox_obj,
        BoxSource::Visib => view.bbox_visib,
        BoxSource::Detections(_) => dets.get(&(view.scene_id, view.im_id, obj_id)).copied(),
        // Detection finds its own box; the ground truth only gates the query
        // as for `Obj`, so both evaluate the same queries.
        BoxSource::Detect(_) => view.bbox_obj,
        &BoxSource::Jittered { scale_min, scale_max, shift, seed } => view
            .bbox_obj
            .map(|b| jitter_box(b, [scale_min, scale_max], shift, seed, [view.scene_id, view.im_id, obj_id])),
    }
}

/// The report must describe what ran: the estimator's options and crop size must be the config's.
fn check_matches(cfg: &EvalConfig, e: &super::Estimator) -> Result<()> {
    if cfg.options == *e.options() && cfg.img_size == e.img_size() {
        return Ok(());
    }
    Err(EstimatorError::Input {
        what: "evaluation config".into(),
        message: format!(
            "differs from the estimator: options {} vs {}, img_size {} vs {}",
            cfg.options.to_json(),
            e.options().to_json(),
            cfg.img_size,
            e.img_size()
        ),
    })
}

/// What produces the poses of an evaluation.
#[derive(Clone, Copy)]
pub enum Method<'a> {
    /// The network (references encoded once per object).
    Network(&'a super::Estimator),
    /// Ground-truth proxy pointmaps of the queries through the PnP stage (no GPU).
    Oracle,
    /// The `nearest-ref` retrieval baseline ([`super::baseline`]): the
    /// closest of the same FPS-selected references, best in-plane roll, GT translation.
    NearestRef,
}

impl Method<'_> {
    /// The `method` string of an [`EvalConfig`] for the non-network methods.
    pub fn name(&self) -> Option<&'static str> {
        match self {
            Method::Network(_) => None,
            Method::Oracle => Some("oracle"),
            Method::NearestRef => Some("nearest-ref"),
        }
    }
}

/// Run an evaluation. `estimator = None` is the oracle (ground-truth proxy
/// pointmaps of the queries, no GPU); otherwise the network. `progress(done,
/// total)` is called after every query of this shard.
pub async fn evaluate(
    cfg: &EvalConfig,
    estimator: Option<&super::Estimator>,
    shard: Option<Shard>,
    progress: impl FnMut(usize, usize),
) -> Result<EvalReport> {
    let method = estimator.map_or(Method::Oracle, Method::Network);
    evaluate_with(cfg, method, shard, progress).await
}

/// [`evaluate`] for any [`Method`].
pub async fn evaluate_with(
    cfg: &EvalConfig,
    method: Method<'_>,
    shard: Option<Shard>,
    progress: impl FnMut(usize, usize),
) -> Result<EvalReport> {
    evaluate_journaled(cfg, method, shard, None, progress).await
}

/// [`evaluate_with`], appending every finished query to `journal` and
/// skipping the queries it already holds (see [`Journal::resume`]): the
/// report equals an uninterrupted run's.
pub async fn evaluate_journaled(
    cfg: &EvalConfig,
    method: Method<'_>,
    shard: Option<Shard>,
    mut journal: Option<&mut Journal>,
    mut progress: impl FnMut(usize, usize),
) -> Result<EvalReport> {
    let estimator = match method {
        Method::Network(e) => Some(e),
        _ => None,
    };
    let ds = BopDataset::open(&cfg.dataset).context(|| format!("dataset {}", cfg.dataset.display()))?;
    let opts = cfg.options.clone();
    opts.validate()?;
    if let Some(e) = estimator {
        check_matches(cfg, e)?;
    }
    if let BoxSource::Detect(o) = &cfg.boxes {
        o.validate()?;
        if estimator.is_none() {
            return Err(crate::estimator::error::input_error("boxes", "detection needs the network (--weights)"));
        }
    }
    let dets = match &cfg.boxes {
        BoxSource::Detections(p) => load_detections(p)?,
        _ => HashMap::new(),
    };
    let total_queries = plan(&ds, cfg, None)?.iter().map(|p| p.queries.len()).sum();
    let plans = plan(&ds, cfg, shard)?;
    let todo: usize = plans.iter().map(|p| p.queries.len()).sum();
    let mut records = Vec::with_capacity(todo);
    let mut symmetric = BTreeMap::new();
    let mut encode_ms = BTreeMap::new();
    let done = journal.as_ref().map(|j| j.done().clone()).unwrap_or_default();
    if let Some(j) = &journal {
        encode_ms.extend(j.encode_ms().iter().map(|(k, v)| (*k, *v)));
    }
    for p in &plans {
        let info = ds.model_info(p.obj_id).context(|| format!("object {}", p.obj_id))?;
        symmetric.insert(p.obj_id, info.symmetric());
        // Queries a resumed journal already holds keep their records.
        let mut queries = Vec::with_capacity(p.queries.len());
        for q in &p.queries {
            match done.get(&q.0) {
                Some(r) => records.push(r.clone()),
                None => queries.push(q.clone()),
            }
        }
        progress(records.len(), todo);
        if queries.is_empty() {
            continue;
        }
        let model = ObjectModel::load(&ds, p.obj_id)?;
        let proxy = ds.proxy_box(p.obj_id).context(|| format!("object {}", p.obj_id))?;
        let refs = match estimator {
            Some(e) => {
                let cands = candidates(&p.references);
                let r = e.build_references_with(&cands, proxy, cfg.proxy_kind, |i| {
                    load_rgb(&p.references[i].rgb_path).context(|| format!("object {} reference {i}", p.obj_id))
                })?;
                let pool = r.pool.as_ref().map_or(String::new(), |p| format!(" (a pool of {})", p.views.len()));
                let kp = r.keypoint_summary().map_or(String::new(), |k| format!("; {k}"));
                eprintln!(
                    "object {}: {} references{pool} encoded in {:.0} ms, {} memory tokens{kp}",
                    p.obj_id,
                    r.views.len(),
                    r.encode_ms,
                    r.memory_tokens()
                );
                let c = e.depth_calibration(&r).await?;
                if c.views > 0 {
                    eprintln!(
                        "object {}: depth scale {:.4} from {} of {} calibration views in {:.0} ms",
                        p.obj_id,
                        c.scale,
                        c.used(),
                        c.views,
                        c.ms
                    );
                }
                // A resumed object is encoded again: the journal's time is replaced.
                encode_ms.insert(p.obj_id, r.encode_ms);
                if let Some(j) = journal.as_deref_mut() {
                    j.encoded(p.obj_id, r.encode_ms)?;
                }
                Some(r)
            }
            None => None,
        };
        // The baseline picks among the same references the network would get.
        let baseline_refs: Vec<Pose> = match method {
            Method::NearestRef => {
                let cands = candidates(&p.references);
                let poses: Vec<Pose> = cands.iter().map(|c| c.pose).collect();
                super::select_reference_views(&poses, &proxy, opts.num_refs, opts.seed)?
                    .into_iter()
                    .map(|i| poses[i])
                    .collect()
            }
            _ => Vec::new(),
        };
        for chunk in queries.chunks(opts.query_batch) {
            let mut images = Vec::with_capacity(chunk.len());
            for (j, v) in chunk {
                images.push(load_rgb(&v.rgb_path).context(|| format!("query {j} ({})", v.rgb_path.display()))?);
            }
            let boxes: Vec<Option<[f64; 4]>> =
                chunk.iter().map(|(_, v)| query_box(v, p.obj_id, &cfg.boxes, &dets)).collect();
            let with_box: Vec<usize> = (0..chunk.len()).filter(|&i| boxes[i].is_some()).collect();
            let queries: Vec<Query<'_>> = with_box
                .iter()
                .map(|&i| Query { image: &images[i], k: chunk[i].1.k, bbox: boxes[i].unwrap_or_default() })
                .collect();
            // Detection: the detected box replaces the ground truth one.
            let mut detected: Vec<Option<[f64; 4]>> = vec![None; chunk.len()];
            let mut cand_records: Vec<Vec<CandidateRecord>> = vec![Vec::new(); chunk.len()];
            let estimates: Vec<Estimate> = match (&refs, estimator, &cfg.boxes) {
                (Some(r), Some(e), BoxSource::Detect(o)) => {
                    let mut out = Vec::with_capacity(queries.len());
                    for (&i, q) in with_box.iter().zip(&queries) {
                        let report = e.detect_report(r, q.image, q.k, o).await?;
                        if cfg.keep_candidates {
                            cand_records[i] = candidate_records(&report, &chunk[i].1, &model)?;
                        }
                        let best = report.detections.into_iter().next();
                        out.push(match best {
                            Some(d) => {
                                detected[i] = Some(d.bbox);
                                d.estimate
                            }
                            None => Estimate::invalid(
                                crate::estimator::NoPose::InvalidQuery(
                                    "no detection: no candidate crop gave a pose".into(),
                                ),
                                0.0,
                            ),
                        });
                    }
                    out
                }
                (Some(r), Some(e), _) => e.estimate(r, &queries).await?,
                _ if matches!(method, Method::NearestRef) => {
                    with_box.iter().map(|&i| nearest_ref_estimate(&baseline_refs, &proxy, &chunk[i].1.pose)).collect()
                }
                _ => with_box
                    .iter()
                    .zip(&queries)
                    .map(|(&i, q)| estimate_oracle(&opts, &proxy, cfg.proxy_kind, q, &chunk[i].1.pose, cfg.img_size))
                    .collect(),
            };
            let mut by_slot: Vec<Option<Estimate>> = vec![None; chunk.len()];
            for (&i, e) in with_box.iter().zip(estimates) {
                by_slot[i] = Some(e);
            }
            for (slot, (j, v)) in chunk.iter().enumerate() {
                let rec = match (&by_slot[slot], detected[slot]) {
                    (Some(e), Some(d)) => QueryRecord {
                        detect_iou: v.bbox_obj.map(|g| crate::estimator::box_iou(&d, &g)),
                        candidates: std::mem::take(&mut cand_records[slot]),
                        ..record(*j, v, p.obj_id, Some(d), e, &model)?
                    },
                    (Some(e), None) => QueryRecord {
                        candidates: std::mem::take(&mut cand_records[slot]),
                        ..record(*j, v, p.obj_id, boxes[slot], e, &model)?
                    },
                    (None, _) => no_box_record(*j, v, p.obj_id, &cfg.boxes),
                };
                if let Some(jn) = journal.as_deref_mut() {
                    jn.record(&rec)?;
                }
                records.push(rec);
                progress(records.len(), todo);
            }
        }
    }
    records.sort_by_key(|r| r.index);
    let summary = summarize(&records, &symmetric);
    Ok(EvalReport { config: cfg.clone(), shard, total_queries, symmetric, records, summary, encode_ms })
}
