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
