"""mfos: model-free, one-shot 6D object pose estimation (MFOS) from Python.

The estimator is the Rust crate's (network on a wgpu GPU: Vulkan, Metal,
DX12 or GL, or on the CPU through Mesa lavapipe; crops, proxy pointmaps and
SQPnP/RANSAC on the CPU); this package gives it NumPy and OpenCV conventions:

* images are ``uint8`` arrays of shape ``(H, W, 3)``, RGB; pass ``bgr=True``
  for frames straight from ``cv2.imread`` / ``cv2.VideoCapture``;
* ``K`` is a 3x3 matrix (or its 9 numbers row-major, or ``fx, fy, cx, cy``);
* poses are object-to-camera ``R`` (3x3) and ``t`` (3,), metres, as
  ``cv2.solvePnP`` gives after ``cv2.Rodrigues``;
* boxes are ``(x, y, w, h)`` in pixels.

Errors: ``ValueError`` for bad input (the Rust error's message names it),
``FileNotFoundError`` for a missing file, ``RuntimeError`` for GPU failures.
The GIL is released while the GPU and PnP work.

    import cv2, mfos
    est = mfos.Estimator("demo/mfos_demo.safetensors")
    refs = est.encode_references("demo/refsets/obj_000001.json")
    r = est.estimate(refs, cv2.imread("query.png"), K, box, bgr=True)
    print(r.R, r.t) if r.ok else print(r.no_pose, r.reason)
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, NamedTuple, Optional, Sequence, Union

import numpy as np

from . import _native
from . import bop, capture, metrics
from ._convert import as_box, as_image, as_k, as_pose, as_vec3

__all__ = ["Estimator", "References", "EstimateResult", "Adapter", "estimate_oracle", "load_rgb", "metrics", "bop", "capture",
           "BOX_EDGES", "DEFAULTS", "__version__"]
__version__ = _native.__version__

#: The Rust ``EstimatorOptions`` defaults: every option the keyword arguments of
#: ``Estimator`` and ``estimate_oracle`` take (``ransac`` is a dict of the Rust
#: ``RansacOptions``: ``threshold_px``, ``max_iterations``, ``refine_lm``, ...).
DEFAULTS: Dict[str, Any] = json.loads(_native.default_options())


def _options_json(options: Mapping[str, Any]) -> str:
    """Keyword arguments -> the JSON the Rust ``EstimatorOptions`` reads (the
    one conversion: Rust rejects unknown names and bad values, naming them)."""
    def plain(x: Any) -> Any:
        if isinstance(x, np.generic):
            return x.item()
        if isinstance(x, np.ndarray):
            return x.tolist()
        raise TypeError(f"estimator option value {x!r}: not a number, bool, string or dict")
    try:
        return json.dumps(dict(options), default=plain, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"estimator options: {e}") from None

PathLike = Union[str, "os.PathLike[str]"]


class Adapter(NamedTuple):
    """The GPU adapter the estimator runs on."""
    name: str
    #: "vulkan", "metal", "dx12", "gl" or "browserwebgpu"
    backend: str
    #: "fast" (subgroups, register blocking) or "portable"
    kernels: str


@dataclass
class EstimateResult:
    """The outcome of one query. ``ok`` False means no pose: see ``no_pose`` and ``reason``."""
    ok: bool
    #: object-to-camera rotation (3x3 float64) and translation (3,), metres
    R: Optional[np.ndarray] = None
    t: Optional[np.ndarray] = None
    inliers: int = 0
    iterations: int = 0
    kept_pixels: int = 0
    sampled_points: int = 0
    mean_confidence: float = float("nan")
    #: "invalid_query", "too_few_pixels", "pnp_failed" or "not_detected" (track) when there is no pose
    no_pose: Optional[str] = None
    reason: Optional[str] = None
    #: the query crop: x0, y0, side (query pixels) and size (the network's crop side)
    crop: Optional[Dict[str, float]] = None
    #: re-cropping rounds behind the result (option ``recrop_rounds``; 0: the given box's crop)
    recrops: int = 0
    #: with the option ``local_refs``: the reference views (indices into the reference set's
    #: views) of the second pass that gave the result; None: the first pass's references
    local_refs: Optional[List[int]] = None
    #: with the option ``keypoints`` (on by default for photographs): the PnP inliers of keypoint
    #: localization when its pose replaced the network's; None: the network's pose
    keypoint_inliers: Optional[int] = None
    #: and the median angle (degrees) at its inliers' points between the query camera and the
    #: reference views they matched (SPEC 6.6e step 5; with ``max_view_angle`` set, a pose over
    #: it is rejected; off by default)
    keypoint_view_angle_deg: Optional[float] = None
    #: and the median angle (degrees) by which its inliers' SIFT orientations turn from their
    #: matches' beyond what the pose predicts (likewise ``max_orientation_error``; off by default)
    keypoint_orientation_error_deg: Optional[float] = None
    #: with ``Estimator.track``: the box behind the frame's estimate, whether it was lost and
    #: whether it came from a detection in the whole frame; with ``Estimator.detect`` (or
    #: ``estimate`` without a box): the detected box, its score and whether it came from the
    #: objectness map's proposal rather than the candidate grid
    box: Optional[List[float]] = None
    lost: bool = False
    redetected: bool = False
    score: Optional[float] = None
    proposal: bool = False
    #: crop, network, pnp, total (the Rust side's wall times) and binding (this call's
    #: wall time minus the Rust total: conversions and the Python/Rust crossing)
    timings_ms: Dict[str, float] = field(default_factory=dict)
    #: normalized proxy coordinates (3 x N x N float32) and confidence (N x N), with maps=True
    coords: Optional[np.ndarray] = None
    conf: Optional[np.ndarray] = None

    @classmethod
    def _from_native(cls, d: Mapping[str, Any]) -> "EstimateResult":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})

    @property
    def rvec(self) -> Optional[np.ndarray]:
        """The rotation as a Rodrigues vector (what cv2.projectPoints takes)."""
        if self.R is None:
            return None
        return _rodrigues(self.R)


class References:
    """A reference set encoded once on the GPU; reuse it for every query of the object."""

    def __init__(self, native: "_native.References"):
        self._native = native

    @property
    def count(self) -> int:
        """Number of encoded (selected) views."""
        return self._native.count

    @property
    def source_indices(self) -> List[int]:
        """Indices of the selected views in the file or list given, in selection order."""
        return list(self._native.source_indices)

    @property
    def encode_ms(self) -> float:
        return self._native.encode_ms

    @property
    def depth_scale(self) -> Optional[float]:
        """With the option ``depth_calibration``: estimated over true depth on the
        calibration views (every pose's translation is divided by it); ``None``
        before the first estimate with this set, 1.0 when off."""
        return self._native.depth_scale

    @property
    def proxy(self) -> Dict[str, Any]:
        """The proxy box: centre, size (metres, object frame) and kind."""
        return {"centre": list(self._native.proxy_centre), "size": list(self._native.proxy_size),
                "kind": self._native.kind}

    def corners(self) -> np.ndarray:
        """The 8 proxy-box corners in the object frame (8 x 3, metres), in the order of ``BOX_EDGES``."""
        return self._native.corners()

    def __repr__(self) -> str:
        return f"References(count={self.count}, kind={self._native.kind!r}, encode_ms={self.encode_ms:.1f})"


#: The 12 edges of the proxy box as index pairs into ``References.corners()``.
BOX_EDGES: List[tuple] = [tuple(e) for e in _native.BOX_EDGES]


class Estimator:
    """The MFOS network on a GPU (or lavapipe) plus the geometric stages.

    Args:
        weights_path: safetensors checkpoint (SPEC 5.4), e.g. ``demo/mfos_demo.safetensors``.
        kernels: "auto", "fast" (needs subgroups) or "portable".
        keypoint_cache: a folder where the reference photos' SIFT keypoints are
            kept between runs (content-addressed, README "The keypoint cache"),
            e.g. ``~/.cache/mfos/keypoints``; ``None`` (the default) extracts
            them at every ``encode_refset``.
        **options: fields of the Rust ``EstimatorOptions`` (``mfos.DEFAULTS`` lists
            them with their defaults), e.g. ``num_refs=16`` (reference views kept by
            farthest-point sampling), ``tau_min=1.2`` (keep pixels whose confidence
            exceeds it), ``seed=0``, ``ransac={"threshold_px": 5.0}`` (RANSAC
            inlier threshold in crop pixels; the other RANSAC fields keep their
            defaults). An unknown name or a bad value is a ``ValueError`` naming it.
    """

    def __init__(self, weights_path: PathLike, kernels: str = "auto", keypoint_cache: Optional[PathLike] = None,
                 **options: Any):
        path = os.fspath(weights_path)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"weights {path}: no such file")
        cache = None if keypoint_cache is None else os.fspath(os.path.expanduser(keypoint_cache))
        self._native = _native.Estimator(path, _options_json(options), str(kernels), cache)

    @property
    def adapter(self) -> Adapter:
        """The adapter: (name, backend, kernels)."""
        return Adapter(*self._native.adapter)

    @property
    def img_size(self) -> int:
        """The network's crop side N in pixels."""
        return self._native.img_size

    @property
    def config(self) -> Dict[str, Any]:
        """The checkpoint's network config."""
        return json.loads(self._native.config_json)

    @property
    def options(self) -> Dict[str, Any]:
        """The options in use: every field of ``DEFAULTS``, as the Rust estimator holds them."""
        return json.loads(self._native.options_json)

    def __repr__(self) -> str:
        return f"Estimator(img_size={self.img_size}, adapter={self._native.describe!r})"

    def encode_references(self, refset: Union[PathLike, Sequence[Mapping[str, Any]]],
                          proxy: Optional[Mapping[str, Any]] = None, *, bgr: bool = False) -> References:
        """Select ``num_refs`` views and encode them on the GPU.

        ``refset`` is a reference-set JSON path (SPEC 9: proxy box and posed
        views; only the selected images are read), or a list of views, each a
        mapping with ``image`` (H x W x 3 uint8; BGR when ``bgr=True``), ``K``,
        ``R``, ``t`` and optionally ``box``; a list needs ``proxy``:
        ``{"centre": (3,), "size": (3,), "kind": "cuboid" | "ellipsoid"}`` (metres, object frame).
        """
        if isinstance(refset, (str, os.PathLike)):
            if proxy is not None:
                raise ValueError("proxy: a reference-set file names its own proxy box; pass it only with a list of views")
            path = os.fspath(refset)
            if not os.path.isfile(path):
                raise FileNotFoundError(f"reference set {path}: no such file")
            return References(self._native.encode_refset(path))
        if proxy is None:
            raise ValueError("proxy: a list of views needs the proxy box {'centre': ..., 'size': ...}")
        centre, size, kind = _proxy(proxy)
        images, ks, rs, ts, boxes = [], [], [], [], []
        try:
            views = list(refset)
        except TypeError:
            raise ValueError(f"refset: expected a reference-set path or a list of views, got {type(refset).__name__}") from None
        for i, v in enumerate(views):
            what = f"views[{i}]"
            if not isinstance(v, Mapping):
                raise ValueError(f"{what}: expected a mapping with image, K, R, t (and box), got {type(v).__name__}")
            missing = [k for k in ("image", "K", "R", "t") if k not in v]
            if missing:
                raise ValueError(f"{what}: missing {', '.join(missing)}")
            images.append(as_image(v["image"], f"{what}.image", bgr))
            ks.append(as_k(v["K"], f"{what}.K"))
            r, t = as_pose(v["R"], v["t"], what)
            rs.append(r)
            ts.append(t)
            boxes.append(None if v.get("box") is None else as_box(v["box"], f"{what}.box"))
        return References(self._native.encode_views(images, ks, rs, ts, boxes, centre, size, kind))

    def estimate(self, refs: References, image: np.ndarray, K: Any, box: Optional[Sequence[float]] = None, *,
                 bgr: bool = False, maps: bool = False) -> EstimateResult:
        """Estimate the object's pose in one query image.

        ``K``: the query's intrinsics; ``box``: the object's 2D box (x, y, w, h), or
        ``None`` to find the object first (``detect``; the result's ``box`` is the
        detected one). No pose is a result (``ok`` False), not an exception.
        """
        if box is None:
            found = self.detect(refs, image, K, bgr=bgr, maps=maps)
            if found:
                return found[0]
            return EstimateResult(ok=False, no_pose="invalid_query",
                                  reason="no detection: no candidate crop of the image gave a pose")
        return self.estimate_batch(refs, [image], [K], [box], bgr=bgr, maps=maps)[0]

    def detect(self, refs: References, image: np.ndarray, K: Any, *, bgr: bool = False,
               maps: bool = False, **options: Any) -> List[EstimateResult]:
        """Find the object in the whole image from the references, without a box:
        square candidate crops on a multi-scale grid go through the network, the best
        (confident share x inlier share x objectness, when the weights have that head)
        are re-cropped around the object's box estimated from their maps and pose, and
        the peak of the objectness map is one more candidate. With keypoint
        localization on (for photographs by default: ``keypoints={"enabled": "auto"}``),
        the whole image and then windows of it are first localized against the reference photos' keypoints, and a
        pose there is the only detection (its ``score``: the keypoint PnP's inlier share;
        SPEC 6.6e). Returns the detections
        best first (empty if no crop gave a pose), each with ``box``, ``score`` and
        ``proposal``. ``options``: the Rust ``DetectOptions`` (``scales``, ``stride``,
        ``refine``, ``refine_rounds``, ``refine_box``, ``nms_iou``, ``proposals``,
        ``proposal_rounds``, ``proposal_threshold``, ``objectness_weight``)."""
        if not isinstance(refs, References):
            raise ValueError(f"refs: expected the References from encode_references, got {type(refs).__name__}")
        img = as_image(image, "image", bgr)
        out = []
        native = self._native.detect(refs._native, img, as_k(K, "K"), _options_json(options), bool(maps))
        return [EstimateResult._from_native(d) for d in native]

    def estimate_batch(self, refs: References, images: Sequence[np.ndarray], Ks: Sequence[Any],
                       boxes: Sequence[Sequence[float]], *, bgr: bool = False,
                       maps: bool = False) -> List[EstimateResult]:
        """Estimate several queries of the same object (decoded together, faster per query)."""
        import time
        t0 = time.perf_counter()
        if not isinstance(refs, References):
            raise ValueError(f"refs: expected the References from encode_references, got {type(refs).__name__}")
        images, Ks, boxes = list(images), list(Ks), list(boxes)
        if not (len(images) == len(Ks) == len(boxes)):
            raise ValueError(f"queries: {len(images)} images, {len(Ks)} K and {len(boxes)} boxes")
        one = len(images) == 1
        name = (lambda i: "query") if one else (lambda i: f"queries[{i}]")
        imgs = [as_image(im, f"{name(i)} image", bgr) for i, im in enumerate(images)]
        ks = [as_k(k, f"{name(i)} K") for i, k in enumerate(Ks)]
        bxs = [as_box(b, f"{name(i)} box") for i, b in enumerate(boxes)]
        out = [EstimateResult._from_native(d) for d in self._native.estimate(refs._native, imgs, ks, bxs, bool(maps))]
        wall = (time.perf_counter() - t0) * 1e3
        rust = sum(r.timings_ms.get("total", 0.0) for r in out)
        for r in out:
            r.timings_ms["binding"] = max(wall - rust, 0.0) / len(out)
        return out


    def track(self, refs: References, frames: Sequence[np.ndarray], K: Any,
              box: Optional[Sequence[float]] = None, *, Ks: Optional[Sequence[Any]] = None,
              bgr: bool = False, **options: Any) -> List[EstimateResult]:
        """Track the object through ``frames`` (in order; ``K`` for all of them, or ``Ks`` one
        per frame) from the first frame's ``box`` (without one the first frame is detected):
        each next frame is cropped around the proxy box projected at the previous pose, and a
        lost frame is detected again. Each result also has ``box`` (the box behind its
        estimate), ``lost`` (weak or no pose even after re-detection: the next frame keeps the
        last good box) and ``redetected``. ``options``: the Rust ``TrackOptions``
        (``min_inliers``, ``min_confidence``, ``redetect``, ``detect``: a dict of
        ``DetectOptions``; ``keyframes``, ``keyframe_inliers``, ``keyframe_spacing_deg``:
        frames localized by keypoints join the reference keypoints for later frames)."""
        if not isinstance(refs, References):
            raise ValueError(f"refs: expected the References from encode_references, got {type(refs).__name__}")
        frames = list(frames)
        Ks = list(Ks) if Ks is not None else [K] * len(frames)
        if len(Ks) != len(frames):
            raise ValueError(f"frames: {len(frames)} images and {len(Ks)} Ks")
        imgs = [as_image(f, f"frames[{i}] image", bgr) for i, f in enumerate(frames)]
        ks = [as_k(k, f"frames[{i}] K") for i, k in enumerate(Ks)]
        first = None if box is None else as_box(box, "box")
        native = self._native.track(refs._native, imgs, ks, first, _options_json(options))
        return [EstimateResult._from_native(d) for d in native]


def estimate_oracle(proxy: Union[References, PathLike, Mapping[str, Any]], image: np.ndarray, K: Any,
                    box: Sequence[float], R_gt: Any, t_gt: Any, *, img_size: int = 224, bgr: bool = False,
                    **options: Any) -> EstimateResult:
    """The PnP stage fed with the ground-truth proxy pointmap of the query instead of
    the network (no GPU): what a perfect network would give. ``proxy``: a
    ``References``, a reference-set JSON path, or ``{"centre", "size", "kind"}``.
    The result carries the oracle maps (``coords``, ``conf``). ``options``: as
    for ``Estimator`` (``num_refs`` does not apply)."""
    if isinstance(proxy, References):
        proxy = proxy.proxy
    elif isinstance(proxy, (str, os.PathLike)):
        path = os.fspath(proxy)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"reference set {path}: no such file")
        with open(path) as f:
            try:
                proxy = json.load(f)["proxy"]
            except (ValueError, KeyError) as e:
                raise ValueError(f"{path}: no proxy box ({e})") from None
    centre, size, kind = _proxy(proxy)
    r, t = as_pose(R_gt, t_gt, "ground truth")
    d = _native.estimate_oracle(centre, size, kind, as_image(image, "query image", bgr), as_k(K, "K"),
                                as_box(box, "box"), r, t, _count(img_size, "img_size"), _options_json(options))
    return EstimateResult._from_native(d)


def load_rgb(path: PathLike) -> np.ndarray:
    """Decode an image file (PNG/JPEG) with the Rust tools' decoder: H x W x 3 uint8 RGB."""
    return _native.load_rgb(os.fspath(path))


# ---------------------------------------------------------------- helpers

def _count(x: Any, what: str) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 0:
        raise ValueError(f"{what}: expected a whole number >= 0, got {x!r}")
    return int(x)


def _proxy(p: Mapping[str, Any]):
    if not isinstance(p, Mapping) or "centre" not in p or "size" not in p:
        raise ValueError(f"proxy: expected a mapping with centre and size (and kind), got {p!r}")
    return as_vec3(p["centre"], "proxy centre"), as_vec3(p["size"], "proxy size"), str(p.get("kind", "cuboid"))


def _rodrigues(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> axis * angle (no OpenCV needed)."""
    R = np.asarray(R, dtype=np.float64)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(c))
    if angle < 1e-12:
        return np.zeros(3)
    if np.pi - angle < 1e-6:
        # Near 180 deg: axis from the largest column of (R + I) / 2.
        m = (R + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(m)))
        axis = m[:, i] / np.sqrt(max(m[i, i], 1e-300))
        return axis / np.linalg.norm(axis) * angle
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2.0 * np.sin(angle))
    return w * angle
