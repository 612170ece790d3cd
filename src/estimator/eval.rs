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
use crate::data::{load_rgb, BopDataset, DataError};
use crate::geometry::{
    add_correct, cm_deg, proj2d, rotation_error_deg, translation_error, Intrinsics, ModelIndex, Pose, ProxyKind,
};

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
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoxSource {
    /// `bbox_obj` of `scene_gt_info.json` (the whole silhouette).
    Obj,
    /// `bbox_visib` (the visible part).
    Visib,
    /// A BOP detections file (list of `{scene_id, image_id, category_id, bbox, score}`);
    /// the best-scoring box per image and object.
    Detections(PathBuf),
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
    pub num_refs: usize,
    pub tau_min: f32,
    /// RANSAC inlier threshold in crop pixels (reports before it existed: 5).
    #[serde(default = "default_ransac_px")]
    pub ransac_px: f64,
    pub crop_scale: f64,
    pub seed: u64,
    pub img_size: usize,
    pub proxy_kind: ProxyKind,
    /// Stop after this many queries (before sharding); `None` = all.
    pub max_queries: Option<usize>,
}

fn default_ransac_px() -> f64 {
    5.0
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
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard {s:?}: expected i/n, e.g. 0/4"))?;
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

/// One annotated object instance in one image.
#[derive(Clone, Debug, PartialEq)]
pub struct BopView {
    pub split: String,
    pub scene_id: u32,
    pub im_id: u32,
    /// Index of the instance in the image's annotation list.
    pub gt_id: usize,
    pub k: Intrinsics,
    pub pose: Pose,
    pub bbox_obj: Option<[f64; 4]>,
    pub bbox_visib: Option<[f64; 4]>,
    pub rgb_path: PathBuf,
}

/// Every instance of `obj_id` in `split` (all scenes), in scene, image order.
pub fn object_views(ds: &BopDataset, split: &str, obj_id: u32) -> Result<Vec<BopView>> {
    let scenes = ds
        .scenes()
        .context(|| format!("listing the scenes of {}", ds.root().display()))?;
    let mut out = Vec::new();
    for sid in scenes.into_iter().filter(|s| s.split == split) {
        out.extend(scene_views(ds, split, sid.scene_id, obj_id)?);
    }
    Ok(out)
}

/// Every instance of `obj_id` in one scene, in image order.
pub fn scene_views(ds: &BopDataset, split: &str, scene_id: u32, obj_id: u32) -> Result<Vec<BopView>> {
    let scene = ds
        .open_scene(split, scene_id)
        .context(|| format!("scene {split}/{scene_id:06}"))?;
    let mut out = Vec::new();
    for img in scene.images() {
        for (gt_id, o) in img.objects.iter().enumerate().filter(|(_, o)| o.obj_id == obj_id) {
            out.push(BopView {
                split: split.to_string(),
                scene_id,
                im_id: img.im_id,
                gt_id,
                k: img.camera.k,
                pose: o.pose,
                bbox_obj: o.bbox_obj,
                bbox_visib: o.bbox_visib,
                rgb_path: img.rgb_path.clone(),
            });
        }
    }
    Ok(out)
}

/// References (crops from the projected proxy box, SPEC 3) for a list of views.
pub fn candidates(views: &[BopView]) -> Vec<ReferenceCandidate> {
    views
        .iter()
        .map(|v| ReferenceCandidate {
            k: v.k,
            pose: v.pose,
            bbox: None,
        })
        .collect()
}

/// The references and queries of one object.
#[derive(Clone, Debug)]
pub struct ObjectPlan {
    pub obj_id: u32,
    pub references: Vec<BopView>,
    /// `(global query index, view)`.
    pub queries: Vec<(usize, BopView)>,
}

/// Split every object's views into references and queries, number the
/// queries globally, apply `max_queries` and keep this shard's queries.
pub fn plan(ds: &BopDataset, cfg: &EvalConfig, shard: Option<Shard>) -> Result<Vec<ObjectPlan>> {
    let objects = if cfg.objects.is_empty() {
        ds.object_ids()
    } else {
        cfg.objects.clone()
    };
    let mut next = 0usize;
    let mut plans = Vec::new();
    for obj_id in objects {
        ds.model_info(obj_id).context(|| format!("object {obj_id}"))?;
        let (references, queries) = match &cfg.split {
            SplitMode::Splits { references, queries } => (
                object_views(ds, references, obj_id)?,
                object_views(ds, queries, obj_id)?,
            ),
            SplitMode::Every { split, n } => {
                let n = (*n).max(1);
                let all = object_views(ds, split, obj_id)?;
                let (r, q): (Vec<_>, Vec<_>) = all.into_iter().enumerate().partition(|(j, _)| j % n == 0);
                (
                    r.into_iter().map(|x| x.1).collect(),
                    q.into_iter().map(|x| x.1).collect(),
                )
            }
        };
        let mut numbered = Vec::new();
        for q in queries {
            if cfg.max_queries.is_some_and(|m| next >= m) {
                break;
            }
            if shard.is_none_or(|s| s.takes(next)) {
                numbered.push((next, q));
            }
            next += 1;
        }
        plans.push(ObjectPlan {
            obj_id,
            references,
            queries: numbered,
        });
    }
    Ok(plans)
}

/// Best-scoring detection per `(scene_id, image_id, obj_id)` of a BOP detections file.
pub fn load_detections(path: &Path) -> Result<HashMap<(u32, u32, u32), [f64; 4]>> {
    #[derive(Deserialize)]
    struct Det {
        scene_id: u32,
        image_id: u32,
        category_id: u32,
        bbox: [f64; 4],
        #[serde(default)]
        score: f64,
    }
    let what = || format!("detections {}", path.display());
    let text = std::fs::read_to_string(path).map_err(|e| EstimatorError::Input {
        what: what(),
        message: e.to_string(),
    })?;
    let dets: Vec<Det> = serde_json::from_str(&text).map_err(|e| EstimatorError::Input {
        what: what(),
        message: e.to_string(),
    })?;
    let mut best: HashMap<(u32, u32, u32), (f64, [f64; 4])> = HashMap::new();
    for d in dets {
        let e = best
            .entry((d.scene_id, d.image_id, d.category_id))
            .or_insert((f64::NEG_INFINITY, d.bbox));
        if d.score > e.0 {
            *e = (d.score, d.bbox);
        }
    }
    Ok(best.into_iter().map(|(k, v)| (k, v.1)).collect())
}

// ---------------------------------------------------------------- metrics

/// What the metrics need of an object's model.
pub struct ObjectModel {
    pub obj_id: u32,
    pub index: ModelIndex,
    pub diameter: f64,
    pub symmetric: bool,
}

impl ObjectModel {
    pub fn load(ds: &BopDataset, obj_id: u32) -> Result<Self> {
        let what = || format!("model of object {obj_id}");
        let info = ds.model_info(obj_id).context(what)?;
        let vertices = ds.load_model_vertices(obj_id).context(what)?;
        let index = ModelIndex::new(&vertices).context(what)?;
        Ok(ObjectModel {
            obj_id,
            index,
            diameter: info.diameter,
            symmetric: info.symmetric(),
        })
    }
}

/// Row-major rotation and translation (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    #[serde(rename = "R")]
    pub r: [f64; 9],
    pub t: [f64; 3],
}

impl From<&Pose> for PoseJson {
    fn from(p: &Pose) -> Self {
        PoseJson {
            r: p.r_row_major(),
            t: p.t.to_array(),
        }
    }
}

impl PoseJson {
    pub fn pose(&self) -> Pose {
        Pose::from_row_major(&self.r, self.t)
    }
}

/// Errors of one estimate against the ground truth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct QueryMetrics {
    /// ADD, metres.
    pub add: f64,
    /// ADD-S, metres (always computed; used for symmetric objects).
    pub add_s: f64,
    /// The one the ADD(S)-0.1d criterion uses.
    pub add_used: f64,
    pub add_correct: bool,
    /// Mean reprojection distance of the model vertices, pixels (full image);
    /// infinite (`null` in JSON) when a vertex is behind the camera.
    #[serde(with = "finite_or_null")]
    pub proj2d_px: f64,
    pub proj2d_correct: bool,
    pub rotation_error_deg: f64,
    pub translation_error_cm: f64,
    /// n cm - n deg for n = 1, 3, 5.
    pub cm_deg: [bool; 3],
}

/// JSON has no infinity: write it as `null`, read `null` back as `+inf`.
mod finite_or_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

/// ADD(-S), Proj2D, rotation/translation errors of `est` against `gt` (SPEC 8).
pub fn query_metrics(model: &ObjectModel, k: &Intrinsics, gt: &Pose, est: &Pose) -> Result<QueryMetrics> {
    let what = || format!("metrics of object {}", model.obj_id);
    let add = model.index.add(gt, est).context(what)?;
    let add_s = model.index.add_s(gt, est).context(what)?;
    let add_used = if model.symmetric { add_s } else { add };
    let proj2d_px = proj2d(model.index.vertices(), k, gt, est).context(what)?;
    Ok(QueryMetrics {
        add,
        add_s,
        add_used,
        add_correct: add_correct(add_used, model.diameter, 0.1),
        proj2d_px,
        proj2d_correct: proj2d_px < 5.0,
        rotation_error_deg: rotation_error_deg(gt, est),
        translation_error_cm: translation_error(gt, est) * 100.0,
        cm_deg: [1.0, 3.0, 5.0].map(|n| cm_deg(gt, est, n)),
    })
}

// ---------------------------------------------------------------- records

/// One query's outcome, as written to the report JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QueryRecord {
    /// Global query index (see [`Shard`]).
    pub index: usize,
    pub obj_id: u32,
    pub split: String,
    pub scene_id: u32,
    pub im_id: u32,
    pub gt_id: usize,
    /// The box the query was cropped around (`None`: no box available).
    pub bbox: Option<[f64; 4]>,
    pub gt: PoseJson,
    /// The estimate; `None` on failure.
    pub pose: Option<PoseJson>,
    /// Failure tag (`no_box`, `invalid_query`, `too_few_pixels`, `pnp_failed`) and message.
    pub failure: Option<String>,
    pub reason: Option<String>,
    pub metrics: Option<QueryMetrics>,
    pub inliers: Option<usize>,
    pub iterations: Option<usize>,
    pub mean_confidence: Option<f64>,
    pub crop_ms: f64,
    pub network_ms: f64,
    pub pnp_ms: f64,
    pub total_ms: f64,
}

impl QueryRecord {
    /// A record of the query's identity and ground truth, with no outcome yet.
    fn empty(index: usize, view: &BopView, obj_id: u32, bbox: Option<[f64; 4]>) -> QueryRecord {
        QueryRecord {
            index,
            obj_id,
            split: view.split.clone(),
            scene_id: view.scene_id,
            im_id: view.im_id,
            gt_id: view.gt_id,
            bbox,
            gt: (&view.pose).into(),
            pose: None,
            failure: None,
            reason: None,
            metrics: None,
            inliers: None,
            iterations: None,
            mean_confidence: None,
            crop_ms: 0.0,
            network_ms: 0.0,
            pnp_ms: 0.0,
            total_ms: 0.0,
        }
    }
}

/// Turn an estimate into a record (metrics against the ground truth when it has a pose).
pub fn record(
    index: usize,
    view: &BopView,
    obj_id: u32,
    bbox: Option<[f64; 4]>,
    est: &Estimate,
    model: &ObjectModel,
) -> Result<QueryRecord> {
    let t = &est.timings;
    let mut r = QueryRecord {
        crop_ms: t.crop_ms,
        network_ms: t.network_ms,
        pnp_ms: t.pnp_ms,
        total_ms: t.total_ms,
        ..QueryRecord::empty(index, view, obj_id, bbox)
    };
    match &est.result {
        Ok(p) => {
            r.pose = Some((&p.pose).into());
            r.metrics = Some(query_metrics(model, &view.k, &view.pose, &p.pose)?);
            r.inliers = Some(p.inliers);
            r.iterations = Some(p.iterations);
            r.mean_confidence = Some(p.mean_confidence);
        }
        Err(why) => {
            r.failure = Some(why.tag().to_string());
            r.reason = Some(why.to_string());
        }
    }
    Ok(r)
}

fn no_box_record(index: usize, view: &BopView, obj_id: u32, source: &BoxSource) -> QueryRecord {
    let reason = match source {
        BoxSource::Obj => "no bbox_obj for this instance".to_string(),
        BoxSource::Visib => "no bbox_visib for this instance (not visible)".to_string(),
        BoxSource::Detections(p) => format!("no detection in {}", p.display()),
    };
    QueryRecord {
        failure: Some("no_box".into()),
        reason: Some(reason),
        ..QueryRecord::empty(index, view, obj_id, None)
    }
}

// ---------------------------------------------------------------- tables

/// One row of the tables (an object, or the mean over objects).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Object id, or `None` for the mean row.
    pub obj_id: Option<u32>,
    /// `"ADD"`, `"ADD-S"`, or `"mixed"` in the mean row.
    pub metric: String,
    pub queries: usize,
    pub failures: usize,
    /// Percentages.
    pub add_01d: f64,
    pub proj2d_5px: f64,
    pub cm_deg_1: f64,
    pub cm_deg_3: f64,
    pub cm_deg_5: f64,
    /// Rotation error < 10 deg and translation error < 10 cm (the training issue's bar).
    #[serde(default)]
    pub cm_deg_10: f64,
    /// `None` = infinite (over half of the queries failed).
    pub median_rotation_deg: Option<f64>,
    pub median_translation_cm: Option<f64>,
    /// Mean per-query time (crop + network share + PnP), milliseconds.
    pub mean_time_ms: f64,
    pub mean_network_ms: f64,
    pub mean_pnp_ms: f64,
}

/// The paper's tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub objects: Vec<Row>,
    pub mean: Row,
}

fn pct(records: &[&QueryRecord], ok: impl Fn(&QueryMetrics) -> bool) -> f64 {
    if records.is_empty() {
        return 0.0;
    }
    let n = records.iter().filter(|r| r.metrics.as_ref().is_some_and(&ok)).count();
    100.0 * n as f64 / records.len() as f64
}

/// Median with failures as `+inf`; `None` when the median is infinite or there are no records.
fn median(records: &[&QueryRecord], f: impl Fn(&QueryMetrics) -> f64) -> Option<f64> {
    let mut v: Vec<f64> = records
        .iter()
        .map(|r| r.metrics.as_ref().map_or(f64::INFINITY, &f))
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    let med = if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    };
    med.is_finite().then_some(med)
}

fn mean_of(records: &[&QueryRecord], f: impl Fn(&QueryRecord) -> f64) -> f64 {
    if records.is_empty() {
        0.0
    } else {
        records.iter().map(|r| f(r)).sum::<f64>() / records.len() as f64
    }
}

fn row(obj_id: Option<u32>, metric: String, recs: &[&QueryRecord]) -> Row {
    Row {
        obj_id,
        metric,
        queries: recs.len(),
        failures: recs.iter().filter(|r| r.pose.is_none()).count(),
        add_01d: pct(recs, |m| m.add_correct),
        proj2d_5px: pct(recs, |m| m.proj2d_correct),
        cm_deg_1: pct(recs, |m| m.cm_deg[0]),
        cm_deg_3: pct(recs, |m| m.cm_deg[1]),
        cm_deg_5: pct(recs, |m| m.cm_deg[2]),
        cm_deg_10: pct(recs, |m| m.rotation_error_deg < 10.0 && m.translation_error_cm < 10.0),
        median_rotation_deg: median(recs, |m| m.rotation_error_deg),
        median_translation_cm: median(recs, |m| m.translation_error_cm),
        mean_time_ms: mean_of(recs, |r| r.total_ms),
        mean_network_ms: mean_of(recs, |r| r.network_ms),
        mean_pnp_ms: mean_of(recs, |r| r.pnp_ms),
    }
}

/// Tables from records; `symmetric` says which objects use ADD-S.
pub fn summarize(records: &[QueryRecord], symmetric: &BTreeMap<u32, bool>) -> Summary {
    let mut by_obj: BTreeMap<u32, Vec<&QueryRecord>> = BTreeMap::new();
    for r in records {
        by_obj.entry(r.obj_id).or_default().push(r);
    }
    let metric_of = |id: u32| {
        if symmetric.get(&id).copied().unwrap_or(false) {
            "ADD-S"
        } else {
            "ADD"
        }
    };
    let objects: Vec<Row> = by_obj
        .iter()
        .map(|(&id, recs)| row(Some(id), metric_of(id).into(), recs))
        .collect();
    let all: Vec<&QueryRecord> = records.iter().collect();
    let metrics: Vec<&str> = by_obj.keys().map(|&id| metric_of(id)).collect();
    let metric = if metrics.iter().all(|m| *m == "ADD") {
        "ADD"
    } else if metrics.iter().all(|m| *m == "ADD-S") {
        "ADD-S"
    } else {
        "mixed"
    };
    let mut mean = row(None, metric.into(), &all);
    // Accuracies: unweighted mean over objects (SPEC 8).
    if !objects.is_empty() {
        let avg = |f: fn(&Row) -> f64| objects.iter().map(f).sum::<f64>() / objects.len() as f64;
        mean.add_01d = avg(|r| r.add_01d);
        mean.proj2d_5px = avg(|r| r.proj2d_5px);
        mean.cm_deg_1 = avg(|r| r.cm_deg_1);
        mean.cm_deg_3 = avg(|r| r.cm_deg_3);
        mean.cm_deg_5 = avg(|r| r.cm_deg_5);
        mean.cm_deg_10 = avg(|r| r.cm_deg_10);
    }
    Summary { objects, mean }
}

fn opt(v: Option<f64>) -> String {
    v.map_or("inf".into(), |x| format!("{x:.2}"))
}

/// The tables as Markdown.
pub fn markdown(s: &Summary) -> String {
    let mut out = String::from(
        "| object | metric | queries | no pose | ADD(S)-0.1d | Proj2D@5px | 1cm-1deg | 3cm-3deg | 5cm-5deg | med. rot (deg) | med. trans (cm) | ms/query (net, pnp) |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let line = |name: String, r: &Row| {
        format!(
            "| {name} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {:.2} ({:.2}, {:.2}) |\n",
            r.metric,
            r.queries,
            r.failures,
            r.add_01d,
            r.proj2d_5px,
            r.cm_deg_1,
            r.cm_deg_3,
            r.cm_deg_5,
            opt(r.median_rotation_deg),
            opt(r.median_translation_cm),
            r.mean_time_ms,
            r.mean_network_ms,
            r.mean_pnp_ms
        )
    };
    for r in &s.objects {
        out.push_str(&line(format!("{}", r.obj_id.unwrap_or(0)), r));
    }
    out.push_str(&line("**mean**".into(), &s.mean));
    out
}

// ---------------------------------------------------------------- reports

/// What `evaluate` writes: the config, the shard, every record and the tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub config: EvalConfig,
    /// `None` for an unsharded or merged report.
    pub shard: Option<Shard>,
    /// Total queries before sharding.
    pub total_queries: usize,
    /// Which objects use ADD-S.
    pub symmetric: BTreeMap<u32, bool>,
    pub records: Vec<QueryRecord>,
    pub summary: Summary,
    /// Per object: milliseconds to select, crop, render and encode the references.
    pub encode_ms: BTreeMap<u32, f64>,
}

impl EvalReport {
    pub fn load(path: &Path) -> Result<Self> {
        let what = || format!("report {}", path.display());
        let text = std::fs::read_to_string(path).map_err(|e| EstimatorError::Input {
            what: what(),
            message: e.to_string(),
        })?;
        serde_json::from_str(&text).map_err(|e| EstimatorError::Input {
            what: what(),
            message: e.to_string(),
        })
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let what = || format!("report {}", path.display());
        let text = serde_json::to_string_pretty(self).map_err(|e| EstimatorError::Input {
            what: what(),
            message: e.to_string(),
        })?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| DataError::Io {
                    path: dir.to_path_buf(),
                    source: e,
                })
                .context(what)?;
        }
        std::fs::write(path, text).map_err(|e| EstimatorError::Input {
            what: what(),
            message: e.to_string(),
        })
    }
}

/// Combine shard reports (same config, shards `0..n` each once) into the unsharded report.
pub fn merge_reports(parts: Vec<EvalReport>) -> Result<EvalReport> {
    let bad = |m: String| EstimatorError::Input {
        what: "merge".into(),
        message: m,
    };
    let Some(first) = parts.first() else {
        return Err(bad("no reports given".into()));
    };
    let (config, total, symmetric) = (first.config.clone(), first.total_queries, first.symmetric.clone());
    let count = first.shard.map_or(1, |s| s.count);
    let mut seen = vec![false; count];
    let mut records = Vec::new();
    let mut encode_ms = BTreeMap::new();
    for (i, p) in parts.into_iter().enumerate() {
        if p.config != config || p.total_queries != total {
            return Err(bad(format!("report {i} was made with a different configuration")));
        }
        let s = p.shard.unwrap_or(Shard { index: 0, count: 1 });
        if s.count != count || seen[s.index] {
            return Err(bad(format!(
                "report {i}: shard {}/{} repeated or from another split of {count}",
                s.index, s.count
            )));
        }
        seen[s.index] = true;
        records.extend(p.records);
        for (obj, ms) in p.encode_ms {
            *encode_ms.entry(obj).or_insert(0.0f64) += ms;
        }
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(bad(format!("shard {missing}/{count} is missing")));
    }
    records.sort_by_key(|r| r.index);
    if records.len() != total || records.iter().enumerate().any(|(i, r)| r.index != i) {
        return Err(bad(format!(
            "{} records for {total} queries (duplicates or gaps)",
            records.len()
        )));
    }
    let summary = summarize(&records, &symmetric);
    Ok(EvalReport {
        config,
        shard: None,
        total_queries: total,
        symmetric,
        records,
        summary,
        encode_ms,
    })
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
        })
        .ok_or_else(|| super::NoPose::InvalidQuery("no reference views".into()));
    Estimate { crop: None, maps: None, result, timings: Default::default() }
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
    }
}

/// The report must describe what ran: the estimator's options and crop size must be the config's.
fn check_matches(cfg: &EvalConfig, e: &super::Estimator) -> Result<()> {
    let o = e.options();
    let same = o.num_refs == cfg.num_refs
        && o.tau_min == cfg.tau_min
        && o.ransac.threshold_px == cfg.ransac_px
        && o.crop_scale == cfg.crop_scale
        && o.seed == cfg.seed
        && e.img_size() == cfg.img_size;
    if same {
        return Ok(());
    }
    Err(EstimatorError::Input {
        what: "evaluation config".into(),
        message: format!(
            "differs from the estimator: num_refs {} vs {}, tau_min {} vs {}, ransac_px {} vs {}, crop_scale {} vs {}, seed {} vs {}, img_size {} vs {}",
            cfg.num_refs, o.num_refs, cfg.tau_min, o.tau_min, cfg.ransac_px, o.ransac.threshold_px, cfg.crop_scale, o.crop_scale, cfg.seed, o.seed,
            cfg.img_size, e.img_size()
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
    mut progress: impl FnMut(usize, usize),
) -> Result<EvalReport> {
    let estimator = match method {
        Method::Network(e) => Some(e),
        _ => None,
    };
    let ds = BopDataset::open(&cfg.dataset).context(|| format!("dataset {}", cfg.dataset.display()))?;
    let opts = EstimatorOptions {
        num_refs: cfg.num_refs,
        tau_min: cfg.tau_min,
        crop_scale: cfg.crop_scale,
        seed: cfg.seed,
        ransac: crate::geometry::RansacOptions {
            threshold_px: cfg.ransac_px,
            ..estimator.map_or_else(EstimatorOptions::default, |e| e.options().clone()).ransac
        },
        ..estimator.map_or_else(EstimatorOptions::default, |e| e.options().clone())
    };
    opts.validate()?;
    if let Some(e) = estimator {
        check_matches(cfg, e)?;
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
    for p in &plans {
        let info = ds.model_info(p.obj_id).context(|| format!("object {}", p.obj_id))?;
        symmetric.insert(p.obj_id, info.symmetric());
        if p.queries.is_empty() {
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
                encode_ms.insert(p.obj_id, r.encode_ms);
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
        for chunk in p.queries.chunks(opts.query_batch) {
            let mut images = Vec::with_capacity(chunk.len());
            for (j, v) in chunk {
                images.push(load_rgb(&v.rgb_path).context(|| format!("query {j} ({})", v.rgb_path.display()))?);
            }
            let boxes: Vec<Option<[f64; 4]>> = chunk
                .iter()
                .map(|(_, v)| query_box(v, p.obj_id, &cfg.boxes, &dets))
                .collect();
            let with_box: Vec<usize> = (0..chunk.len()).filter(|&i| boxes[i].is_some()).collect();
            let queries: Vec<Query<'_>> = with_box
                .iter()
                .map(|&i| Query {
                    image: &images[i],
                    k: chunk[i].1.k,
                    bbox: boxes[i].unwrap_or_default(),
                })
                .collect();
            let estimates: Vec<Estimate> = match (&refs, estimator) {
                (Some(r), Some(e)) => e.estimate(r, &queries).await?,
                _ if matches!(method, Method::NearestRef) => with_box
                    .iter()
                    .map(|&i| nearest_ref_estimate(&baseline_refs, &proxy, &chunk[i].1.pose))
                    .collect(),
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
                let rec = match &by_slot[slot] {
                    Some(e) => record(*j, v, p.obj_id, boxes[slot], e, &model)?,
                    None => no_box_record(*j, v, p.obj_id, &cfg.boxes),
                };
                records.push(rec);
                progress(records.len(), todo);
            }
        }
    }
    let summary = summarize(&records, &symmetric);
    Ok(EvalReport {
        config: cfg.clone(),
        shard,
        total_queries,
        symmetric,
        records,
        summary,
        encode_ms,
    })
}
