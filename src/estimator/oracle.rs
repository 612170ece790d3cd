//! The PnP stage fed with ground-truth maps: tests the conventions end to end
//! without trained weights or a GPU.

use super::clock::Clock;
use super::error::NoPose;
use super::options::EstimatorOptions;
use super::pnp_stage::estimate_from_maps;
use super::query::{prepare_query, Estimate, Maps, Query, QueryCrop};
use crate::geometry::{proxy_pointmap, GeometryError, Pose, ProxyBox, ProxyKind};

/// Confidence given to valid pixels of oracle maps ([`oracle_maps`]); above
/// any sensible `tau_min`.
pub const ORACLE_CONFIDENCE: f32 = 10.0;

/// Ground-truth maps of a query crop: the proxy pointmap rendered with the
/// true pose in the crop camera, confidence [`ORACLE_CONFIDENCE`] on the
/// proxy and 0 elsewhere.
pub fn oracle_maps(proxy: &ProxyBox, kind: ProxyKind, crop: &QueryCrop, gt: &Pose) -> Result<Maps, GeometryError> {
    let pm = proxy_pointmap(proxy, kind, &crop.k, gt, crop.size)?;
    let conf = pm.mask.iter().map(|&m| if m { ORACLE_CONFIDENCE } else { 0.0 }).collect();
    Ok(Maps { size: crop.size, coords: pm.coords, conf, objectness: None })
}

/// The PnP stage fed with the ground-truth proxy pointmap of the query
/// instead of the network (`n` = crop side). Needs no GPU.
pub fn estimate_oracle(
    opts: &EstimatorOptions,
    proxy: &ProxyBox,
    kind: ProxyKind,
    query: &Query<'_>,
    gt: &Pose,
    n: usize,
) -> Estimate {
    let clock = Clock::start();
    let crop = match prepare_query(query, opts.crop_scale, n) {
        Ok(c) => c,
        Err(why) => return Estimate::invalid(why, clock.ms()),
    };
    let maps = match oracle_maps(proxy, kind, &crop, gt) {
        Ok(m) => m,
        Err(e) => return Estimate::invalid(NoPose::InvalidQuery(format!("oracle pointmap: {e}")), clock.ms()),
    };
    let crop_ms = clock.ms();
    let mut e = estimate_from_maps(opts, proxy, crop, maps);
    e.timings.crop_ms = crop_ms;
    e.timings.total_ms = crop_ms + e.timings.pnp_ms;
    e
}
