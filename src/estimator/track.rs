//! Tracking an object through a sequence of frames (a video, or a capture
//! in capture order): each frame is cropped around the proxy box projected
//! at the previous frame's pose (then re-cropped as the estimator's
//! `recrop_rounds` say), so only the first frame needs a box.
//!
//! A frame whose pose is weak (fewer inliers or a lower mean confidence than
//! [`TrackOptions`] ask) or missing is *lost*: its pose is reported but the
//! next frame keeps the last good box, so one bad frame does not send the
//! crop away from the object.

use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::options::{options_from_json, parse_json};
use super::query::projected_proxy_box;
use super::{EncodedReferences, Estimate, Estimator, Query, Result};
use crate::geometry::Intrinsics;

/// When a frame counts as lost.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackOptions {
    /// Fewer RANSAC inliers than this: lost. Default 16.
    pub min_inliers: usize,
    /// A lower mean confidence of the kept pixels: lost. Default 0 (off).
    pub min_confidence: f64,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self { min_inliers: 16, min_confidence: 0.0 }
    }
}

impl TrackOptions {
    /// From JSON text (snake_case fields, any subset); the error names the field.
    pub fn from_json(json: &str) -> Result<Self> {
        Self::from_json_value(parse_json(json, "track")?)
    }

    /// [`TrackOptions::from_json`] of a parsed value.
    pub fn from_json_value(v: serde_json::Value) -> Result<Self> {
        options_from_json(v, "track")
    }
}

/// One tracked frame.
#[derive(Clone, Debug)]
pub struct TrackedFrame {
    /// Frame number, from 0.
    pub index: usize,
    /// The box the frame was first cropped around (x, y, w, h).
    pub bbox: [f64; 4],
    pub estimate: Estimate,
    /// The pose was missing or weak: the next frame keeps this frame's box.
    pub lost: bool,
}

/// The state carried from frame to frame.
pub struct Tracker<'a> {
    est: &'a Estimator,
    refs: &'a EncodedReferences,
    opts: TrackOptions,
    bbox: [f64; 4],
    next: usize,
}

/// `b` clipped to a `w x h` image; `None` when nothing is left.
fn clip_box(b: [f64; 4], w: f64, h: f64) -> Option<[f64; 4]> {
    let (x0, y0) = (b[0].max(0.0), b[1].max(0.0));
    let (x1, y1) = ((b[0] + b[2]).min(w), (b[1] + b[3]).min(h));
    (x1 > x0 && y1 > y0).then_some([x0, y0, x1 - x0, y1 - y0])
}

impl<'a> Tracker<'a> {
    /// Start with the first frame's box.
    pub fn new(est: &'a Estimator, refs: &'a EncodedReferences, first_box: [f64; 4], opts: TrackOptions) -> Self {
        Tracker { est, refs, opts, bbox: first_box, next: 0 }
    }

    /// The box the next frame will be cropped around.
    pub fn bbox(&self) -> [f64; 4] {
        self.bbox
    }

    /// Estimate the next frame (`k`: its intrinsics) and move the box.
    pub async fn next(&mut self, image: &RgbImage, k: Intrinsics) -> Result<TrackedFrame> {
        let used = self.bbox;
        let query = Query { image, k, bbox: used };
        let estimate = self.est.estimate(self.refs, &[query]).await?.pop().expect("one estimate per query");
        let good = estimate
            .result
            .as_ref()
            .is_ok_and(|p| p.inliers >= self.opts.min_inliers && p.mean_confidence >= self.opts.min_confidence);
        // The next box: this pose's projected proxy box, clipped to the image
        // (as the evaluation's query boxes are).
        let moved = estimate
            .pose()
            .filter(|_| good)
            .and_then(|p| projected_proxy_box(&k, p, &self.refs.proxy))
            .and_then(|b| clip_box(b, image.width() as f64, image.height() as f64));
        if let Some(b) = moved {
            self.bbox = b;
        }
        let index = self.next;
        self.next += 1;
        Ok(TrackedFrame { index, bbox: used, estimate, lost: moved.is_none() })
    }
}

#[cfg(test)]
mod tests {
    use super::clip_box;

    #[test]
    fn boxes_are_clipped_to_the_image() {
        assert_eq!(clip_box([-10.0, 5.0, 30.0, 10.0], 100.0, 50.0), Some([0.0, 5.0, 20.0, 10.0]));
        assert_eq!(clip_box([90.0, 40.0, 30.0, 30.0], 100.0, 50.0), Some([90.0, 40.0, 10.0, 10.0]));
        assert_eq!(clip_box([120.0, 0.0, 10.0, 10.0], 100.0, 50.0), None);
    }
}
