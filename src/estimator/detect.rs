//! Detection from the references: a pose when no box is given.
//!
//! With keypoint localization on ([`KeypointOptions::detect`], SPEC 6.6e)
//! the whole image is first localized against the reference photos'
//! keypoints (then windows of it); a pose there is the detection, and the
//! grid below does not run. Otherwise the network itself is the detector. Square candidate crops on a coarse
//! multi-scale grid over the image go through the packed decoder like
//! queries; a crop that holds the object at about the training scale gets
//! many confident pixels whose coordinates agree on one pose, a crop of
//! background gets the background confidence (`tau` near 1) everywhere. So a
//! candidate's score is the share of its crop that is confident times the
//! share of RANSAC inliers among its sampled points. That score alone does
//! not tell the object from a distractor (every crop in training showed the
//! references' object), so a model with the objectness head (SPEC 5.3b)
//! multiplies it by the crop's mean objectness, and also builds the image's
//! objectness map from every candidate's tokens, whose peak region is one
//! more candidate (a *proposal*): it finds the object where no grid crop is
//! centred on it. The best few (non-overlapping) grid candidates are then
//! re-cropped around the object's box estimated from their maps and pose
//! ([`RecropBox::Blend`]) and scored again (kept x inliers) with the
//! proposals, and the best one is the detection. [`Estimator::detect_report`] also returns every
//! candidate with the [`CandidateFeatures`] a score could use (`evaluate
//! --detect-candidates` keeps them; demo/MODEL.md has what they were
//! measured to separate).
//!
//! Cost: one decoder pass per candidate (the default grid has 78 on a square
//! image, 103 on 4:3; 44 % and 61 % of them at the smallest scale) plus at
//! most `refine x refine_rounds` (10) passes and one per proposal; the
//! references are encoded once. Candidates are batched like queries
//! (`query_batch`).

use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::clock::Clock;
use super::error::input_error;
use super::keypoints::{extract as extract_keypoints, localize_levels, window_levels, KeypointOptions, Keypoints};
use super::options::{json_options, RecropBox};
use super::query::projected_box_in;
use super::{EncodedReferences, Estimate, Estimator, PoseEstimate, Query, Result};
use crate::geometry::{rect_iou, Intrinsics};

/// Candidate grid and refinement.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectOptions {
    /// Candidate crop sides as fractions of the image's shorter side.
    /// Default `[0.9, 0.6, 0.4, 0.27]` (a factor 1.5 apart: an object fits
    /// one of them within the training crops' 1.1-1.4x).
    pub scales: Vec<f64>,
    /// Grid step as a fraction of the crop side. Default 0.5.
    pub stride: f64,
    /// Best (non-overlapping) candidates refined by re-cropping. Default 5.
    pub refine: usize,
    /// Re-crop rounds per refined candidate. Default 2.
    pub refine_rounds: usize,
    /// What a refinement round cuts around; the detection reports that box of
    /// its final estimate. Default [`RecropBox::Blend`] (the footprint's and
    /// the pose's estimates of the object box averaged; measured against
    /// `footprint` and `silhouette` on validation data, demo/MODEL.md).
    pub refine_box: RecropBox,
    /// Candidates overlapping a better one by more than this IoU are not
    /// refined. Default 0.5.
    pub nms_iou: f64,
    /// Boxes read off the objectness map (SPEC 6.6b) estimated beside the
    /// grid's best, when the model has the objectness head. Default 1.
    pub proposals: usize,
    /// Re-crop rounds of a proposal. Default 0: the proposal's own box is
    /// what it reports.
    pub proposal_rounds: usize,
    /// A proposal is the connected region around a peak of the map where
    /// it exceeds this share of the peak. Default 0.5.
    pub proposal_threshold: f64,
    /// The grid's first-stage scores are `kept * inliers *
    /// objectness^objectness_weight` (the candidate box's mean objectness)
    /// when the model has the head; the refined candidates are ranked by
    /// `kept * inliers` (objectness favours crops inside the object there).
    /// Default 1.
    pub objectness_weight: f64,
}

impl Default for DetectOptions {
    fn default() -> Self {
        Self {
            scales: vec![0.9, 0.6, 0.4, 0.27],
            stride: 0.5,
            refine: 5,
            refine_rounds: 2,
            refine_box: RecropBox::Blend,
            nms_iou: 0.5,
            proposals: 1,
            proposal_rounds: 0,
            proposal_threshold: 0.5,
            objectness_weight: 1.0,
        }
    }
}

json_options!(DetectOptions, "detect");

impl DetectOptions {
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &str, msg: String| Err(input_error(format!("detect option {name}"), msg));
        if self.scales.is_empty() || self.scales.iter().any(|s| !(s.is_finite() && *s > 0.0 && *s <= 4.0)) {
            return bad("scales", format!("need at least one scale in (0, 4], got {:?}", self.scales));
        }
        if !(self.stride.is_finite() && self.stride >= 0.05) {
            return bad("stride", format!("must be at least 0.05 of the crop side, got {}", self.stride));
        }
        if !(0.0..=1.0).contains(&self.nms_iou) {
            return bad("nms_iou", format!("must be in [0, 1], got {}", self.nms_iou));
        }
        if !(self.proposal_threshold > 0.0 && self.proposal_threshold < 1.0) {
            return bad("proposal_threshold", format!("must be in (0, 1), got {}", self.proposal_threshold));
        }
        if !(self.objectness_weight.is_finite() && self.objectness_weight >= 0.0) {
            return bad("objectness_weight", format!("must be finite and at least 0, got {}", self.objectness_weight));
        }
        Ok(())
    }
}

/// One detection: the box and the estimate behind it, best first.
#[derive(Clone, Debug)]
pub struct Detection {
    /// The object's box (x, y, w, h): the `refine_box` of the last crop's
    /// estimate ([`footprint_box`](super::footprint_box) or
    /// [`silhouette_box`](super::silhouette_box)), or the candidate's box when
    /// that cannot be formed.
    pub bbox: [f64; 4],
    /// Confident share of the crop x inlier share (0..1); for a detection by
    /// keypoints ([`KeypointOptions::detect`]), the inlier share of its PnP.
    pub score: f64,
    /// The estimate of that crop (its pose, maps and timings; `recrops`
    /// counts the refinement rounds).
    pub estimate: Estimate,
    /// It started from a box of the objectness map (not the grid).
    pub proposal: bool,
}

/// What one candidate crop's estimate says about it: the inputs a candidate
/// score can use (the default score is `kept * inliers`). Kept in the
/// evaluation records (`QueryRecord::candidates`) to tune detection on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CandidateFeatures {
    /// Share of the crop's pixels above `tau_min`.
    pub kept: f64,
    /// RANSAC inliers over the sampled points.
    pub inliers: f64,
    /// Mean confidence of the kept pixels (0 without a pose).
    pub confidence: f64,
    /// The crop's box side (crop side / `crop_scale`) over the image's shorter side.
    pub scale: f64,
    /// Longer side of the object box the estimate points at (`refine_box`)
    /// over the crop's box side; 0 without one.
    pub fit: f64,
    /// Distance between that box's centre and the crop's centre, over the crop's box side.
    pub shift: f64,
    /// Spread of the predicted proxy coordinates over the kept pixels: the
    /// product of the per-axis 5th-95th percentile ranges (0 without a pose).
    pub spread: f64,
    /// Bhattacharyya similarity (0..1) of the RGB histograms (8 levels per
    /// channel) of the central half of the crop's box and of the references' crops.
    pub colour: f64,
    /// Mean objectness of the tokens inside the crop's box ([`box_objectness`];
    /// 0 without the objectness head).
    #[serde(default)]
    pub objectness: f64,
}

/// A scored candidate: the box it was cropped around, or for a refined one
/// the box it reports; `score` is its [`detection_score`].
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub bbox: [f64; 4],
    /// The object box its estimate points at (`refine_box`, what a
    /// refinement round would crop around next); `None` without a pose.
    pub target: Option<[f64; 4]>,
    pub score: f64,
    pub features: CandidateFeatures,
    /// A refined candidate that started from the objectness map.
    pub proposal: bool,
}

/// Everything one detection measured: the detections (as [`Estimator::detect`]
/// returns them), every first-stage candidate and the refined ones.
#[derive(Clone, Debug)]
pub struct DetectReport {
    pub detections: Vec<Detection>,
    /// One per grid box, in [`candidate_boxes`] order.
    pub candidates: Vec<Candidate>,
    /// One per refined candidate, in the order of `detections`.
    pub refined: Vec<Candidate>,
}

const HIST_LEVELS: usize = 8;

/// Adds to `hist` the RGB histogram counts (`HIST_LEVELS` per channel) of the
/// pixels of `img` inside the square of side `side` centred on (cx, cy),
/// clipped to the image.
fn colour_histogram(img: &RgbImage, cx: f64, cy: f64, side: f64, hist: &mut [f64]) {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let x0 = (cx - 0.5 * side).max(0.0).floor() as u32;
    let y0 = (cy - 0.5 * side).max(0.0).floor() as u32;
    let x1 = (cx + 0.5 * side).min(w).ceil() as u32;
    let y1 = (cy + 0.5 * side).min(h).ceil() as u32;
    let bin = |v: u8| v as usize * HIST_LEVELS / 256;
    for y in y0..y1.min(img.height()) {
        for x in x0..x1.min(img.width()) {
            let p = img.get_pixel(x, y).0;
            hist[(bin(p[0]) * HIST_LEVELS + bin(p[1])) * HIST_LEVELS + bin(p[2])] += 1.0;
        }
    }
}

fn normalized(mut hist: Vec<f64>) -> Vec<f64> {
    let total: f64 = hist.iter().sum();
    if total > 0.0 {
        hist.iter_mut().for_each(|v| *v /= total);
    }
    hist
}

/// Bhattacharyya similarity of two normalized histograms (1: the same).
fn bhattacharyya(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x * y).sqrt()).sum::<f64>().min(1.0)
}

/// The references' pooled histogram: the central half of each crop's box.
fn reference_histogram(refs: &EncodedReferences, crop_scale: f64) -> Vec<f64> {
    let mut hist = vec![0.0; HIST_LEVELS.pow(3)];
    for v in &refs.views {
        let n = v.image.width() as f64;
        colour_histogram(&v.image, 0.5 * n, 0.5 * n, 0.5 * n / crop_scale, &mut hist);
    }
    normalized(hist)
}

/// 5th to 95th percentile range of `v` (sorted in place); 0 when empty.
fn percentile_range(v: &mut [f32]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] as f64;
    at(0.95) - at(0.05)
}

/// Square candidate boxes (x, y, w, h) whose estimator crop (`crop_scale` x
/// the box) is one grid cell: per scale, crops of side `scale * min(W, H)`
/// stepped by `stride` of the side, spread evenly to cover the image edge to
/// edge.
pub fn candidate_boxes(width: u32, height: u32, opts: &DetectOptions, crop_scale: f64) -> Vec<[f64; 4]> {
    let mut out = Vec::new();
    for &s in &opts.scales {
        let side = s * width.min(height) as f64;
        let b = side / crop_scale;
        for c in square_grid([0.0, 0.0, width as f64, height as f64], side, opts.stride) {
            let (cx, cy) = (c[0] + 0.5 * side, c[1] + 0.5 * side);
            out.push([cx - 0.5 * b, cy - 0.5 * b, b, b]);
        }
    }
    out
}

/// Squares of `side` over `region` (x, y, w, h), row by row, stepped by at
/// most `stride x side` and spread evenly from edge to edge (one centred
/// square along an extent that `side` covers).
pub(crate) fn square_grid(region: [f64; 4], side: f64, stride: f64) -> Vec<[f64; 4]> {
    let starts = |origin: f64, extent: f64| -> Vec<f64> {
        let room = (extent - side).max(0.0);
        let n = (room / (stride * side)).ceil() as usize + 1;
        (0..n).map(|i| origin + if n == 1 { 0.5 * room } else { room * i as f64 / (n - 1) as f64 }).collect()
    };
    let (xs, ys) = (starts(region[0], region[2]), starts(region[1], region[3]));
    ys.iter().flat_map(|&y| xs.iter().map(move |&x| [x, y, side, side])).collect()
}

/// Intersection over union of two x, y, w, h boxes ([`rect_iou`] of their corners).
pub fn box_iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let rect = |r: &[f64; 4]| [r[0], r[1], r[0] + r[2], r[1] + r[3]];
    rect_iou(rect(a), rect(b))
}

/// (confident share of the crop, inlier share of the sampled points), each
/// at most 1; `None` without a pose.
fn shares(e: &Estimate) -> Option<(f64, f64)> {
    let (Ok(p), Some(c)) = (&e.result, e.crop) else { return None };
    let crop_px = (c.size * c.size).max(1) as f64;
    let kept = p.kept_pixels as f64 / crop_px;
    let inl = if p.sampled_points > 0 { p.inliers as f64 / p.sampled_points as f64 } else { 0.0 };
    Some((kept.min(1.0), inl.min(1.0)))
}

/// A candidate's score: confident share of the crop x inlier share; 0 without a pose.
pub fn detection_score(e: &Estimate) -> f64 {
    shares(e).map_or(0.0, |(kept, inl)| kept * inl)
}

/// Side `G` of a square `G x G` token map; `None` for an empty or non-square one.
fn token_grid(o: &[f32]) -> Option<usize> {
    let g = (o.len() as f64).sqrt().round() as usize;
    (g > 0 && g * g == o.len()).then_some(g)
}

/// Mean objectness of the tokens inside the crop's box (the central
/// `1 / crop_scale` of the crop); `None` without the objectness head.
pub fn box_objectness(e: &Estimate, crop_scale: f64) -> Option<f64> {
    let o = e.maps.as_ref()?.objectness.as_ref()?;
    let g = token_grid(o)?;
    let half = 0.5 / crop_scale.max(1.0);
    let inside = |i: usize| ((i as f64 + 0.5) / g as f64 - 0.5).abs() <= half + 1e-9;
    let (mut sum, mut n) = (0.0, 0usize);
    for r in (0..g).filter(|&r| inside(r)) {
        for c in (0..g).filter(|&c| inside(c)) {
            sum += o[r * g + c] as f64;
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

/// [`detection_score`] weighted by the box's objectness (`objectness_weight`
/// as the exponent) when the estimate has an objectness map.
fn candidate_score(e: &Estimate, opts: &DetectOptions, crop_scale: f64) -> f64 {
    let s = detection_score(e);
    match box_objectness(e, crop_scale) {
        Some(o) if opts.objectness_weight > 0.0 => s * o.max(0.0).powf(opts.objectness_weight),
        _ => s,
    }
}

/// Side of an objectness-map cell in image pixels.
const MAP_CELL: f64 = 4.0;

/// The image's objectness map (SPEC 6.6b): each cell of `MAP_CELL` pixels
/// holds the mean objectness of the candidate tokens whose patch covers it
/// (0 where none does). `None` when no estimate has an objectness map.
pub fn objectness_map(width: u32, height: u32, estimates: &[Estimate]) -> Option<ObjectnessMap> {
    let (mw, mh) = ((width as f64 / MAP_CELL).ceil() as usize, (height as f64 / MAP_CELL).ceil() as usize);
    let mut acc = vec![0.0f64; mw * mh];
    let mut cnt = vec![0u32; mw * mh];
    let mut any = false;
    for e in estimates {
        let (Some(c), Some(o)) = (e.crop, e.maps.as_ref().and_then(|m| m.objectness.as_ref())) else { continue };
        let Some(g) = token_grid(o) else { continue };
        any = true;
        let step = c.crop.side / g as f64;
        let cells = |start: f64, i: usize, limit: usize| {
            let a = ((start + i as f64 * step) / MAP_CELL).floor().max(0.0) as usize;
            let b = (((start + (i + 1) as f64 * step) / MAP_CELL).ceil().max(0.0) as usize).min(limit);
            a..b
        };
        for r in 0..g {
            for col in 0..g {
                let p = o[r * g + col] as f64;
                for y in cells(c.crop.y0, r, mh) {
                    for x in cells(c.crop.x0, col, mw) {
                        acc[y * mw + x] += p;
                        cnt[y * mw + x] += 1;
                    }
                }
            }
        }
    }
    any.then(|| ObjectnessMap {
        width: mw,
        height: mh,
        cell: MAP_CELL,
        values: acc.iter().zip(&cnt).map(|(a, &n)| if n > 0 { (a / n as f64) as f32 } else { 0.0 }).collect(),
    })
}

/// Where the objectness head says the object is, over a whole image.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectnessMap {
    pub width: usize,
    pub height: usize,
    /// Side of a cell in image pixels.
    pub cell: f64,
    /// Row-major mean objectness per cell (0..1).
    pub values: Vec<f32>,
}

impl ObjectnessMap {
    /// Up to `count` boxes (x, y, w, h in image pixels), strongest first: the
    /// bounding box of the 4-connected cells above `threshold` x the peak
    /// around each peak; each region is cleared before the next peak.
    pub fn proposals(&self, count: usize, threshold: f64) -> Vec<[f64; 4]> {
        let mut v = self.values.clone();
        let mut out = Vec::new();
        while out.len() < count {
            let Some((peak, &max)) = v.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) else { break };
            if max <= 0.0 {
                break;
            }
            let cut = (threshold * max as f64) as f32;
            let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
            let mut stack = vec![peak];
            v[peak] = 0.0;
            while let Some(i) = stack.pop() {
                let (x, y) = (i % self.width, i / self.width);
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                let mut visit = |j: usize| {
                    if v[j] > cut {
                        v[j] = 0.0;
                        stack.push(j);
                    }
                };
                if x > 0 {
                    visit(i - 1);
                }
                if x + 1 < self.width {
                    visit(i + 1);
                }
                if y > 0 {
                    visit(i - self.width);
                }
                if y + 1 < self.height {
                    visit(i + self.width);
                }
            }
            let c = self.cell;
            out.push([x0 as f64 * c, y0 as f64 * c, (x1 - x0 + 1) as f64 * c, (y1 - y0 + 1) as f64 * c]);
        }
        out
    }
}

impl Estimator {
    /// The [`CandidateFeatures`] of an estimate of `image` (`target`: the
    /// box it points at, `ref_hist`: [`reference_histogram`]).
    fn candidate_features(
        &self,
        image: &RgbImage,
        e: &Estimate,
        target: Option<[f64; 4]>,
        ref_hist: &[f64],
    ) -> CandidateFeatures {
        let Some(c) = e.crop else { return CandidateFeatures::default() };
        let side = c.crop.side / self.options().crop_scale;
        let (cx, cy) = (c.crop.x0 + 0.5 * c.crop.side, c.crop.y0 + 0.5 * c.crop.side);
        let mut hist = vec![0.0; HIST_LEVELS.pow(3)];
        colour_histogram(image, cx, cy, 0.5 * side, &mut hist);
        let hist = normalized(hist);
        let mut f = CandidateFeatures {
            scale: side / image.width().min(image.height()).max(1) as f64,
            colour: bhattacharyya(&hist, ref_hist),
            objectness: box_objectness(e, self.options().crop_scale).unwrap_or(0.0),
            ..CandidateFeatures::default()
        };
        if let (Some((kept, inl)), Ok(p)) = (shares(e), &e.result) {
            (f.kept, f.inliers, f.confidence) = (kept, inl, p.mean_confidence);
        }
        if let Some(b) = target {
            f.fit = b[2].max(b[3]) / side;
            f.shift = (b[0] + 0.5 * b[2] - cx).hypot(b[1] + 0.5 * b[3] - cy) / side;
        }
        if let (Some(m), Ok(_)) = (&e.maps, &e.result) {
            let n2 = m.size * m.size;
            let tau = self.options().tau_min;
            let kept: Vec<usize> = (0..n2.min(m.conf.len())).filter(|&i| m.conf[i] > tau).collect();
            if m.coords.len() == 3 * n2 && !kept.is_empty() {
                f.spread = (0..3)
                    .map(|a| percentile_range(&mut kept.iter().map(|&i| m.coords[a * n2 + i]).collect::<Vec<_>>()))
                    .product();
            }
        }
        f
    }

    /// Find the object of `refs` in `image` without a box: the ranked
    /// detections (at most `opts.refine`, best first; empty when no candidate
    /// gives a pose). The best one's estimate is the pose. A detection by
    /// keypoints (module doc) is the only one returned.
    pub async fn detect(
        &self,
        refs: &EncodedReferences,
        image: &RgbImage,
        k: Intrinsics,
        opts: &DetectOptions,
    ) -> Result<Vec<Detection>> {
        let search = self.search(refs, image, k, opts).await?;
        Ok(search.refined.into_iter().map(|(d, _)| d).collect())
    }

    /// [`detect`](Self::detect) with every candidate's score and
    /// [`CandidateFeatures`] (the evaluation keeps them to tune detection on).
    pub async fn detect_report(
        &self,
        refs: &EncodedReferences,
        image: &RgbImage,
        k: Intrinsics,
        opts: &DetectOptions,
    ) -> Result<DetectReport> {
        let search = self.search(refs, image, k, opts).await?;
        let ref_hist = reference_histogram(refs, self.options().crop_scale);
        let candidate = |bbox: [f64; 4], target: Option<[f64; 4]>, score: f64, e: &Estimate| Candidate {
            bbox,
            target,
            score,
            features: self.candidate_features(image, e, target, &ref_hist),
            proposal: false,
        };
        let candidates = (search.boxes.iter().zip(&search.first).zip(&search.scores))
            .map(|((&bbox, e), &score)| candidate(bbox, self.next_box(refs, &k, e, opts.refine_box), score, e))
            .collect();
        let (detections, refined) = search
            .refined
            .into_iter()
            .map(|(d, target)| {
                let c = Candidate { proposal: d.proposal, ..candidate(d.bbox, target, d.score, &d.estimate) };
                (d, c)
            })
            .unzip();
        Ok(DetectReport { detections, candidates, refined })
    }

    /// The grid's first stage and the refinement of its best candidates
    /// (best first, each with the `refine_box` box of its last estimate).
    async fn search(
        &self,
        refs: &EncodedReferences,
        image: &RgbImage,
        k: Intrinsics,
        opts: &DetectOptions,
    ) -> Result<Search> {
        opts.validate()?;
        if image.width() == 0 || image.height() == 0 {
            return Err(input_error("detect image", "the image is empty"));
        }
        if let Some(found) = self.keypoint_detection(refs, image, k).await? {
            let refined = vec![found];
            return Ok(Search { boxes: Vec::new(), first: Vec::new(), scores: Vec::new(), refined });
        }
        let crop_scale = self.options().crop_scale;
        let boxes = candidate_boxes(image.width(), image.height(), opts, crop_scale);
        let queries: Vec<Query<'_>> = boxes.iter().map(|&bbox| Query { image, k, bbox }).collect();
        let first = self.estimate_crops(refs, &queries).await?;
        let scores: Vec<f64> = first.iter().map(|e| candidate_score(e, opts, crop_scale)).collect();
        let mut order: Vec<usize> = (0..first.len()).filter(|&i| scores[i] > 0.0).collect();
        order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
        // Non-maximum suppression on the candidate boxes.
        let mut keep: Vec<usize> = Vec::new();
        for i in order {
            if keep.len() >= opts.refine.max(1) {
                break;
            }
            if keep.iter().all(|&j| box_iou(&boxes[i], &boxes[j]) <= opts.nms_iou) {
                keep.push(i);
            }
        }
        let refine_q: Vec<Query<'_>> = keep.iter().map(|&i| queries[i]).collect();
        let mut refined: Vec<Estimate> = keep.iter().map(|&i| first[i].clone()).collect();
        self.recrop(refs, &refine_q, &mut refined, opts.refine_rounds, opts.refine_box).await?;
        let mut origin: Vec<([f64; 4], bool)> = keep.iter().map(|&i| (boxes[i], false)).collect();
        // The objectness map's proposals: one pass each, then their own rounds.
        let proposals = match objectness_map(image.width(), image.height(), &first) {
            Some(map) if opts.proposals > 0 => map.proposals(opts.proposals, opts.proposal_threshold),
            _ => Vec::new(),
        };
        if !proposals.is_empty() {
            let pq: Vec<Query<'_>> = proposals.iter().map(|&bbox| Query { image, k, bbox }).collect();
            let mut pe = self.estimate_crops(refs, &pq).await?;
            self.recrop(refs, &pq, &mut pe, opts.proposal_rounds, opts.refine_box).await?;
            refined.extend(pe);
            origin.extend(proposals.iter().map(|&b| (b, true)));
        }
        let mut refined: Vec<(Detection, Option<[f64; 4]>)> = refined
            .into_iter()
            .zip(&origin)
            .map(|(estimate, &(from, proposal))| {
                let target = self.next_box(refs, &k, &estimate, opts.refine_box);
                // An unrefined proposal reports the map's box; everything else
                // the box its last estimate points at.
                let bbox = if proposal && estimate.recrops == 0 { Some(from) } else { target }.unwrap_or(from);
                (Detection { bbox, score: detection_score(&estimate), estimate, proposal }, target)
            })
            .collect();
        refined.sort_by(|a, b| b.0.score.total_cmp(&a.0.score));
        Ok(Search { boxes, first, scores, refined })
    }
}

impl Estimator {
    /// Detection by keypoint localization ([`KeypointOptions::detect`]): the
    /// whole image, then its windows ([`KeypointOptions::window_scales`]),
    /// localized against the references' keypoints; with a pose, its
    /// projected proxy box (clipped to the image) is estimated as a given box
    /// would be (`estimate`: the network, then the keypoint pass in its
    /// crop), and when that crop's own localization fails the whole image's
    /// pose is kept. `None` when it is off or finds no pose.
    async fn keypoint_detection(
        &self,
        refs: &EncodedReferences,
        image: &RgbImage,
        k: Intrinsics,
    ) -> Result<Option<(Detection, Option<[f64; 4]>)>> {
        let opts = &self.options().keypoints;
        if !opts.enabled.may_run() || !opts.detect || refs.keypoints.len() < 2 {
            return Ok(None);
        }
        let clock = Clock::start();
        let (w, h) = (image.width() as f64, image.height() as f64);
        let whole =
            KeypointOptions { max_side: opts.detect_side, max_keypoints: opts.detect_keypoints, ..opts.clone() };
        let points = extract_keypoints(image, [0.0, 0.0, w, h], &whole);
        let levels = window_levels([0.0, 0.0, w, h], &opts.window_scales);
        let seed = self.options().seed;
        let localize = |points: &Keypoints| {
            localize_levels(points, &k, &refs.keypoints, &refs.keypoint_pairs, &levels, opts, seed)
        };
        let mut found = localize(&points);
        if found.is_none() && opts.detect_upscale > 1.0 {
            // The first pass's scale times the factor: `max_side` and
            // `min_side` both at the resulting longer side give exactly it.
            let (f, first) = (opts.detect_upscale, whole.scale_for(w.max(h)));
            let side = (w.max(h) * first * f).round() as u32;
            let finer = KeypointOptions {
                max_side: side,
                min_side: side,
                max_upscale: f * first,
                max_keypoints: (opts.detect_keypoints as f64 * f * f).round() as usize,
                ..opts.clone()
            };
            found = localize(&extract_keypoints(image, [0.0, 0.0, w, h], &finer));
        }
        let Some(found) = found else {
            return Ok(None);
        };
        let Some(bbox) = projected_box_in(&k, &found.pose, &refs.proxy, image) else {
            return Ok(None);
        };
        let ms = clock.ms();
        let mut estimate = self.estimate(refs, &[Query { image, k, bbox }]).await?.remove(0);
        estimate.timings.pnp_ms += ms;
        estimate.timings.total_ms += ms;
        let score = found.inliers as f64 / found.pairs.max(1) as f64;
        match &mut estimate.result {
            Ok(p) if p.keypoints.is_some() => {}
            Ok(p) => {
                p.pose = found.pose;
                p.keypoints = Some(found);
            }
            Err(_) => {
                estimate.result = Ok(PoseEstimate {
                    pose: found.pose,
                    inliers: 0,
                    iterations: 0,
                    kept_pixels: 0,
                    sampled_points: 0,
                    mean_confidence: 0.0,
                    keypoints: Some(found),
                })
            }
        }
        let target = estimate.pose().and_then(|p| projected_box_in(&k, p, &refs.proxy, image));
        let detection = Detection { bbox: target.unwrap_or(bbox), score, estimate, proposal: false };
        Ok(Some((detection, target)))
    }
}

/// What `Estimator::search` measured: the grid boxes with their estimates
/// and scores, and the refined detections (best first) with the box each
/// one's last estimate points at.
struct Search {
    boxes: Vec<[f64; 4]>,
    first: Vec<Estimate>,
    scores: Vec<f64>,
    refined: Vec<(Detection, Option<[f64; 4]>)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candidates_cover_the_image_at_every_scale() {
        let o = DetectOptions::default();
        let c = candidate_boxes(640, 480, &o, 1.2);
        // Per scale: crops of side s * 480 stepped by half a side, edge to edge.
        let mut n = 0;
        for &s in &o.scales {
            let side = s * 480.0;
            let per = |ext: f64| ((ext - side).max(0.0) / (0.5 * side)).ceil() as usize + 1;
            n += per(640.0) * per(480.0);
        }
        assert_eq!(c.len(), n);
        for b in &c {
            // The estimator's crop of the box (1.2 x its side, same centre) stays in the image.
            let (cx, cy, side) = (b[0] + 0.5 * b[2], b[1] + 0.5 * b[3], 1.2 * b[2]);
            assert!(cx - 0.5 * side > -1e-9 && cx + 0.5 * side < 640.0 + 1e-9, "{b:?}");
            assert!(cy - 0.5 * side > -1e-9 && cy + 0.5 * side < 480.0 + 1e-9, "{b:?}");
        }
        // The image corners are inside some smallest-scale crop.
        let small = 0.27 * 480.0 / 1.2;
        assert!(c.iter().any(|b| (b[2] - small).abs() < 1e-9 && b[0] < 20.0 && b[1] < 20.0));
        assert!(c.iter().any(|b| (b[2] - small).abs() < 1e-9 && b[0] + b[2] > 620.0 && b[1] + b[3] > 460.0));
    }

    /// A 40 px crop at (x0, y0) of a 4 x 4 token map with objectness `v` on
    /// `hot` tokens and 0.1 elsewhere.
    fn token_estimate(x0: f64, y0: f64, hot: &[usize], v: f32) -> Estimate {
        let mut o = vec![0.1f32; 16];
        hot.iter().for_each(|&i| o[i] = v);
        let crop = crate::geometry::CropBox { x0, y0, side: 40.0 };
        let k = Intrinsics { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0 };
        let mut e = Estimate::invalid(super::super::NoPose::InvalidQuery("test".into()), 0.0);
        e.crop = Some(super::super::QueryCrop { crop, k, size: 8 });
        e.maps = Some(super::super::Maps { size: 8, coords: vec![0.0; 192], conf: vec![0.0; 64], objectness: Some(o) });
        e
    }

    #[test]
    fn objectness_map_and_its_proposals() {
        // Two crops side by side; the first has the object on its tokens (1, 1)
        // and (1, 2) (pixels 10-30 wide, 10-20 high), the second a weaker one
        // on (2, 3) (pixels 70-80, 20-30). Cells under two tokens average them.
        let a = token_estimate(0.0, 0.0, &[5, 6], 0.9);
        let b = token_estimate(40.0, 0.0, &[11], 0.8);
        let map = objectness_map(80, 40, &[a.clone(), b]).unwrap();
        assert_eq!((map.width, map.height, map.cell), (20, 10, 4.0));
        assert!((map.values[3 * 20 + 3] - 0.9).abs() < 1e-6, "a cell under token (1, 1)");
        assert!((map.values[0] - 0.1).abs() < 1e-6);
        let p = map.proposals(3, 0.5);
        // Strongest first, each region (cells above half its peak, the
        // half-covered border cells at 0.5 included) cleared before the next;
        // the third is what is left of the first crop's border.
        assert_eq!(p[0], [8.0, 8.0, 24.0, 12.0], "{p:?}");
        assert_eq!(p[1], [68.0, 20.0, 12.0, 12.0], "{p:?}");
        assert_eq!(p.len(), 3);
        // A low threshold joins the background to the region.
        assert_eq!(map.proposals(1, 0.05)[0], [0.0, 0.0, 80.0, 40.0]);
        // Box objectness: the tokens whose centre is in the central 1 / crop_scale
        // of the crop: all 16 at 1.2 on this coarse grid, the middle 2 x 2 at 2.
        assert!((box_objectness(&a, 1.2).unwrap() - (2.0 * 0.9 + 14.0 * 0.1) / 16.0).abs() < 1e-6);
        assert!((box_objectness(&a, 2.0).unwrap() - (0.9 + 0.9 + 0.1 + 0.1) / 4.0).abs() < 1e-6);
        // Without the head there is no map and the score is the plain one.
        let mut plain = a.clone();
        plain.maps.as_mut().unwrap().objectness = None;
        assert!(objectness_map(80, 40, &[plain.clone()]).is_none() && box_objectness(&plain, 1.2).is_none());
        assert_eq!(candidate_score(&plain, &DetectOptions::default(), 1.2), 0.0);
    }

    #[test]
    fn colour_histograms_and_percentile_ranges() {
        // Left half red, right half blue: the box over the left half sees only red.
        let img =
            RgbImage::from_fn(40, 20, |x, _| if x < 20 { image::Rgb([250, 0, 0]) } else { image::Rgb([0, 0, 250]) });
        let mut h = vec![0.0; HIST_LEVELS.pow(3)];
        colour_histogram(&img, 10.0, 10.0, 20.0, &mut h);
        let red = (7 * HIST_LEVELS) * HIST_LEVELS;
        assert_eq!(h[red], 400.0);
        assert_eq!(h.iter().sum::<f64>(), 400.0);
        // Clipped to the image: a box hanging over the right edge counts the blue pixels inside.
        let mut b = vec![0.0; HIST_LEVELS.pow(3)];
        colour_histogram(&img, 40.0, 10.0, 20.0, &mut b);
        assert_eq!(b[7], 200.0);
        assert_eq!(b.iter().sum::<f64>(), 200.0);
        let (h, b) = (normalized(h), normalized(b));
        assert!((bhattacharyya(&h, &h) - 1.0).abs() < 1e-12 && bhattacharyya(&h, &b) == 0.0);
        let mut v: Vec<f32> = (0..101).rev().map(|i| i as f32 / 100.0).collect();
        assert!((percentile_range(&mut v) - 0.9).abs() < 1e-6);
        assert_eq!(percentile_range(&mut []), 0.0);
    }

    #[test]
    fn iou_and_option_errors() {
        assert_eq!(box_iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 1.0, 2.0, 2.0]), 1.0 / 7.0);
        assert_eq!(box_iou(&[0.0, 0.0, 1.0, 1.0], &[5.0, 5.0, 1.0, 1.0]), 0.0);
        let e = DetectOptions::from_json(r#"{"scales": []}"#).unwrap_err().to_string();
        assert!(e.contains("detect option scales"), "{e}");
        let e = DetectOptions::from_json(r#"{"strid": 0.5}"#).unwrap_err().to_string();
        assert!(e.contains("unknown field `strid`"), "{e}");
        assert_eq!(DetectOptions::from_json("{}").unwrap(), DetectOptions::default());
    }
}
