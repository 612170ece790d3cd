"""NumPy / OpenCV conventions -> the plain arrays `mfos._native` takes.

Shapes and dtypes are checked here (with the input's name in the message);
what the numbers mean (finite, a rotation, a pinhole K) is checked by the
Rust side, with the same words as its file readers.
"""

from __future__ import annotations

from typing import Any, List, Tuple

import numpy as np


def _floats(x: Any, what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected numbers, got {type(x).__name__}") from None
    return a


def as_image(img: Any, what: str, bgr: bool = False) -> np.ndarray:
    """An H x W x 3 uint8 array (RGB, or BGR with ``bgr=True``) -> C-contiguous RGB."""
    if not isinstance(img, np.ndarray):
        raise ValueError(f"{what}: expected a NumPy uint8 array of shape (H, W, 3), got {type(img).__name__}")
    if img.dtype != np.uint8:
        raise ValueError(f"{what}: expected dtype uint8, got {img.dtype} (convert with "
                         f"np.clip(x, 0, 255).astype(np.uint8) for 0-255 values)")
    if img.ndim != 3 or img.shape[2] != 3:
        hint = " (grey image: use cv2.cvtColor(img, cv2.COLOR_GRAY2RGB))" if img.ndim == 2 else ""
        hint = hint or (" (RGBA/BGRA: drop the alpha channel)" if img.ndim == 3 and img.shape[2] == 4 else "")
        raise ValueError(f"{what}: expected shape (H, W, 3), got {img.shape}{hint}")
    if img.shape[0] == 0 or img.shape[1] == 0:
        raise ValueError(f"{what}: empty image of shape {img.shape}")
    if bgr:
        img = img[:, :, ::-1]
    return np.ascontiguousarray(img)


def as_k(k: Any, what: str) -> List[float]:
    """3x3 K, its 9 numbers row-major, or (fx, fy, cx, cy) -> 9 numbers row-major."""
    a = _floats(k, what)
    if a.shape == (4,):
        fx, fy, cx, cy = a.tolist()
        return [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    if a.shape in ((3, 3), (9,)):
        return a.reshape(9).tolist()
    raise ValueError(f"{what}: expected a 3x3 matrix, 9 numbers or (fx, fy, cx, cy), got shape {a.shape}")


def as_pose(r: Any, t: Any, what: str) -> Tuple[List[float], List[float]]:
    """R (3x3 or 9 row-major) and t (3, or 3x1 as cv2 gives) -> lists."""
    ra = _floats(r, f"{what} R")
    if ra.shape not in ((3, 3), (9,)):
        hint = " (a Rodrigues vector: convert with cv2.Rodrigues)" if ra.size == 3 else ""
        raise ValueError(f"{what} R: expected a 3x3 rotation matrix, got shape {ra.shape}{hint}")
    return ra.reshape(9).tolist(), as_vec3(t, f"{what} t")


def as_vec3(v: Any, what: str) -> List[float]:
    a = _floats(v, what)
    if a.size != 3 or a.ndim > 2:
        raise ValueError(f"{what}: expected 3 numbers, got shape {a.shape}")
    return a.reshape(3).tolist()


def as_box(b: Any, what: str) -> List[float]:
    a = _floats(b, what)
    if a.shape != (4,):
        raise ValueError(f"{what}: expected 4 numbers (x, y, w, h), got shape {a.shape}")
    return a.tolist()


def as_points(p: Any, what: str) -> np.ndarray:
    a = _floats(p, what)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{what}: expected an N x 3 array, got shape {a.shape}")
    return np.ascontiguousarray(a)
