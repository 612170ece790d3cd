//! `mfos._native`: the Python binding over the Rust crate (PyO3 + rust-numpy).
//!
//! The public API is the pure-Python package `mfos` (`python/mfos/`), which
//! turns NumPy and OpenCV conventions (array dtypes and shapes, BGR frames,
//! lists or arrays for K) into the plain arrays this module takes. This module
//! checks what the numbers mean (finite, a rotation, a pinhole K) with the
//! crate's own checks, runs the crate's code with the GIL released, and maps
//! the crate's errors onto Python exceptions:
//!
//! * a missing file anywhere in the error chain -> `FileNotFoundError`;
//! * a GPU failure (no adapter, device, shader, readback) -> `RuntimeError`;
//! * anything else (bad input, bad file contents, bad options) -> `ValueError`,
//!   with the Rust error's whole message.

use std::path::{Path, PathBuf};

use image::RgbImage;
use mfos::data::{refset, BopDataset, RefSet, RefView};
use mfos::error_chain;
use mfos::estimator::eval::object_views;
use mfos::estimator::{self as est, EncodedReferences, Estimate, EstimatorOptions, Query, ReferenceCandidate};
use mfos::geometry::checks::{check_box, check_intrinsics_matrix, check_rotation, check_size};
use mfos::geometry::{self as geo, Intrinsics, Pose, ProxyBox, ProxyKind};
use mfos::gpu::{Gpu, GpuError, Variant};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Largest accepted `max |R^T R - I|` for poses handed in from Python (the
/// reference-set file's tolerance: float32 round trips pass, non-rotations do not).
const ROTATION_TOLERANCE: f64 = refset::ROTATION_TOLERANCE;

// ---------------------------------------------------------------- errors

/// Which Python exception an error chain becomes (see the module docs).
fn to_py_err(e: &(dyn std::error::Error + 'static)) -> PyErr {
    let msg = error_chain(e);
    let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(c) = cur {
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            if io.kind() == std::io::ErrorKind::NotFound {
                return PyFileNotFoundError::new_err(msg);
            }
        }
        if let Some(g) = c.downcast_ref::<GpuError>() {
            // Shape and size errors of an op are caused by the inputs; the rest is the GPU.
            if !matches!(g, GpuError::Shape { .. } | GpuError::ZeroSized { .. } | GpuError::DataLength { .. }) {
                return PyRuntimeError::new_err(msg);
            }
        }
        cur = c.source();
    }
    PyValueError::new_err(msg)
}

fn value_err(what: &str, msg: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{what}: {msg}"))
}

// ---------------------------------------------------------------- inputs

fn arr<const N: usize>(v: &[f64], what: &str) -> PyResult<[f64; N]> {
    v.try_into().map_err(|_| value_err(what, format!("expected {N} numbers, got {}", v.len())))
}

fn intrinsics(k: &[f64], what: &str) -> PyResult<Intrinsics> {
    let m = arr::<9>(k, what)?;
    match check_intrinsics_matrix(&m) {
        None => Ok(Intrinsics::from_row_major(&m)),
        Some(p) => Err(value_err(what, p)),
    }
}

fn pose(r: &[f64], t: &[f64], what: &str) -> PyResult<Pose> {
    let r = arr::<9>(r, &format!("{what} R"))?;
    let t = arr::<3>(t, &format!("{what} t"))?;
    if let Some(p) = check_rotation(&r, ROTATION_TOLERANCE) {
        return Err(value_err(&format!("{what} R"), p));
    }
    if t.iter().any(|x| !x.is_finite()) {
        return Err(value_err(&format!("{what} t"), "not finite"));
    }
    Ok(Pose::from_row_major(&r, t))
}

fn bbox(b: &[f64], what: &str) -> PyResult<[f64; 4]> {
    let b = arr::<4>(b, what)?;
    match check_box(&b) {
        None => Ok(b),
        Some(p) => Err(value_err(what, p)),
    }
}

fn proxy(centre: &[f64], size: &[f64], kind: &str) -> PyResult<(ProxyBox, ProxyKind)> {
    let centre = arr::<3>(centre, "proxy centre")?;
    let size = arr::<3>(size, "proxy size")?;
    if centre.iter().any(|x| !x.is_finite()) {
        return Err(value_err("proxy centre", "not finite"));
    }
    if let Some(p) = check_size(&size) {
        return Err(value_err("proxy size", p));
    }
    Ok((ProxyBox { centre, size }, parse_kind(kind)?))
}

fn parse_kind(kind: &str) -> PyResult<ProxyKind> {
    refset::parse_kind(kind)
        .ok_or_else(|| value_err("kind", format!("unknown proxy kind {kind:?} (cuboid or ellipsoid)")))
}

/// A C-contiguous `H x W x 3` uint8 array (the Python layer makes it so) -> RGB image.
fn rgb_image(a: &PyReadonlyArray3<'_, u8>, what: &str) -> PyResult<RgbImage> {
    let shape = a.shape();
    let (h, w) = (shape[0], shape[1]);
    if shape[2] != 3 || h == 0 || w == 0 {
        return Err(value_err(what, format!("expected a non-empty H x W x 3 image, got shape {shape:?}")));
    }
    let data = a.as_slice().map_err(|_| value_err(what, "the array is not C-contiguous"))?;
    let (w32, h32) = (u32::try_from(w), u32::try_from(h));
    match (w32, h32) {
        (Ok(w), Ok(h)) => RgbImage::from_raw(w, h, data.to_vec()).ok_or_else(|| value_err(what, "bad image size")),
        _ => Err(value_err(what, format!("image of {w} x {h} pixels is too large"))),
    }
}

fn points(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<glam::DVec3>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(value_err(what, format!("expected an N x 3 array, got shape {:?}", a.shape())));
    }
    Ok(v.rows().into_iter().map(|r| glam::DVec3::new(r[0], r[1], r[2])).collect())
}

// ---------------------------------------------------------------- outputs

fn mat3<'py>(py: Python<'py>, m: [f64; 9]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_vec((3, 3), m.to_vec()).expect("3x3").into_pyarray(py)
}

/// One estimate as a dict (the Python layer wraps it in `EstimateResult`).
fn estimate_dict<'py>(py: Python<'py>, e: &Estimate, maps: bool) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("ok", e.result.is_ok())?;
    match &e.result {
        Ok(p) => {
            d.set_item("R", mat3(py, p.pose.r_row_major()))?;
            d.set_item("t", Array1::from(p.pose.t.to_array().to_vec()).into_pyarray(py))?;
            d.set_item("inliers", p.inliers)?;
            d.set_item("iterations", p.iterations)?;
            d.set_item("kept_pixels", p.kept_pixels)?;
            d.set_item("sampled_points", p.sampled_points)?;
            d.set_item("mean_confidence", p.mean_confidence)?;
            if let Some(kp) = &p.keypoints {
                d.set_item("keypoint_inliers", kp.inliers)?;
                d.set_item("keypoint_view_angle_deg", kp.view_angle_deg)?;
                d.set_item("keypoint_orientation_error_deg", kp.orientation_error_deg)?;
            }
        }
        Err(why) => {
            d.set_item("no_pose", why.tag())?;
            d.set_item("reason", why.to_string())?;
        }
    }
    d.set_item("recrops", e.recrops)?;
    d.set_item("local_refs", e.local_refs.clone())?;
    if let Some(c) = &e.crop {
        let crop = PyDict::new(py);
        crop.set_item("x0", c.crop.x0)?;
        crop.set_item("y0", c.crop.y0)?;
        crop.set_item("side", c.crop.side)?;
        crop.set_item("size", c.size)?;
        d.set_item("crop", crop)?;
    }
    let t = PyDict::new(py);
    t.set_item("crop", e.timings.crop_ms)?;
    t.set_item("network", e.timings.network_ms)?;
    t.set_item("pnp", e.timings.pnp_ms)?;
    t.set_item("total", e.timings.total_ms)?;
    d.set_item("timings_ms", t)?;
    if let (true, Some(m)) = (maps, &e.maps) {
        let n = m.size;
        let coords = Array3::from_shape_vec((3, n, n), m.coords.clone()).map_err(|e| value_err("maps", e))?;
        let conf = Array2::from_shape_vec((n, n), m.conf.clone()).map_err(|e| value_err("maps", e))?;
        d.set_item("coords", coords.into_pyarray(py))?;
        d.set_item("conf", conf.into_pyarray(py))?;
    }
    Ok(d)
}

/// An estimate dict with the `box` behind it (detections and tracked frames).
fn boxed_estimate_dict<'py>(py: Python<'py>, e: &Estimate, maps: bool, bbox: [f64; 4]) -> PyResult<Bound<'py, PyDict>> {
    let d = estimate_dict(py, e, maps)?;
    d.set_item("box", bbox.to_vec())?;
    Ok(d)
}

// ---------------------------------------------------------------- options

/// The one conversion of the Python keyword arguments: the package writes
/// them as JSON, serde reads them into `EstimatorOptions` (unknown names and
/// bad values are a `ValueError` naming the field).
fn options(json: &str) -> PyResult<EstimatorOptions> {
    EstimatorOptions::from_json(json).map_err(|e| to_py_err(&e))
}

/// The Rust defaults of every option as JSON (`mfos.DEFAULTS`).
#[pyfunction]
fn default_options() -> String {
    EstimatorOptions::default().to_json().to_string()
}

// ---------------------------------------------------------------- References

/// A reference set encoded once on the GPU.
#[pyclass(frozen, module = "mfos._native")]
struct References {
    inner: EncodedReferences,
}

#[pymethods]
impl References {
    /// Number of encoded (selected) views.
    #[getter]
    fn count(&self) -> usize {
        self.inner.views.len()
    }

    /// Indices of the selected views in the list or file given, in selection order.
    #[getter]
    fn source_indices(&self) -> Vec<usize> {
        self.inner.views.iter().map(|v| v.source_index).collect()
    }

    /// Milliseconds of cropping, pointmap rendering and encoding.
    #[getter]
    fn encode_ms(&self) -> f64 {
        self.inner.encode_ms
    }

    /// The depth scale of the option ``depth_calibration`` (estimated over true
    /// depth on the calibration views; poses are divided by it), or ``None``
    /// before the first estimate with this set.
    #[getter]
    fn depth_scale(&self) -> Option<f64> {
        self.inner.measured_depth_calibration().map(|c| c.scale)
    }

    #[getter]
    fn proxy_centre(&self) -> [f64; 3] {
        self.inner.proxy.centre
    }

    #[getter]
    fn proxy_size(&self) -> [f64; 3] {
        self.inner.proxy.size
    }

    #[getter]
    fn kind(&self) -> &'static str {
        refset::kind_name(self.inner.kind)
    }

    /// The 8 proxy-box corners in the object frame, metres (8 x 3).
    fn corners<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let c: Vec<f64> = self.inner.proxy.corners().iter().flat_map(|c| c.to_array()).collect();
        Array2::from_shape_vec((8, 3), c).expect("8x3").into_pyarray(py)
    }
}

// ---------------------------------------------------------------- Estimator

/// The network on a wgpu device plus the options of the geometric stages.
#[pyclass(frozen, module = "mfos._native")]
struct Estimator {
    inner: est::Estimator,
    name: String,
    backend: String,
    kernels: String,
    describe: String,
}

#[pymethods]
impl Estimator {
    #[new]
    #[pyo3(signature = (weights_path, options_json, kernels, keypoint_cache=None))]
    fn new(
        py: Python<'_>,
        weights_path: PathBuf,
        options_json: &str,
        kernels: &str,
        keypoint_cache: Option<PathBuf>,
    ) -> PyResult<Self> {
        let opts = options(options_json)?;
        let want = match kernels {
            "auto" => None,
            "fast" => Some(Variant::Fast),
            "portable" => Some(Variant::Portable),
            _ => {
                return Err(value_err(
                    "kernels",
                    format!("expected \"auto\", \"fast\" or \"portable\", got {kernels:?}"),
                ))
            }
        };
        py.detach(|| {
            let gpu = pollster::block_on(Gpu::new()).map_err(|e| to_py_err(&e))?;
            let gpu = match want {
                None => gpu,
                Some(v) => gpu.with_variant(v).ok_or_else(|| {
                    PyRuntimeError::new_err(format!(
                        "kernels=\"fast\": the adapter has no usable subgroups ({})",
                        gpu.describe()
                    ))
                })?,
            };
            let inner = est::Estimator::from_checkpoint(&gpu, &weights_path, opts)
                .map_err(|e| to_py_err(&e))?
                .with_keypoint_cache(keypoint_cache.map(est::KeypointCache::new));
            let info = gpu.adapter_info();
            Ok(Estimator {
                inner,
                name: info.name.clone(),
                backend: format!("{:?}", info.backend).to_lowercase(),
                kernels: format!("{:?}", gpu.variant()).to_lowercase(),
                describe: gpu.describe(),
            })
        })
    }

    /// (adapter name, backend, kernel variant).
    #[getter]
    fn adapter(&self) -> (String, String, String) {
        (self.name.clone(), self.backend.clone(), self.kernels.clone())
    }

    /// The one-line adapter description the Rust tools print.
    #[getter]
    fn describe(&self) -> String {
        self.describe.clone()
    }

    #[getter]
    fn img_size(&self) -> usize {
        self.inner.img_size()
    }

    /// The checkpoint's network config as JSON text.
    #[getter]
    fn config_json(&self) -> String {
        self.inner.model().config().to_json()
    }

    /// The options in use (`EstimatorOptions`) as JSON text.
    #[getter]
    fn options_json(&self) -> String {
        self.inner.options().to_json().to_string()
    }

    /// Read a reference-set JSON (SPEC 9) and encode its selected views.
    fn encode_refset(&self, py: Python<'_>, path: PathBuf) -> PyResult<References> {
        py.detach(|| {
            let set = RefSet::load(&path).map_err(|e| to_py_err(&e))?;
            let inner = self.inner.references_from_refset(&set).map_err(|e| to_py_err(&e))?;
            Ok(References { inner })
        })
    }

    /// Encode views given as arrays: images (H x W x 3 uint8 RGB), K, R (9
    /// row-major numbers each), t (3), box (4 or None) and the proxy box.
    #[allow(clippy::too_many_arguments)]
    fn encode_views(
        &self,
        py: Python<'_>,
        images: Vec<PyReadonlyArray3<'_, u8>>,
        ks: Vec<Vec<f64>>,
        rs: Vec<Vec<f64>>,
        ts: Vec<Vec<f64>>,
        boxes: Vec<Option<Vec<f64>>>,
        centre: Vec<f64>,
        size: Vec<f64>,
        kind: &str,
    ) -> PyResult<References> {
        let n = images.len();
        if n == 0 {
            return Err(value_err("views", "no reference views given"));
        }
        if [ks.len(), rs.len(), ts.len(), boxes.len()].iter().any(|&m| m != n) {
            return Err(value_err("views", "images, K, R, t and box lists differ in length"));
        }
        let (proxy, kind) = proxy(&centre, &size, kind)?;
        let mut views = Vec::with_capacity(n);
        let mut loaded = Vec::with_capacity(n);
        for i in 0..n {
            let what = format!("views[{i}]");
            let k = intrinsics(&ks[i], &format!("{what}.K"))?;
            let pose = pose(&rs[i], &ts[i], &what)?;
            let bbox = boxes[i].as_deref().map(|b| bbox(b, &format!("{what}.box"))).transpose()?;
            loaded.push(Some(rgb_image(&images[i], &format!("{what}.image"))?));
            views.push(RefView { image: PathBuf::from(format!("views[{i}]")), k, pose, bbox });
        }
        // The file reader's checks, for an in-memory set.
        RefSet { proxy, kind, views: views.clone() }.validate().map_err(|e| to_py_err(&e))?;
        let candidates: Vec<ReferenceCandidate> = views.iter().map(ReferenceCandidate::from).collect();
        py.detach(move || {
            let inner = self
                .inner
                .build_references_with(&candidates, proxy, kind, |i| {
                    loaded[i].take().ok_or_else(|| est::EstimatorError::Input {
                        what: format!("views[{i}]"),
                        message: "image taken twice".into(),
                    })
                })
                .map_err(|e| to_py_err(&e))?;
            Ok(References { inner })
        })
    }

    /// Estimate the pose in each query (packed through the decoder together).
    #[pyo3(signature = (refs, images, ks, boxes, maps=false))]
    fn estimate<'py>(
        &self,
        py: Python<'py>,
        refs: &References,
        images: Vec<PyReadonlyArray3<'py, u8>>,
        ks: Vec<Vec<f64>>,
        boxes: Vec<Vec<f64>>,
        maps: bool,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        if ks.len() != images.len() || boxes.len() != images.len() {
            return Err(value_err(
                "queries",
                format!("{} images, {} K and {} boxes", images.len(), ks.len(), boxes.len()),
            ));
        }
        let mut inputs = Vec::with_capacity(images.len());
        for (i, ((img, k), b)) in images.iter().zip(&ks).zip(&boxes).enumerate() {
            let what = if images.len() == 1 { "query".to_string() } else { format!("queries[{i}]") };
            let image = rgb_image(img, &format!("{what} image"))?;
            let k = intrinsics(k, &format!("{what} K"))?;
            let b = bbox(b, &format!("{what} box"))?;
            inputs.push((image, k, b));
        }
        let out = py.detach(|| {
            let queries: Vec<Query<'_>> =
                inputs.iter().map(|(image, k, bbox)| Query { image, k: *k, bbox: *bbox }).collect();
            pollster::block_on(self.inner.estimate(&refs.inner, &queries)).map_err(|e| to_py_err(&e))
        })?;
        out.iter().map(|e| estimate_dict(py, e, maps)).collect()
    }

    /// Find the object in a whole image from the references (`Estimator::detect`):
    /// the detections best first, each an estimate dict with `box` (the
    /// detected box) and `score`. `options_json`: `DetectOptions` as JSON.
    fn detect<'py>(
        &self,
        py: Python<'py>,
        refs: &References,
        image: PyReadonlyArray3<'py, u8>,
        k: Vec<f64>,
        options_json: &str,
        maps: bool,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let opts = est::DetectOptions::from_json(options_json).map_err(|e| to_py_err(&e))?;
        let img = rgb_image(&image, "image")?;
        let k = intrinsics(&k, "K")?;
        let found = py
            .detach(|| pollster::block_on(self.inner.detect(&refs.inner, &img, k, &opts)).map_err(|e| to_py_err(&e)))?;
        found
            .iter()
            .map(|d| {
                let out = boxed_estimate_dict(py, &d.estimate, maps, d.bbox)?;
                out.set_item("score", d.score)?;
                out.set_item("proposal", d.proposal)?;
                Ok(out)
            })
            .collect()
    }

    /// Track through frames in order from the first frame's box, or detecting
    /// it without one (`est::Tracker`): one estimate dict per frame, with `box`
    /// (the box behind the estimate), `lost` and `redetected`. `options_json`:
    /// `TrackOptions` as JSON.
    fn track<'py>(
        &self,
        py: Python<'py>,
        refs: &References,
        images: Vec<PyReadonlyArray3<'py, u8>>,
        ks: Vec<Vec<f64>>,
        first_box: Option<Vec<f64>>,
        options_json: &str,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        if ks.len() != images.len() {
            return Err(value_err("frames", format!("{} images and {} K", images.len(), ks.len())));
        }
        let opts = est::TrackOptions::from_json(options_json).map_err(|e| to_py_err(&e))?;
        let b = first_box.map(|b| bbox(&b, "box")).transpose()?;
        let mut inputs = Vec::with_capacity(images.len());
        for (i, (img, k)) in images.iter().zip(&ks).enumerate() {
            inputs.push((rgb_image(img, &format!("frames[{i}] image"))?, intrinsics(k, &format!("frames[{i}] K"))?));
        }
        let frames = py.detach(|| {
            let mut tracker = est::Tracker::new(&self.inner, &refs.inner, b, opts);
            let mut out = Vec::with_capacity(inputs.len());
            for (image, k) in &inputs {
                out.push(pollster::block_on(tracker.next(image, *k)).map_err(|e| to_py_err(&e))?);
            }
            Ok::<_, PyErr>(out)
        })?;
        frames
            .iter()
            .map(|f| {
                let d = boxed_estimate_dict(py, &f.estimate, false, f.bbox)?;
                d.set_item("lost", f.lost)?;
                d.set_item("redetected", f.redetected)?;
                Ok(d)
            })
            .collect()
    }
}

// ---------------------------------------------------------------- oracle

/// The PnP stage fed with the ground-truth proxy pointmap (no GPU, no network).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn estimate_oracle<'py>(
    py: Python<'py>,
    centre: Vec<f64>,
    size: Vec<f64>,
    kind: &str,
    image: PyReadonlyArray3<'py, u8>,
    k: Vec<f64>,
    bbox_: Vec<f64>,
    r_gt: Vec<f64>,
    t_gt: Vec<f64>,
    img_size: usize,
    options_json: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = EstimatorOptions { num_refs: 1, ..options(options_json)? };
    let (proxy, kind) = proxy(&centre, &size, kind)?;
    let image = rgb_image(&image, "query image")?;
    let k = intrinsics(&k, "K")?;
    let b = bbox(&bbox_, "box")?;
    let gt = pose(&r_gt, &t_gt, "ground truth")?;
    if !(8..=4096).contains(&img_size) {
        return Err(value_err("img_size", format!("expected 8..=4096, got {img_size}")));
    }
    let e =
        py.detach(|| est::estimate_oracle(&opts, &proxy, kind, &Query { image: &image, k, bbox: b }, &gt, img_size));
    estimate_dict(py, &e, true)
}

// ---------------------------------------------------------------- metrics

fn metric_poses(r_gt: &[f64], t_gt: &[f64], r: &[f64], t: &[f64]) -> PyResult<(Pose, Pose)> {
    Ok((pose(r_gt, t_gt, "ground truth")?, pose(r, t, "estimate")?))
}

/// ADD: mean distance between the model points under the two poses (units of t).
#[pyfunction]
fn metric_add(
    points_: PyReadonlyArray2<'_, f64>,
    r_gt: Vec<f64>,
    t_gt: Vec<f64>,
    r: Vec<f64>,
    t: Vec<f64>,
) -> PyResult<f64> {
    let (gt, e) = metric_poses(&r_gt, &t_gt, &r, &t)?;
    geo::add(&points(&points_, "points")?, &gt, &e).map_err(|e| to_py_err(&e))
}

/// ADD-S: mean distance to the nearest transformed model point (symmetric objects).
#[pyfunction]
fn metric_add_s(
    py: Python<'_>,
    points_: PyReadonlyArray2<'_, f64>,
    r_gt: Vec<f64>,
    t_gt: Vec<f64>,
    r: Vec<f64>,
    t: Vec<f64>,
) -> PyResult<f64> {
    let (gt, e) = metric_poses(&r_gt, &t_gt, &r, &t)?;
    let pts = points(&points_, "points")?;
    py.detach(|| geo::add_s(&pts, &gt, &e)).map_err(|e| to_py_err(&e))
}

/// Proj2D: mean distance between the projected model points, pixels.
#[pyfunction]
fn metric_proj2d(
    points_: PyReadonlyArray2<'_, f64>,
    k: Vec<f64>,
    r_gt: Vec<f64>,
    t_gt: Vec<f64>,
    r: Vec<f64>,
    t: Vec<f64>,
) -> PyResult<f64> {
    let k = intrinsics(&k, "K")?;
    let (gt, e) = metric_poses(&r_gt, &t_gt, &r, &t)?;
    geo::proj2d(&points(&points_, "points")?, &k, &gt, &e).map_err(|e| to_py_err(&e))
}

/// (rotation error in degrees, translation error in the units of t).
#[pyfunction]
fn metric_re_te(r_gt: Vec<f64>, t_gt: Vec<f64>, r: Vec<f64>, t: Vec<f64>) -> PyResult<(f64, f64)> {
    let (gt, e) = metric_poses(&r_gt, &t_gt, &r, &t)?;
    Ok((geo::rotation_error_deg(&gt, &e), geo::translation_error(&gt, &e)))
}

// ---------------------------------------------------------------- BOP

/// A BOP dataset root opened with the crate's reader.
#[pyclass(frozen, module = "mfos._native")]
struct BopReader {
    inner: BopDataset,
}

#[pymethods]
impl BopReader {
    #[new]
    fn new(root: PathBuf) -> PyResult<Self> {
        BopDataset::open(&root).map(|inner| BopReader { inner }).map_err(|e| to_py_err(&e))
    }

    #[getter]
    fn root(&self) -> String {
        self.inner.root().to_string_lossy().into_owned()
    }

    fn object_ids(&self) -> Vec<u32> {
        self.inner.object_ids()
    }

    /// The dataset-level camera.json as a dict, or None.
    fn camera<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(c) = self.inner.camera() else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("K", mat3(py, c.k.to_row_major()))?;
        d.set_item("width", c.width)?;
        d.set_item("height", c.height)?;
        d.set_item("depth_scale", c.depth_scale)?;
        Ok(Some(d))
    }

    /// models_info.json of one object: diameter, box, symmetry.
    fn model_info<'py>(&self, py: Python<'py>, obj_id: u32) -> PyResult<Bound<'py, PyDict>> {
        let m = self.inner.model_info(obj_id).map_err(|e| to_py_err(&e))?;
        let d = PyDict::new(py);
        d.set_item("obj_id", m.obj_id)?;
        d.set_item("diameter", m.diameter)?;
        d.set_item("min", m.min)?;
        d.set_item("size", m.size)?;
        d.set_item("symmetric", m.symmetric())?;
        let p = m.proxy_box();
        d.set_item("proxy_centre", p.centre)?;
        d.set_item("proxy_size", p.size)?;
        Ok(d)
    }

    /// The model's vertices, metres (N x 3).
    fn model_vertices<'py>(&self, py: Python<'py>, obj_id: u32) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = py.detach(|| self.inner.load_model_vertices(obj_id)).map_err(|e| to_py_err(&e))?;
        let flat: Vec<f64> = v.iter().flat_map(|p| p.to_array()).collect();
        Ok(Array2::from_shape_vec((v.len(), 3), flat).expect("N x 3").into_pyarray(py))
    }

    /// Every annotated instance of `obj_id` in `split`, scene and image order.
    fn views<'py>(&self, py: Python<'py>, split: &str, obj_id: u32) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let views = py.detach(|| object_views(&self.inner, split, obj_id)).map_err(|e| to_py_err(&e))?;
        views
            .iter()
            .map(|v| {
                let d = PyDict::new(py);
                d.set_item("split", &v.split)?;
                d.set_item("scene_id", v.scene_id)?;
                d.set_item("im_id", v.im_id)?;
                d.set_item("gt_id", v.gt_id)?;
                d.set_item("K", mat3(py, v.k.to_row_major()))?;
                d.set_item("R", mat3(py, v.pose.r_row_major()))?;
                d.set_item("t", Array1::from(v.pose.t.to_array().to_vec()).into_pyarray(py))?;
                d.set_item("bbox_obj", v.bbox_obj)?;
                d.set_item("bbox_visib", v.bbox_visib)?;
                d.set_item("rgb_path", v.rgb_path.to_string_lossy())?;
                Ok(d)
            })
            .collect()
    }
}

/// Decode an image file with the crate's decoder (the pixels the Rust tools see).
#[pyfunction]
fn load_rgb<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
    let img = py.detach(|| mfos::data::load_rgb(Path::new(&path))).map_err(|e| to_py_err(&e))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok(Array3::from_shape_vec((h, w, 3), img.into_raw()).expect("H x W x 3").into_pyarray(py))
}

/// Import a real capture as a reference set (`mfos::capture::import`); the
/// summary is returned as the JSON text the import writes beside the refset.
#[pyfunction]
#[pyo3(signature = (folder, out, *, format=None, masks=None, no_masks=false, object_box=None, max_side=None,
                    every=None, offset=None, bop=None, copy_task=None, scale=1.0, figure=true))]
#[allow(clippy::too_many_arguments)]
fn capture_import(
    py: Python<'_>,
    folder: PathBuf,
    out: PathBuf,
    format: Option<String>,
    masks: Option<PathBuf>,
    no_masks: bool,
    object_box: Option<Vec<f64>>,
    max_side: Option<u32>,
    every: Option<usize>,
    offset: Option<usize>,
    bop: Option<PathBuf>,
    copy_task: Option<usize>,
    scale: f64,
    figure: bool,
) -> PyResult<String> {
    use mfos::capture::{import, ImportOptions, MaskSource};
    let format = match format.as_deref() {
        None => None,
        Some(f) => Some(
            mfos::data::capture::CaptureFormat::parse(f)
                .ok_or_else(|| value_err("format", format!("{f:?} (colmap, colmap-text, nerf, llff)")))?,
        ),
    };
    let masks = match (no_masks, masks) {
        (true, _) => MaskSource::None,
        (false, Some(d)) => MaskSource::Dir(d),
        (false, None) => MaskSource::Auto,
    };
    let opts = ImportOptions {
        format,
        masks,
        object_box,
        max_side,
        every,
        offset,
        invert: false,
        bop,
        copy_task,
        scale,
        figure,
    };
    let report = py.detach(|| import(&folder, &out, &opts, &mut |_, _, _| {})).map_err(|e| to_py_err(&e))?;
    std::fs::read_to_string(&report.summary).map_err(|e| to_py_err(&e))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Estimator>()?;
    m.add_class::<References>()?;
    m.add_class::<BopReader>()?;
    m.add_function(wrap_pyfunction!(default_options, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_oracle, m)?)?;
    m.add_function(wrap_pyfunction!(metric_add, m)?)?;
    m.add_function(wrap_pyfunction!(metric_add_s, m)?)?;
    m.add_function(wrap_pyfunction!(metric_proj2d, m)?)?;
    m.add_function(wrap_pyfunction!(metric_re_te, m)?)?;
    m.add_function(wrap_pyfunction!(load_rgb, m)?)?;
    m.add_function(wrap_pyfunction!(capture_import, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("BOX_EDGES", mfos::viz::BOX_EDGES.to_vec())?;
    Ok(())
}
