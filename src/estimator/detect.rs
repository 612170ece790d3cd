//! Detection from the references: a pose when no box is given.
//!
//! The network itself is the detector. Square candidate crops on a coarse
//! multi-scale grid over the image go through the packed decoder like
//! queries; a crop that holds the object at about the training scale gets
//! many confident pixels whose coordinates agree on one pose, a crop of
//! background gets the background confidence (`tau` near 1) everywhere. So a
//! candidate's score is the share of its crop that is confident times the
//! share of RANSAC inliers among its sampled points. The best few
//! (non-overlapping) candidates are then re-cropped around the object's box
//! estimated from their maps and pose ([`RecropBox::Blend`]) and scored
//! again, and the best one is the detection. [`Estimator::detect_report`]
//! also returns every candidate with the [`CandidateFeatures`] a score could
//! use (`evaluate --detect-candidates` keeps them; demo/MODEL.md has what
//! they were measured to separate).
//!
//! Cost: one decoder pass per candidate (the default grid has 78 on a square
//! image, 103 on 4:3; 44 % and 61 % of them at the smallest scale) plus at
//! most `refine x refine_rounds` (10) passes; the references are encoded once.
//! Candidates are batched like queries (`query_batch`).

use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::error::input_error;
use super::options::{json_options, RecropBox};
use super::{EncodedReferences, Estimate, Estimator, Query, Result};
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
    /// Confident share of the crop x inlier share (0..1).
    pub score: f64,
    /// The estimate of that crop (its pose, maps and timings; `recrops`
    /// counts the refinement rounds).
    pub estimate: Estimate,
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
    let (w, h) = (width as f64, height as f64);
    let mut out = Vec::new();
    for &s in &opts.scales {
        let side = s * w.min(h);
        let starts = |extent: f64| -> Vec<f64> {
            let room = (extent - side).max(0.0);
            let n = (room / (opts.stride * side)).ceil() as usize + 1;
            (0..n).map(|i| if n == 1 { 0.5 * room } else { room * i as f64 / (n - 1) as f64 }).collect()
        };
        let b = side / crop_scale;
        for y in starts(h) {
            for x in starts(w) {
                let (cx, cy) = (x + 0.5 * side, y + 0.5 * side);
                out.push([cx - 0.5 * b, cy - 0.5 * b, b, b]);
            }
        }
    }
    out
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
    /// gives a pose). The best one's estimate is the pose.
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
        };
        let candidates = (search.boxes.iter().zip(&search.first).zip(&search.scores))
            .map(|((&bbox, e), &score)| candidate(bbox, self.next_box(refs, &k, e, opts.refine_box), score, e))
            .collect();
        let (detections, refined) = search
            .refined
            .into_iter()
            .map(|(d, target)| {
                let c = candidate(d.bbox, target, d.score, &d.estimate);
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
        let boxes = candidate_boxes(image.width(), image.height(), opts, self.options().crop_scale);
        let queries: Vec<Query<'_>> = boxes.iter().map(|&bbox| Query { image, k, bbox }).collect();
        let first = self.estimate_crops(refs, &queries).await?;
        let scores: Vec<f64> = first.iter().map(detection_score).collect();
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
        let mut refined: Vec<(Detection, Option<[f64; 4]>)> = refined
            .into_iter()
            .zip(&keep)
            .map(|(estimate, &i)| {
                let target = self.next_box(refs, &k, &estimate, opts.refine_box);
                let bbox = target.unwrap_or(boxes[i]);
                (Detection { bbox, score: detection_score(&estimate), estimate }, target)
            })
            .collect();
        refined.sort_by(|a, b| b.0.score.total_cmp(&a.0.score));
        Ok(Search { boxes, first, scores, refined })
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
