//! Estimator settings (SPEC 6) and their validation.
//!
//! [`EstimatorOptions`] is the one description of the options: every front
//! end reads and writes it through serde (the CLI's flags, the JS API in
//! camelCase, the Python keyword arguments, the evaluation reports), so an
//! option is added here and nowhere else. Missing fields take the defaults,
//! unknown fields are an error (a typo would otherwise keep a default).

use serde::{Deserialize, Serialize};

use super::error::{input_error, Result};
use super::keypoints::KeypointOptions;
use crate::geometry::{RansacOptions, DEFAULT_CROP_SCALE};
use crate::model::WeightPrecision;

/// JSON text of `what` options (`estimator`, `track`), parsed.
pub(crate) fn parse_json(json: &str, what: &str) -> Result<serde_json::Value> {
    serde_json::from_str(json).map_err(|e| input_error(format!("{what} options"), format!("not JSON: {e}")))
}

/// Options of type `T` from a JSON object (serde: missing fields default,
/// unknown ones are errors); the error names the field as `{what} option
/// <path>`, e.g. `estimator option ransac.threshold_px`.
pub(crate) fn options_from_json<T: serde::de::DeserializeOwned>(v: serde_json::Value, what: &str) -> Result<T> {
    // serde would also read a struct from an array, by field order.
    if !v.is_object() {
        return Err(input_error(format!("{what} options"), format!("expected a JSON object, got {v}")));
    }
    serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let at = if path == "." { format!("{what} options") } else { format!("{what} option {path}") };
        input_error(at, e.into_inner().to_string())
    })
}

/// `from_json` / `from_json_value` for an options type with a `validate()`:
/// one source for every options struct (estimator, detect, track), so they
/// parse and report errors alike.
macro_rules! json_options {
    ($ty:ty, $what:literal) => {
        impl $ty {
            #[doc = concat!("Options from JSON text (snake_case fields, any subset; the rest default), validated. The error names the field (`", $what, " option <field>: ...`) or the unknown one.")]
            pub fn from_json(json: &str) -> Result<Self> {
                Self::from_json_value($crate::estimator::options::parse_json(json, $what)?)
            }

            /// `from_json` of a parsed value.
            pub fn from_json_value(v: serde_json::Value) -> Result<Self> {
                let o: Self = $crate::estimator::options::options_from_json(v, $what)?;
                o.validate()?;
                Ok(o)
            }
        }
    };
}
pub(crate) use json_options;

json_options!(EstimatorOptions, "estimator");

/// Default confidence threshold `tau_min` (SPEC 6.1).
///
/// Training (SPEC 10) minimizes `tau |y^ - y| - log tau` per pixel, whose
/// optimum is `tau = 1 / E|y^ - y|`, with the error replaced by `E = 1` off the
/// proxy shape: background pixels are trained towards `tau = 1`. A threshold a
/// little above 1 keeps the pixels the network expects to be better than the
/// background level. 1.2 is the value tuned for the shipped model on the
/// validation set (weights_convert/tune_pnp.py: 10 deg / 10 cm accuracy 41.7 %
/// at 1.2 vs 39.6 at 1.0 and 37.5 at 1.5 and 2.0, RANSAC 5 crop px; demo/MODEL.md).
pub const DEFAULT_TAU_MIN: f32 = 1.2;

/// Object box / projected proxy box, per side: the median over the reference
/// views (ground-truth `bbox_obj` against the cuboid proxy projected at the
/// ground-truth pose) of the 12 validation objects (seed 200), 0.876 and 0.882
/// for width and height (per object 0.70 to 1.01), with `bbox_obj`'s width
/// read as BOP writes it. `weights_convert/calibrate_silhouette.py` computes
/// it with the loader's edge convention (width + 1 px): 0.886 and 0.899, both
/// sides pooled 0.893. 0.88 was kept: every figure was measured with it, and
/// boxes off by up to 5 % cost about 1 point (demo/MODEL.md). How loose a
/// capture's proxy (`object_box`) is around its object was not measured.
pub const DEFAULT_SILHOUETTE_SCALE: f64 = 0.88;

/// The box a re-cropping round crops around ([`EstimatorOptions::recrop_rounds`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecropBox {
    /// The proxy box's 8 corners projected at the pose (the reference crop
    /// rule). It is larger than the object's silhouette, which the network's
    /// training crops are cut around.
    Proxy,
    /// The confident footprint: the crop pixels above `tau_min`, 2nd to 98th
    /// percentile per axis, mapped back to the image (close to the
    /// silhouette's box; [`footprint_box`](super::footprint_box)).
    Footprint,
    /// The projected proxy box shrunk about its centre by
    /// [`EstimatorOptions::silhouette_scale`]: an estimate of the object's
    /// own box (what training crops are cut around) from the pose alone.
    Silhouette,
    /// The mean (per edge) of the `Footprint` and `Silhouette` boxes: two
    /// estimates of the object's box whose errors differ (the network's
    /// confident extent, the pose and the proxy's fit); the one that can be
    /// formed when the other cannot. The default: from loose boxes it
    /// measured best of the four on validation data (demo/MODEL.md).
    #[default]
    Blend,
}

/// Estimator settings. Defaults follow SPEC 6 and the paper's K = 16 setting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorOptions {
    /// Reference views kept by farthest-point sampling (`K_ref`). Default 16.
    pub num_refs: usize,
    /// Keep pixels with confidence `tau > tau_min`. Default [`DEFAULT_TAU_MIN`] (1.2, tuned on validation data).
    pub tau_min: f32,
    /// Crop side = `crop_scale * max(w, h)` of the box. Default 1.2 (SPEC 3).
    pub crop_scale: f64,
    /// At most this many kept pixels go to PnP, sampled without replacement
    /// with probability proportional to `tau`. Default 1024.
    pub max_points: usize,
    /// Fewer kept pixels than this is "no pose" (a pose from a handful of
    /// pixels is not worth reporting). Default 16; at least 4 is used.
    pub min_points: usize,
    /// RANSAC: 5 px inlier threshold **in crop pixels**, 1000 iterations,
    /// confidence 0.999, LM polish off (`ransac.refine_lm`). Its `seed` is
    /// replaced by [`EstimatorOptions::seed`].
    pub ransac: RansacOptions,
    /// Seed of the view selection start, the pixel sampling and RANSAC. Every
    /// query uses the same seed, so a query's result does not depend on the
    /// other queries of its batch. Default 0.
    pub seed: u64,
    /// Queries decoded together in one packed `predict` call. Default 16.
    pub query_batch: usize,
    /// Re-cropping rounds: after a pose, crop again around the object's box
    /// estimated from that pose and the maps (`recrop_box`) and estimate again,
    /// keeping the new pose when it has one. A loose box costs accuracy (the network was
    /// trained on crops 1.1-1.4x the object, shifted by at most 8 %); this
    /// recovers it at one more network pass per round. Default 0.
    pub recrop_rounds: usize,
    /// Stop re-cropping a query once its crop moves (centre or side) by less
    /// than this fraction of the side. Default 0.05.
    pub recrop_tolerance: f64,
    /// What a re-crop is cut around. Default [`RecropBox::Blend`].
    pub recrop_box: RecropBox,
    /// Object box / projected proxy box for [`RecropBox::Silhouette`] (and the
    /// box a detection reports). Default [`DEFAULT_SILHOUETTE_SCALE`].
    pub silhouette_scale: f64,
    /// Storage of the weight matrices when [`Estimator::from_checkpoint`](super::Estimator::from_checkpoint)
    /// loads them. Default [`WeightPrecision::Auto`] (f16 for f16 checkpoints
    /// on adapters with `SHADER_F16`).
    pub weight_precision: WeightPrecision,
    /// Decoder memory: `None` attends to every reference token (K x N); `Some(d)`
    /// keeps only the tokens whose patch lies within `d` patches of the
    /// reference's proxy silhouette (the rest are mostly background), which
    /// shortens every cross-attention. Default `None` (demo/MODEL.md: accuracy
    /// and time of d = 0, 1, 2).
    pub memory_dilation: Option<usize>,
    /// References around the pose: after the last pass (the re-crops
    /// included), estimate each posed query once more from the same crop,
    /// with the `local_refs` views of the reference pool (`ref_pool`) nearest
    /// the pose's viewing direction, filled up to `num_refs` in FPS order; the
    /// new pose replaces the first when it has one. The first pass sees
    /// references spread over the whole sphere (FPS), the second the ones
    /// near the object's side in view, at one more network pass per query and
    /// a pool encoded instead of `num_refs` views. Detection does not use it
    /// (measured without a gain). 0 = off. Default 0 (demo/MODEL.md: 8 gives
    /// 53.1 % ADD(S) on the synthetic test set against 46.2 %, at twice the
    /// network time).
    pub local_refs: usize,
    /// Reference views encoded when `local_refs` > 0: the first `ref_pool` of
    /// the FPS order (its first `num_refs` are the first pass's references).
    /// Default 64.
    pub ref_pool: usize,
    /// Depth self-calibration: estimate the `depth_calibration` reference
    /// views that follow the first pass's in FPS order as queries (cropped
    /// around `depth_calibration_box`), once per reference set, and divide
    /// every pose's translation by the median estimated / true depth of those
    /// views
    /// ([`DepthCalibration`](super::DepthCalibration); SPEC 6.6d). The
    /// network's depth error on an unseen object is partly one scale for all
    /// its views; this measures and removes it, at one network pass per view
    /// (two with `local_refs`), once. 0 = off. Default 0 (demo/MODEL.md: 16
    /// gives 49.0 % ADD(S) on the synthetic test set against 46.2 %, and 55.8
    /// against 53.1 % with `local_refs` 8; it does not help on the real
    /// captures and loses on the real validation capture).
    pub depth_calibration: usize,
    /// The box a calibration view without a given box is cropped around, as
    /// a fraction of its projected proxy box (both sides, about its centre).
    /// Match it to the query boxes: the network's depth depends on how tight
    /// the crop is. Default [`DEFAULT_SILHOUETTE_SCALE`] (0.88: boxes around
    /// the object itself, as `bbox_obj` of the synthetic sets, a detection or a
    /// re-crop); 1.0 for query boxes that are the projected proxy box (the
    /// capture import's `bbox_obj`).
    pub depth_calibration_box: f64,
    /// Keypoint localization (SPEC 6.6e): after the network's passes, locate
    /// the query against the reference photos' SIFT keypoints (retrieval,
    /// triangulation between the retrieved views' known poses, PnP); a pose
    /// with enough inliers replaces the network's. For photographs with
    /// texture and references a few degrees apart (a capture's frames). By
    /// default `auto`: on where the reference boxes' median side is at least
    /// `auto_min_side` (128 px; demo/MODEL.md: the real captures' figures),
    /// off for small renders. Native only.
    pub keypoints: KeypointOptions,
}

impl Default for EstimatorOptions {
    fn default() -> Self {
        Self {
            num_refs: 16,
            tau_min: DEFAULT_TAU_MIN,
            crop_scale: DEFAULT_CROP_SCALE,
            max_points: 1024,
            min_points: 16,
            ransac: RansacOptions::default(),
            seed: 0,
            query_batch: 16,
            recrop_rounds: 0,
            recrop_tolerance: 0.05,
            recrop_box: RecropBox::Blend,
            silhouette_scale: DEFAULT_SILHOUETTE_SCALE,
            weight_precision: WeightPrecision::Auto,
            memory_dilation: None,
            local_refs: 0,
            ref_pool: 64,
            depth_calibration: 0,
            depth_calibration_box: DEFAULT_SILHOUETTE_SCALE,
            keypoints: KeypointOptions::default(),
        }
    }
}

impl EstimatorOptions {
    /// Options as a JSON value (every field, snake_case).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("options serialize")
    }

    /// Reject options that would make every estimate fail or misbehave.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &str, msg: String| Err(input_error(format!("estimator option {name}"), msg));
        if self.num_refs == 0 {
            return bad("num_refs", "must be at least 1".into());
        }
        if !self.tau_min.is_finite() {
            return bad("tau_min", format!("must be finite, got {}", self.tau_min));
        }
        if !(self.crop_scale.is_finite() && self.crop_scale > 0.0) {
            return bad("crop_scale", format!("must be finite and > 0, got {}", self.crop_scale));
        }
        if self.max_points < 4 {
            return bad("max_points", format!("PnP needs at least 4 points, got {}", self.max_points));
        }
        if self.query_batch == 0 {
            return bad("query_batch", "must be at least 1".into());
        }
        if !(self.recrop_tolerance.is_finite() && self.recrop_tolerance >= 0.0) {
            return bad("recrop_tolerance", format!("must be finite and >= 0, got {}", self.recrop_tolerance));
        }
        if !(self.silhouette_scale.is_finite() && self.silhouette_scale > 0.0 && self.silhouette_scale <= 2.0) {
            return bad("silhouette_scale", format!("must be in (0, 2], got {}", self.silhouette_scale));
        }
        if self.local_refs > self.num_refs {
            return bad("local_refs", format!("at most num_refs ({}), got {}", self.num_refs, self.local_refs));
        }
        if self.local_refs > 0 && self.ref_pool < self.num_refs {
            return bad("ref_pool", format!("at least num_refs ({}), got {}", self.num_refs, self.ref_pool));
        }
        if self.local_refs > 0 && self.memory_dilation.is_some() {
            return bad(
                "local_refs",
                "cannot be combined with memory_dilation (a pruned memory has no whole references)".into(),
            );
        }
        let b = self.depth_calibration_box;
        if !(b.is_finite() && b > 0.0 && b <= 2.0) {
            return bad("depth_calibration_box", format!("must be in (0, 2], got {b}"));
        }
        if self.depth_calibration > 0 && self.memory_dilation.is_some() {
            return bad(
                "depth_calibration",
                "cannot be combined with memory_dilation (a pruned memory has no whole references)".into(),
            );
        }
        self.keypoints.validate()?;
        let px = self.ransac.threshold_px;
        if !(px.is_finite() && px > 0.0) {
            return bad("ransac threshold_px", format!("must be finite and > 0, got {px}"));
        }
        if self.ransac.max_iterations == 0 {
            return bad("ransac max_iterations", "must be at least 1".into());
        }
        Ok(())
    }

    /// Reference views the builder encodes: the pool when `local_refs` is on,
    /// else `num_refs`.
    pub fn encoded_refs(&self) -> usize {
        if self.local_refs > 0 {
            self.ref_pool.max(self.num_refs)
        } else {
            self.num_refs
        }
    }

    /// Reference views the builder selects (FPS order; it reads the images
    /// of those it uses): [`EstimatorOptions::encoded_refs`], or the first
    /// `num_refs + depth_calibration` when that is more (the calibration
    /// views follow the first pass's), or the first `keypoints.max_views`
    /// when keypoint localization can run (`On`, or `Auto`, which decides
    /// from these views' boxes) and that is more.
    pub fn loaded_refs(&self) -> usize {
        let calibrated = match self.depth_calibration {
            0 => self.encoded_refs(),
            m => self.encoded_refs().max(self.num_refs + m),
        };
        match self.keypoints.enabled.may_run() {
            true => calibrated.max(self.keypoints.max_views),
            false => calibrated,
        }
    }

    pub(crate) fn ransac(&self) -> RansacOptions {
        RansacOptions { seed: self.seed, ..self.ransac }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_round_trip_and_partial_options() {
        let d = EstimatorOptions::default();
        assert_eq!(EstimatorOptions::from_json(&d.to_json().to_string()).unwrap(), d);
        assert_eq!(EstimatorOptions::from_json("{}").unwrap(), d);
        let o = EstimatorOptions::from_json(
            r#"{"num_refs": 8, "ransac": {"threshold_px": 7.5}, "weight_precision": "f16"}"#,
        )
        .unwrap();
        let want = EstimatorOptions {
            num_refs: 8,
            ransac: RansacOptions { threshold_px: 7.5, ..d.ransac },
            weight_precision: WeightPrecision::F16,
            ..d.clone()
        };
        assert_eq!(o, want);
        // Every field is written, nested RANSAC included.
        let j = d.to_json();
        for key in ["num_refs", "tau_min", "crop_scale", "max_points", "min_points", "seed", "query_batch"] {
            assert!(j.get(key).is_some(), "{key} missing from {j}");
        }
        assert_eq!(j["ransac"]["max_iterations"], 1000);
        assert_eq!(j["weight_precision"], "auto");
    }

    #[test]
    fn views_the_builder_loads() {
        let o = |j: &str| EstimatorOptions::from_json(j).unwrap();
        // Keypoints off: the network's views only.
        let off = |j: &str| {
            let mut v: serde_json::Value = serde_json::from_str(j).unwrap();
            v["keypoints"]["enabled"] = false.into();
            EstimatorOptions::from_json_value(v).unwrap().loaded_refs()
        };
        assert_eq!(off("{}"), 16);
        // The calibration views follow the first pass's 16 in FPS order ...
        assert_eq!(off(r#"{"depth_calibration": 16}"#), 32);
        // ... inside the pool of 64 when there is one, beyond it when it is shorter.
        assert_eq!(off(r#"{"local_refs": 8, "depth_calibration": 16}"#), 64);
        assert_eq!(off(r#"{"local_refs": 8, "ref_pool": 20, "depth_calibration": 16}"#), 32);
        assert_eq!(o(r#"{"keypoints": {"enabled": true}}"#).loaded_refs(), 128);
        assert_eq!(o(r#"{"keypoints": {"enabled": true, "max_views": 8}, "local_refs": 4}"#).loaded_refs(), 64);
        assert_eq!(o(r#"{"keypoints": {"enabled": true, "max_views": 8}}"#).loaded_refs(), 16);
        // `auto` (the default) selects the keypoint views and
        // decides from their boxes which images it reads.
        assert_eq!(o("{}").loaded_refs(), 128);
    }

    #[test]
    fn keypoint_switch_json() {
        use crate::estimator::KeypointSwitch;
        let o = |j: &str| EstimatorOptions::from_json(j).map(|o| o.keypoints.enabled);
        assert_eq!(o("{}").unwrap(), KeypointSwitch::Auto);
        assert_eq!(o(r#"{"keypoints": {"enabled": true}}"#).unwrap(), KeypointSwitch::On);
        assert_eq!(o(r#"{"keypoints": {"enabled": false}}"#).unwrap(), KeypointSwitch::Off);
        assert_eq!(o(r#"{"keypoints": {"enabled": "auto"}}"#).unwrap(), KeypointSwitch::Auto);
        let e = o(r#"{"keypoints": {"enabled": "yes"}}"#).unwrap_err().to_string();
        assert!(e.contains("keypoints.enabled") && e.contains("\"auto\""), "{e}");
        assert_eq!(EstimatorOptions::default().to_json()["keypoints"]["enabled"], "auto");
        // Auto runs from auto_min_side up, and only where a box is known.
        let k = crate::estimator::KeypointOptions::default();
        assert!(k.runs_for(Some(128.0)) && !k.runs_for(Some(127.0)) && !k.runs_for(None));
        let on = crate::estimator::KeypointOptions { enabled: KeypointSwitch::On, ..k };
        assert!(on.runs_for(Some(10.0)) && on.runs_for(None));
    }

    #[test]
    fn json_errors_name_the_field() {
        let err = |s: &str| EstimatorOptions::from_json(s).unwrap_err().to_string();
        let e = err(r#"{"tau_mn": 1.5}"#);
        assert!(e.contains("unknown field `tau_mn`") && e.contains("`tau_min`"), "{e}");
        let e = err(r#"{"ransac": {"threshold_px": "five"}}"#);
        assert!(e.starts_with("estimator option ransac.threshold_px: invalid type"), "{e}");
        let e = err(r#"{"ransac": {"thresh": 3}}"#);
        assert!(e.contains("unknown field `thresh`"), "{e}");
        let e = err(r#"{"weight_precision": "f8"}"#);
        assert!(e.contains("weight_precision") && e.contains("f16"), "{e}");
        let e = err(r#"{"num_refs": 0}"#);
        assert!(e.contains("num_refs") && e.contains("at least 1"), "{e}");
        let e = err(r#"{"silhouette_scale": 0}"#);
        assert!(e.contains("silhouette_scale") && e.contains("(0, 2]"), "{e}");
        let e = err(r#"{"recrop_box": "tight"}"#);
        assert!(e.contains("recrop_box") && e.contains("blend"), "{e}");
        let e = err(r#"{"local_refs": 17}"#);
        assert!(e.contains("local_refs") && e.contains("at most num_refs (16)"), "{e}");
        let e = err(r#"{"local_refs": 8, "ref_pool": 12}"#);
        assert!(e.contains("ref_pool") && e.contains("at least num_refs"), "{e}");
        let e = err(r#"{"local_refs": 8, "memory_dilation": 1}"#);
        assert!(e.contains("local_refs") && e.contains("memory_dilation"), "{e}");
        let e = err(r#"{"depth_calibration_box": 0}"#);
        assert!(e.contains("depth_calibration_box") && e.contains("(0, 2]"), "{e}");
        let e = err(r#"{"depth_calibration": 16, "memory_dilation": 1}"#);
        assert!(e.contains("depth_calibration") && e.contains("memory_dilation"), "{e}");
        let o = EstimatorOptions::from_json(r#"{"recrop_box": "silhouette", "silhouette_scale": 0.8}"#).unwrap();
        assert_eq!((o.recrop_box, o.silhouette_scale), (RecropBox::Silhouette, 0.8));
        let e = err("[1, 2]");
        assert!(e.starts_with("estimator options:"), "{e}");
        assert!(err("{").contains("not JSON"));
    }
}
