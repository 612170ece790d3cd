"""Training inputs for MFOS, computed exactly as the Rust estimator computes them.

The images come from the project's own renderer (`cargo run --release
--example synth -- --style rich ...` writes BOP folders); this module reads
those folders into memory and builds network inputs with the same rules as
`src/geometry/crop.rs` (SPEC 3), `src/geometry/pointmap.rs` (SPEC 4, cuboid
proxy, here by analytic ray casting instead of triangle rasterization: the
SPEC requires both to agree at pixel centres) and `normalize_chw` (SPEC 2).
`tests/train_inputs.rs` checks this equality against the Rust code on a
committed fixture written by `write_fixture` below.

Conventions: poses object-to-camera in metres, K as (fx, fy, cx, cy), images
uint8 HWC RGB, network tensors float32 CHW.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
CROP_SCALE = 1.2


# --------------------------------------------------------------------------
# Crops (src/geometry/crop.rs)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class CropBox:
    """Square crop: top-left corner (x0, y0) and side, in edge coordinates."""

    x0: float
    y0: float
    side: float

    @staticmethod
    def from_bbox(bbox, scale: float = CROP_SCALE) -> "CropBox":
        x, y, w, h = (float(v) for v in bbox)
        if not (w >= 0 and h >= 0 and (w > 0 or h > 0)):
            raise ValueError(f"invalid box {bbox}")
        side = scale * max(w, h)
        return CropBox(x + 0.5 * w - 0.5 * side, y + 0.5 * h - 0.5 * side, side)

    @staticmethod
    def from_points(uv: np.ndarray, scale: float = CROP_SCALE) -> "CropBox":
        """Box of pixel-centre points -> edge coordinates (+0.5) -> from_bbox."""
        uv = uv[np.all(np.isfinite(uv), axis=1)]
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        return CropBox.from_bbox([lo[0] + 0.5, lo[1] + 0.5, hi[0] - lo[0], hi[1] - lo[1]], scale)

    @staticmethod
    def for_proxy(k, R, t, centre, size, scale: float = CROP_SCALE) -> "CropBox":
        """Reference crop: the box of the 8 projected proxy corners."""
        corners = proxy_corners(centre, size)
        pc = corners @ np.asarray(R, np.float64).T + np.asarray(t, np.float64)
        if np.any(pc[:, 2] <= 0):
            raise ValueError("a proxy corner is behind the camera")
        fx, fy, cx, cy = k
        uv = np.stack([fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy], axis=1)
        return CropBox.from_points(uv, scale)

    def intrinsics(self, k, n: int) -> Tuple[float, float, float, float]:
        s = n / self.side
        fx, fy, cx, cy = k
        return (fx * s, fy * s, (cx - self.x0 + 0.5) * s - 0.5, (cy - self.y0 + 0.5) * s - 0.5)


def proxy_corners(centre, size) -> np.ndarray:
    """The 8 corners in the order of ProxyBox::corners (x fastest... any order
    works for a bounding box)."""
    c, h = np.asarray(centre, np.float64), np.asarray(size, np.float64) / 2
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)
    return c + signs * h


def _axis_taps(n: int, start: float, step: float):
    i = np.arange(n, dtype=np.float64)
    x = start - 0.5 + (i + 0.5) * step
    x0 = np.floor(x)
    a = (x - x0).astype(np.float32)
    return x0.astype(np.int64), (np.float32(1.0) - a).astype(np.float32), a


def crop_image(img: np.ndarray, crop: CropBox, n: int) -> np.ndarray:
    """Bilinear n x n resample, black outside; the arithmetic of crop_image in
    crop.rs (f32 weights, per-channel top/bottom blend, round half away)."""
    h, w = img.shape[:2]
    step = crop.side / n
    xs, wx0, wx1 = _axis_taps(n, crop.x0, step)
    ys, wy0, wy1 = _axis_taps(n, crop.y0, step)
    src = img.astype(np.float32)

    def fetch(yy, xx):
        ok = (yy[:, None] >= 0) & (yy[:, None] < h) & (xx[None, :] >= 0) & (xx[None, :] < w)
        v = src[np.clip(yy, 0, h - 1)[:, None], np.clip(xx, 0, w - 1)[None, :]]
        return np.where(ok[..., None], v, np.float32(0))

    p00, p10 = fetch(ys, xs), fetch(ys, xs + 1)
    p01, p11 = fetch(ys + 1, xs), fetch(ys + 1, xs + 1)
    wx0_, wx1_ = wx0[None, :, None], wx1[None, :, None]
    top = p00 * wx0_ + p10 * wx1_
    bot = p01 * wx0_ + p11 * wx1_
    v = top * wy0[:, None, None] + bot * wy1[:, None, None]
    out = np.clip(np.floor(v + np.float32(0.5)), 0, 255).astype(np.uint8)
    # Rows/columns whose both taps are outside the image are skipped in Rust (left 0).
    out[(ys + 1 < 0) | (ys >= h)] = 0
    out[:, (xs + 1 < 0) | (xs >= w)] = 0
    return out


def normalize_chw(img: np.ndarray) -> np.ndarray:
    """uint8 HWC -> float32 CHW, (x/255 - mean)/std (SPEC 2)."""
    x = img.astype(np.float32) / np.float32(255.0)
    return ((x - IMAGENET_MEAN) / IMAGENET_STD).transpose(2, 0, 1).copy()


# --------------------------------------------------------------------------
# Cuboid pointmaps (SPEC 4)
# --------------------------------------------------------------------------

def cuboid_pointmap(k, R, t, centre, size, n: int) -> Tuple[np.ndarray, np.ndarray]:
    """Normalized proxy coordinates of the front-most box point per crop pixel.

    -> (coords float32 [3, n, n], 0 where the ray misses; mask bool [n, n]).
    """
    fx, fy, cx, cy = k
    R = np.asarray(R, np.float64)
    t = np.asarray(t, np.float64)
    c = np.asarray(centre, np.float64)
    half = np.asarray(size, np.float64) / 2
    v, u = np.mgrid[0:n, 0:n].astype(np.float64)
    d_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    d = d_cam @ R            # R^T d per pixel (row vectors)
    o = -R.T @ t - c          # camera centre relative to the box centre
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    tmin = np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2))
    tmax = np.where(np.isnan(t1), np.inf, np.maximum(t1, t2))
    tn = tmin.max(axis=-1)
    tf = tmax.min(axis=-1)
    hit = (tn <= tf) & (tn > 0)
    p = o + tn[..., None] * d
    coords = np.where(hit[..., None], np.clip(p / half, -1.0, 1.0), 0.0)
    return coords.astype(np.float32).transpose(2, 0, 1).copy(), hit


# --------------------------------------------------------------------------
# BOP datasets written by the synth example
# --------------------------------------------------------------------------

@dataclass
class ObjectViews:
    """All views of one object: images [V, H, W, 3] uint8 and annotations."""

    obj_id: int
    images: np.ndarray
    K: np.ndarray          # [V, 4] fx, fy, cx, cy
    R: np.ndarray          # [V, 3, 3]
    t: np.ndarray          # [V, 3] metres
    bbox: np.ndarray       # [V, 4] bbox_obj (x, y, w, h)
    centre: np.ndarray     # [3] proxy box centre, metres
    size: np.ndarray       # [3] proxy box size, metres
    diameter: float
    split_of: List[str]    # per view: the split it came from

    def view_dirs(self) -> np.ndarray:
        """Unit vectors object centre -> camera in the object frame (SPEC 7)."""
        cam = -np.einsum("vji,vj->vi", self.R, self.t) - self.centre
        return cam / np.linalg.norm(cam, axis=1, keepdims=True)


def _read_image(path: Path) -> np.ndarray:
    import cv2  # only for PNG/JPEG folders; `synth --npy` folders need no decoder
    for p in (path, path.with_suffix(".jpg"), path.with_suffix(".png")):
        if p.exists():
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise ValueError(f"{p}: cannot decode image")
            return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    raise FileNotFoundError(f"{path}: no such image (.png/.jpg)")


def load_bop(root, splits: Sequence[str] = ("train", "test"),
             obj_ids: Optional[Sequence[int]] = None, progress=None) -> List[ObjectViews]:
    """Read single-object synth scenes (scene id = object id) of `splits`."""
    root = Path(root)
    infos = json.loads((root / "models" / "models_info.json").read_text())
    per_obj: Dict[int, dict] = {}
    scene_dirs = []
    for split in splits:
        d = root / split
        if d.is_dir():
            scene_dirs += [(split, s) for s in sorted(d.iterdir()) if s.is_dir()]
    for split, sd in scene_dirs:
        obj = int(sd.name)
        if obj_ids is not None and obj not in obj_ids:
            continue
        cams = json.loads((sd / "scene_camera.json").read_text())
        gts = json.loads((sd / "scene_gt.json").read_text())
        infos_gt = json.loads((sd / "scene_gt_info.json").read_text())
        acc = per_obj.setdefault(obj, {"img": [], "K": [], "R": [], "t": [], "bbox": [], "split": []})
        packed = np.load(sd / "rgb.npy") if (sd / "rgb.npy").exists() else None
        for j, im in enumerate(sorted(gts, key=int)):
            g = gts[im][0]
            kk = cams[im]["cam_K"]
            acc["img"].append(packed[j] if packed is not None else _read_image(sd / "rgb" / f"{int(im):06d}.png"))
            acc["K"].append([kk[0], kk[4], kk[2], kk[5]])
            acc["R"].append(np.array(g["cam_R_m2c"], np.float64).reshape(3, 3))
            acc["t"].append(np.array(g["cam_t_m2c"], np.float64) / 1000.0)
            # bop_toolkit boxes (w = xmax - xmin) -> edge coordinates, as src/data/bop.rs reads them.
            bx, by, bw, bh = infos_gt[im][0]["bbox_obj"]
            acc["bbox"].append([bx, by, bw + 1, bh + 1])
            acc["split"].append(split)
        if progress:
            progress(obj)
    out = []
    for obj, a in sorted(per_obj.items()):
        info = infos[str(obj)]
        mn = np.array([info["min_x"], info["min_y"], info["min_z"]], np.float64) / 1000.0
        size = np.array([info["size_x"], info["size_y"], info["size_z"]], np.float64) / 1000.0
        # One array when every view has the same size; a list otherwise (a
        # phone capture mixing portrait and landscape frames).
        same = len({im.shape for im in a["img"]}) == 1
        out.append(ObjectViews(obj, np.stack(a["img"]) if same else a["img"], np.array(a["K"], np.float64), np.stack(a["R"]),
                               np.stack(a["t"]), np.array(a["bbox"], np.float64), mn + size / 2, size,
                               float(info["diameter"]) / 1000.0, a["split"]))
    return out


def fps(dirs: np.ndarray, k: int, start: int) -> List[int]:
    """Greedy farthest-point sampling of unit directions (SPEC 7)."""
    chosen = [start]
    best = np.arccos(np.clip(dirs @ dirs[start], -1, 1))
    while len(chosen) < min(k, len(dirs)):
        i = int(np.argmax(best))
        chosen.append(i)
        best = np.minimum(best, np.arccos(np.clip(dirs @ dirs[i], -1, 1)))
    return chosen


# --------------------------------------------------------------------------
# Inference-time inputs of one view (what the Rust estimator feeds the network)
# --------------------------------------------------------------------------

def reference_input(ov: ObjectViews, v: int, n: int, aug=None):
    """-> (image CHW f32, pointmap CHW f32, mask, crop K) of reference view v.
    `aug(img_u8, pm, mask) -> (img_u8, pm, mask)`: training augmentation of
    the crop (None: exactly the estimator's input)."""
    crop = CropBox.for_proxy(ov.K[v], ov.R[v], ov.t[v], ov.centre, ov.size)
    kc = crop.intrinsics(ov.K[v], n)
    pm, mask = cuboid_pointmap(kc, ov.R[v], ov.t[v], ov.centre, ov.size, n)
    img = crop_image(ov.images[v], crop, n)
    if aug is not None:
        img, pm, mask = aug(img, pm, mask)
    return normalize_chw(img), pm, mask, kc


def query_input(ov: ObjectViews, v: int, n: int, crop: Optional[CropBox] = None, aug=None):
    """-> (image CHW f32, target pointmap CHW f32, mask, crop K); crop defaults
    to the estimator's: bbox_obj scaled by 1.2. `aug` as in reference_input."""
    crop = crop or CropBox.from_bbox(ov.bbox[v])
    kc = crop.intrinsics(ov.K[v], n)
    pm, mask = cuboid_pointmap(kc, ov.R[v], ov.t[v], ov.centre, ov.size, n)
    img = crop_image(ov.images[v], crop, n)
    if aug is not None:
        img, pm, mask = aug(img, pm, mask)
    return normalize_chw(img), pm, mask, kc


def write_fixture(dataset_root, out_path, n: int = 64, views=((1, 0), (1, 3)), with_images: bool = False) -> None:
    """Training inputs of a few views of a BOP set, for tests/train_inputs.rs.

    For each (obj, view index in load order) the reference input (crop of the
    projected proxy box) and the query input (bbox_obj x 1.2), as float32.
    `with_images` also stores each view's decoded full image (`image{j}`, HWC,
    0-255): JPEG decoders differ by a few grey levels, so for JPEG sources the
    Rust test crops the same decoded pixels and reports the decoders'
    difference separately.
    """
    import st_io  # local module, same folder

    objs = {o.obj_id: o for o in load_bop(dataset_root, splits=("train",))}
    tensors, meta = {}, []
    for j, (obj, v) in enumerate(views):
        ov = objs[obj]
        ri, rp, _, rk = reference_input(ov, v, n)
        qi, qp, _, qk = query_input(ov, v, n)
        tensors.update({f"ref{j}_image": ri, f"ref{j}_pointmap": rp, f"query{j}_image": qi,
                        f"query{j}_pointmap": qp})
        if with_images:
            tensors[f"image{j}"] = np.ascontiguousarray(ov.images[v], dtype=np.float32)
        meta.append({"obj_id": obj, "view": v, "ref_k": list(rk), "query_k": list(qk)})
    md = {"views": json.dumps(meta), "img_size": str(n)}
    if with_images:  # generated pairs (not committed): where the Rust side finds the set
        md["dataset"] = str(Path(dataset_root).resolve())
    st_io.save_file(out_path, tensors, md)
