//! Tracking an object through a sequence of frames (a video, or a capture
//! in capture order): each frame is cropped around the proxy box projected
//! at the previous frame's pose and shrunk to the object's own box
//! (`silhouette_scale`; then re-cropped as the estimator's
//! `recrop_rounds` say), so only the first frame needs a box, and not even
//! that one: a tracker started without a box detects the object
//! ([`Estimator::detect`]) in the first frame.
//!
//! A frame whose pose is weak (fewer inliers or a lower mean confidence than
//! [`TrackOptions`] ask) or missing is *lost*. With `redetect` (the default)
//! the object is then searched for in the whole frame; a detection whose
//! pose passes the same test replaces the frame's estimate and the track
//! goes on from it. Otherwise the lost frame's pose is reported but the next
//! frame keeps the last good box, so one bad frame does not send the crop
//! away from the object. A detection costs the detector's grid (about 80
//! decoder passes), so it runs only on lost frames.
//!
//! With keypoint localization, frames it localizes firmly become keyframes
//! (SPEC 6.6c): the later frames are matched against them as well as the
//! references, which matters where the references are far apart and
//! consecutive frames are close.

use glam::DVec3;
use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::detect::DetectOptions;
use super::error::{input_error, NoPose};
use super::keypoints::{extract as extract_keypoints, KeypointView, PairCache};
use super::options::{json_options, RecropBox};
use super::query::projected_box_in;
use super::{EncodedReferences, Estimate, Estimator, Query, Result};
use crate::geometry::{viewing_direction, Intrinsics};

/// When a frame counts as lost, and what then.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackOptions {
    /// Fewer RANSAC inliers than this: lost. Default 16 (a floor: on the
    /// validation sequences wrong poses had up to ~1000 inliers, so the
    /// inlier count does not tell them apart).
    pub min_inliers: usize,
    /// A lower mean confidence of the kept pixels: lost. Default 2.0,
    /// measured with the shipped weights on validation sequences (six
    /// synthetic ones never trained on and the validation capture, tracked
    /// without re-detection): it flags 58 of the 67 frames with no pose or a
    /// rotation error above 30 deg and 1 of the 102 within 10 deg. The
    /// confidence scale belongs to the weights: measure it again for others.
    pub min_confidence: f64,
    /// Search the whole frame again ([`Estimator::detect`]) when a frame is
    /// lost. Default true.
    pub redetect: bool,
    /// The detector's grid and refinement (for re-detection and for a
    /// tracker started without a box).
    pub detect: DetectOptions,
    /// Keyframes: a frame localized by keypoints with at least
    /// `keyframe_inliers` inliers, seen from a direction at least
    /// `keyframe_spacing_deg` from every reference view and keyframe, joins
    /// the reference keypoints for the frames after it (its keypoints with
    /// its localized pose), so a sequence is matched against its own recent
    /// frames where the references are far apart. At most this many are
    /// kept (the oldest goes); 0 = none. Default 16.
    pub keyframes: usize,
    /// Default 30 (twice the localization's `min_inliers`: a keyframe's
    /// pose error is carried into the frames matched against it).
    pub keyframe_inliers: usize,
    /// Default 5.
    pub keyframe_spacing_deg: f64,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self {
            min_inliers: 16,
            min_confidence: 2.0,
            redetect: true,
            detect: DetectOptions::default(),
            keyframes: 16,
            keyframe_inliers: 30,
            keyframe_spacing_deg: 5.0,
        }
    }
}

json_options!(TrackOptions, "track");

impl TrackOptions {
    /// Reject options that would make tracking fail (the re-detection's).
    pub fn validate(&self) -> Result<()> {
        let s = self.keyframe_spacing_deg;
        if !(s.is_finite() && s >= 0.0) {
            return Err(input_error("track option keyframe_spacing_deg", format!("must be finite and >= 0, got {s}")));
        }
        self.detect.validate()
    }

    /// Whether `e` is a pose the track can go on from.
    pub fn is_good(&self, e: &Estimate) -> bool {
        // A keypoint-localized pose passed its own inlier test.
        e.result.as_ref().is_ok_and(|p| {
            p.keypoints.is_some() || (p.inliers >= self.min_inliers && p.mean_confidence >= self.min_confidence)
        })
    }
}

/// One tracked frame.
#[derive(Clone, Debug)]
pub struct TrackedFrame {
    /// Frame number, from 0.
    pub index: usize,
    /// The box behind the estimate (x, y, w, h): the box the frame was
    /// cropped around, or the detected box when `redetected`; the whole frame
    /// when a detection found nothing and there was no box to fall back on.
    pub bbox: [f64; 4],
    pub estimate: Estimate,
    /// The estimate comes from a detection in the whole frame (the first
    /// frame without a box, or a lost frame with `redetect`).
    pub redetected: bool,
    /// The pose was missing or weak (after any re-detection): the next frame
    /// keeps the last good box.
    pub lost: bool,
}

/// The state carried from frame to frame.
pub struct Tracker<'a> {
    est: &'a Estimator,
    refs: &'a EncodedReferences,
    opts: TrackOptions,
    /// `None` until a first box is given or detected.
    bbox: Option<[f64; 4]>,
    next: usize,
    /// The references' keypoint views, then the keyframes (slot `i` of the
    /// ring at position `refs.keypoints.len() + i`).
    views: Vec<KeypointView>,
    /// Pairs of `views`: the references' own, seeded from `refs`, and the
    /// keyframes' (forgotten when a slot is reused).
    pairs: PairCache,
    /// The ring slot the next keyframe takes.
    slot: usize,
}

/// `b` clipped to a `w x h` image; `None` when nothing is left.
pub(crate) fn clip_box(b: [f64; 4], w: f64, h: f64) -> Option<[f64; 4]> {
    let (x0, y0) = (b[0].max(0.0), b[1].max(0.0));
    let (x1, y1) = ((b[0] + b[2]).min(w), (b[1] + b[3]).min(h));
    (x1 > x0 && y1 > y0).then_some([x0, y0, x1 - x0, y1 - y0])
}

impl<'a> Tracker<'a> {
    /// Start with the first frame's box, or without one (`None`: the first
    /// frame is detected).
    pub fn new(
        est: &'a Estimator,
        refs: &'a EncodedReferences,
        first_box: Option<[f64; 4]>,
        opts: TrackOptions,
    ) -> Self {
        let pairs = PairCache::seeded_from(&refs.keypoint_pairs);
        Tracker { est, refs, opts, bbox: first_box, next: 0, views: refs.keypoints.clone(), pairs, slot: 0 }
    }

    /// Keyframes held now.
    pub fn keyframes(&self) -> usize {
        self.views.len() - self.refs.keypoints.len()
    }

    /// Make frame `index` (`image`, `k`, its estimate `e`) a keyframe if
    /// [`TrackOptions::keyframes`] says so.
    fn add_keyframe(&mut self, index: usize, image: &RgbImage, k: &Intrinsics, e: &Estimate) {
        let o = &self.opts;
        let Some(p) =
            e.result.as_ref().ok().filter(|p| p.keypoints.as_ref().is_some_and(|kp| kp.inliers >= o.keyframe_inliers))
        else {
            return;
        };
        if o.keyframes == 0 {
            return;
        }
        let centre = DVec3::from_array(self.refs.proxy.centre);
        let Some(dir) = viewing_direction(&p.pose, centre) else { return };
        let cos = o.keyframe_spacing_deg.to_radians().cos();
        if self.views.iter().filter_map(|v| viewing_direction(&v.pose, centre)).any(|d| d.dot(dir) > cos) {
            return;
        }
        // Its keypoints inside its projected proxy box, as a reference view's.
        let Some(region) = projected_box_in(k, &p.pose, &self.refs.proxy, image) else { return };
        let keypoints = extract_keypoints(image, region, &self.est.options().keypoints);
        let base = self.refs.keypoints.len();
        let view =
            KeypointView { source_index: index, keyframe: true, k: *k, pose: p.pose, keypoints: keypoints.into() };
        if self.views.len() - base < o.keyframes {
            self.views.push(view);
        } else {
            let at = base + self.slot;
            self.pairs.forget(at);
            self.views[at] = view;
        }
        self.slot = (self.slot + 1) % o.keyframes;
    }

    /// The box the next frame will be cropped around (`None`: it will be detected).
    pub fn bbox(&self) -> Option<[f64; 4]> {
        self.bbox
    }

    /// Estimate the next frame (`k`: its intrinsics) and move the box.
    pub async fn next(&mut self, image: &RgbImage, k: Intrinsics) -> Result<TrackedFrame> {
        let (w, h) = (image.width() as f64, image.height() as f64);
        let mut tracked = match self.bbox {
            Some(bbox) => {
                let q = [Query { image, k, bbox }];
                let e = self.est.estimate_with_views(self.refs, &q, &self.views, &self.pairs).await?;
                Some((bbox, e.into_iter().next().expect("one estimate per query")))
            }
            None => None,
        };
        let mut redetected = false;
        let weak = tracked.as_ref().is_none_or(|(_, e)| !self.opts.is_good(e));
        if weak && (tracked.is_none() || self.opts.redetect) {
            let best = self.est.detect(self.refs, image, k, &self.opts.detect).await?.into_iter().next();
            if let Some(d) = best.filter(|d| tracked.is_none() || self.opts.is_good(&d.estimate)) {
                tracked = Some((d.bbox, d.estimate));
                redetected = true;
            }
        }
        let (used, estimate) = tracked.unwrap_or_else(|| {
            let why = NoPose::NotDetected("no candidate crop of the frame gave a pose".into());
            ([0.0, 0.0, w, h], Estimate::invalid(why, 0.0))
        });
        // The next box: this pose's projected proxy box shrunk to the object's
        // own box (`silhouette_scale`, the box the crop rule expects), clipped
        // to the image (as the evaluation's query boxes are).
        let moved = Some(&estimate)
            .filter(|e| self.opts.is_good(e))
            .and_then(|e| self.est.next_box(self.refs, &k, e, RecropBox::Silhouette))
            .and_then(|b| clip_box(b, w, h));
        if moved.is_some() {
            self.bbox = moved;
        }
        let index = self.next;
        self.next += 1;
        self.add_keyframe(index, image, &k, &estimate);
        Ok(TrackedFrame { index, bbox: used, estimate, redetected, lost: moved.is_none() })
    }
}

#[cfg(test)]
mod tests {
    use super::{clip_box, TrackOptions};

    #[test]
    fn track_options_from_json_validate_the_detector() {
        let o = TrackOptions::from_json(r#"{"redetect": false, "detect": {"scales": [0.9, 0.6]}}"#).unwrap();
        assert!(!o.redetect && o.detect.scales == [0.9, 0.6] && o.min_confidence == 2.0);
        let e = TrackOptions::from_json(r#"{"detect": {"scales": []}}"#).unwrap_err().to_string();
        assert!(e.contains("detect option scales"), "{e}");
        let e = TrackOptions::from_json(r#"{"detect": {"strid": 0.5}}"#).unwrap_err().to_string();
        assert!(e.contains("track option detect") && e.contains("strid"), "{e}");
        assert_eq!(TrackOptions::from_json("{}").unwrap(), TrackOptions::default());
    }

    #[test]
    fn boxes_are_clipped_to_the_image() {
        assert_eq!(clip_box([-10.0, 5.0, 30.0, 10.0], 100.0, 50.0), Some([0.0, 5.0, 20.0, 10.0]));
        assert_eq!(clip_box([90.0, 40.0, 30.0, 30.0], 100.0, 50.0), Some([90.0, 40.0, 10.0, 10.0]));
        assert_eq!(clip_box([120.0, 0.0, 10.0, 10.0], 100.0, 50.0), None);
    }
}
