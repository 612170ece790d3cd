//! Reference views: selection (SPEC 7), crops (SPEC 3), proxy pointmaps (SPEC 4)
//! and the encoded set reused for every query.

use std::sync::OnceLock;

use glam::DVec3;
use image::RgbImage;

use super::calibrate::DepthCalibration;
use super::clock::Clock;
use super::error::{input_error, Context, Result};
use super::keypoint_cache::{KeypointCache, KeypointCacheStats, KeypointJob};
use super::keypoints::{sift_each, KeypointOptions, KeypointSwitch, KeypointView, PairCache, SiftRegion};
use super::options::EstimatorOptions;
use super::query::silhouette_box;
use crate::geometry::{
    crop_image, proxy_pointmap, select_views, viewing_direction, CropBox, FpsStart, Intrinsics, Pose, ProxyBox,
    ProxyKind,
};
use crate::model::ReferenceSet;

/// A posed reference view held in memory.
#[derive(Clone, Debug)]
pub struct ReferenceView {
    pub image: RgbImage,
    /// Full-image intrinsics.
    pub k: Intrinsics,
    /// Object-to-camera pose, metres.
    pub pose: Pose,
    /// Optional 2D box (x, y, w, h); without it the crop is the box of the
    /// projected proxy corners (SPEC 3).
    pub bbox: Option<[f64; 4]>,
}

/// A reference view before its image is loaded (for [`Estimator::build_references_with`](super::Estimator::build_references_with)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceCandidate {
    pub k: Intrinsics,
    pub pose: Pose,
    pub bbox: Option<[f64; 4]>,
}

impl From<&crate::data::RefView> for ReferenceCandidate {
    fn from(v: &crate::data::RefView) -> Self {
        ReferenceCandidate { k: v.k, pose: v.pose, bbox: v.bbox }
    }
}

/// One selected, cropped reference view.
#[derive(Clone, Debug)]
pub struct EncodedView {
    /// Index of the view in the list given to the builder.
    pub source_index: usize,
    pub crop: CropBox,
    /// The crop camera `K'`.
    pub k: Intrinsics,
    pub pose: Pose,
    /// The `N x N` crop (for figures).
    pub image: RgbImage,
    /// Pixels of the crop covered by the proxy pointmap.
    pub pointmap_pixels: usize,
}

/// A reference set encoded once on the GPU, reused for every query of the object.
pub struct EncodedReferences {
    pub proxy: ProxyBox,
    pub kind: ProxyKind,
    /// The selected views, in selection order.
    pub views: Vec<EncodedView>,
    /// Wall time of cropping, rendering and encoding, milliseconds, until the GPU
    /// has finished (natively; on wasm until the encoder is submitted, and the
    /// JS API's `encodeMs` adds its wait for the GPU).
    pub encode_ms: f64,
    pub(crate) set: ReferenceSet,
    /// The pool a local pass picks from ([`EstimatorOptions::local_refs`]);
    /// `None` when it is off or the pool would hold no more than `views`.
    pub pool: Option<ReferencePool>,
    /// The views [`EstimatorOptions::depth_calibration`] estimates: the next
    /// ones of the FPS order after `views` (positions `num_refs..`), cropped
    /// as queries; not in the first pass's memory. Empty when it is off.
    pub calibration_views: Vec<EncodedView>,
    /// The depth calibration, measured on first use
    /// ([`Estimator::depth_calibration`](super::Estimator::depth_calibration)).
    pub(crate) depth: OnceLock<DepthCalibration>,
    /// SIFT keypoints of the reference views for
    /// [`EstimatorOptions::keypoints`] (empty when it is off).
    pub keypoints: Vec<KeypointView>,
    /// Wall time of loading the views and extracting their keypoints,
    /// milliseconds (part of `encode_ms`; 0 when off).
    pub keypoint_ms: f64,
    /// The object points of pairs of `keypoints`, triangulated on first use.
    pub keypoint_pairs: PairCache,
    /// The median longer side (pixels) of the boxes of the views keypoint
    /// localization would read, which `keypoints.enabled` `Auto` compares with
    /// `auto_min_side`; `None` when it is off.
    pub keypoint_box_side: Option<f64>,
    /// What the [`KeypointCache`] did (`None`: no cache, or no keypoints).
    pub keypoint_cache: Option<KeypointCacheStats>,
}

/// Encoded reference views beyond the first pass's: what
/// [`EstimatorOptions::local_refs`] chooses the references around a pose from.
pub struct ReferencePool {
    /// The pool's views in FPS order; its first `num_refs` are
    /// [`EncodedReferences::views`].
    pub views: Vec<EncodedView>,
    /// Each view's viewing direction about the proxy centre (SPEC 7).
    dirs: Vec<DVec3>,
    pub(crate) set: ReferenceSet,
}

impl EncodedReferences {
    /// "SIFT keypoints of N views (M keypoints) in T ms" when
    /// [`EstimatorOptions::keypoints`] extracted them, or why `Auto` left
    /// them off, for progress output; `None` when they are off by option.
    pub fn keypoint_summary(&self) -> Option<String> {
        let side = self.keypoint_box_side?;
        if self.keypoints.is_empty() {
            return Some(format!(
                "SIFT keypoints: off (keypoints.enabled auto: the reference boxes' median side is {side:.0} px, \
                 under keypoints.auto_min_side; set enabled to true to force them)"
            ));
        }
        let total: usize = self.keypoints.iter().map(|v| v.keypoints.len()).sum();
        let cache = match &self.keypoint_cache {
            None => String::new(),
            Some(c) if c.misses == 0 => " (all from the keypoint cache)".into(),
            Some(c) => match &c.write_error {
                None => format!(" ({} from the keypoint cache, {} extracted and kept)", c.hits, c.misses),
                Some(e) => format!(" ({} from the keypoint cache, {} extracted, not kept: {e})", c.hits, c.misses),
            },
        };
        Some(format!(
            "SIFT keypoints of {} views ({total} keypoints, boxes' median side {side:.0} px) in {:.0} ms{cache}",
            self.keypoints.len(),
            self.keypoint_ms
        ))
    }
}

impl ReferencePool {
    pub(crate) fn new(views: Vec<EncodedView>, proxy: &ProxyBox, set: ReferenceSet) -> Result<Self> {
        let centre = DVec3::from_array(proxy.centre);
        let dirs = views
            .iter()
            .map(|v| {
                viewing_direction(&v.pose, centre).ok_or_else(|| {
                    input_error(format!("reference view {}", v.source_index), "camera at the proxy centre")
                })
            })
            .collect::<Result<_>>()?;
        Ok(ReferencePool { views, dirs, set })
    }

    /// Pool indices of the references around `pose`: the `near` views whose
    /// viewing direction is closest to the pose's (nearest first), then the
    /// rest in FPS order, `count` in all. `None` when the pose's camera sits
    /// at the proxy centre.
    pub fn around(&self, pose: &Pose, proxy: &ProxyBox, near: usize, count: usize) -> Option<Vec<usize>> {
        self.around_without(pose, proxy, near, count, None)
    }

    /// [`ReferencePool::around`] with the pool view `skip` left out (a depth
    /// calibration view inside the pool: a query's own view is never a reference).
    pub(crate) fn around_without(
        &self,
        pose: &Pose,
        proxy: &ProxyBox,
        near: usize,
        count: usize,
        skip: Option<usize>,
    ) -> Option<Vec<usize>> {
        let d = viewing_direction(pose, DVec3::from_array(proxy.centre))?;
        let mut order: Vec<usize> = (0..self.dirs.len()).filter(|&i| Some(i) != skip).collect();
        order.sort_by(|&a, &b| self.dirs[b].dot(d).total_cmp(&self.dirs[a].dot(d)).then(a.cmp(&b)));
        let mut chosen: Vec<usize> = order.into_iter().take(near.min(count)).collect();
        for i in (0..self.dirs.len()).filter(|&i| Some(i) != skip) {
            if chosen.len() >= count {
                break;
            }
            if !chosen.contains(&i) {
                chosen.push(i);
            }
        }
        Some(chosen)
    }
}

impl std::fmt::Debug for ReferencePool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferencePool").field("views", &self.views.len()).finish()
    }
}

impl EncodedReferences {
    /// The network's cached reference memory.
    pub fn reference_set(&self) -> &ReferenceSet {
        &self.set
    }

    /// The depth calibration, once measured (the first estimate, detection or
    /// [`Estimator::depth_calibration`](super::Estimator::depth_calibration) call on this set).
    pub fn measured_depth_calibration(&self) -> Option<&DepthCalibration> {
        self.depth.get()
    }

    /// Reference tokens the decoder attends to (K x N, fewer with `memory_dilation`).
    pub fn memory_tokens(&self) -> usize {
        self.set.tokens()
    }
}

impl std::fmt::Debug for EncodedReferences {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EncodedReferences")
            .field("proxy", &self.proxy)
            .field("kind", &self.kind)
            .field("views", &self.views.len())
            .field("encode_ms", &self.encode_ms)
            .field("pool", &self.pool)
            .field("depth", &self.depth.get())
            .finish()
    }
}

/// FPS view selection about the proxy centre, first view drawn with `seed` (SPEC 7).
pub fn select_reference_views(poses: &[Pose], proxy: &ProxyBox, k: usize, seed: u64) -> Result<Vec<usize>> {
    select_views(poses, DVec3::from_array(proxy.centre), k, FpsStart::Seeded(seed))
        .context(|| "selecting reference views".to_string())
}

/// A selected reference view, cropped, with its proxy pointmap (CPU work only).
#[derive(Clone, Debug)]
pub struct PreparedReference {
    pub view: EncodedView,
    /// Proxy pointmap coordinates in the crop camera, `[3, N, N]`, 0 off the proxy.
    pub pointmap: Vec<f32>,
}

/// Select `opts.num_refs` views (SPEC 7), load them with `load(index)`, crop
/// them to `n x n` (SPEC 3) and render their proxy pointmaps (SPEC 4). The
/// CPU half of [`Estimator::build_references_with`](super::Estimator::build_references_with); no GPU needed.
pub fn prepare_references(
    opts: &EstimatorOptions,
    candidates: &[ReferenceCandidate],
    proxy: &ProxyBox,
    kind: ProxyKind,
    n: usize,
    load: impl FnMut(usize) -> Result<RgbImage>,
) -> Result<Vec<PreparedReference>> {
    // Only the first pass's views: no pool, no calibration views.
    let first = EstimatorOptions {
        local_refs: 0,
        depth_calibration: 0,
        keypoints: KeypointOptions { enabled: KeypointSwitch::Off, ..opts.keypoints.clone() },
        ..opts.clone()
    };
    Ok(prepare_reference_views(&first, candidates, proxy, kind, n, None, load)?.refs)
}

/// [`prepare_references`] for the views the builder encodes (the first
/// [`EstimatorOptions::encoded_refs`] of the FPS order), and the views of
/// [`EstimatorOptions::depth_calibration`]: FPS positions
/// `num_refs..num_refs + depth_calibration`, each cropped **as a
/// query** (the crop rule around its given box, or else its projected proxy
/// box scaled by `depth_calibration_box` about its centre), not as a
/// reference: the network's depth depends on how tight the crop is, so the
/// calibration views must be cropped as the queries will be. One FPS order,
/// and every image loaded once (a pool view can be both).
pub(crate) fn prepare_reference_views(
    opts: &EstimatorOptions,
    candidates: &[ReferenceCandidate],
    proxy: &ProxyBox,
    kind: ProxyKind,
    n: usize,
    cache: Option<&KeypointCache>,
    mut load: impl FnMut(usize) -> Result<RgbImage>,
) -> Result<LoadedViews> {
    let plan = ReferencePlan::new(opts, candidates, proxy)?;
    let mut out = LoadedViews::default();
    let mut sift_regions = Vec::new();
    let clock = Clock::start();
    for (pos, &i) in plan.chosen.iter().enumerate() {
        let c = &candidates[i];
        let Some(reads) = plan.reads(pos, c) else { continue };
        let image = load(i)?;
        if reads.encode {
            out.refs.push(prepare_reference(i, &image, c, proxy, kind, opts.crop_scale, n)?);
        }
        if let Some(bbox) = reads.calibration {
            let q = ReferenceCandidate { bbox: Some(bbox), ..*c };
            out.calibration.push(prepare_reference(i, &image, &q, proxy, kind, opts.crop_scale, n)?.view);
        }
        if let Some(b) = reads.keypoints {
            sift_regions.push(((i, c), SiftRegion::new(&image, b, &opts.keypoints)));
        }
    }
    // The SIFT of the views after loading them, in parallel (the regions are small).
    let (views, regions): (Vec<_>, Vec<_>) = sift_regions.into_iter().unzip();
    let (keypoints, cache_stats) = sift_each(&regions, opts.keypoints.max_keypoints, cache);
    out.keypoints = views
        .into_iter()
        .zip(keypoints)
        .map(|((i, c), keypoints)| KeypointView {
            source_index: i,
            keyframe: false,
            k: c.k,
            pose: c.pose,
            keypoints: keypoints.into(),
        })
        .collect();
    out.keypoint_ms = if plan.keypoint_views > 0 { clock.ms() } else { 0.0 };
    out.keypoint_box_side = plan.box_side;
    out.keypoint_cache = cache_stats.filter(|_| plan.keypoint_views > 0);
    Ok(out)
}

/// The keypoint extractions [`prepare_reference_views`] will look up in its
/// cache, one per keypoint view whose image `image` gives (the same plan,
/// boxes and regions), for a caller that runs them elsewhere first.
pub(crate) fn keypoint_jobs<'i>(
    opts: &EstimatorOptions,
    candidates: &[ReferenceCandidate],
    proxy: &ProxyBox,
    image: impl Fn(usize) -> Option<&'i RgbImage>,
) -> Result<Vec<KeypointJob>> {
    let plan = ReferencePlan::new(opts, candidates, proxy)?;
    let boxes =
        plan.chosen.iter().enumerate().filter_map(|(pos, &i)| Some((i, plan.keypoint_box(pos, &candidates[i])?)));
    let regions = boxes.filter_map(|(i, b)| SiftRegion::new(image(i)?, b, &opts.keypoints));
    Ok(regions.map(|r| KeypointJob::new(r, opts.keypoints.max_keypoints)).collect())
}

/// Which views of one FPS order [`prepare_reference_views`] reads, and what
/// for: the first `count` are encoded, the calibration positions are cropped
/// as queries, the first `keypoint_views` give keypoints. Shared with
/// [`Estimator::select_references`](super::Estimator::select_references), so
/// a caller that loads images itself (the web build) loads just these.
pub(crate) struct ReferencePlan<'a> {
    opts: &'a EstimatorOptions,
    proxy: &'a ProxyBox,
    /// The FPS order over every view the builder may read.
    chosen: Vec<usize>,
    count: usize,
    /// The keypoint views' median box side (keypoints not off), which
    /// decides `"auto"`.
    box_side: Option<f64>,
    keypoint_views: usize,
}

impl<'a> ReferencePlan<'a> {
    pub(crate) fn new(
        opts: &'a EstimatorOptions,
        candidates: &[ReferenceCandidate],
        proxy: &'a ProxyBox,
    ) -> Result<Self> {
        if candidates.is_empty() {
            return Err(input_error("references", "no reference views given"));
        }
        let poses: Vec<Pose> = candidates.iter().map(|c| c.pose).collect();
        let chosen = select_reference_views(&poses, proxy, opts.loaded_refs(), opts.seed)?;
        let max_views = opts.keypoints.max_views;
        let mut plan =
            ReferencePlan { opts, proxy, chosen, count: opts.encoded_refs(), box_side: None, keypoint_views: 0 };
        if opts.keypoints.enabled != KeypointSwitch::Off {
            let sides = plan.chosen.iter().take(max_views).filter_map(|&i| plan.view_box(&candidates[i]));
            plan.box_side = crate::stats::median(&sides.map(|b| b[2].max(b[3])).collect::<Vec<_>>());
        }
        if opts.keypoints.runs_for(plan.box_side) {
            plan.keypoint_views = max_views;
        }
        Ok(plan)
    }

    /// A view's given box, else its projected proxy box (where its keypoints are).
    fn view_box(&self, c: &ReferenceCandidate) -> Option<[f64; 4]> {
        c.bbox.or_else(|| silhouette_box(&c.k, &c.pose, self.proxy, 1.0))
    }

    /// The box FPS position `pos` is cropped around as a query, where it is a
    /// depth-calibration view: its given box, else its projected proxy box
    /// scaled by `depth_calibration_box`.
    fn calibration_box(&self, pos: usize, c: &ReferenceCandidate) -> Option<[f64; 4]> {
        let o = self.opts;
        (o.num_refs..o.num_refs + o.depth_calibration)
            .contains(&pos)
            .then(|| c.bbox.or_else(|| silhouette_box(&c.k, &c.pose, self.proxy, o.depth_calibration_box)))
            .flatten()
    }

    /// The region FPS position `pos` gives keypoints in, where it is a keypoint view.
    fn keypoint_box(&self, pos: usize, c: &ReferenceCandidate) -> Option<[f64; 4]> {
        (pos < self.keypoint_views).then(|| self.view_box(c)).flatten()
    }

    /// What FPS position `pos` (view `c`) is read for; `None`: nothing.
    fn reads(&self, pos: usize, c: &ReferenceCandidate) -> Option<Reads> {
        let r = Reads {
            encode: pos < self.count,
            calibration: self.calibration_box(pos, c),
            keypoints: self.keypoint_box(pos, c),
        };
        (r.encode || r.calibration.is_some() || r.keypoints.is_some()).then_some(r)
    }

    /// The views the builder loads, in FPS order.
    pub(crate) fn loaded(&self, candidates: &[ReferenceCandidate]) -> Vec<usize> {
        let read = |&(pos, &i): &(usize, &usize)| self.reads(pos, &candidates[i]).is_some();
        self.chosen.iter().enumerate().filter(read).map(|(_, &i)| i).collect()
    }
}

/// One view's uses in [`prepare_reference_views`] ([`ReferencePlan::reads`]).
struct Reads {
    /// It is one of the encoded references.
    encode: bool,
    /// The box it is cropped around as a depth-calibration query.
    calibration: Option<[f64; 4]>,
    /// The region its keypoints are extracted in.
    keypoints: Option<[f64; 4]>,
}

/// What [`prepare_reference_views`] loads from one FPS order.
#[derive(Default)]
pub(crate) struct LoadedViews {
    /// The views the builder encodes.
    pub refs: Vec<PreparedReference>,
    /// The depth calibration's views, cropped as queries.
    pub calibration: Vec<EncodedView>,
    /// The keypoint localization's views.
    pub keypoints: Vec<KeypointView>,
    /// Wall time of the loop when keypoints are extracted (they dominate it).
    pub keypoint_ms: f64,
    /// [`EncodedReferences::keypoint_box_side`].
    pub keypoint_box_side: Option<f64>,
    /// [`EncodedReferences::keypoint_cache`].
    pub keypoint_cache: Option<KeypointCacheStats>,
}

/// Crop one reference view and render its proxy pointmap in the crop camera.
fn prepare_reference(
    index: usize,
    image: &RgbImage,
    view: &ReferenceCandidate,
    proxy: &ProxyBox,
    kind: ProxyKind,
    scale: f64,
    n: usize,
) -> Result<PreparedReference> {
    let what = || format!("reference view {index}");
    let crop = match view.bbox {
        Some(b) => CropBox::from_bbox(b, scale),
        None => CropBox::for_proxy(&view.k, &view.pose, proxy, scale),
    }
    .context(what)?;
    let k = crop.intrinsics(&view.k, n);
    let pm = proxy_pointmap(proxy, kind, &k, &view.pose, n).context(what)?;
    let crop_img = crop_image(image, &crop, n).context(what)?;
    let pointmap_pixels = pm.valid_count();
    let view = EncodedView { source_index: index, crop, k, pose: view.pose, image: crop_img, pointmap_pixels };
    Ok(PreparedReference { view, pointmap: pm.coords })
}

#[cfg(test)]
mod tests {
    use glam::{DMat3, DVec3};

    use super::*;

    /// A camera 1 m out along `dir` looking at the origin.
    fn look_from(dir: DVec3) -> Pose {
        let z = -dir.normalize();
        let up = if z.cross(DVec3::Y).length() > 1e-6 { DVec3::Y } else { DVec3::X };
        let x = up.cross(z).normalize();
        let r = DMat3::from_cols(x, z.cross(x), z).transpose();
        Pose::new(r, -(r * dir.normalize()))
    }

    /// The views a caller is told to load are the ones the builder reads:
    /// the encoded ones, the calibration views, and the keypoint views only
    /// where `"auto"` turns keypoints on for these boxes.
    #[test]
    fn the_views_to_load_are_the_ones_the_builder_reads() {
        let proxy = ProxyBox { centre: [0.0; 3], size: [0.2; 3] };
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0);
        let views = |side: f64| -> Vec<ReferenceCandidate> {
            (0..40)
                .map(|i| {
                    let a = i as f64 * 0.7;
                    let dir = DVec3::new(a.cos(), 0.3 * (i as f64 * 1.3).sin(), a.sin());
                    ReferenceCandidate { k, pose: look_from(dir), bbox: Some([100.0, 50.0, side, side]) }
                })
                .collect()
        };
        // One grey level per view, so that each view's keypoint region has its own key.
        let images: Vec<RgbImage> = (0..40u8).map(|i| RgbImage::from_pixel(640, 480, image::Rgb([i * 6; 3]))).collect();
        let fps = |n: usize, c: &[ReferenceCandidate]| {
            let poses: Vec<Pose> = c.iter().map(|c| c.pose).collect();
            select_reference_views(&poses, &proxy, n, 0).unwrap()
        };
        let off = KeypointOptions { enabled: KeypointSwitch::Off, ..KeypointOptions::default() };
        let cases = [
            // (options, box side, views loaded, keypoint views). Photo-sized
            // boxes: "auto" reads every view (under max_views 128) for keypoints.
            (EstimatorOptions::default(), 300.0, 40, 40),
            (
                EstimatorOptions {
                    keypoints: KeypointOptions { max_views: 24, ..KeypointOptions::default() },
                    ..Default::default()
                },
                300.0,
                24,
                24,
            ),
            // Render-sized boxes: only the 16 encoded views (and the calibration's 4).
            (EstimatorOptions::default(), 60.0, 16, 0),
            (EstimatorOptions { depth_calibration: 4, ..Default::default() }, 60.0, 20, 0),
            (EstimatorOptions { keypoints: off, ..Default::default() }, 300.0, 16, 0),
        ];
        for (opts, side, want, keypoint_views) in cases {
            let c = views(side);
            let loaded = ReferencePlan::new(&opts, &c, &proxy).unwrap().loaded(&c);
            assert_eq!(loaded, fps(want, &c), "side {side}, {opts:?}");
            let mut read = Vec::new();
            let cache = KeypointCache::in_memory();
            let out = prepare_reference_views(&opts, &c, &proxy, ProxyKind::Cuboid, 32, Some(&cache), |i| {
                read.push(i);
                Ok(images[i].clone())
            })
            .unwrap();
            assert_eq!(read, loaded, "side {side}: the builder read other views than it said");
            assert_eq!(out.keypoints.len(), keypoint_views, "side {side}");
            // The jobs handed out beforehand are the extractions the build looks up.
            let jobs = keypoint_jobs(&opts, &c, &proxy, |i| images.get(i)).unwrap();
            // (Natively the lookups run in parallel, so in any order.)
            let mut keys: Vec<String> = jobs.iter().map(|j| j.key().to_string()).collect();
            let mut looked_up = cache.take_looked_up();
            keys.sort();
            looked_up.sort();
            assert_eq!(keys, looked_up, "side {side}: the jobs are not the build's lookups");
            keys.dedup();
            assert_eq!(keys.len(), keypoint_views, "side {side}: one job per keypoint view");
        }
    }
}
