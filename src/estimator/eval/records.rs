//! Per-query metrics (ADD, ADD-S, Proj2D, n cm - n deg) and the records the
//! report stores.

use super::*;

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
        Ok(ObjectModel { obj_id, index, diameter: info.diameter, symmetric: info.symmetric() })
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
        PoseJson { r: p.r_row_major(), t: p.t.to_array() }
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
    /// The query image's intrinsics (`scene_camera.json`), as used for the crop and the metrics.
    pub k: Intrinsics,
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
    /// PnP inliers of keypoint localization when its pose is the estimate
    /// (`EstimatorOptions::keypoints`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keypoint_inliers: Option<usize>,
    /// [`KeypointPose::view_angle_deg`](crate::estimator::KeypointPose::view_angle_deg) of that pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keypoint_view_angle_deg: Option<f64>,
    /// [`KeypointPose::orientation_error_deg`](crate::estimator::KeypointPose::orientation_error_deg) of that pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keypoint_orientation_error_deg: Option<f64>,
    /// Re-cropping rounds behind the estimate (`Estimate::recrops`).
    #[serde(default)]
    pub recrops: usize,
    /// The crop behind the estimate, `[x0, y0, side]` in image pixels (after
    /// any re-cropping; `None` when the query could not be cropped).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crop: Option<[f64; 3]>,
    /// With detection ([`BoxSource::Detect`]): IoU of the detected box with
    /// `bbox_obj`; `None` otherwise or when nothing was detected.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detect_iou: Option<f64>,
    /// With detection: every first-stage candidate, then the refined ones
    /// (`refined: true`), with their IoU with `bbox_obj`, score and
    /// features (to tune the detector on).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub candidates: Vec<CandidateRecord>,
    pub crop_ms: f64,
    pub network_ms: f64,
    pub pnp_ms: f64,
    pub total_ms: f64,
}

/// One detection candidate of a query ([`crate::estimator::Candidate`] with its IoU).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateRecord {
    pub refined: bool,
    pub bbox: [f64; 4],
    /// IoU of `bbox` with `bbox_obj` (`None` without one).
    pub iou: Option<f64>,
    /// IoU of the box its estimate points at (`Candidate::target`) with `bbox_obj`.
    pub target_iou: Option<f64>,
    pub score: f64,
    pub features: crate::estimator::CandidateFeatures,
    /// A refined candidate that started from the objectness map's proposal.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub proposal: bool,
    /// A refined candidate's pose scored against the ground truth (`None`
    /// for grid candidates and without a pose), so that another pick among
    /// the refined ones can be measured offline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<QueryMetrics>,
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
            k: view.k,
            gt: (&view.pose).into(),
            pose: None,
            failure: None,
            reason: None,
            metrics: None,
            inliers: None,
            iterations: None,
            mean_confidence: None,
            keypoint_inliers: None,
            keypoint_view_angle_deg: None,
            keypoint_orientation_error_deg: None,
            recrops: 0,
            crop: None,
            detect_iou: None,
            candidates: Vec::new(),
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
        recrops: est.recrops,
        crop: est.crop.map(|c| [c.crop.x0, c.crop.y0, c.crop.side]),
        ..QueryRecord::empty(index, view, obj_id, bbox)
    };
    match &est.result {
        Ok(p) => {
            r.pose = Some((&p.pose).into());
            r.metrics = Some(query_metrics(model, &view.k, &view.pose, &p.pose)?);
            r.inliers = Some(p.inliers);
            r.iterations = Some(p.iterations);
            r.mean_confidence = Some(p.mean_confidence);
            r.keypoint_inliers = p.keypoints.as_ref().map(|k| k.inliers);
            r.keypoint_view_angle_deg = p.keypoints.as_ref().map(|k| k.view_angle_deg);
            r.keypoint_orientation_error_deg = p.keypoints.as_ref().map(|k| k.orientation_error_deg);
        }
        Err(why) => {
            r.failure = Some(why.tag().to_string());
            r.reason = Some(why.to_string());
        }
    }
    Ok(r)
}

/// The records of a detection's candidates: every grid candidate, then the
/// refined ones (best first) with their poses' metrics.
pub fn candidate_records(
    report: &crate::estimator::DetectReport,
    view: &BopView,
    model: &ObjectModel,
) -> Result<Vec<CandidateRecord>> {
    let gt = view.bbox_obj;
    let rec = |refined: bool, c: &crate::estimator::Candidate| CandidateRecord {
        refined,
        bbox: c.bbox,
        iou: gt.map(|g| crate::estimator::box_iou(&c.bbox, &g)),
        target_iou: gt.zip(c.target).map(|(g, t)| crate::estimator::box_iou(&t, &g)),
        score: c.score,
        features: c.features,
        proposal: c.proposal,
        metrics: None,
    };
    let mut out: Vec<CandidateRecord> = report.candidates.iter().map(|c| rec(false, c)).collect();
    // `refined` and `detections` are in the same order.
    for (c, d) in report.refined.iter().zip(&report.detections) {
        let metrics = match &d.estimate.result {
            Ok(p) => Some(query_metrics(model, &view.k, &view.pose, &p.pose)?),
            Err(_) => None,
        };
        out.push(CandidateRecord { metrics, ..rec(true, c) });
    }
    Ok(out)
}

pub(super) fn no_box_record(index: usize, view: &BopView, obj_id: u32, source: &BoxSource) -> QueryRecord {
    let reason = match source {
        BoxSource::Obj | BoxSource::Jittered { .. } => "no bbox_obj for this instance".to_string(),
        BoxSource::Visib => "no bbox_visib for this instance (not visible)".to_string(),
        BoxSource::Detections(p) => format!("no detection in {}", p.display()),
        BoxSource::Detect(_) => "no bbox_obj for this instance (detection is scored against it)".to_string(),
    };
    QueryRecord {
        failure: Some("no_box".into()),
        reason: Some(reason),
        ..QueryRecord::empty(index, view, obj_id, None)
    }
}

/// Detection rate of a report: (queries whose detected box has IoU >= 0.5
/// with `bbox_obj`, queries evaluated with detection); `None` without detection.
pub fn detection_rate(records: &[QueryRecord], detect: bool) -> Option<(usize, usize)> {
    detect.then(|| {
        let hit = records.iter().filter(|r| r.detect_iou.is_some_and(|x| x >= 0.5)).count();
        (hit, records.iter().filter(|r| r.failure.as_deref() != Some("no_box")).count())
    })
}
