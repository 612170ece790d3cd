//! Queries, their crops (SPEC 3) and the per-query outcome.

use image::RgbImage;

use super::error::NoPose;
use crate::geometry::{crop_image, normalize_chw, projected_proxy_rect, CropBox, Intrinsics, Pose, ProxyBox};

/// One query: the full image, its intrinsics and a 2D box of the object.
#[derive(Clone, Copy, Debug)]
pub struct Query<'a> {
    pub image: &'a RgbImage,
    pub k: Intrinsics,
    /// x, y, w, h in pixels (edge coordinates, as BOP's `bbox_obj`).
    pub bbox: [f64; 4],
}

/// The query crop and its camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QueryCrop {
    pub crop: CropBox,
    /// The crop camera `K'` (SPEC 3).
    pub k: Intrinsics,
    /// Crop side in pixels (the network's `img_size`).
    pub size: usize,
}

/// Per-pixel maps of one query crop.
#[derive(Clone, Debug, PartialEq)]
pub struct Maps {
    pub size: usize,
    /// Normalized proxy coordinates, `[3, N, N]`.
    pub coords: Vec<f32>,
    /// Confidence `tau`, `[N, N]`.
    pub conf: Vec<f32>,
    /// Objectness probability per token, `[G, G]` row-major, when the model
    /// has the head (SPEC 5.3b); detection uses it.
    pub objectness: Option<Vec<f32>>,
}

impl Maps {
    pub(crate) fn check(&self) -> std::result::Result<(), NoPose> {
        let n2 = self.size * self.size;
        if self.size == 0 || self.coords.len() != 3 * n2 || self.conf.len() != n2 {
            return Err(NoPose::InvalidQuery(format!(
                "maps of size {}: expected {} coordinates and {} confidences, got {} and {}",
                self.size,
                3 * n2,
                n2,
                self.coords.len(),
                self.conf.len()
            )));
        }
        Ok(())
    }
}

/// A solved pose with its diagnostics.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEstimate {
    /// Object-to-camera pose in the full-image camera, metres.
    pub pose: Pose,
    /// RANSAC inliers among the sampled points.
    pub inliers: usize,
    /// RANSAC iterations used.
    pub iterations: usize,
    /// Pixels above `tau_min`.
    pub kept_pixels: usize,
    /// Points handed to PnP (`min(kept, max_points)`).
    pub sampled_points: usize,
    /// Mean confidence of the kept pixels.
    pub mean_confidence: f64,
    /// Set when keypoint localization ([`EstimatorOptions::keypoints`](super::EstimatorOptions::keypoints))
    /// replaced the network's pose with its own; the other fields stay the
    /// network's.
    pub keypoints: Option<super::KeypointPose>,
}

/// Wall times of one query, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    pub crop_ms: f64,
    /// This query's share of its packed network batch (batch time / batch size).
    pub network_ms: f64,
    pub pnp_ms: f64,
    pub total_ms: f64,
}

/// The outcome for one query.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// `None` only when the query could not be cropped.
    pub crop: Option<QueryCrop>,
    /// `None` only when the query could not be cropped.
    pub maps: Option<Maps>,
    pub result: std::result::Result<PoseEstimate, NoPose>,
    /// Wall times, summed over the re-cropping rounds.
    pub timings: Timings,
    /// Re-cropping rounds that gave this result (0: the crop of the given box;
    /// [`EstimatorOptions::recrop_rounds`](super::EstimatorOptions::recrop_rounds)).
    pub recrops: usize,
    /// The references of the local pass that gave this result, as indices
    /// into the views given to the builder ([`EstimatorOptions::local_refs`](super::EstimatorOptions::local_refs));
    /// `None`: the first pass's references.
    pub local_refs: Option<Vec<usize>>,
}

impl Estimate {
    pub fn pose(&self) -> Option<&Pose> {
        self.result.as_ref().ok().map(|p| &p.pose)
    }

    pub(crate) fn invalid(why: NoPose, crop_ms: f64) -> Self {
        Estimate {
            crop: None,
            maps: None,
            result: Err(why),
            timings: Timings { crop_ms, total_ms: crop_ms, ..Timings::default() },
            recrops: 0,
            local_refs: None,
        }
    }
}

impl Timings {
    /// Field-wise sum (the cost of several rounds of one query).
    pub fn add(&self, o: &Timings) -> Timings {
        Timings {
            crop_ms: self.crop_ms + o.crop_ms,
            network_ms: self.network_ms + o.network_ms,
            pnp_ms: self.pnp_ms + o.pnp_ms,
            total_ms: self.total_ms + o.total_ms,
        }
    }
}

/// The 2D box (x, y, w, h, edge coordinates) of the proxy box's 8 corners
/// projected at `pose`: the box a re-crop is cut around. `None` when a corner
/// is behind the camera.
pub fn projected_proxy_box(k: &Intrinsics, pose: &Pose, proxy: &ProxyBox) -> Option<[f64; 4]> {
    projected_proxy_rect(k, pose, proxy)
        .filter(|r| r.iter().all(|x| x.is_finite()))
        .map(|r| [r[0], r[1], r[2] - r[0], r[3] - r[1]])
}

/// [`projected_proxy_box`] clipped to the `image` it is seen in: where a
/// localized pose puts the object (a detection's box, a keyframe's region).
pub(crate) fn projected_box_in(k: &Intrinsics, pose: &Pose, proxy: &ProxyBox, image: &RgbImage) -> Option<[f64; 4]> {
    let (w, h) = (image.width() as f64, image.height() as f64);
    projected_proxy_box(k, pose, proxy).and_then(|b| super::track::clip_box(b, w, h))
}

/// [`projected_proxy_box`] with both sides times `scale` about its centre:
/// the object's own box estimated from the pose ([`RecropBox::Silhouette`](super::RecropBox::Silhouette)).
pub fn silhouette_box(k: &Intrinsics, pose: &Pose, proxy: &ProxyBox, scale: f64) -> Option<[f64; 4]> {
    projected_proxy_box(k, pose, proxy).map(|[x, y, w, h]| {
        let (cx, cy) = (x + 0.5 * w, y + 0.5 * h);
        [cx - 0.5 * scale * w, cy - 0.5 * scale * h, scale * w, scale * h]
    })
}

/// The box (x, y, w, h, full-image edge coordinates) of a query's confident
/// footprint: the crop pixels with confidence above `tau_min`, from the 2nd to
/// the 98th percentile per axis (a few stray confident pixels do not stretch
/// it), mapped back through the crop. `None` with fewer than `min_pixels`
/// (at least 4) such pixels or maps that do not match the crop.
pub fn footprint_box(crop: &QueryCrop, maps: &Maps, tau_min: f32, min_pixels: usize) -> Option<[f64; 4]> {
    let n = maps.size;
    if maps.check().is_err() || n != crop.size {
        return None;
    }
    let (mut us, mut vs) = (Vec::new(), Vec::new());
    for (p, &t) in maps.conf.iter().enumerate() {
        if t > tau_min && t.is_finite() {
            us.push(p % n);
            vs.push(p / n);
        }
    }
    if us.len() < min_pixels.max(4) {
        return None;
    }
    us.sort_unstable();
    vs.sort_unstable();
    let at = |v: &[usize], f: f64| v[((v.len() - 1) as f64 * f).round() as usize] as f64;
    let (u0, u1) = (at(&us, 0.02), at(&us, 0.98) + 1.0);
    let (v0, v1) = (at(&vs, 0.02), at(&vs, 0.98) + 1.0);
    let s = crop.crop.side / n as f64;
    Some([crop.crop.x0 + u0 * s, crop.crop.y0 + v0 * s, (u1 - u0) * s, (v1 - v0) * s])
}

/// How far a crop moved relative to `from`'s side: the largest of the centre
/// shift (per axis) and the side change.
pub(crate) fn crop_motion(from: &CropBox, to: &CropBox) -> f64 {
    let c = |b: &CropBox| (b.x0 + 0.5 * b.side, b.y0 + 0.5 * b.side);
    let ((ax, ay), (bx, by)) = (c(from), c(to));
    let d = (ax - bx).abs().max((ay - by).abs()).max((from.side - to.side).abs());
    d / from.side.max(f64::MIN_POSITIVE)
}

/// The query's crop box and crop camera (SPEC 3); an unusable box or camera is [`NoPose::InvalidQuery`].
pub fn prepare_query(query: &Query<'_>, scale: f64, n: usize) -> std::result::Result<QueryCrop, NoPose> {
    if !query.k.is_valid() {
        return Err(NoPose::InvalidQuery(format!("intrinsics not invertible or not finite: {:?}", query.k)));
    }
    if query.image.width() == 0 || query.image.height() == 0 {
        return Err(NoPose::InvalidQuery("empty image".into()));
    }
    let crop = CropBox::from_bbox(query.bbox, scale).map_err(|e| NoPose::InvalidQuery(e.to_string()))?;
    // A box without area locates nothing (a line or a point).
    if !(query.bbox[2] > 0.0 && query.bbox[3] > 0.0) {
        return Err(NoPose::InvalidQuery(format!("box {:?} has zero area", query.bbox)));
    }
    // A box that misses the image would crop only padding: the network would
    // still answer, with a pose of nothing.
    let [x, y, w, h] = query.bbox;
    let (iw, ih) = (query.image.width() as f64, query.image.height() as f64);
    if x >= iw || y >= ih || x + w <= 0.0 || y + h <= 0.0 {
        return Err(NoPose::InvalidQuery(format!("box {:?} does not overlap the {iw}x{ih} image", query.bbox)));
    }
    Ok(QueryCrop { crop, k: crop.intrinsics(&query.k, n), size: n })
}

/// The query's crop and its normalized network input `[3, n, n]`: exactly
/// what [`Estimator::estimate`](super::Estimator::estimate) feeds the network (the training pipeline's
/// inputs are tested against it).
pub fn query_input(query: &Query<'_>, scale: f64, n: usize) -> std::result::Result<(QueryCrop, Vec<f32>), NoPose> {
    crop_query(0, query, prepare_query(query, scale, n)?)
}

/// The normalized network input of a query crop.
pub(crate) fn crop_query(
    index: usize,
    q: &Query<'_>,
    c: QueryCrop,
) -> std::result::Result<(QueryCrop, Vec<f32>), NoPose> {
    let img = crop_image(q.image, &c.crop, c.size).map_err(|e| NoPose::InvalidQuery(format!("query {index}: {e}")))?;
    Ok((c, normalize_chw(&img)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn footprint_box_maps_the_confident_pixels_back_to_the_image() {
        // A 10 x 10 crop of side 50 at (100, 200): 5 image pixels per crop pixel.
        let crop = QueryCrop {
            crop: CropBox::new(100.0, 200.0, 50.0).unwrap(),
            k: Intrinsics::new(10.0, 10.0, 5.0, 5.0),
            size: 10,
        };
        let mut conf = vec![1.0f32; 100];
        for v in 2..6 {
            for u in 3..8 {
                conf[v * 10 + u] = 5.0;
            }
        }
        let maps = Maps { size: 10, coords: vec![0.0; 300], conf, objectness: None };
        // Columns 3..=7, rows 2..=5 -> x 115..140, y 210..230.
        assert_eq!(footprint_box(&crop, &maps, 1.2, 16), Some([115.0, 210.0, 25.0, 20.0]));
        assert_eq!(footprint_box(&crop, &maps, 1.2, 21), None, "20 pixels < 21");
        assert_eq!(footprint_box(&crop, &maps, 6.0, 4), None, "none above 6");
        let bad = Maps { size: 9, ..maps };
        assert_eq!(footprint_box(&crop, &bad, 1.2, 4), None);
    }
}
