//! Keypoint localization (SPEC 6.6e, [`EstimatorOptions::keypoints`](super::EstimatorOptions::keypoints)):
//! the query localized against its posed reference photos with SIFT
//! keypoints, where the photos have the texture for it.
//!
//! Once per reference set, SIFT keypoints (the `sift-features` crate, OpenCV's
//! SIFT) are extracted inside each reference view's box. Per query: the
//! keypoints inside its crop are matched (nearest neighbour, Lowe's ratio
//! test) against every reference view; the `retrieve` views with the most
//! matches are matched with each other and with their `neighbours` nearest
//! views by rotation, those matches kept where they meet the epipolar line
//! of the two known poses and triangulated; the query's
//! matches to triangulated keypoints give 2D-3D pairs for the project's PnP
//! RANSAC (SQPnP). A pose with at least `min_inliers` inliers replaces the
//! network's. The network's pose is not needed (the views are retrieved by
//! their matches), so the step also mends a wrong network pose; where the
//! images lack texture (the 128 px synthetic sets) it finds too few
//! inliers and the network's pose stays.
//!
//! Matching is brute force (descriptor distances from one matrix product per
//! pair of images; the retrieval with the query's `retrieval_keypoints`
//! strongest keypoints only; windows share a `MatchTable` filled as they
//! ask); extraction is about 0.5 s per 512 px view on one core, the views in
//! parallel natively (the wasm build runs the same code on one thread).

use std::collections::HashMap;
use std::ops::Range;
use std::sync::{Arc, Mutex};

use glam::{DMat3, DVec2, DVec3};
use image::RgbImage;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::error::{input_error, Result};
use super::keypoint_cache::{KeypointCache, KeypointCacheStats};
use crate::geometry::{rotation_error, solve_pnp_ransac, Intrinsics, Pose, RansacOptions};
use crate::stats::{median_point, upper_median};

/// Whether keypoint localization runs: JSON `true`, `false` or `"auto"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum KeypointSwitch {
    Off,
    On,
    /// On where the reference views show the object large enough for SIFT:
    /// the median longer side of their boxes (the given box, else the
    /// projected proxy box) at least [`KeypointOptions::auto_min_side`].
    #[default]
    Auto,
}

impl KeypointSwitch {
    /// Whether it can be on for some reference set.
    pub fn may_run(self) -> bool {
        self != KeypointSwitch::Off
    }
}

impl From<bool> for KeypointSwitch {
    fn from(on: bool) -> Self {
        if on {
            KeypointSwitch::On
        } else {
            KeypointSwitch::Off
        }
    }
}

impl Serialize for KeypointSwitch {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            KeypointSwitch::Off => s.serialize_bool(false),
            KeypointSwitch::On => s.serialize_bool(true),
            KeypointSwitch::Auto => s.serialize_str("auto"),
        }
    }
}

impl<'de> Deserialize<'de> for KeypointSwitch {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        match serde_json::Value::deserialize(d)? {
            serde_json::Value::Bool(on) => Ok(on.into()),
            serde_json::Value::String(s) if s == "auto" => Ok(KeypointSwitch::Auto),
            v => Err(serde::de::Error::custom(format!("expected true, false or \"auto\", got {v}"))),
        }
    }
}

/// Settings of keypoint localization. Serde: missing fields default, unknown
/// ones are an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeypointOptions {
    /// Run it: `On`, `Off`, or `Auto` (default): on when the reference
    /// views' boxes have a median longer side of at least `auto_min_side`
    /// (photographs: a capture imported at 512 px), off for small renders
    /// where SIFT finds too few keypoints (the synthetic sets: 71-115 px).
    pub enabled: KeypointSwitch,
    /// `Auto`'s threshold, pixels of the reference images. Default 128.
    pub auto_min_side: f64,
    /// Reference views whose keypoints are extracted: the first `max_views`
    /// of the FPS order (every view of a capture up to this). Localization
    /// needs neighbours a few degrees from the query, so it uses the whole
    /// capture rather than the network's `num_refs`. Default 128.
    pub max_views: usize,
    /// A box larger than this (pixels, longer side) is downscaled to it
    /// before extraction. Default 512.
    pub max_side: u32,
    /// A region smaller than this (pixels, longer side) is upscaled to it,
    /// by at most `max_upscale`, before extraction: a small object's finest
    /// texture then yields keypoints at the scales the references' do
    /// (demo/MODEL.md: the validation capture shrunk into cluttered photos,
    /// 66.7 -> 90.0 % ADD(S)). 0: never. Default 512.
    pub min_side: u32,
    /// The largest factor `min_side` upscales by. Default 2.
    pub max_upscale: f64,
    /// Strongest keypoints kept per image. Default 2000.
    pub max_keypoints: usize,
    /// The query's strongest keypoints used to rank the reference views.
    /// Default 300.
    pub retrieval_keypoints: usize,
    /// Reference views (most matches first) triangulated against each other
    /// and matched in full. Default 4.
    pub retrieve: usize,
    /// Each retrieved view is also triangulated against this many other
    /// views, those whose rotations are closest to its own: where the views
    /// are far apart (a sparse capture, a specular object), the retrieved
    /// views share few keypoints with each other, and a view's nearest
    /// neighbours give its keypoints their object points. The pairs are
    /// cached like the retrieved ones. 0: the retrieved views only.
    /// Default 4.
    pub neighbours: usize,
    /// Lowe's ratio test: nearest / second-nearest descriptor distance below
    /// this. Default 0.8.
    pub ratio: f64,
    /// Reference matches farther than this from the epipolar line of the two
    /// known poses are dropped (pixels). Default 2.
    pub epipolar_px: f64,
    /// PnP RANSAC inlier threshold, image pixels. Default 3.
    pub threshold_px: f64,
    /// A pose with fewer inliers keeps the network's. Default 15.
    pub min_inliers: usize,
    /// A pose whose inliers' median view angle
    /// ([`KeypointPose::view_angle_deg`]) exceeds this (degrees) is
    /// rejected: SIFT does not match a surface point across much more than
    /// 45 deg of viewpoint change, so such a pose puts the query where its
    /// matches could not have come from (a chance pose). 180: never, the
    /// default. On the validation captures right poses reach 45 deg and the
    /// chance poses of a loosened setting (`min_inliers` 6, `ratio` 0.9)
    /// 16-169; 60 with `max_orientation_error` 30 rejects 17 of those 19
    /// and no right pose there, but at the default `min_inliers` and
    /// `ratio` no chance pose appears to reject (demo/MODEL.md), so both
    /// are for loosened settings.
    pub max_view_angle: f64,
    /// A pose whose inliers' median orientation error
    /// ([`KeypointPose::orientation_error_deg`]) exceeds this (degrees) is
    /// rejected: a matched feature turns in the image as the pose turns it,
    /// so a pose rolled far from what the keypoints' orientations show
    /// (matches of repeated texture fitted by a turned pose) is not the
    /// object's. On the validation captures right poses reach 9 deg and the
    /// chance poses of a loosened setting 14-166. 180: never, the default
    /// (see `max_view_angle`).
    pub max_orientation_error: f64,
    /// Detection ([`Estimator::detect`](super::Estimator::detect)) first
    /// localizes the whole image; with a pose, its projected proxy box is the
    /// detection and the network's candidate grid is not run. Default true.
    pub detect: bool,
    /// The whole image is downscaled to at most this (longer side, pixels)
    /// for that. Default 1024.
    pub detect_side: u32,
    /// Strongest keypoints kept from the whole image. Default 4000.
    pub detect_keypoints: usize,
    /// Where the whole image and its windows give no pose, the image is
    /// extracted again upscaled by this factor (longer side at most
    /// `detect_side` times it, `detect_keypoints` times its square kept) and
    /// its windows are localized again: an object a few hundred pixels
    /// across has its finest texture below SIFT's first octave at the
    /// image's own scale. 1: no second pass; at most 4.
    pub detect_upscale: f64,
    /// Where a region (a query's crop, or the whole image in detection)
    /// gives no pose (its strongest keypoints can all be background), square
    /// windows of these sides (fractions of the region's shorter side,
    /// stepped by half a side) are localized with the keypoints inside them,
    /// coarse to fine; the first scale with a pose gives the one with the
    /// most inliers. Default `[0.6, 0.35]`; empty: the region only.
    pub window_scales: Vec<f64>,
}

impl Default for KeypointOptions {
    fn default() -> Self {
        Self {
            enabled: KeypointSwitch::Auto,
            auto_min_side: 128.0,
            max_views: 128,
            max_side: 512,
            min_side: 512,
            max_upscale: 2.0,
            max_keypoints: 2000,
            retrieval_keypoints: 300,
            retrieve: 4,
            neighbours: 4,
            ratio: 0.8,
            epipolar_px: 2.0,
            threshold_px: 3.0,
            min_inliers: 15,
            max_view_angle: 180.0,
            max_orientation_error: 180.0,
            detect: true,
            detect_side: 1024,
            detect_keypoints: 4000,
            detect_upscale: 2.0,
            window_scales: vec![0.6, 0.35],
        }
    }
}

impl KeypointOptions {
    /// The factor a region of longer side `side` (pixels) is resized by
    /// before extraction: down to `max_side`, or up to `min_side` (at most
    /// `max_upscale`).
    pub fn scale_for(&self, side: f64) -> f64 {
        if side > self.max_side as f64 {
            self.max_side as f64 / side
        } else if side < self.min_side as f64 {
            (self.min_side as f64 / side).min(self.max_upscale).max(1.0)
        } else {
            1.0
        }
    }

    /// Whether localization runs for reference views whose boxes have the
    /// median longer side `box_side` (pixels; `None`: no box known).
    pub fn runs_for(&self, box_side: Option<f64>) -> bool {
        match self.enabled {
            KeypointSwitch::Auto => box_side.is_some_and(|s| s >= self.auto_min_side),
            e => e.may_run(),
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        let bad = |name: &str, msg: String| Err(input_error(format!("estimator option keypoints.{name}"), msg));
        if !(self.auto_min_side.is_finite() && self.auto_min_side >= 0.0) {
            return bad("auto_min_side", format!("must be finite and >= 0, got {}", self.auto_min_side));
        }
        if self.enabled == KeypointSwitch::Off {
            return Ok(());
        }
        if self.max_views < 2 {
            return bad("max_views", format!("triangulation needs at least 2 views, got {}", self.max_views));
        }
        if self.retrieve < 2 {
            return bad("retrieve", format!("triangulation needs at least 2 views, got {}", self.retrieve));
        }
        for (name, v) in [("max_side", self.max_side), ("detect_side", self.detect_side)] {
            if v < 16 {
                return bad(name, format!("at least 16 pixels, got {v}"));
            }
        }
        for (name, v) in [
            ("max_keypoints", self.max_keypoints),
            ("retrieval_keypoints", self.retrieval_keypoints),
            ("detect_keypoints", self.detect_keypoints),
        ] {
            if v == 0 {
                return bad(name, "must be at least 1".into());
            }
        }
        if !(self.ratio > 0.0 && self.ratio <= 1.0) {
            return bad("ratio", format!("must be in (0, 1], got {}", self.ratio));
        }
        for (name, v) in [("epipolar_px", self.epipolar_px), ("threshold_px", self.threshold_px)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, format!("must be finite and > 0, got {v}"));
            }
        }
        if !(self.max_upscale.is_finite() && self.max_upscale >= 1.0) {
            return bad("max_upscale", format!("must be finite and >= 1, got {}", self.max_upscale));
        }
        // Its square multiplies the pixels and keypoints of a whole photo.
        if !(1.0..=4.0).contains(&self.detect_upscale) {
            return bad("detect_upscale", format!("must be in [1, 4], got {}", self.detect_upscale));
        }
        if let Some(&s) = self.window_scales.iter().find(|&&s| !(s > 0.0 && s <= 1.0)) {
            return bad("window_scales", format!("each must be in (0, 1], got {s}"));
        }
        for (name, v) in
            [("max_view_angle", self.max_view_angle), ("max_orientation_error", self.max_orientation_error)]
        {
            if !(v > 0.0 && v <= 180.0) {
                return bad(name, format!("must be in (0, 180] degrees, got {v}"));
            }
        }
        if self.min_inliers < 4 {
            return bad("min_inliers", format!("PnP needs at least 4, got {}", self.min_inliers));
        }
        Ok(())
    }
}

/// SIFT keypoints of one image region, strongest first.
#[derive(Clone, Debug)]
pub struct Keypoints {
    /// Full-image pixel coordinates (pixel centres at integers, as `K`).
    pub points: Vec<DVec2>,
    /// Each keypoint's orientation, radians in image coordinates (from +x
    /// towards +y, which points down): SIFT's dominant gradient direction.
    pub angles: Vec<f64>,
    /// Descriptors as columns (`128 x n`), for the GEMM of [`ratio_matches`].
    descriptors: DMatrix<f32>,
    /// Squared norm of each descriptor.
    norms: Vec<f32>,
}

impl Default for Keypoints {
    fn default() -> Self {
        Keypoints::new(Vec::new(), &[])
    }
}

impl Keypoints {
    fn new(points: Vec<DVec2>, descriptors: &[[u8; 128]]) -> Self {
        let data: Vec<f32> = descriptors.iter().flatten().map(|&v| v as f32).collect();
        let descriptors = DMatrix::from_column_slice(128, points.len(), &data);
        let norms = descriptors.column_iter().map(|c| c.norm_squared()).collect();
        let angles = vec![0.0; points.len()];
        Keypoints { points, angles, descriptors, norms }
    }

    /// Keypoints as [`sift`] would give them: points, orientations and the
    /// SIFT descriptors' bytes (the keypoint cache's entries).
    pub(crate) fn from_parts(points: Vec<DVec2>, angles: Vec<f64>, descriptors: &[[u8; 128]]) -> Self {
        Self::new(points, descriptors).with_angles(angles)
    }

    /// The descriptors' bytes, as SIFT gave them (the matrix holds them as
    /// whole numbers 0-255, so this is exact).
    pub(crate) fn descriptor_bytes(&self) -> Vec<[u8; 128]> {
        self.descriptors.column_iter().map(|c| std::array::from_fn(|j| c[j] as u8)).collect()
    }

    /// The same keypoints with these orientations (see `angles`).
    fn with_angles(mut self, angles: Vec<f64>) -> Self {
        assert_eq!(angles.len(), self.points.len());
        self.angles = angles;
        self
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// The keypoints inside `region` (x, y, w, h), in the same order.
    pub fn inside(&self, region: [f64; 4]) -> Keypoints {
        let keep = self.indices_inside(region);
        Keypoints {
            points: keep.iter().map(|&i| self.points[i]).collect(),
            angles: keep.iter().map(|&i| self.angles[i]).collect(),
            descriptors: DMatrix::from_fn(128, keep.len(), |r, c| self.descriptors[(r, keep[c])]),
            norms: keep.iter().map(|&i| self.norms[i]).collect(),
        }
    }

    fn indices_inside(&self, r: [f64; 4]) -> Vec<usize> {
        let inside = |p: &DVec2| p.x >= r[0] && p.x < r[0] + r[2] && p.y >= r[1] && p.y < r[1] + r[3];
        (0..self.len()).filter(|&i| inside(&self.points[i])).collect()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// A posed reference view's keypoints.
#[derive(Clone, Debug)]
pub struct KeypointView {
    /// Index of the view in the list given to the builder, or, for a
    /// tracker's keyframe, its frame index.
    pub source_index: usize,
    /// A tracker's keyframe, not a reference view.
    pub keyframe: bool,
    /// Full-image intrinsics and pose of the view.
    pub k: Intrinsics,
    pub pose: Pose,
    /// Shared: a tracker lists the reference views with its keyframes.
    pub keypoints: Arc<Keypoints>,
}

/// SIFT keypoints inside `region` (x, y, w, h, clipped to the image) of `image`.
pub fn extract(image: &RgbImage, region: [f64; 4], opts: &KeypointOptions) -> Keypoints {
    SiftRegion::new(image, region, opts).map_or_else(Keypoints::default, |r| sift(&r, opts.max_keypoints))
}

/// [`sift`] on each of `regions` (none: no keypoints), in parallel
/// natively: the SIFT of one region is single-threaded. With a `cache`,
/// each region's keypoints are read from it where they are there, and
/// written to it where they are not.
pub(crate) fn sift_each(
    regions: &[Option<SiftRegion>],
    max_keypoints: usize,
    cache: Option<&KeypointCache>,
) -> (Vec<Keypoints>, Option<KeypointCacheStats>) {
    let looked_up = per_view(regions.len(), |i| match (&regions[i], cache) {
        (None, _) => (Keypoints::default(), None),
        (Some(r), None) => (sift(r, max_keypoints), None),
        (Some(r), Some(c)) => {
            let (kp, lookup) = c.get_or_extract(r, max_keypoints, || sift(r, max_keypoints));
            (kp, Some(lookup))
        }
    });
    let mut stats = cache.map(|_| KeypointCacheStats::default());
    let mut keypoints = Vec::with_capacity(looked_up.len());
    for (kp, lookup) in looked_up {
        if let (Some(s), Some(l)) = (stats.as_mut(), lookup) {
            s.add(l);
        }
        keypoints.push(kp);
    }
    (keypoints, stats)
}

/// The grey image SIFT runs on: a region cropped from an image and resized
/// by `scale` (`opts.scale_for` its longer side), with its origin. A
/// reference view's is at most `max_side` (or `min_side`) px, so the
/// builder holds them all while their SIFT runs in parallel.
pub(crate) struct SiftRegion {
    gray: image::GrayImage,
    scale: f64,
    origin: DVec2,
}

impl SiftRegion {
    /// The grey image, its scale and its origin (what the cache key hashes).
    pub(crate) fn parts(&self) -> (&image::GrayImage, f64, DVec2) {
        (&self.gray, self.scale, self.origin)
    }

    /// A region from its parts (as [`Self::parts`] gives them).
    pub(crate) fn from_parts(gray: image::GrayImage, scale: f64, origin: DVec2) -> Self {
        SiftRegion { gray, scale, origin }
    }

    /// `None` where the clipped region is under 16 px either way.
    pub(crate) fn new(image: &RgbImage, region: [f64; 4], opts: &KeypointOptions) -> Option<Self> {
        let (w, h) = (image.width() as f64, image.height() as f64);
        let x0 = region[0].max(0.0).floor();
        let y0 = region[1].max(0.0).floor();
        let x1 = (region[0] + region[2]).min(w).ceil();
        let y1 = (region[1] + region[3]).min(h).ceil();
        if !(x1 - x0 >= 16.0 && y1 - y0 >= 16.0) {
            return None;
        }
        let sub = image::imageops::crop_imm(image, x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32).to_image();
        let gray = image::imageops::grayscale(&sub);
        let s = opts.scale_for((x1 - x0).max(y1 - y0));
        let (nw, nh) = (((x1 - x0) * s).round().max(1.0) as u32, ((y1 - y0) * s).round().max(1.0) as u32);
        let gray = if s < 1.0 {
            image::imageops::resize(&gray, nw, nh, image::imageops::FilterType::Triangle)
        } else if s > 1.0 {
            image::imageops::resize(&gray, nw, nh, image::imageops::FilterType::CatmullRom)
        } else {
            gray
        };
        Some(SiftRegion { gray, scale: s, origin: DVec2::new(x0, y0) })
    }
}

/// SIFT on `region`, the `max_keypoints` strongest, strongest first, in
/// full-image pixels.
pub(crate) fn sift(region: &SiftRegion, max_keypoints: usize) -> Keypoints {
    let (s, o) = (region.scale, region.origin);
    let r = sift_features::sift(&region.gray, Some(max_keypoints));
    let mut order: Vec<usize> = (0..r.keypoints.len()).collect();
    order.sort_by(|&a, &b| r.keypoints[b].response.total_cmp(&r.keypoints[a].response));
    let (mut points, mut descriptors) = (Vec::with_capacity(order.len()), Vec::with_capacity(order.len()));
    let mut angles = Vec::with_capacity(order.len());
    for i in order {
        let kp = &r.keypoints[i];
        // The crate's coordinates are off the pixel centres by an amount that
        // depends on the octave, which a downscale would magnify; remove it,
        // then map the resized pixel centres back to full-image ones.
        let b = octave_bias(kp.size as f64);
        let p = DVec2::new((kp.x as f64 - b + 0.5) / s - 0.5 + o.x, (kp.y as f64 - b + 0.5) / s - 0.5 + o.y);
        let mut d = [0u8; 128];
        for (j, v) in d.iter_mut().enumerate() {
            *v = r.descriptors[[i, j]];
        }
        points.push(p);
        descriptors.push(d);
        // The crate reports degrees from +x towards +y (checked by the test
        // `keypoint_orientations_turn_with_the_image`).
        angles.push((kp.angle as f64).to_radians());
    }
    Keypoints::new(points, &descriptors).with_angles(angles)
}

/// Where `sift-features` 0.1 puts a keypoint of size `size` relative to the
/// pixel centre it stands for (pixels of the image it was given). Its seed
/// image is the input upsampled 2x (pixel `u` of the seed is at `u / 2 -
/// 0.25`), each next octave samples every 2nd pixel starting at the 2nd
/// (`image`'s nearest-neighbour resize), and coordinates are reported as
/// `u * 2^o / 2` in both, so a keypoint of octave `o` (0 = the seed's) lies
/// `0.25 - (2^o - 1) / 2` from where it is reported. Its size is `0.8 *
/// 2^((s + ds) / 3) * 2^o` with the scale index `s` in 1..=3 and `|ds| <
/// 0.5`, which gives `o`. Checked by the test
/// `downscaled_keypoints_land_on_the_full_size_ones` (before: a 0.75 px gap
/// between half-size and full-size extraction, 2 px at a quarter).
fn octave_bias(size: f64) -> f64 {
    let octave = ((size / 0.8).log2() - 1.0 / 6.0).floor().max(0.0);
    0.25 - (2f64.powf(octave) - 1.0) / 2.0
}

/// `(i, j)` for each descriptor `i` in `rows` of `a` whose nearest
/// neighbour `j` in `b` passes the ratio test (L2 distances, as OpenCV's).
fn ratio_matches(a: &Keypoints, rows: Range<usize>, b: &Keypoints, ratio: f64) -> Vec<(usize, usize)> {
    let (start, end) = (rows.start, rows.end.min(a.len()));
    if start >= end {
        return Vec::new();
    }
    let left = a.descriptors.columns(start, end - start).transpose();
    nearest_passing(&left, &a.norms[start..end], b, ratio).into_iter().map(|(i, j)| (start + i, j)).collect()
}

/// [`ratio_matches`] for the descriptors `rows` of `a` in any order:
/// `(r, j)` with `r` one of `rows`.
fn ratio_matches_of(a: &Keypoints, rows: &[usize], b: &Keypoints, ratio: f64) -> Vec<(usize, usize)> {
    if rows.is_empty() {
        return Vec::new();
    }
    let left = a.descriptors.select_columns(rows).transpose();
    let norms: Vec<f32> = rows.iter().map(|&r| a.norms[r]).collect();
    nearest_passing(&left, &norms, b, ratio).into_iter().map(|(i, j)| (rows[i], j)).collect()
}

/// `(i, j)` for each row `i` of `left` (descriptors as rows, squared norms
/// `norms`) whose nearest neighbour `j` in `b` passes the ratio test.
/// Distances from one matrix product: `|a|^2 + |b|^2 - 2 a.b`.
fn nearest_passing(left: &DMatrix<f32>, norms: &[f32], b: &Keypoints, ratio: f64) -> Vec<(usize, usize)> {
    if b.len() < 2 {
        return Vec::new();
    }
    let dots = left * &b.descriptors;
    let r2 = (ratio * ratio) as f32;
    let mut out = Vec::new();
    for (i, &na) in norms.iter().enumerate() {
        let (mut best, mut second, mut arg) = (f32::INFINITY, f32::INFINITY, 0);
        for (j, &nb) in b.norms.iter().enumerate() {
            let d = nb - 2.0 * dots[(i, j)];
            if d < best {
                (second, best, arg) = (best, d, j);
            } else if d < second {
                second = d;
            }
        }
        let (best, second) = ((best + na).max(0.0), (second + na).max(0.0));
        if best < r2 * second {
            out.push((i, arg));
        }
    }
    out
}

/// The ratio-test matches of one image's keypoints in each view, each
/// computed the first time a region asks for it and kept for the others
/// (a keypoint's match does not depend on the other keypoints). Windows
/// need their strongest keypoints in every view (the retrieval) but the
/// rest only in the few views they retrieve, so most of the full table is
/// never computed.
struct MatchTable<'a> {
    q: &'a Keypoints,
    refs: &'a [KeypointView],
    ratio: f64,
    /// Per view, per query keypoint: [`MatchTable::UNKNOWN`],
    /// [`MatchTable::NONE`] or the matched keypoint's index.
    views: Vec<Mutex<Vec<u32>>>,
}

impl<'a> MatchTable<'a> {
    const UNKNOWN: u32 = u32::MAX;
    const NONE: u32 = u32::MAX - 1;

    fn new(q: &'a Keypoints, refs: &'a [KeypointView], ratio: f64) -> Self {
        let views = refs.iter().map(|_| Mutex::new(vec![Self::UNKNOWN; q.len()])).collect();
        MatchTable { q, refs, ratio, views }
    }

    /// `(i, j)` for the query keypoints `idx[i]`, `i` in `rows`, that
    /// match keypoint `j` of view `v`.
    fn matches(&self, v: usize, idx: &[usize], rows: Range<usize>) -> Vec<(usize, usize)> {
        let end = rows.end.min(idx.len());
        let rows = rows.start.min(end)..end;
        let Ok(mut row) = self.views[v].lock() else { return Vec::new() };
        let missing: Vec<usize> = idx[rows.clone()].iter().copied().filter(|&g| row[g] == Self::UNKNOWN).collect();
        for &g in &missing {
            row[g] = Self::NONE;
        }
        for (g, j) in ratio_matches_of(self.q, &missing, &self.refs[v].keypoints, self.ratio) {
            row[g] = j as u32;
        }
        rows.filter(|&i| row[idx[i]] < Self::NONE).map(|i| (i, row[idx[i]] as usize)).collect()
    }
}

fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(DVec3::new(0.0, v.z, -v.y), DVec3::new(-v.z, 0.0, v.x), DVec3::new(v.y, -v.x, 0.0))
}

fn k_matrix(k: &Intrinsics) -> DMat3 {
    DMat3::from_cols(DVec3::new(k.fx, 0.0, 0.0), DVec3::new(0.0, k.fy, 0.0), DVec3::new(k.cx, k.cy, 1.0))
}

/// The object point seen at `pa` in view `a` and `pb` in view `b` (linear
/// triangulation), when it lies in front of both cameras and reprojects
/// within `tol` pixels in both.
fn triangulate(a: &KeypointView, pa: DVec2, b: &KeypointView, pb: DVec2, tol: f64) -> Option<DVec3> {
    let mut m = nalgebra::Matrix4::<f64>::zeros();
    for (row, (v, p)) in [(a, pa), (b, pb)].into_iter().enumerate() {
        // P = K [R | t], rows P1..P3; equations x P3 - P1, y P3 - P2.
        let kr = k_matrix(&v.k) * v.pose.r;
        let kt = k_matrix(&v.k) * v.pose.t;
        for (e, c) in [(0usize, p.x), (1usize, p.y)] {
            for col in 0..3 {
                m[(2 * row + e, col)] = c * kr.col(col)[2] - kr.col(col)[e];
            }
            m[(2 * row + e, 3)] = c * kt[2] - kt[e];
        }
    }
    let svd = m.svd(false, true);
    let v_t = svd.v_t?;
    let (i, _) = svd.singular_values.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1))?;
    let hgen = v_t.row(i);
    if hgen[3].abs() < 1e-12 {
        return None;
    }
    let x = DVec3::new(hgen[0] / hgen[3], hgen[1] / hgen[3], hgen[2] / hgen[3]);
    for (v, p) in [(a, pa), (b, pb)] {
        let c = v.pose.apply(x);
        if c.z <= 0.0 {
            return None;
        }
        let (u, w) = v.k.project(c)?;
        if DVec2::new(u, w).distance(p) > tol {
            return None;
        }
    }
    Some(x)
}

/// Distance of `pb` (view `b`) from the epipolar line of `pa` (view `a`).
fn epipolar_distance(f: &DMat3, pa: DVec2, pb: DVec2) -> f64 {
    let l = *f * pa.extend(1.0);
    (l.dot(pb.extend(1.0))).abs() / (l.x * l.x + l.y * l.y).sqrt().max(1e-12)
}

/// The fundamental matrix taking view `a`'s pixels to epipolar lines in `b`.
fn fundamental(a: &KeypointView, b: &KeypointView) -> DMat3 {
    let r_ab = b.pose.r * a.pose.r.transpose();
    let t_ab = b.pose.t - r_ab * a.pose.t;
    k_matrix(&b.k).inverse().transpose() * skew(t_ab) * r_ab * k_matrix(&a.k).inverse()
}

/// What [`localize`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct KeypointPose {
    pub pose: Pose,
    /// PnP inliers among `pairs` 2D-3D pairs.
    pub inliers: usize,
    pub pairs: usize,
    /// The retrieved reference views (indices into the builder's list).
    pub views: Vec<usize>,
    /// The retrieved keyframes of a tracker (frame indices).
    pub keyframes: Vec<usize>,
    /// Median over the inliers of the angle (degrees), at the inlier's
    /// point on its keypoint's ray (at the inliers' median depth), between
    /// the query camera and the view its keypoint matched: how far the pose
    /// puts the query from the views that gave its matches.
    pub view_angle_deg: f64,
    /// Median over the inliers of how far (degrees) the query keypoint's
    /// SIFT orientation turns from its matched keypoint's beyond the turn
    /// the pose predicts there: a pose rolled against what the image shows.
    pub orientation_error_deg: f64,
}

impl KeypointPose {
    /// Its fields but the pose (which the estimate reports), snake_case, as
    /// the command-line tools print them and the JS result holds them (in
    /// camelCase).
    pub fn summary_json(&self) -> serde_json::Value {
        serde_json::json!({
            "inliers": self.inliers, "pairs": self.pairs, "views": self.views, "keyframes": self.keyframes,
            "view_angle_deg": self.view_angle_deg, "orientation_error_deg": self.orientation_error_deg,
        })
    }
}

/// The object points triangulated from ordered pairs of reference views,
/// computed on first use: consecutive queries (a sequence, an evaluation)
/// retrieve the same views, and a pair's points do not depend on the query.
/// Keyed by the two views' positions in the reference list and the two
/// options the points depend on.
#[derive(Debug, Default)]
pub struct PairCache(Mutex<HashMap<PairKey, Arc<PairPoints>>>);

/// (view a, view b, `ratio` bits, `epipolar_px` bits).
type PairKey = (usize, usize, u64, u64);
/// (keypoint in a, keypoint in b, object point).
type PairPoints = Vec<(usize, usize, DVec3)>;

impl PairCache {
    /// A cache holding `base`'s pairs, for a list of views that starts with
    /// `base`'s (a tracker's: the references, then its keyframes).
    pub fn seeded_from(base: &PairCache) -> PairCache {
        PairCache(Mutex::new(base.0.lock().map(|m| m.clone()).unwrap_or_default()))
    }

    /// Drop every pair with the view at `position` (it was replaced).
    pub fn forget(&self, position: usize) {
        if let Ok(mut m) = self.0.lock() {
            m.retain(|k, _| k.0 != position && k.1 != position);
        }
    }

    /// Pairs computed so far.
    pub fn len(&self) -> usize {
        self.0.lock().map_or(0, |m| m.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn get(&self, refs: &[KeypointView], a: usize, b: usize, opts: &KeypointOptions) -> Arc<PairPoints> {
        let key = (a, b, opts.ratio.to_bits(), opts.epipolar_px.to_bits());
        if let Some(p) = self.0.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return p;
        }
        let points = Arc::new(pair_points(&refs[a], &refs[b], opts));
        if let Ok(mut m) = self.0.lock() {
            m.insert(key, points.clone());
        }
        points
    }
}

/// Matches of view `a`'s keypoints in view `b` within `epipolar_px` of their
/// epipolar lines, triangulated.
fn pair_points(va: &KeypointView, vb: &KeypointView, opts: &KeypointOptions) -> PairPoints {
    let f = fundamental(va, vb);
    ratio_matches(&va.keypoints, 0..va.keypoints.len(), &vb.keypoints, opts.ratio)
        .into_iter()
        .filter_map(|(i, j)| {
            let (pa, pb) = (va.keypoints.points[i], vb.keypoints.points[j]);
            if epipolar_distance(&f, pa, pb) > opts.epipolar_px {
                return None;
            }
            triangulate(va, pa, vb, pb, 2.0 * opts.epipolar_px).map(|x| (i, j, x))
        })
        .collect()
}

/// The query pose from its keypoints `q` (`k`: the query's intrinsics)
/// against `refs`; `None` without enough inliers.
pub fn localize(
    q: &Keypoints,
    k: &Intrinsics,
    refs: &[KeypointView],
    opts: &KeypointOptions,
    seed: u64,
) -> Option<KeypointPose> {
    localize_cached(q, k, refs, &PairCache::default(), opts, seed)
}

/// [`localize`] with the pairs' object points from `cache` (which must have
/// been filled from the same `refs`).
pub fn localize_cached(
    q: &Keypoints,
    k: &Intrinsics,
    refs: &[KeypointView],
    cache: &PairCache,
    opts: &KeypointOptions,
    seed: u64,
) -> Option<KeypointPose> {
    let matches = |v: usize, rows: Range<usize>| ratio_matches(q, rows, &refs[v].keypoints, opts.ratio);
    localize_with(&q.points, &q.angles, matches, k, refs, cache, opts, seed)
}

/// The steps of [`localize`] for query keypoints at `points` with
/// orientations `angles` (strongest first), `matches(view, rows)` giving the
/// ratio-test matches `(i, j)` of the keypoints `rows` in reference view
/// `view`.
#[allow(clippy::too_many_arguments)]
fn localize_with(
    points: &[DVec2],
    angles: &[f64],
    matches: impl Fn(usize, Range<usize>) -> Vec<(usize, usize)> + Sync,
    k: &Intrinsics,
    refs: &[KeypointView],
    cache: &PairCache,
    opts: &KeypointOptions,
    seed: u64,
) -> Option<KeypointPose> {
    let len = points.len();
    if len < 4 || refs.len() < 2 {
        return None;
    }
    // Rank the views by the ratio-test matches of the query's strongest keypoints.
    let n = opts.retrieval_keypoints.min(len);
    let mut score: Vec<(Vec<(usize, usize)>, usize)> =
        per_view(refs.len(), |v| matches(v, 0..n)).into_iter().zip(0..).collect();
    score.sort_by(|a, b| b.0.len().cmp(&a.0.len()).then(a.1.cmp(&b.1)));
    score.truncate(opts.retrieve);
    score.retain(|s| !s.0.is_empty());
    if score.len() < 2 {
        return None;
    }
    let top: Vec<usize> = score.iter().map(|s| s.1).collect();
    // Object points of the top views' keypoints, triangulated pairwise; a
    // keypoint's first triangulation is its point.
    let mut object_points: Vec<Vec<Option<DVec3>>> = top.iter().map(|&i| vec![None; refs[i].keypoints.len()]).collect();
    for a in 0..top.len() {
        for b in a + 1..top.len() {
            for &(i, j, x) in cache.get(refs, top[a], top[b], opts).iter() {
                object_points[a][i].get_or_insert(x);
                object_points[b][j].get_or_insert(x);
            }
        }
    }
    // Then against each one's nearest views by rotation, outside the top.
    if opts.neighbours > 0 {
        for (a, &va) in top.iter().enumerate() {
            let angle = |v: usize| rotation_error(&refs[v].pose, &refs[va].pose);
            let mut near: Vec<usize> = (0..refs.len()).filter(|v| !top.contains(v)).collect();
            near.sort_by(|&x, &y| angle(x).total_cmp(&angle(y)).then(x.cmp(&y)));
            for &v in near.iter().take(opts.neighbours) {
                for &(i, _, x) in cache.get(refs, va, v, opts).iter() {
                    object_points[a][i].get_or_insert(x);
                }
            }
        }
    }
    // The query's matches to them: the retrieval's rows, then the rest.
    let rest = per_view(top.len(), |a| matches(top[a], n..len));
    let (mut object, mut image, mut source) = (Vec::new(), Vec::new(), Vec::new());
    for (a, ((first, v), rest)) in score.into_iter().zip(rest).enumerate() {
        for (i, j) in first.into_iter().chain(rest) {
            if let Some(x) = object_points[a][j] {
                object.push(x);
                image.push(points[i]);
                source.push(Match { view: v, turn: angles[i] - refs[v].keypoints.angles[j] });
            }
        }
    }
    if object.len() < opts.min_inliers.max(4) {
        return None;
    }
    let ransac = RansacOptions { threshold_px: opts.threshold_px, seed, ..RansacOptions::default() };
    let fit = solve_pnp_ransac(&object, &image, k, None, &ransac).ok()?;
    if fit.inliers.len() < opts.min_inliers {
        return None;
    }
    let points = check_points(&fit.inliers, &object, &source, refs);
    let view_angle_deg = median_view_angle(&fit.pose, &fit.inliers, &points, &source, refs);
    let orientation_error_deg = median_orientation_error(&fit.pose, k, &fit.inliers, &points, &source, refs);
    let agrees = view_angle_deg <= opts.max_view_angle && orientation_error_deg <= opts.max_orientation_error;
    agrees.then(|| KeypointPose {
        view_angle_deg,
        orientation_error_deg,
        pose: fit.pose,
        inliers: fit.inliers.len(),
        pairs: object.len(),
        views: top.iter().filter(|&&i| !refs[i].keyframe).map(|&i| refs[i].source_index).collect(),
        keyframes: top.iter().filter(|&&i| refs[i].keyframe).map(|&i| refs[i].source_index).collect(),
    })
}

/// `a` wrapped to (-pi, pi].
fn wrap_angle(a: f64) -> f64 {
    let t = a.rem_euclid(std::f64::consts::TAU);
    if t > std::f64::consts::PI {
        t - std::f64::consts::TAU
    } else {
        t
    }
}

/// Where a 2D-3D pair came from: the reference view whose keypoint gave
/// the object point, and the query keypoint's orientation minus that one's.
struct Match {
    view: usize,
    turn: f64,
}

/// The inliers' points for the two checks: each one on the ray of its
/// keypoint in the view it matched, at the depth there of the inliers'
/// median object point. A point triangulated from a short baseline can lie
/// far off along that ray, and the angles at it would be wrong; the ray
/// itself is what the match fixes.
fn check_points(inliers: &[usize], object: &[DVec3], source: &[Match], refs: &[KeypointView]) -> Vec<DVec3> {
    let centre = median_point(&inliers.iter().map(|&i| object[i]).collect::<Vec<_>>());
    inliers
        .iter()
        .map(|&i| {
            let view = &refs[source[i].view].pose;
            let (xc, depth) = (view.apply(object[i]), view.apply(centre).z);
            if xc.z <= 0.0 || depth <= 0.0 {
                return object[i];
            }
            view.r.transpose() * (xc * (depth / xc.z) - view.t)
        })
        .collect()
}

/// [`KeypointPose::view_angle_deg`]: the median over the inliers of the
/// angle at each one's check point between the query camera (`pose`) and
/// the matched view's.
fn median_view_angle(pose: &Pose, inliers: &[usize], points: &[DVec3], source: &[Match], refs: &[KeypointView]) -> f64 {
    let q = pose.camera_centre_in_object();
    let angle = |(&i, &x): (&usize, &DVec3)| {
        (q - x).angle_between(refs[source[i].view].pose.camera_centre_in_object() - x).to_degrees()
    };
    upper_median(&inliers.iter().zip(points).map(angle).collect::<Vec<_>>())
}

/// How far (radians, image coordinates) the image of a short segment at
/// object point `x`, lying across the ray of view `from` along its image's
/// +x, turns from that view (`None` behind either camera).
fn predicted_turn(x: DVec3, from: &KeypointView, pose: &Pose, k: &Intrinsics) -> Option<f64> {
    let xc = from.pose.apply(x);
    let ray = xc.normalize();
    let across = (DVec3::X - ray * ray.x).normalize() * 0.01 * xc.length();
    let y = from.pose.r.transpose() * (xc + across - from.pose.t);
    let direction = |k: &Intrinsics, p: &Pose| -> Option<f64> {
        let (a, b) = (k.project(p.apply(x))?, k.project(p.apply(y))?);
        Some((b.1 - a.1).atan2(b.0 - a.0))
    };
    Some(direction(k, pose)? - direction(&from.k, &from.pose)?)
}

/// [`KeypointPose::orientation_error_deg`]: the median over the inliers of
/// how far the query keypoint's orientation turns from its matched
/// keypoint's beyond what `pose` predicts at its check point.
fn median_orientation_error(
    pose: &Pose,
    k: &Intrinsics,
    inliers: &[usize],
    points: &[DVec3],
    source: &[Match],
    refs: &[KeypointView],
) -> f64 {
    let error = |(&i, &x): (&usize, &DVec3)| {
        let m = &source[i];
        predicted_turn(x, &refs[m.view], pose, k)
            .map_or(std::f64::consts::PI, |t| wrap_angle(m.turn - t).abs())
            .to_degrees()
    };
    upper_median(&inliers.iter().zip(points).map(error).collect::<Vec<_>>())
}

/// The regions [`localize_levels`] tries for `region` (x, y, w, h): the
/// region, then for each of `scales` the squares of that share of its
/// shorter side stepped by half a side (`window_scales`).
pub fn window_levels(region: [f64; 4], scales: &[f64]) -> Vec<Vec<[f64; 4]>> {
    let mut levels = vec![vec![region]];
    for &s in scales {
        levels.push(super::detect::square_grid(region, s * region[2].min(region[3]), 0.5));
    }
    levels
}

/// `f(v)` for every `v < n` (views, regions), in parallel natively.
fn per_view<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        (0..n).into_par_iter().map(&f).collect()
    }
    #[cfg(target_arch = "wasm32")]
    (0..n).map(f).collect()
}

/// Localization of a whole image from its keypoints `q`: each level of
/// `levels` (regions, coarse to fine) localizes the keypoints inside each of
/// its regions as [`localize_cached`] would; the first level that gives a
/// pose gives the one with the most inliers. The regions share one
/// [`MatchTable`] of `q`'s matches, filled as they ask.
pub fn localize_levels(
    q: &Keypoints,
    k: &Intrinsics,
    refs: &[KeypointView],
    cache: &PairCache,
    levels: &[Vec<[f64; 4]>],
    opts: &KeypointOptions,
    seed: u64,
) -> Option<KeypointPose> {
    let table = MatchTable::new(q, refs, opts.ratio);
    for level in levels {
        // The regions in parallel (each one's pose does not depend on the
        // others or on the order the table is filled in), picked in order.
        let found = per_view(level.len(), |r| {
            let idx = q.indices_inside(level[r]);
            let points: Vec<DVec2> = idx.iter().map(|&i| q.points[i]).collect();
            let angles: Vec<f64> = idx.iter().map(|&i| q.angles[i]).collect();
            let matches = |v: usize, rows: Range<usize>| table.matches(v, &idx, rows);
            localize_with(&points, &angles, matches, k, refs, cache, opts, seed)
        });
        let best = found.into_iter().flatten().max_by(|a, b| a.inliers.cmp(&b.inliers).then(b.pairs.cmp(&a.pairs)));
        if best.is_some() {
            return best;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{rotation_error_deg, translation_error};

    /// 300 random object points in a 10 cm cube with unique random
    /// descriptors, and the generator for what follows.
    fn random_object(seed: u64) -> (rand_chacha::ChaCha8Rng, Vec<DVec3>, Vec<[u8; 128]>) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let coord = |rng: &mut rand_chacha::ChaCha8Rng| rng.random_range(-0.05..0.05);
        let pts: Vec<DVec3> = (0..300).map(|_| DVec3::new(coord(&mut rng), coord(&mut rng), coord(&mut rng))).collect();
        let desc = (0..pts.len()).map(|_| std::array::from_fn(|_| rng.random_range(0..=255u8))).collect();
        (rng, pts, desc)
    }

    const TEST_K: Intrinsics = Intrinsics { fx: 500.0, fy: 500.0, cx: 256.0, cy: 256.0 };

    /// A camera 40 cm from the object, turned by `yaw` about its y axis.
    fn test_pose(yaw: f64) -> Pose {
        Pose::new(DMat3::from_rotation_y(yaw) * DMat3::from_rotation_x(0.3), DVec3::new(0.0, 0.0, 0.4))
    }

    /// Views of random object points with unique random descriptors: the
    /// pipeline (retrieval, epipolar filter, triangulation, PnP) recovers the
    /// query pose exactly; a query seen from elsewhere is not matched.
    #[test]
    fn localizes_a_query_from_posed_views_with_shared_keypoints() {
        use rand::Rng;
        let (mut rng, pts, desc) = random_object(3);
        let (k, pose_at) = (TEST_K, test_pose);
        let view = |pose: Pose, noise: f64, rng: &mut rand_chacha::ChaCha8Rng| {
            let points = pts
                .iter()
                .map(|p| {
                    let (u, v) = k.project(pose.apply(*p)).unwrap();
                    DVec2::new(u + rng.random_range(-noise..=noise), v + rng.random_range(-noise..=noise))
                })
                .collect();
            Keypoints::new(points, &desc)
        };
        let refs: Vec<KeypointView> = (0..6)
            .map(|i| {
                let pose = pose_at(0.15 * i as f64);
                KeypointView {
                    source_index: i,
                    keyframe: false,
                    k,
                    pose,
                    keypoints: Arc::new(view(pose, 0.0, &mut rng)),
                }
            })
            .collect();
        let truth = pose_at(0.37);
        let q = view(truth, 0.3, &mut rng);
        // The retrieved views' pairs only (`neighbours` has its own test).
        let opts = KeypointOptions { enabled: KeypointSwitch::On, neighbours: 0, ..KeypointOptions::default() };
        let got = localize(&q, &k, &refs, &opts, 0).expect("a pose");
        let (angle, dt) = (rotation_error_deg(&truth, &got.pose), translation_error(&truth, &got.pose));
        assert!(angle < 0.2 && dt < 1e-3, "rotation {angle} deg, translation {dt} m");
        assert!(got.inliers >= 250 && got.views.len() == 4, "{got:?}");
        // The pairs' points from a cache: the same pose, 6 pairs computed once.
        let cache = PairCache::default();
        for _ in 0..2 {
            assert_eq!(localize_cached(&q, &k, &refs, &cache, &opts, 0).as_ref(), Some(&got));
            assert_eq!(cache.len(), 6);
        }
        // A tracker's cache starts with these pairs; a keyframe in place of a
        // retrieved view (here the query itself, at its true pose) forgets
        // that view's 3 pairs, and is retrieved in its place.
        let seeded = PairCache::seeded_from(&cache);
        assert_eq!(seeded.len(), 6);
        let gone = got.views[0];
        seeded.forget(gone);
        assert_eq!(seeded.len(), 3);
        let mut with_keyframe = refs.clone();
        with_keyframe[gone] =
            KeypointView { source_index: 7, keyframe: true, k, pose: truth, keypoints: Arc::new(q.clone()) };
        let kf = localize_cached(&q, &k, &with_keyframe, &seeded, &opts, 0).expect("a pose");
        assert!(kf.keyframes == [7] && kf.views.len() == 3 && !kf.views.contains(&gone), "{kf:?}");
        assert!((kf.pose.t - truth.t).length() < 1e-3, "{kf:?}");
        // The query beside 500 keypoints of background (x >= 600): by levels,
        // a background-only window gives nothing, and the next level (read
        // from the match table) finds the same pose as the query's own keypoints.
        let bg_points: Vec<DVec2> =
            (0..500).map(|_| DVec2::new(rng.random_range(600.0..1000.0), rng.random_range(0.0..512.0))).collect();
        let bg_desc: Vec<[u8; 128]> = (0..500).map(|_| std::array::from_fn(|_| rng.random_range(0..=255u8))).collect();
        let both = Keypoints::new([q.points.clone(), bg_points].concat(), &[desc.clone(), bg_desc].concat());
        let (object, background) = ([0.0, 0.0, 512.0, 512.0], [600.0, 0.0, 400.0, 512.0]);
        assert_eq!(both.inside(object).points, q.points);
        let levels = |l: Vec<Vec<[f64; 4]>>| localize_levels(&both, &k, &refs, &cache, &l, &opts, 0);
        assert_eq!(levels(vec![vec![background]]), None);
        assert_eq!(levels(vec![vec![background], vec![background, object]]).as_ref(), Some(&got));
        // Other descriptors: nothing matches, no pose.
        let random: Vec<[u8; 128]> =
            (0..q.len()).map(|_| std::array::from_fn(|_| rng.random_range(0..=255u8))).collect();
        let other = Keypoints::new(q.points.clone(), &random);
        assert!(localize(&other, &k, &refs, &opts, 0).is_none());
    }

    /// The match table answers each keypoint as the full ratio test does,
    /// whichever regions ask first and in whatever order, and computes only
    /// what is asked.
    #[test]
    fn the_match_table_answers_as_the_full_ratio_test() {
        use rand::Rng;
        let (mut rng, pts, desc) = random_object(11);
        let refs = yaw_views(&pts, &desc);
        // Query descriptors: noisy copies of the object's (most match) and
        // random ones (most do not).
        let mut noisy: Vec<[u8; 128]> =
            desc.iter().map(|d| std::array::from_fn(|c| d[c].saturating_add(rng.random_range(0..40u8)))).collect();
        noisy.extend((0..200).map(|_| -> [u8; 128] { std::array::from_fn(|_| rng.random_range(0..=255u8)) }));
        let q = Keypoints::new(vec![DVec2::ZERO; noisy.len()], &noisy);
        let table = MatchTable::new(&q, &refs, 0.8);
        let evens: Vec<usize> = (0..q.len()).step_by(2).collect();
        let all: Vec<usize> = (0..q.len()).rev().collect();
        for (v, view) in refs.iter().enumerate() {
            let full = ratio_matches(&q, 0..q.len(), &view.keypoints, 0.8);
            assert!(full.len() > 50 && full.len() < q.len() - 100, "{} of {}", full.len(), q.len());
            let expect = |idx: &[usize], rows: Range<usize>| -> Vec<(usize, usize)> {
                rows.filter_map(|i| full.iter().find(|m| m.0 == idx[i]).map(|m| (i, m.1))).collect()
            };
            assert_eq!(table.matches(v, &evens, 0..30), expect(&evens, 0..30));
            let known =
                |t: &MatchTable| t.views[v].lock().unwrap().iter().filter(|&&m| m != MatchTable::UNKNOWN).count();
            assert_eq!(known(&table), 30);
            assert_eq!(table.matches(v, &all, 10..q.len() + 5), expect(&all, 10..q.len()));
            assert_eq!(table.matches(v, &evens, 0..evens.len()), expect(&evens, 0..evens.len()));
            // Never asked: the odd keypoints among the last 10.
            assert_eq!(known(&table), q.len() - (q.len() - 10..q.len()).filter(|g| g % 2 == 1).count());
        }
    }

    /// Two retrieved views that share no keypoint (each sees its own half of
    /// the object) give no object points; each one's nearest view by
    /// rotation (`neighbours`), which sees part of the same half and is not
    /// retrieved (fewer matches), gives them, and the pose is found.
    #[test]
    fn nearest_views_give_object_points_where_the_retrieved_views_share_none() {
        let (_, pts, desc) = random_object(5);
        let (k, pose_at) = (TEST_K, test_pose);
        let view = |pose: Pose, seen: Range<usize>| {
            let points =
                pts[seen.clone()].iter().map(|p| k.project(pose.apply(*p)).map(DVec2::from).unwrap()).collect();
            Keypoints::new(points, &desc[seen])
        };
        // (yaw, keypoints seen): A, B are retrieved (150 matches each); A'
        // and B' (100 each) are 0.1 rad from A and B and 0.2-0.4 from the other.
        let refs: Vec<KeypointView> = [(0.2, 0..150), (0.5, 150..300), (0.3, 0..100), (0.6, 150..250)]
            .into_iter()
            .enumerate()
            .map(|(i, (yaw, seen))| {
                let pose = pose_at(yaw);
                KeypointView { source_index: i, keyframe: false, k, pose, keypoints: Arc::new(view(pose, seen)) }
            })
            .collect();
        let truth = pose_at(0.37);
        let q = view(truth, 0..300);
        let opts = |neighbours| KeypointOptions {
            enabled: KeypointSwitch::On,
            retrieve: 2,
            neighbours,
            ..KeypointOptions::default()
        };
        assert_eq!(localize(&q, &k, &refs, &opts(0), 0), None);
        let cache = PairCache::default();
        let got = localize_cached(&q, &k, &refs, &cache, &opts(1), 0).expect("a pose");
        let (angle, dt) = (rotation_error_deg(&truth, &got.pose), translation_error(&truth, &got.pose));
        assert!(angle < 0.2 && dt < 1e-3, "rotation {angle} deg, translation {dt} m");
        // The object points of A's first 100 and B's first 100 keypoints.
        assert!(got.views == [0, 1] && got.pairs == 200 && got.inliers >= 190, "{got:?}");
        // A-B, A-A', B-B': the nearest views by rotation, not the other half's.
        assert_eq!(cache.len(), 3);
    }

    /// Every one of `pts` seen by `pose` (`TEST_K`), orientations 0.
    fn projected(pts: &[DVec3], desc: &[[u8; 128]], pose: Pose) -> Keypoints {
        Keypoints::new(pts.iter().map(|p| TEST_K.project(pose.apply(*p)).map(DVec2::from).unwrap()).collect(), desc)
    }

    /// Four views of `pts` at yaw 0, 0.15, 0.3 and 0.45 rad.
    fn yaw_views(pts: &[DVec3], desc: &[[u8; 128]]) -> Vec<KeypointView> {
        (0..4)
            .map(|i| {
                let pose = test_pose(0.15 * i as f64);
                let keypoints = Arc::new(projected(pts, desc, pose));
                KeypointView { source_index: i, keyframe: false, k: TEST_K, pose, keypoints }
            })
            .collect()
    }

    /// The object points seen by views at yaw 0-0.45 rad, with the query's
    /// keypoints where a camera behind the object (yaw pi + 0.2) would see
    /// them: PnP fits that pose exactly, but it puts the query about 160 deg
    /// from the views its matches came from, which no SIFT match survives;
    /// `max_view_angle` rejects it, 180 keeps it. The same query seen from
    /// yaw 0.37 is kept, with its median view angle under 20 deg.
    #[test]
    fn a_pose_facing_away_from_its_matched_views_is_rejected() {
        let (_, pts, desc) = random_object(7);
        let (k, pose_at) = (TEST_K, test_pose);
        let view = |pose: Pose| projected(&pts, &desc, pose);
        let refs = yaw_views(&pts, &desc);
        // (The orientation check is off, the default: it would reject this pose too.)
        let opts = |max_view_angle| KeypointOptions {
            enabled: KeypointSwitch::On,
            max_view_angle,
            ..KeypointOptions::default()
        };
        let front = pose_at(0.37);
        let got = localize(&view(front), &k, &refs, &opts(60.0), 0).expect("a pose");
        assert!(rotation_error_deg(&front, &got.pose) < 0.1 && got.view_angle_deg < 20.0, "{got:?}");
        let behind = pose_at(std::f64::consts::PI + 0.2);
        assert_eq!(localize(&view(behind), &k, &refs, &opts(60.0), 0), None);
        let kept = localize(&view(behind), &k, &refs, &opts(180.0), 0).expect("a pose");
        assert!(rotation_error_deg(&behind, &kept.pose) < 0.1, "{kept:?}");
        assert!(kept.view_angle_deg > 140.0 && kept.inliers >= 290, "{kept:?}");
    }

    /// The views' keypoints all have orientation 0. A query camera rolled
    /// 90 deg about its optical axis (at yaw 0.37) sees them turned by 90 deg
    /// in the image: with its keypoints' orientations turned by that much
    /// (as SIFT finds them) the rolled pose is kept; with the unturned
    /// orientations of the views, the same points' pose is rejected: it
    /// turns the features 90 deg against what the keypoints show.
    #[test]
    fn a_pose_rolled_against_the_keypoint_orientations_is_rejected() {
        use std::f64::consts::FRAC_PI_2;
        let (_, pts, desc) = random_object(9);
        let (k, pose_at) = (TEST_K, test_pose);
        let view = |pose: Pose| projected(&pts, &desc, pose);
        let refs = yaw_views(&pts, &desc);
        let front = pose_at(0.37);
        let roll = DMat3::from_rotation_z(FRAC_PI_2);
        let rolled = Pose::new(roll * front.r, roll * front.t);
        let opts =
            KeypointOptions { enabled: KeypointSwitch::On, max_orientation_error: 30.0, ..KeypointOptions::default() };
        let turned = view(rolled).with_angles(vec![FRAC_PI_2; pts.len()]);
        let got = localize(&turned, &k, &refs, &opts, 0).expect("a pose");
        assert!(rotation_error_deg(&rolled, &got.pose) < 0.1, "{got:?}");
        assert!(got.orientation_error_deg < 10.0 && got.view_angle_deg < 20.0, "{got:?}");
        assert_eq!(localize(&view(rolled), &k, &refs, &opts, 0), None);
        let off = KeypointOptions { max_orientation_error: 180.0, ..opts };
        let kept = localize(&view(rolled), &k, &refs, &off, 0).expect("a pose");
        assert!(rotation_error_deg(&rolled, &kept.pose) < 0.1, "{kept:?}");
        assert!(kept.orientation_error_deg > 80.0 && kept.orientation_error_deg < 100.0, "{kept:?}");
    }

    /// A real photo (ethiopian_head, 1000 px), or `None` where the shared
    /// data is absent (never under CI).
    #[cfg(not(target_arch = "wasm32"))]
    fn real_photo() -> Option<RgbImage> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/data/captures/ethiopian_head/images/DSC_0007.JPG");
        if !path.is_file() {
            assert!(std::env::var_os("CI").is_none(), "{} missing (CI is set: nothing may be skipped)", path.display());
            return None;
        }
        Some(crate::data::load_rgb(&path).unwrap())
    }

    /// `a`'s ratio-test matches in `b`, those of the same feature (closer
    /// than `within` px), and their median offset per axis.
    #[cfg(not(target_arch = "wasm32"))]
    fn matched_offsets(a: &Keypoints, b: &Keypoints, ratio: f64, within: f64) -> (usize, usize, f64, f64) {
        let matches = ratio_matches(a, 0..a.len(), b, ratio);
        let close: Vec<DVec2> =
            matches.iter().map(|&(i, j)| a.points[i] - b.points[j]).filter(|v| v.length() < within).collect();
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        let (mx, my) = (median(close.iter().map(|v| v.x).collect()), median(close.iter().map(|v| v.y).collect()));
        (matches.len(), close.len(), mx, my)
    }

    /// Downscaled extraction maps keypoints back to full-image pixel centres:
    /// on a real photo (1000 px) extracted at full size and at half and
    /// quarter size, the matched keypoints' positions agree without a bias.
    #[test]
    #[cfg(not(target_arch = "wasm32"))]
    fn downscaled_keypoints_land_on_the_full_size_ones() {
        let Some(image) = real_photo() else { return };
        let region = [0.0, 0.0, image.width() as f64, image.height() as f64];
        let opts = |max_side| KeypointOptions { max_side, ..KeypointOptions::default() };
        let full = extract(&image, region, &opts(1000));
        for side in [500, 250] {
            let small = extract(&image, region, &opts(side));
            // Only matches of the same feature (within 3 px).
            let (matches, close, mx, my) = matched_offsets(&small, &full, 0.6, 3.0);
            eprintln!("{side} px: {close} of {matches} matches within 3 px; median offset ({mx:.3}, {my:.3}) px");
            assert!(close >= 50, "{side} px: {close} close matches");
            assert!(mx.abs() < 0.2 && my.abs() < 0.2, "{side} px: median offset ({mx}, {my}) px");
        }
    }

    /// Orientations are in image coordinates: a real photo turned 90 deg
    /// clockwise (+90 deg from +x towards +y) gives its matched keypoints
    /// orientations 90 deg larger.
    #[test]
    #[cfg(not(target_arch = "wasm32"))]
    fn keypoint_orientations_turn_with_the_image() {
        let Some(image) = real_photo() else { return };
        let image = image::imageops::resize(
            &image,
            500,
            500 * image.height() / image.width(),
            image::imageops::FilterType::Triangle,
        );
        let turned = image::imageops::rotate90(&image);
        let (w, h) = (image.width() as f64, image.height() as f64);
        let opts = KeypointOptions::default();
        let a = extract(&image, [0.0, 0.0, w, h], &opts);
        let b = extract(&turned, [0.0, 0.0, h, w], &opts);
        // rotate90 moves pixel (x, y) to (h - 1 - y, x).
        let turns: Vec<f64> = ratio_matches(&a, 0..a.len(), &b, 0.6)
            .into_iter()
            .filter(|&(i, j)| {
                let p = a.points[i];
                (DVec2::new(h - 1.0 - p.y, p.x) - b.points[j]).length() < 2.0
            })
            .map(|(i, j)| wrap_angle(b.angles[j] - a.angles[i]).to_degrees())
            .collect();
        assert!(turns.len() >= 50, "{} matches of the same feature", turns.len());
        let median = upper_median(&turns);
        eprintln!("{} matches: median turn {median:.2} deg", turns.len());
        assert!((median - 90.0).abs() < 3.0, "median turn {median} deg");
    }

    /// `min_side`: a photo shrunk to 200 px (a small object), upscaled 2x
    /// before extraction, gives keypoints that map back onto those of the
    /// shrunk photo as it is (matched to them, the median offset per axis
    /// is under 0.1 px), and more of them. Whether they localize better is
    /// measured end to end (tests/demo_weights.rs, demo/MODEL.md).
    #[test]
    #[cfg(not(target_arch = "wasm32"))]
    fn upscaled_keypoints_land_on_the_plain_ones() {
        let Some(image) = real_photo() else { return };
        let f = image.width().max(image.height()) as f64 / 200.0;
        let (w, h) = ((image.width() as f64 / f).round() as u32, (image.height() as f64 / f).round() as u32);
        let small = image::imageops::resize(&image, w, h, image::imageops::FilterType::Triangle);
        let region = [0.0, 0.0, w as f64, h as f64];
        let plain = extract(&small, region, &KeypointOptions { min_side: 0, ..KeypointOptions::default() });
        let opts = KeypointOptions::default();
        assert_eq!(opts.scale_for(w.max(h) as f64), 2.0);
        let up = extract(&small, region, &opts);
        let (matches, close, mx, my) = matched_offsets(&up, &plain, 0.6, 1.5);
        eprintln!(
            "{} keypoints upscaled, {} plain; {close} of {matches} matches within 1.5 px, median offset ({mx:.3}, {my:.3}) px",
            up.len(),
            plain.len(),
        );
        assert!(close >= 50, "{close} close matches");
        assert!(mx.abs() < 0.1 && my.abs() < 0.1, "median offset ({mx}, {my}) px");
        assert!(up.len() > plain.len(), "{} keypoints upscaled, {} plain", up.len(), plain.len());
    }

    #[test]
    fn regions_are_resized_towards_max_side_and_min_side() {
        let o = KeypointOptions::default();
        assert_eq!((o.max_side, o.min_side, o.max_upscale), (512, 512, 2.0));
        assert_eq!(o.scale_for(1024.0), 0.5);
        assert_eq!(o.scale_for(512.0), 1.0);
        assert_eq!(o.scale_for(400.0), 1.28);
        assert_eq!(o.scale_for(100.0), 2.0);
        let never = KeypointOptions { min_side: 0, ..o.clone() };
        assert_eq!(never.scale_for(100.0), 1.0);
        let between = KeypointOptions { max_side: 800, min_side: 400, ..o };
        assert_eq!(between.scale_for(600.0), 1.0);
    }

    #[test]
    fn window_levels_cover_the_region() {
        let region = [10.0, 20.0, 100.0, 50.0];
        let levels = window_levels(region, &[0.6]);
        assert_eq!(levels[0], vec![region]);
        // Squares of 30 px stepped by at most 15: 6 along x (10..110), 3 along y (20..70).
        let w = &levels[1];
        assert_eq!(w.len(), 18);
        assert!(w.iter().all(|r| r[2] == 30.0 && r[3] == 30.0));
        assert_eq!((w[0][0], w[0][1]), (10.0, 20.0));
        assert_eq!((w[17][0] + 30.0, w[17][1] + 30.0), (110.0, 70.0));
    }

    #[test]
    fn options_validate() {
        let on = KeypointOptions { enabled: KeypointSwitch::On, ..KeypointOptions::default() };
        assert!(on.validate().is_ok());
        let e = KeypointOptions { retrieve: 1, ..on.clone() }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.retrieve"), "{e}");
        let e = KeypointOptions { ratio: 1.5, ..on.clone() }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.ratio"), "{e}");
        let e = KeypointOptions { detect_side: 8, ..on.clone() }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.detect_side"), "{e}");
        let e = KeypointOptions { max_upscale: 0.5, ..on.clone() }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.max_upscale"), "{e}");
        for bad in [f64::NAN, 0.5, 8.0] {
            let e = KeypointOptions { detect_upscale: bad, ..on.clone() }.validate().unwrap_err().to_string();
            assert!(e.contains("keypoints.detect_upscale"), "{e}");
        }
        let e = KeypointOptions { window_scales: vec![0.5, 1.5], ..on.clone() }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.window_scales"), "{e}");
        let e = KeypointOptions { max_view_angle: 0.0, ..on.clone() }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.max_view_angle"), "{e}");
        let e = KeypointOptions { max_orientation_error: 200.0, ..on.clone() }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.max_orientation_error"), "{e}");
        let e = KeypointOptions { detect_keypoints: 0, ..on }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.detect_keypoints"), "{e}");
        // Off: nothing else is checked; auto (the default) checks them all.
        let off = KeypointOptions { enabled: KeypointSwitch::Off, ..KeypointOptions::default() };
        assert!(KeypointOptions { retrieve: 0, ..off.clone() }.validate().is_ok());
        let e = KeypointOptions { retrieve: 0, ..KeypointOptions::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.retrieve"), "{e}");
        let e = KeypointOptions { auto_min_side: -1.0, ..off }.validate().unwrap_err().to_string();
        assert!(e.contains("keypoints.auto_min_side"), "{e}");
    }
}
