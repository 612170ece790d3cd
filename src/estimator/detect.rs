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
//! again, and the best one is the detection.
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

/// A candidate's score: confident share of the crop x inlier share; 0 without a pose.
pub fn detection_score(e: &Estimate) -> f64 {
    let (Ok(p), Some(c)) = (&e.result, e.crop) else { return 0.0 };
    let crop_px = (c.size * c.size).max(1) as f64;
    let kept = p.kept_pixels as f64 / crop_px;
    let inl = if p.sampled_points > 0 { p.inliers as f64 / p.sampled_points as f64 } else { 0.0 };
    kept.min(1.0) * inl.min(1.0)
}

impl Estimator {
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
        let mut out: Vec<Detection> = refined
            .into_iter()
            .zip(&keep)
            .map(|(estimate, &i)| {
                let bbox = self.next_box(refs, &k, &estimate, opts.refine_box).unwrap_or(boxes[i]);
                Detection { bbox, score: detection_score(&estimate), estimate }
            })
            .collect();
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        Ok(out)
    }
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
