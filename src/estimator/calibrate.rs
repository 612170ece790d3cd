//! Depth self-calibration (SPEC 6.6d): the network's depth bias on one
//! object, measured on the object's own reference views.
//!
//! On an unseen object the network's coordinate maps tend to be a little too
//! small or too large as a whole, so PnP puts the object too near or too far
//! by a few percent, the same way in every view (demo/MODEL.md: the log depth
//! ratios of two queries of one object correlate at any angle between them,
//! their rotation errors do not). Reference views have known poses, so the
//! ones that come after the first pass's in FPS order (views between its
//! references, as a query's usually is) are estimated as queries, and the
//! median of estimated / true depth over them is the object's depth scale;
//! every later pose's translation is divided by it.

use super::clock::Clock;
use super::error::{Context, Result};
use super::query::{Estimate, Query};
use super::references::EncodedReferences;
use super::Estimator;
use crate::geometry::{rotation_error_deg, CropBox};

/// Calibration views whose pose is further off than this in rotation are
/// not counted: a pose the network got wrong tells nothing about its depth
/// scale (20, 45 and 180 deg gave about the same in a first offline check on
/// validation data).
pub const CALIBRATION_MAX_ROTATION_DEG: f64 = 45.0;

/// Fewer usable views than this leaves the scale at 1.
pub const CALIBRATION_MIN_VIEWS: usize = 3;

/// What [`Estimator::depth_calibration`] measured on one reference set.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthCalibration {
    /// Estimated over true depth, the median over the counted views; every
    /// pose's translation is divided by it. 1 when calibration is off or too
    /// few views were usable.
    pub scale: f64,
    /// Calibration views estimated.
    pub views: usize,
    /// `ln(estimated / true depth)` of every usable view, in view order.
    pub log_ratios: Vec<f64>,
    /// Wall time of the calibration views' estimates, milliseconds.
    pub ms: f64,
}

impl DepthCalibration {
    /// No calibration: scale 1, nothing measured.
    pub fn off() -> Self {
        DepthCalibration { scale: 1.0, views: 0, log_ratios: Vec::new(), ms: 0.0 }
    }

    /// Views that counted (a pose within [`CALIBRATION_MAX_ROTATION_DEG`]).
    pub fn used(&self) -> usize {
        self.log_ratios.len()
    }

    /// The scale the views give: `exp(median log ratio)`, or 1 with fewer
    /// than [`CALIBRATION_MIN_VIEWS`].
    pub fn from_log_ratios(views: usize, log_ratios: Vec<f64>, ms: f64) -> Self {
        let scale = match crate::stats::median(&log_ratios) {
            Some(m) if log_ratios.len() >= CALIBRATION_MIN_VIEWS => m.exp(),
            _ => 1.0,
        };
        DepthCalibration { scale, views, log_ratios, ms }
    }

    /// Divide the translation of `e`'s pose (if any) by the scale.
    pub(crate) fn apply(&self, e: &mut Estimate) {
        if self.scale != 1.0 {
            if let Ok(p) = &mut e.result {
                p.pose.t /= self.scale;
            }
        }
    }
}

impl Estimator {
    /// The depth calibration of `refs` (on its
    /// [`calibration_views`](EncodedReferences::calibration_views)), measured
    /// on the first call and kept in `refs`;
    /// [`DepthCalibration::off`] when the option is 0. [`Estimator::estimate`]
    /// and detection call it themselves; call it first to report it or to keep
    /// its time out of the first query's.
    pub async fn depth_calibration<'r>(&self, refs: &'r EncodedReferences) -> Result<&'r DepthCalibration> {
        if let Some(c) = refs.depth.get() {
            return Ok(c);
        }
        let c = self.calibrate_depth(refs).await?;
        Ok(refs.depth.get_or_init(|| c))
    }

    async fn calibrate_depth(&self, refs: &EncodedReferences) -> Result<DepthCalibration> {
        let views = &refs.calibration_views;
        if self.options.depth_calibration == 0 || views.is_empty() {
            return Ok(DepthCalibration::off());
        }
        let clock = Clock::start();
        // Each view's own crop, given as the whole image: its crop is itself.
        let whole = CropBox { x0: 0.0, y0: 0.0, side: self.img_size() as f64 };
        let bbox = whole.square_box(self.options.crop_scale);
        let queries: Vec<Query<'_>> = views.iter().map(|v| Query { image: &v.image, k: v.k, bbox }).collect();
        // The first pass, batched: the views are not in its memory.
        let mut out = self.estimate_crops_with(&refs.proxy, &refs.set, &queries).await?;
        if let (Some(pool), true) = (&refs.pool, self.options.local_refs > 0) {
            for (i, (e, q)) in out.iter_mut().zip(&queries).enumerate() {
                // The view's FPS position; inside the pool it is left out, as a
                // query's own view is not among the references.
                let pos = self.options.num_refs + i;
                let skip = (pos < pool.views.len()).then_some(pos);
                let Some(pose) = e.pose() else { continue };
                let Some(chosen) =
                    pool.around_without(pose, &refs.proxy, self.options.local_refs, self.options.num_refs, skip)
                else {
                    continue;
                };
                let what = || format!("depth calibration on reference view {}", views[i].source_index);
                let set = self.model.reference_subset(&pool.set, &chosen).context(what)?;
                let local = self.estimate_crops_with(&refs.proxy, &set, std::slice::from_ref(q)).await?.remove(0);
                if local.result.is_ok() {
                    *e = local;
                }
            }
        }
        let mut log_ratios = Vec::with_capacity(views.len());
        for (e, v) in out.iter().zip(views) {
            let Some(p) = e.pose() else { continue };
            if rotation_error_deg(&v.pose, p) < CALIBRATION_MAX_ROTATION_DEG && p.t.z > 0.0 && v.pose.t.z > 0.0 {
                log_ratios.push((p.t.z / v.pose.t.z).ln());
            }
        }
        Ok(DepthCalibration::from_log_ratios(views.len(), log_ratios, clock.ms()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_the_usable_views() {
        let c = DepthCalibration::from_log_ratios(5, vec![0.1, -0.02, 0.04], 0.0);
        assert!((c.scale - 0.04f64.exp()).abs() < 1e-12, "{c:?}");
        let c = DepthCalibration::from_log_ratios(5, vec![0.1, -0.02, 0.04, 0.0], 0.0);
        assert!((c.scale - 0.02f64.exp()).abs() < 1e-12, "{c:?}");
        // Too few usable views: no correction.
        let c = DepthCalibration::from_log_ratios(16, vec![0.3, 0.2], 0.0);
        assert_eq!(c.scale, 1.0);
        assert_eq!(c.used(), 2);
    }
}
