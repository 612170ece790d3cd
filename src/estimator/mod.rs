//! The estimator: posed reference views + a query image and box -> object pose
//! (SPEC 1, 3, 6, 7). The one place that joins the network ([`crate::model`])
//! and the CPU geometry ([`crate::geometry`]).
//!
//! 1. [`Estimator::build_references`] selects `num_refs` views by farthest-point
//!    sampling of their viewing directions (SPEC 7), crops each around its
//!    projected proxy box (or its given 2D box, SPEC 3), renders its proxy
//!    pointmap in the crop camera (SPEC 4) and encodes the set **once**
//!    ([`EncodedReferences`]).
//! 2. [`Estimator::estimate`] crops every query around its 2D box, runs the
//!    packed decoder on all queries of the object in one `predict` call
//!    (chunked by [`EstimatorOptions::query_batch`]), then, per query, keeps the
//!    pixels with confidence `tau > tau_min`, samples up to `max_points` of them
//!    with probability proportional to `tau` and solves PnP with RANSAC in the
//!    crop camera `K'` (SPEC 6). A crop only changes the intrinsics, so that
//!    pose is the object-to-camera pose in the full image.
//!
//! A query that gives no pose (bad box, too few confident pixels, PnP failure)
//! yields an [`Estimate`] whose `result` is a [`NoPose`] reason; it never
//! fails the batch. [`EstimatorError`] is kept for what makes the whole call
//! impossible (unreadable files, GPU or model errors, bad options).
//!
//! The PnP stage also runs on given maps instead of the network
//! ([`estimate_from_maps`], [`estimate_oracle`]): fed with the ground-truth
//! proxy pointmap of the query it recovers the ground-truth pose, which tests
//! the conventions (crop camera, normalized coordinates, pose direction,
//! units) end to end without trained weights.
//!
//! ```no_run
//! # async fn demo() -> Result<(), Box<dyn std::error::Error>> {
//! use mfos::estimator::{Estimator, EstimatorOptions, Query};
//! use mfos::data::{load_rgb, RefSet};
//! use mfos::geometry::Intrinsics;
//!
//! let gpu = mfos::gpu::Gpu::new().await?;
//! let est = Estimator::from_checkpoint(&gpu, "mfos.safetensors".as_ref(), EstimatorOptions::default())?;
//! let refs = est.references_from_refset(&RefSet::load("refset.json")?)?; // once per object
//! let image = load_rgb("query.png")?;
//! let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0);
//! let queries = [Query { image: &image, k, bbox: [250.0, 180.0, 120.0, 110.0] }];
//! for e in est.estimate(&refs, &queries).await? {
//!     match &e.result {
//!         Ok(p) => println!("R {:?} t {:?} ({} inliers)", p.pose.r_row_major(), p.pose.t, p.inliers),
//!         Err(why) => println!("no pose: {why}"),
//!     }
//! }
//! # Ok(()) }
//! ```
//!
//! The oracle path needs no GPU:
//!
//! ```
//! use mfos::estimator::{estimate_oracle, EstimatorOptions, Query};
//! use mfos::geometry::{Intrinsics, Pose, ProxyBox, ProxyKind};
//! use glam::{DMat3, DVec3};
//!
//! let proxy = ProxyBox { centre: [0.0, 0.0, 0.01], size: [0.08, 0.06, 0.05] };
//! let gt = Pose::new(DMat3::from_rotation_y(0.6) * DMat3::from_rotation_x(-0.4), DVec3::new(0.01, -0.02, 0.4));
//! let k = Intrinsics::new(300.0, 300.0, 127.5, 127.5);
//! let image = image::RgbImage::new(256, 256);
//! let query = Query { image: &image, k, bbox: [80.0, 70.0, 90.0, 100.0] };
//! let e = estimate_oracle(&EstimatorOptions::default(), &proxy, ProxyKind::Cuboid, &query, &gt, 64);
//! let pose = e.result.unwrap().pose;
//! assert!((pose.t - gt.t).length() < 1e-6);
//! ```

pub mod baseline;
mod calibrate;
mod clock;
mod detect;
mod error;
pub mod eval;
mod keypoint_cache;
mod keypoints;
mod options;
mod oracle;
mod pnp_stage;
mod query;
mod references;
mod track;

use std::path::Path;

use image::RgbImage;

pub use calibrate::{DepthCalibration, CALIBRATION_MAX_ROTATION_DEG, CALIBRATION_MIN_VIEWS};
pub use detect::{
    box_iou, box_objectness, candidate_boxes, detection_score, objectness_map, Candidate, CandidateFeatures,
    DetectOptions, DetectReport, Detection, ObjectnessMap,
};
pub use error::{Context, EstimatorError, NoPose, Result};
pub use keypoint_cache::{KeypointCache, KeypointCacheStats, KeypointJob};
pub use keypoints::{
    extract as extract_keypoints, localize, localize_cached, localize_levels, window_levels, KeypointOptions,
    KeypointPose, KeypointSwitch, KeypointView, Keypoints, PairCache,
};
pub use options::{EstimatorOptions, RecropBox, DEFAULT_SILHOUETTE_SCALE, DEFAULT_TAU_MIN};
pub use oracle::{estimate_oracle, oracle_maps, ORACLE_CONFIDENCE};
pub use pnp_stage::{estimate_from_maps, solve_from_maps, MAX_PROXY_COORD};
pub use query::{
    footprint_box, prepare_query, projected_proxy_box, query_input, silhouette_box, Estimate, Maps, PoseEstimate,
    Query, QueryCrop, Timings,
};
pub use references::{
    prepare_references, select_reference_views, EncodedReferences, EncodedView, PreparedReference, ReferenceCandidate,
    ReferencePool, ReferenceView,
};
pub use track::{TrackOptions, TrackedFrame, Tracker};

use crate::data::RefSet;
use crate::geometry::{normalize_chw, Intrinsics, ProxyBox, ProxyKind};
use crate::gpu::Gpu;
use crate::model::{Checkpoint, Mfos};
use clock::Clock;
use query::{crop_motion, crop_query};
use references::{prepare_reference_views, ReferencePlan};

/// The network plus the options of the geometric stages.
pub struct Estimator {
    model: Mfos,
    options: EstimatorOptions,
    /// Where the reference views' keypoints are kept between runs (none by
    /// default; the command-line tools use the user's cache folder).
    keypoint_cache: Option<KeypointCache>,
}

impl Estimator {
    /// Wrap a loaded model; the options are validated.
    pub fn new(model: Mfos, options: EstimatorOptions) -> Result<Self> {
        options.validate()?;
        Ok(Self { model, options, keypoint_cache: None })
    }

    /// Read and write the reference views' SIFT keypoints in `cache` (`None`:
    /// extract them at every build, the default).
    pub fn with_keypoint_cache(mut self, cache: Option<KeypointCache>) -> Self {
        self.set_keypoint_cache(cache);
        self
    }

    /// [`Estimator::with_keypoint_cache`] in place (for the next builds).
    pub fn set_keypoint_cache(&mut self, cache: Option<KeypointCache>) {
        self.keypoint_cache = cache;
    }

    pub fn keypoint_cache(&self) -> Option<&KeypointCache> {
        self.keypoint_cache.as_ref()
    }

    /// Load a checkpoint (safetensors, SPEC 5.4) onto `gpu`.
    pub fn from_checkpoint(gpu: &Gpu, path: &Path, options: EstimatorOptions) -> Result<Self> {
        let what = || format!("weights {}", path.display());
        let ckpt = Checkpoint::from_file(path).context(what)?;
        let model = Mfos::load_with(gpu, &ckpt, options.weight_precision).context(what)?;
        Self::new(model, options)
    }

    pub fn model(&self) -> &Mfos {
        &self.model
    }

    pub fn options(&self) -> &EstimatorOptions {
        &self.options
    }

    /// The network's crop side `N`.
    pub fn img_size(&self) -> usize {
        self.model.config().img_size
    }

    /// Indices of the views [`Self::build_references_with`] loads, chosen by
    /// farthest-point sampling of the viewing directions about the proxy
    /// centre (SPEC 7), in selection order: the encoded ones (`num_refs`, or
    /// the pool with `local_refs`: [`EstimatorOptions::encoded_refs`]), then
    /// those the depth calibration crops or keypoint localization reads (of
    /// the first [`EstimatorOptions::loaded_refs`]; keypoints `"auto"`
    /// decides from the views' boxes, so no image is needed for it). A caller
    /// that fetches images (the web build) loads just these.
    pub fn select_references(&self, candidates: &[ReferenceCandidate], proxy: &ProxyBox) -> Result<Vec<usize>> {
        Ok(ReferencePlan::new(&self.options, candidates, proxy)?.loaded(candidates))
    }

    /// The keypoint extractions the next build of these references will
    /// look up in its keypoint cache (one per keypoint view whose image
    /// `image(index)` gives; none where the keypoints do not run), for a
    /// caller that runs them elsewhere and fills an in-memory cache first
    /// (the web build's workers; [`KeypointJob`]).
    pub fn keypoint_jobs<'i>(
        &self,
        candidates: &[ReferenceCandidate],
        proxy: &ProxyBox,
        image: impl Fn(usize) -> Option<&'i RgbImage>,
    ) -> Result<Vec<KeypointJob>> {
        references::keypoint_jobs(&self.options, candidates, proxy, image)
    }

    /// Select, crop, render and encode in-memory reference views.
    pub fn build_references(
        &self,
        views: &[ReferenceView],
        proxy: ProxyBox,
        kind: ProxyKind,
    ) -> Result<EncodedReferences> {
        let candidates: Vec<ReferenceCandidate> =
            views.iter().map(|v| ReferenceCandidate { k: v.k, pose: v.pose, bbox: v.bbox }).collect();
        self.build_references_with(&candidates, proxy, kind, |i| Ok(views[i].image.clone()))
    }

    /// As [`Estimator::build_references`], loading only the selected images
    /// through `load(index)`.
    pub fn build_references_with(
        &self,
        candidates: &[ReferenceCandidate],
        proxy: ProxyBox,
        kind: ProxyKind,
        mut load: impl FnMut(usize) -> Result<RgbImage>,
    ) -> Result<EncodedReferences> {
        let clock = Clock::start();
        let n = self.img_size();
        let cache = self.keypoint_cache.as_ref();
        let loaded = prepare_reference_views(&self.options, candidates, &proxy, kind, n, cache, &mut load)?;
        let (prepared, calibration_views) = (loaded.refs, loaded.calibration);
        let (mut images, mut pointmaps) = (Vec::new(), Vec::new());
        for p in &prepared {
            images.extend(normalize_chw(&p.view.image));
            pointmaps.extend_from_slice(&p.pointmap);
        }
        let keep = self.options.memory_dilation.map(|d| self.model.silhouette_tokens(&pointmaps, prepared.len(), d));
        let pool_hint = match prepared.len() > self.options.num_refs {
            true => " (the local_refs pool: a smaller ref_pool needs less)",
            false => "",
        };
        let set = self
            .model
            .reference_set_pruned(&images, &pointmaps, prepared.len(), keep.as_deref())
            .context(|| format!("encoding {} reference views{pool_hint}", prepared.len()))?;
        let mut views: Vec<EncodedView> = prepared.into_iter().map(|p| p.view).collect();
        // With a pool, the first pass attends to its first `num_refs` views
        // (the FPS selection); the pool is kept for the local pass.
        let (set, pool) = if views.len() > self.options.num_refs {
            let first: Vec<usize> = (0..self.options.num_refs).collect();
            let sub =
                self.model.reference_subset(&set, &first).context(|| "the first pass's references".to_string())?;
            let pool_views = views.clone();
            views.truncate(self.options.num_refs);
            (sub, Some(ReferencePool::new(pool_views, &proxy, set)?))
        } else {
            (set, None)
        };
        // Natively, wait for the encoder so that `encode_ms` is the whole cost and
        // the first query's network time is its own (wasm cannot block here: the
        // web wrapper awaits `Gpu::idle` instead).
        #[cfg(not(target_arch = "wasm32"))]
        self.model
            .gpu()
            .wait_idle()
            .map_err(crate::model::ModelError::from)
            .context(|| "waiting for the reference encoder".to_string())?;
        Ok(EncodedReferences {
            proxy,
            kind,
            views,
            encode_ms: clock.ms(),
            set,
            pool,
            calibration_views,
            depth: Default::default(),
            keypoints: loaded.keypoints,
            keypoint_ms: loaded.keypoint_ms,
            keypoint_box_side: loaded.keypoint_box_side,
            keypoint_cache: loaded.keypoint_cache,
            keypoint_pairs: PairCache::default(),
        })
    }

    /// References from a reference-set file (SPEC 9); only the selected images are read.
    pub fn references_from_refset(&self, set: &RefSet) -> Result<EncodedReferences> {
        let candidates: Vec<ReferenceCandidate> = set.views.iter().map(ReferenceCandidate::from).collect();
        self.build_references_with(&candidates, set.proxy, set.kind, |i| {
            set.views[i].load_image().context(|| format!("reference view {i}"))
        })
    }

    /// Estimate the pose of every query. Queries go through the packed
    /// decoder together (`query_batch` at a time). Per-query problems are
    /// [`NoPose`] outcomes; an `Err` means the network itself failed.
    ///
    /// With [`EstimatorOptions::recrop_rounds`] > 0, every query with a pose
    /// is cropped again around its projected proxy box and estimated again
    /// (the re-cropped queries of a round batched together), until its crop
    /// moves by less than `recrop_tolerance` or the rounds are used up; a
    /// round without a pose keeps the previous one.
    ///
    /// With [`EstimatorOptions::local_refs`] > 0, every query with a pose is
    /// then estimated once more from its last crop with the references
    /// around that pose (one query per pass: each has its own references).
    pub async fn estimate(&self, refs: &EncodedReferences, queries: &[Query<'_>]) -> Result<Vec<Estimate>> {
        self.estimate_with_views(refs, queries, &refs.keypoints, &refs.keypoint_pairs).await
    }

    /// [`Estimator::estimate`] with the keypoint pass against `views` (their
    /// pairs' points in `pairs`) in place of `refs`' own: a tracker's
    /// references and keyframes.
    pub(crate) async fn estimate_with_views(
        &self,
        refs: &EncodedReferences,
        queries: &[Query<'_>],
        views: &[KeypointView],
        pairs: &PairCache,
    ) -> Result<Vec<Estimate>> {
        let mut out = self.estimate_crops(refs, queries).await?;
        let (rounds, kind) = (self.options.recrop_rounds, self.options.recrop_box);
        self.recrop(refs, queries, &mut out, rounds, kind).await?;
        self.local_pass(refs, queries, &mut out).await?;
        self.keypoint_pass(views, pairs, queries, &mut out);
        Ok(out)
    }

    /// Keypoint localization ([`EstimatorOptions::keypoints`]) of every
    /// posed query in `out` against `views`, inside its last crop; its time
    /// goes to `pnp_ms`.
    fn keypoint_pass(&self, views: &[KeypointView], pairs: &PairCache, queries: &[Query<'_>], out: &mut [Estimate]) {
        let opts = &self.options.keypoints;
        if !opts.enabled.may_run() || views.len() < 2 {
            return;
        }
        for (q, e) in queries.iter().zip(out.iter_mut()) {
            let region = e.crop.map_or(q.bbox, |c| [c.crop.x0, c.crop.y0, c.crop.side, c.crop.side]);
            let Ok(p) = e.result.as_mut() else { continue };
            let clock = Clock::start();
            let keypoints = keypoints::extract(q.image, region, opts);
            // The crop square clipped to the image, then windows inside it.
            let (w, h) = (q.image.width() as f64, q.image.height() as f64);
            let levels = track::clip_box(region, w, h).map(|r| window_levels(r, &opts.window_scales));
            let seed = self.options.seed;
            let found = levels.and_then(|l| localize_levels(&keypoints, &q.k, views, pairs, &l, opts, seed));
            if let Some(found) = found {
                p.pose = found.pose;
                p.keypoints = Some(found);
            }
            let ms = clock.ms();
            e.timings.pnp_ms += ms;
            e.timings.total_ms += ms;
        }
    }

    /// The pass of [`EstimatorOptions::local_refs`] over `out` (the estimates
    /// of `queries`); a no-op without a pool.
    async fn local_pass(&self, refs: &EncodedReferences, queries: &[Query<'_>], out: &mut [Estimate]) -> Result<()> {
        let Some(pool) = refs.pool.as_ref().filter(|_| self.options.local_refs > 0) else { return Ok(()) };
        for (i, q) in queries.iter().enumerate() {
            let (Some(pose), Some(crop)) = (out[i].pose(), out[i].crop) else { continue };
            let Some(chosen) = pool.around(pose, &refs.proxy, self.options.local_refs, self.options.num_refs) else {
                continue;
            };
            let clock = Clock::start();
            let set =
                self.model.reference_subset(&pool.set, &chosen).context(|| format!("references around query {i}"))?;
            let select_ms = clock.ms();
            // The box whose crop is the last pass's crop.
            let q = Query { bbox: crop.crop.square_box(self.options.crop_scale), ..*q };
            let mut e = self.estimate_crops_with(&refs.proxy, &set, &[q]).await?.remove(0);
            self.depth_calibration(refs).await?.apply(&mut e);
            e.timings.network_ms += select_ms;
            e.timings.total_ms += select_ms;
            let spent = out[i].timings.add(&e.timings);
            if e.result.is_ok() {
                e.recrops = out[i].recrops;
                e.local_refs = Some(chosen.iter().map(|&j| pool.views[j].source_index).collect());
                e.timings = spent;
                out[i] = e;
            } else {
                out[i].timings = spent;
            }
        }
        Ok(())
    }

    /// Up to `rounds` re-cropping rounds over `out` (the estimates of
    /// `queries`), each query's new box from `kind`; see [`Estimator::estimate`].
    async fn recrop(
        &self,
        refs: &EncodedReferences,
        queries: &[Query<'_>],
        out: &mut [Estimate],
        rounds: usize,
        kind: RecropBox,
    ) -> Result<()> {
        let mut active: Vec<usize> = (0..queries.len()).collect();
        for _ in 0..rounds {
            let mut again = Vec::new();
            for &i in &active {
                let Some(crop) = out[i].crop else { continue };
                let Some(bbox) = self.next_box(refs, &queries[i].k, &out[i], kind) else { continue };
                let q = Query { bbox, ..queries[i] };
                let Ok(next) = prepare_query(&q, self.options.crop_scale, crop.size) else { continue };
                if crop_motion(&crop.crop, &next.crop) >= self.options.recrop_tolerance {
                    again.push((i, q));
                }
            }
            if again.is_empty() {
                break;
            }
            let qs: Vec<Query<'_>> = again.iter().map(|a| a.1).collect();
            let results = self.estimate_crops(refs, &qs).await?;
            active.clear();
            for ((i, _), mut e) in again.into_iter().zip(results) {
                let spent = out[i].timings.add(&e.timings);
                if e.result.is_ok() {
                    e.timings = spent;
                    // Only queries re-cropped in every earlier round are active.
                    e.recrops = out[i].recrops + 1;
                    out[i] = e;
                    active.push(i);
                } else {
                    out[i].timings = spent;
                }
            }
        }
        Ok(())
    }

    /// The box `kind` cuts around `e` (a query with intrinsics `k`); `None`
    /// without a pose, or when the box cannot be formed (a proxy corner behind
    /// the camera, too few confident pixels).
    pub(crate) fn next_box(
        &self,
        refs: &EncodedReferences,
        k: &Intrinsics,
        e: &Estimate,
        kind: RecropBox,
    ) -> Option<[f64; 4]> {
        let pose = e.pose()?;
        match kind {
            RecropBox::Proxy => projected_proxy_box(k, pose, &refs.proxy),
            RecropBox::Silhouette => silhouette_box(k, pose, &refs.proxy, self.options.silhouette_scale),
            RecropBox::Footprint => {
                let (crop, maps) = (e.crop.as_ref()?, e.maps.as_ref()?);
                footprint_box(crop, maps, self.options.tau_min, self.options.min_points)
            }
            RecropBox::Blend => {
                let a = self.next_box(refs, k, e, RecropBox::Footprint);
                let b = self.next_box(refs, k, e, RecropBox::Silhouette);
                match (a, b) {
                    (Some(a), Some(b)) => Some(std::array::from_fn(|j| 0.5 * (a[j] + b[j]))),
                    (a, b) => a.or(b),
                }
            }
        }
    }

    /// One pass: crop every query around its box, the network, PnP.
    /// Poses come out divided by the references' depth scale
    /// ([`EstimatorOptions::depth_calibration`]).
    async fn estimate_crops(&self, refs: &EncodedReferences, queries: &[Query<'_>]) -> Result<Vec<Estimate>> {
        let depth = self.depth_calibration(refs).await?;
        let mut out = self.estimate_crops_with(&refs.proxy, refs.reference_set(), queries).await?;
        out.iter_mut().for_each(|e| depth.apply(e));
        Ok(out)
    }

    /// [`Estimator::estimate_crops`] with the memory `set` of references of `proxy`.
    async fn estimate_crops_with(
        &self,
        proxy: &ProxyBox,
        set: &crate::model::ReferenceSet,
        queries: &[Query<'_>],
    ) -> Result<Vec<Estimate>> {
        let n = self.img_size();
        let mut out: Vec<Option<Estimate>> = vec![None; queries.len()];
        // `query_batch` queries at a time, cropped just before their network
        // pass: host memory stays at one batch of crops however many queries
        // come in (the GPU side is chunked again by `Mfos::predict`).
        for start in (0..queries.len()).step_by(self.options.query_batch.max(1)) {
            let end = (start + self.options.query_batch.max(1)).min(queries.len());
            // (query index, crop, normalized crop, crop time)
            let mut batch = Vec::with_capacity(end - start);
            for (i, q) in queries.iter().enumerate().take(end).skip(start) {
                let clock = Clock::start();
                match prepare_query(q, self.options.crop_scale, n).and_then(|c| crop_query(i, q, c)) {
                    Ok((crop, pixels)) => batch.push((i, crop, pixels, clock.ms())),
                    Err(why) => out[i] = Some(Estimate::invalid(why, clock.ms())),
                }
            }
            if batch.is_empty() {
                continue;
            }
            let clock = Clock::start();
            let input: Vec<f32> = batch.iter().flat_map(|b| b.2.iter().copied()).collect();
            let first = batch.first().map_or(0, |b| b.0);
            let last = batch.last().map_or(0, |b| b.0);
            let pred = self
                .model
                .predict(&input, batch.len(), set)
                .await
                .context(|| format!("network on queries {first}..={last}"))?;
            let network_ms = clock.ms() / batch.len() as f64;
            for (j, (i, crop, _, crop_ms)) in batch.iter().enumerate() {
                let (coords, conf) = pred.query(j);
                let objectness = pred.objectness(j).map(|o| o.iter().map(|&l| 1.0 / (1.0 + (-l).exp())).collect());
                let maps = Maps { size: n, coords: coords.to_vec(), conf: conf.to_vec(), objectness };
                let mut e = estimate_from_maps(&self.options, proxy, *crop, maps);
                e.timings.crop_ms = *crop_ms;
                e.timings.network_ms = network_ms;
                e.timings.total_ms = crop_ms + network_ms + e.timings.pnp_ms;
                out[*i] = Some(e);
            }
        }
        // Every slot is filled above; the fallback only guards against a logic slip.
        Ok(out
            .into_iter()
            .map(|e| e.unwrap_or_else(|| Estimate::invalid(NoPose::InvalidQuery("not processed".into()), 0.0)))
            .collect())
    }
}
