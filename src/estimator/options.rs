//! Estimator settings (SPEC 6) and their validation.

use super::error::{input_error, Result};
use crate::geometry::{RansacOptions, DEFAULT_CROP_SCALE};
use crate::model::WeightPrecision;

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

/// Estimator settings. Defaults follow SPEC 6 and the paper's K = 16 setting.
#[derive(Clone, Debug, PartialEq)]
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
    /// Storage of the weight matrices when [`Estimator::from_checkpoint`](super::Estimator::from_checkpoint)
    /// loads them. Default [`WeightPrecision::Auto`] (f16 for f16 checkpoints
    /// on adapters with `SHADER_F16`).
    pub weight_precision: WeightPrecision,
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
            weight_precision: WeightPrecision::Auto,
        }
    }
}

impl EstimatorOptions {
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
        let px = self.ransac.threshold_px;
        if !(px.is_finite() && px > 0.0) {
            return bad("ransac threshold_px", format!("must be finite and > 0, got {px}"));
        }
        if self.ransac.max_iterations == 0 {
            return bad("ransac max_iterations", "must be at least 1".into());
        }
        Ok(())
    }

    pub(crate) fn ransac(&self) -> RansacOptions {
        RansacOptions { seed: self.seed, ..self.ransac }
    }
}
