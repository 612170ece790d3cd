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
pub mod eval;

use std::path::Path;

use glam::{DVec2, DVec3};
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use crate::data::{DataError, RefSet};
use crate::geometry::{
    crop_image, normalize_chw, proxy_pointmap, select_views, solve_pnp_ransac, CropBox, FpsStart, GeometryError,
    Intrinsics, Pose, ProxyBox, ProxyKind, RansacOptions, DEFAULT_CROP_SCALE,
};
use crate::gpu::Gpu;
use crate::model::{Checkpoint, Mfos, ModelError, ReferenceSet, WeightPrecision};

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

/// Confidence given to valid pixels of oracle maps ([`oracle_maps`]); above
/// any sensible `tau_min`.
pub const ORACLE_CONFIDENCE: f32 = 10.0;

// ---------------------------------------------------------------- errors

/// The estimator's one error type. Each variant says which input was bad
/// (file, view index, query index) in `context`. Sources are boxed to keep
/// `Result`s small.
#[derive(Debug, Error)]
pub enum EstimatorError {
    #[error("{context}: {source}")]
    Model {
        context: String,
        #[source]
        source: Box<ModelError>,
    },
    #[error("{context}: {source}")]
    Geometry {
        context: String,
        #[source]
        source: Box<GeometryError>,
    },
    #[error("{context}: {source}")]
    Data {
        context: String,
        #[source]
        source: Box<DataError>,
    },
    /// An option or an in-memory input is unusable.
    #[error("{what}: {message}")]
    Input { what: String, message: String },
}

pub type Result<T, E = EstimatorError> = std::result::Result<T, E>;

/// Attach context to a lower layer's error.
pub trait Context<T> {
    fn context(self, what: impl FnOnce() -> String) -> Result<T>;
}

macro_rules! impl_context {
    ($err:ty, $variant:ident) => {
        impl<T> Context<T> for std::result::Result<T, $err> {
            fn context(self, what: impl FnOnce() -> String) -> Result<T> {
                self.map_err(|source| EstimatorError::$variant { context: what(), source: Box::new(source) })
            }
        }
    };
}
impl_context!(ModelError, Model);
impl_context!(GeometryError, Geometry);
impl_context!(DataError, Data);

fn input_error(what: impl Into<String>, message: impl Into<String>) -> EstimatorError {
    EstimatorError::Input { what: what.into(), message: message.into() }
}

/// Why a query got no pose. Recorded per query; never fails a batch.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum NoPose {
    /// The query's intrinsics or box cannot be used (e.g. an empty box).
    #[error("invalid query: {0}")]
    InvalidQuery(String),
    #[error("{kept} pixels with confidence above tau_min = {tau_min}, need at least {needed}")]
    TooFewPixels { kept: usize, needed: usize, tau_min: f32 },
    #[error("PnP failed: {0}")]
    Pnp(GeometryError),
}

impl NoPose {
    /// A short machine-readable tag: `invalid_query`, `too_few_pixels`, `pnp_failed`.
    pub fn tag(&self) -> &'static str {
        match self {
            NoPose::InvalidQuery(_) => "invalid_query",
            NoPose::TooFewPixels { .. } => "too_few_pixels",
            NoPose::Pnp(_) => "pnp_failed",
        }
    }
}

// ---------------------------------------------------------------- options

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
    /// Storage of the weight matrices when [`Estimator::from_checkpoint`]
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

    fn ransac(&self) -> RansacOptions {
        RansacOptions { seed: self.seed, ..self.ransac }
    }
}

// ---------------------------------------------------------------- references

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

/// A reference view before its image is loaded (for [`Estimator::build_references_with`]).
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
    /// Wall time of cropping, rendering and encoding, milliseconds.
    pub encode_ms: f64,
    set: ReferenceSet,
}

impl EncodedReferences {
    /// The network's cached reference memory.
    pub fn reference_set(&self) -> &ReferenceSet {
        &self.set
    }
}

impl std::fmt::Debug for EncodedReferences {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EncodedReferences")
            .field("proxy", &self.proxy)
            .field("kind", &self.kind)
            .field("views", &self.views.len())
            .field("encode_ms", &self.encode_ms)
            .finish()
    }
}

// ---------------------------------------------------------------- queries and results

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
    fn check(&self) -> std::result::Result<(), NoPose> {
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
    pub timings: Timings,
}

impl Estimate {
    pub fn pose(&self) -> Option<&Pose> {
        self.result.as_ref().ok().map(|p| &p.pose)
    }

    fn invalid(why: NoPose, crop_ms: f64) -> Self {
        Estimate {
            crop: None,
            maps: None,
            result: Err(why),
            timings: Timings { crop_ms, total_ms: crop_ms, ..Timings::default() },
        }
    }
}

// ---------------------------------------------------------------- the estimator

/// The network plus the options of the geometric stages.
pub struct Estimator {
    model: Mfos,
    options: EstimatorOptions,
}

impl Estimator {
    /// Wrap a loaded model; the options are validated.
    pub fn new(model: Mfos, options: EstimatorOptions) -> Result<Self> {
        options.validate()?;
        Ok(Self { model, options })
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

    /// Indices of the `num_refs` views chosen by farthest-point sampling of
    /// the viewing directions about the proxy centre (SPEC 7), in selection order.
    pub fn select_references(&self, poses: &[Pose], proxy: &ProxyBox) -> Result<Vec<usize>> {
        select_reference_views(poses, proxy, self.options.num_refs, self.options.seed)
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
        let prepared = prepare_references(&self.options, candidates, &proxy, kind, n, &mut load)?;
        let (mut images, mut pointmaps) = (Vec::new(), Vec::new());
        for p in &prepared {
            images.extend(normalize_chw(&p.view.image));
            pointmaps.extend_from_slice(&p.pointmap);
        }
        let set = self
            .model
            .reference_set(&images, &pointmaps, prepared.len())
            .context(|| format!("encoding {} reference views", prepared.len()))?;
        let views = prepared.into_iter().map(|p| p.view).collect();
        Ok(EncodedReferences { proxy, kind, views, encode_ms: clock.ms(), set })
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
    pub async fn estimate(&self, refs: &EncodedReferences, queries: &[Query<'_>]) -> Result<Vec<Estimate>> {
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
                .predict(&input, batch.len(), refs.reference_set())
                .await
                .context(|| format!("network on queries {first}..={last}"))?;
            let network_ms = clock.ms() / batch.len() as f64;
            for (j, (i, crop, _, crop_ms)) in batch.iter().enumerate() {
                let (coords, conf) = pred.query(j);
                let maps = Maps { size: n, coords: coords.to_vec(), conf: conf.to_vec() };
                let mut e = estimate_from_maps(&self.options, &refs.proxy, *crop, maps);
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
/// CPU half of [`Estimator::build_references_with`]; no GPU needed.
pub fn prepare_references(
    opts: &EstimatorOptions,
    candidates: &[ReferenceCandidate],
    proxy: &ProxyBox,
    kind: ProxyKind,
    n: usize,
    mut load: impl FnMut(usize) -> Result<RgbImage>,
) -> Result<Vec<PreparedReference>> {
    if candidates.is_empty() {
        return Err(input_error("references", "no reference views given"));
    }
    let poses: Vec<Pose> = candidates.iter().map(|c| c.pose).collect();
    let chosen = select_reference_views(&poses, proxy, opts.num_refs, opts.seed)?;
    let mut out = Vec::with_capacity(chosen.len());
    for i in chosen {
        let image = load(i)?;
        out.push(prepare_reference(i, &image, &candidates[i], proxy, kind, opts.crop_scale, n)?);
    }
    Ok(out)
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
/// what [`Estimator::estimate`] feeds the network (the training pipeline's
/// inputs are tested against it).
pub fn query_input(query: &Query<'_>, scale: f64, n: usize) -> std::result::Result<(QueryCrop, Vec<f32>), NoPose> {
    crop_query(0, query, prepare_query(query, scale, n)?)
}

/// The normalized network input of a query crop.
fn crop_query(index: usize, q: &Query<'_>, c: QueryCrop) -> std::result::Result<(QueryCrop, Vec<f32>), NoPose> {
    let img = crop_image(q.image, &c.crop, c.size).map_err(|e| NoPose::InvalidQuery(format!("query {index}: {e}")))?;
    Ok((c, normalize_chw(&img)))
}

// ---------------------------------------------------------------- the PnP stage

/// Run the PnP stage on given maps (network output or an oracle) for a prepared crop.
pub fn estimate_from_maps(opts: &EstimatorOptions, proxy: &ProxyBox, crop: QueryCrop, maps: Maps) -> Estimate {
    let clock = Clock::start();
    let result = maps.check().and_then(|_| solve_from_maps(opts, proxy, &crop.k, &maps));
    let pnp_ms = clock.ms();
    Estimate {
        crop: Some(crop),
        maps: Some(maps),
        result,
        timings: Timings { pnp_ms, total_ms: pnp_ms, ..Timings::default() },
    }
}

/// Largest normalized proxy coordinate the PnP stage uses: the proxy spans
/// [-1, 1], so anything beyond 100 is a broken prediction, not a surface point.
pub const MAX_PROXY_COORD: f64 = 100.0;

/// Threshold, sample, and solve PnP in the crop camera `crop_k` (SPEC 6).
/// 2D points are crop pixel centres `(u', v')`, 3D points `proxy.denormalize(n)`.
pub fn solve_from_maps(
    opts: &EstimatorOptions,
    proxy: &ProxyBox,
    crop_k: &Intrinsics,
    maps: &Maps,
) -> std::result::Result<PoseEstimate, NoPose> {
    maps.check()?;
    let n = maps.size;
    let np = n * n;
    let coord =
        |p: usize| DVec3::new(maps.coords[p] as f64, maps.coords[np + p] as f64, maps.coords[2 * np + p] as f64);
    // Non-finite network outputs, and coordinates far off the proxy box
    // (which spans [-1, 1]), are treated as not confident.
    let on_proxy = |c: DVec3| c.is_finite() && c.abs().max_element() <= MAX_PROXY_COORD;
    let kept: Vec<usize> =
        (0..np).filter(|&p| maps.conf[p] > opts.tau_min && maps.conf[p].is_finite() && on_proxy(coord(p))).collect();
    let needed = opts.min_points.max(4);
    if kept.len() < needed {
        return Err(NoPose::TooFewPixels { kept: kept.len(), needed, tau_min: opts.tau_min });
    }
    let mean_confidence = kept.iter().map(|&p| maps.conf[p] as f64).sum::<f64>() / kept.len() as f64;
    let sampled = sample_by_weight(&kept, |p| maps.conf[p] as f64, opts.max_points, opts.seed);
    let object: Vec<DVec3> = sampled.iter().map(|&p| proxy.denormalize(coord(p))).collect();
    let image: Vec<DVec2> = sampled.iter().map(|&p| DVec2::new((p % n) as f64, (p / n) as f64)).collect();
    let weights: Vec<f64> = sampled.iter().map(|&p| maps.conf[p] as f64).collect();
    let r = solve_pnp_ransac(&object, &image, crop_k, Some(&weights), &opts.ransac()).map_err(NoPose::Pnp)?;
    Ok(PoseEstimate {
        pose: r.pose,
        inliers: r.inliers.len(),
        iterations: r.iterations,
        kept_pixels: kept.len(),
        sampled_points: sampled.len(),
        mean_confidence,
    })
}

/// Up to `k` items drawn without replacement with probability proportional
/// to `weight` (Efraimidis-Spirakis keys `ln(u) / w`), returned in input order.
/// All items when there are at most `k`.
fn sample_by_weight(items: &[usize], weight: impl Fn(usize) -> f64, k: usize, seed: u64) -> Vec<usize> {
    if items.len() <= k {
        return items.to_vec();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut keyed: Vec<(f64, usize)> = items
        .iter()
        .map(|&it| {
            let u: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
            let w = weight(it).max(f64::MIN_POSITIVE);
            (u.ln() / w, it)
        })
        .collect();
    keyed.select_nth_unstable_by(k - 1, |a, b| b.0.total_cmp(&a.0));
    let mut out: Vec<usize> = keyed[..k].iter().map(|x| x.1).collect();
    out.sort_unstable();
    out
}

// ---------------------------------------------------------------- oracle

/// Ground-truth maps of a query crop: the proxy pointmap rendered with the
/// true pose in the crop camera, confidence [`ORACLE_CONFIDENCE`] on the
/// proxy and 0 elsewhere.
pub fn oracle_maps(proxy: &ProxyBox, kind: ProxyKind, crop: &QueryCrop, gt: &Pose) -> Result<Maps, GeometryError> {
    let pm = proxy_pointmap(proxy, kind, &crop.k, gt, crop.size)?;
    let conf = pm.mask.iter().map(|&m| if m { ORACLE_CONFIDENCE } else { 0.0 }).collect();
    Ok(Maps { size: crop.size, coords: pm.coords, conf })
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

// ---------------------------------------------------------------- timing

/// Wall clock; on wasm32 `std::time::Instant` panics, so it reads the page's
/// `performance.now()` through `web-time`.
#[derive(Clone, Copy)]
struct Clock(Instant);

#[cfg(not(target_arch = "wasm32"))]
use std::time::Instant;
#[cfg(target_arch = "wasm32")]
use web_time::Instant;

impl Clock {
    fn start() -> Self {
        Clock(Instant::now())
    }

    fn ms(&self) -> f64 {
        self.0.elapsed().as_secs_f64() * 1e3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighted_sampling_is_deterministic_and_bounded() {
        let items: Vec<usize> = (0..5000).collect();
        let a = sample_by_weight(&items, |i| 1.0 + i as f64, 1024, 7);
        let b = sample_by_weight(&items, |i| 1.0 + i as f64, 1024, 7);
        assert_eq!(a, b);
        assert_eq!(a.len(), 1024);
        assert!(a.windows(2).all(|w| w[0] < w[1]), "sorted, no duplicates");
        // Heavier items are drawn more often.
        let high = a.iter().filter(|&&i| i >= 2500).count();
        assert!(high > 1024 / 2, "{high}");
        assert_eq!(sample_by_weight(&items[..10], |_| 1.0, 1024, 7), items[..10].to_vec());
    }

    #[test]
    fn bad_maps_are_no_pose() {
        let opts = EstimatorOptions::default();
        let proxy = ProxyBox { centre: [0.0; 3], size: [0.1; 3] };
        let k = Intrinsics::new(100.0, 100.0, 16.0, 16.0);
        let maps = Maps { size: 32, coords: vec![0.0; 10], conf: vec![0.0; 1024] };
        assert!(matches!(solve_from_maps(&opts, &proxy, &k, &maps), Err(NoPose::InvalidQuery(_))));
        let maps = Maps { size: 32, coords: vec![f32::NAN; 3 * 1024], conf: vec![5.0; 1024] };
        assert!(matches!(solve_from_maps(&opts, &proxy, &k, &maps), Err(NoPose::TooFewPixels { kept: 0, .. })));
    }
}
