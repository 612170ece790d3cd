"""Phone-capture augmentation of training crops (the real-photograph issue,
item 2c): what a phone adds to a view that the renders and the imported
captures do not vary enough.

Applied to the uint8 HWC crop *after* the estimator's crop, so the
un-augmented inputs stay equal to the estimator's (tests/train_inputs.rs);
every op is drawn independently with its probability:

- exposure (gain, gamma) and white balance (per-channel gain),
- motion blur (a line kernel at a random angle) or defocus (a disk),
- sensor noise (read noise + signal-dependent shot noise),
- JPEG re-encoding (OpenCV),
- residual lens distortion (a radial warp of image, target pointmap and mask
  together, so the target stays the pixel's true surface point),
- truncation (the object leaves the frame: the crop beyond a random cut line
  is black, as past the image border, and unsupervised).

The loose user box (size and centre jitter of the query crop) lives in
train.Sampler._query_crop, since it changes the crop, not the pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np

try:
    import cv2
except ImportError:  # pragma: no cover - cv2 is in requirements.txt
    cv2 = None


@dataclass
class AugmentConfig:
    p_color: float = 0.8       # exposure / gamma / white balance
    gain: Tuple[float, float] = (0.6, 1.5)
    gamma: Tuple[float, float] = (0.8, 1.25)
    wb: float = 0.12           # per-channel gain in 1 +- wb
    p_blur: float = 0.35       # motion or defocus, half each
    blur_px: Tuple[float, float] = (1.0, 4.0)   # kernel length / disk diameter at the crop size
    p_noise: float = 0.5
    read_sigma: Tuple[float, float] = (0.5, 6.0)  # grey levels
    shot: Tuple[float, float] = (0.0, 0.6)        # sigma = shot * sqrt(level)
    p_jpeg: float = 0.5
    jpeg_q: Tuple[int, int] = (35, 95)
    p_distort: float = 0.3
    k1: float = 0.08           # radial k1 in +-k1, radius normalised to the crop half-side
    p_trunc: float = 0.15
    trunc: Tuple[float, float] = (0.1, 0.35)  # share of the object's box cut away

    @staticmethod
    def off() -> "AugmentConfig":
        return AugmentConfig(p_color=0, p_blur=0, p_noise=0, p_jpeg=0, p_distort=0, p_trunc=0)

    @staticmethod
    def scaled(s: float) -> "AugmentConfig":
        """All probabilities times s (s = 0: off, 1: the defaults)."""
        c = AugmentConfig()
        for f in ("p_color", "p_blur", "p_noise", "p_jpeg", "p_distort", "p_trunc"):
            setattr(c, f, min(1.0, getattr(c, f) * s))
        return c


def color(img: np.ndarray, rng: np.random.Generator, c: AugmentConfig) -> np.ndarray:
    x = img.astype(np.float32) / 255.0
    x = np.power(x, rng.uniform(*c.gamma))
    g = rng.uniform(*c.gain) * rng.uniform(1 - c.wb, 1 + c.wb, size=3).astype(np.float32)
    return np.clip(x * g * 255.0 + 0.5, 0, 255).astype(np.uint8)


def blur_kernel(rng: np.random.Generator, c: AugmentConfig) -> np.ndarray:
    size = rng.uniform(*c.blur_px)
    r = int(np.ceil(size / 2))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1].astype(np.float32)
    if rng.random() < 0.5:  # motion: a line segment of length `size`
        a = rng.uniform(0, np.pi)
        along = xx * np.cos(a) + yy * np.sin(a)
        across = -xx * np.sin(a) + yy * np.cos(a)
        k = np.clip(1.0 - np.abs(across), 0, 1) * (np.abs(along) <= size / 2)
    else:  # defocus: a disk of diameter `size`, anti-aliased edge
        k = np.clip(size / 2 + 0.5 - np.hypot(xx, yy), 0, 1)
    k = k.astype(np.float32)
    if k.sum() <= 0:
        k[r, r] = 1
    return k / k.sum()


def blur(img: np.ndarray, rng: np.random.Generator, c: AugmentConfig) -> np.ndarray:
    k = blur_kernel(rng, c)
    out = cv2.filter2D(img.astype(np.float32), -1, k, borderType=cv2.BORDER_REPLICATE)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def noise(img: np.ndarray, rng: np.random.Generator, c: AugmentConfig) -> np.ndarray:
    x = img.astype(np.float32)
    sigma = np.sqrt(rng.uniform(*c.read_sigma) ** 2 + rng.uniform(*c.shot) ** 2 * x)
    return np.clip(x + sigma * rng.standard_normal(x.shape).astype(np.float32) + 0.5, 0, 255).astype(np.uint8)


def jpeg(img: np.ndarray, rng: np.random.Generator, c: AugmentConfig) -> np.ndarray:
    q = int(rng.integers(c.jpeg_q[0], c.jpeg_q[1] + 1))
    ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, q])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy() if ok else img


def distortion_maps(n: int, k1: float) -> Tuple[np.ndarray, np.ndarray]:
    """Source pixel of each output pixel under r_src = r (1 + k1 r^2), r in
    units of the crop half-side about its centre (pixel centres at i + 0.5)."""
    h = n / 2.0
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
    u, v = (xx + 0.5 - h) / h, (yy + 0.5 - h) / h
    s = 1.0 + k1 * (u * u + v * v)
    return (u * s * h + h - 0.5).astype(np.float32), (v * s * h + h - 0.5).astype(np.float32)


def distort(img, pm, mask, k1: float):
    """Warp image (bilinear), CHW pointmap and mask (nearest) by one radial
    map; pixels mapped from outside the crop become black and off-proxy."""
    n = img.shape[0]
    mx, my = distortion_maps(n, k1)
    img2 = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    ix, iy = np.floor(mx + 0.5).astype(np.int64), np.floor(my + 0.5).astype(np.int64)
    inside = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
    ixc, iyc = np.clip(ix, 0, n - 1), np.clip(iy, 0, n - 1)
    pm2 = pm[:, iyc, ixc] * inside[None]
    mask2 = mask[iyc, ixc] & inside
    return img2, pm2.astype(pm.dtype), mask2


def truncate(img, pm, mask, rng: np.random.Generator, c: AugmentConfig):
    """Cut a share of the object's extent (its mask's bounding box) away at one
    side: black pixels, unsupervised (mask off)."""
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return img, pm, mask
    side = int(rng.integers(4))
    f = rng.uniform(*c.trunc)
    n = img.shape[0]
    lo, hi = (xs.min(), xs.max() + 1) if side < 2 else (ys.min(), ys.max() + 1)
    cut = int(round(lo + f * (hi - lo))) if side % 2 == 0 else int(round(hi - f * (hi - lo)))
    keep = np.ones((n, n), bool)
    idx = np.arange(n)
    gone = idx < cut if side % 2 == 0 else idx >= cut
    if side < 2:
        keep[:, gone] = False
    else:
        keep[gone, :] = False
    img = img * keep[..., None].astype(img.dtype)
    return img, pm * keep[None], mask & keep


def augment(img: np.ndarray, pm: np.ndarray, mask: np.ndarray, rng: np.random.Generator,
            c: AugmentConfig):
    """img uint8 HWC crop, pm float32 CHW target pointmap, mask bool HW ->
    augmented copies (the geometric ops first, then optics, sensor, codec)."""
    if rng.random() < c.p_distort:
        img, pm, mask = distort(img, pm, mask, rng.uniform(-c.k1, c.k1))
    if rng.random() < c.p_trunc:
        img, pm, mask = truncate(img, pm, mask, rng, c)
    if rng.random() < c.p_color:
        img = color(img, rng, c)
    if rng.random() < c.p_blur:
        img = blur(img, rng, c)
    if rng.random() < c.p_noise:
        img = noise(img, rng, c)
    if rng.random() < c.p_jpeg:
        img = jpeg(img, rng, c)
    return img, pm, mask
