#!/usr/bin/env python3
"""Geometry fixtures produced by OpenCV (a peer implementation), for the Rust tests.

Writes (deterministic, seeded) under tests/fixtures/geometry/:

* crops.safetensors: a synthetic RGB image and `cv2.warpAffine(img, M, (N, N),
  flags=INTER_LINEAR, borderMode=BORDER_CONSTANT, borderValue=0)` for several
  square crops (x0, y0, L, N), with `M` the full->crop affine map of SPEC 3:
      M = [[N/L, 0, (0.5 - x0) N/L - 0.5], [0, N/L, (0.5 - y0) N/L - 0.5]]
* undistort.safetensors: `cv2.undistort(img, K, dist)` (newCameraMatrix = K,
  bilinear, black outside) of a synthetic image for the lens parameters of
  two shared real captures at an eighth of their size: tensorf_mydata
  (OPENCV k1, k2, p1, p2, off-centre principal point) and beer_can (COLMAP
  SIMPLE_RADIAL, the capture's largest k = 0.104; COLMAP's principal point
  converted to OpenCV's pixel convention, -0.5).
* pnp_sqpnp.safetensors: random PnP problems (planar and non-planar, 4..200
  points, Gaussian pixel noise) and `cv2.solvePnP(..., flags=SOLVEPNP_SQPNP)`.
* pnp_ransac.safetensors: random problems with 0..60 % outliers and
  `cv2.solvePnPRansac(..., iterationsCount=1000, reprojectionError=5,
  flags=SOLVEPNP_SQPNP)`.

Point data is stored as float32 and OpenCV is run on exactly those (float32
rounded) values, promoted to float64. Problems are concatenated; `offsets[i]`
is the first point of problem i (`offsets` has n_problems + 1 entries).

Usage: python weights_convert/cv_fixtures.py [--out tests/fixtures/geometry]
"""
import argparse
import json
import os

import cv2
import numpy as np
from safetensors.numpy import save_file


def synthetic_image(rng, h=60, w=80):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.zeros((h, w, 3), np.float64)
    img[..., 0] = 127 + 100 * np.sin(xx / 7.0) * np.cos(yy / 11.0)
    img[..., 1] = 255 * xx / (w - 1)
    img[..., 2] = 255 * yy / (h - 1)
    img += rng.normal(0, 20, img.shape)
    # A few hard-edged rectangles.
    for _ in range(4):
        x0, y0 = rng.integers(0, w - 10), rng.integers(0, h - 10)
        img[y0:y0 + rng.integers(4, 15), x0:x0 + rng.integers(4, 15)] = rng.integers(0, 256, 3)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def crops(rng):
    img = synthetic_image(rng)
    h, w = img.shape[:2]
    boxes = [
        (10.0, 5.0, 40.0, 32),        # inside, downscale
        (20.25, 13.75, 16.5, 32),     # inside, upscale, fractional
        (-10.0, -8.0, 50.0, 32),      # top-left outside
        (55.3, 30.7, 40.0, 24),       # bottom-right outside
        (-5.0, -5.0, 90.0, 48),       # covers the whole image
        (0.0, 0.0, 80.0, 80),         # identity-ish (L == N, aligned)
        (100.0, 100.0, 20.0, 16),     # fully outside: black
        (33.5, 21.5, 7.0, 28),        # strong upscale
    ]
    for _ in range(6):
        side = float(rng.uniform(8, 90))
        boxes.append((float(rng.uniform(-20, w - 5)), float(rng.uniform(-20, h - 5)), side, int(rng.integers(8, 48))))
    tensors = {"image": img}
    params = []
    for i, (x0, y0, side, n) in enumerate(boxes):
        s = n / side
        m = np.array([[s, 0.0, (0.5 - x0) * s - 0.5], [0.0, s, (0.5 - y0) * s - 0.5]], np.float64)
        out = cv2.warpAffine(img, m, (n, n), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        tensors[f"crop_{i}"] = np.ascontiguousarray(out)
        params.append([x0, y0, side, n])
    tensors["boxes"] = np.array(params, np.float64)
    return tensors


def undistort(rng):
    cases = [
        # tensorf_mydata transforms.json (800 x 800) at 1/8: fl, c in NeRF convention -> OpenCV (-0.5) -> scaled.
        (100, 100, 838.67, 827.336, 380.216, 434.467, [-0.00102027, -0.0164208, 0.000125091, 0.00124399]),
        # beer_can cameras.bin SIMPLE_RADIAL (720 x 1280) at 1/8, k = 0.104.
        (90, 160, 1155.3, 1155.3, 360.0, 640.0, [0.104, 0.0, 0.0, 0.0]),
    ]
    tensors = {}
    for i, (w, h, fx, fy, cx, cy, dist) in enumerate(cases):
        s = w / (800 if i == 0 else 720)
        k = np.array([[fx * s, 0, (cx - 0.5 + 0.5) * s - 0.5], [0, fy * s, (cy - 0.5 + 0.5) * s - 0.5], [0, 0, 1]])
        img = synthetic_image(rng, h, w)
        out = cv2.undistort(img, k, np.array(dist, np.float64))
        tensors[f"image_{i}"] = img
        tensors[f"undistorted_{i}"] = np.ascontiguousarray(out)
        tensors[f"k_{i}"] = k.reshape(9)
        tensors[f"dist_{i}"] = np.array(dist, np.float64)
    return tensors


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def random_problem(rng, n, planar, noise_px, outlier_ratio, w=640, h=480):
    fx = rng.uniform(450, 900)
    k = np.array([[fx, 0, rng.uniform(300, 340)], [0, fx * rng.uniform(0.98, 1.02), rng.uniform(220, 260)], [0, 0, 1]])
    r = random_rotation(rng)
    t = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.5, 1.5)])
    half = rng.uniform(0.04, 0.15, 3)
    obj = rng.uniform(-1, 1, (n, 3)) * half
    if planar:
        obj[:, 2] = 0.0
    obj += rng.uniform(-0.05, 0.05, 3)
    cam = obj @ r.T + t
    uv = cam[:, :2] / cam[:, 2:3] * [k[0, 0], k[1, 1]] + [k[0, 2], k[1, 2]]
    uv += rng.normal(0, noise_px, uv.shape)
    n_out = int(round(outlier_ratio * n))
    is_out = np.zeros(n, bool)
    if n_out > 0:
        idx = rng.choice(n, n_out, replace=False)
        uv[idx] = rng.uniform([0, 0], [w, h], (n_out, 2))
        is_out[idx] = True
    return k, r, t, obj.astype(np.float32), uv.astype(np.float32), is_out


def pose_of(rvec, tvec):
    r, _ = cv2.Rodrigues(rvec)
    return r.reshape(9), np.asarray(tvec, np.float64).reshape(3)


def pnp_set(rng, count, ransac):
    ks, gt_r, gt_t, cv_r, cv_t, offs, objs, imgs, outs, extra = [], [], [], [], [], [0], [], [], [], []
    for i in range(count):
        if ransac:
            n = int(rng.integers(80, 160))
            planar = i % 4 == 3
            noise = rng.uniform(0.3, 1.5)
            ratio = 0.6 * i / (count - 1)
        else:
            n = int(np.round(np.exp(rng.uniform(np.log(4), np.log(200)))))
            planar = i % 3 == 2
            noise = rng.uniform(0.2, 2.0)
            ratio = 0.0
        k, r, t, obj, uv, is_out = random_problem(rng, n, planar, noise, ratio)
        o64, u64 = obj.astype(np.float64), uv.astype(np.float64)
        if ransac:
            cv2.setRNGSeed(1234 + i)
            ok, rvec, tvec, inl = cv2.solvePnPRansac(
                o64, u64, k, None, iterationsCount=1000, reprojectionError=5.0, flags=cv2.SOLVEPNP_SQPNP)
            n_inl = 0 if inl is None else len(inl)
            if not ok:
                rvec, tvec = np.zeros(3), np.array([0.0, 0.0, 1e6])
            extra.append([1.0 if ok else 0.0, n_inl])
        else:
            ok, rvec, tvec = cv2.solvePnP(o64, u64, k, None, flags=cv2.SOLVEPNP_SQPNP)
            extra.append([1.0 if ok else 0.0, n])
        rr, tt = pose_of(rvec, tvec)
        ks.append(k.reshape(9)); gt_r.append(r.reshape(9)); gt_t.append(t)
        cv_r.append(rr); cv_t.append(tt)
        objs.append(obj); imgs.append(uv); outs.append(is_out.astype(np.uint8))
        offs.append(offs[-1] + n)
    return {
        "k": np.array(ks), "gt_r": np.array(gt_r), "gt_t": np.array(gt_t),
        "cv_r": np.array(cv_r), "cv_t": np.array(cv_t),
        "cv_status": np.array(extra, np.float64),
        "offsets": np.array(offs, np.int64),
        "object": np.concatenate(objs), "image": np.concatenate(imgs),
        "is_outlier": np.concatenate(outs),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "geometry"))
    ap.add_argument("--only", choices=["undistort"], help="write only this fixture (the others stay as committed)")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    meta = {"info": json.dumps({"generator": "weights_convert/cv_fixtures.py", "opencv": cv2.__version__, "numpy": np.__version__}, sort_keys=True)}
    save_file(undistort(np.random.default_rng(4)), os.path.join(args.out, "undistort.safetensors"), metadata=meta)
    if args.only:
        return
    save_file(crops(np.random.default_rng(1)), os.path.join(args.out, "crops.safetensors"), metadata=meta)
    save_file(pnp_set(np.random.default_rng(2), 120, False), os.path.join(args.out, "pnp_sqpnp.safetensors"), metadata=meta)
    save_file(pnp_set(np.random.default_rng(3), 100, True), os.path.join(args.out, "pnp_ransac.safetensors"), metadata=meta)
    for f in sorted(os.listdir(args.out)):
        print(f, os.path.getsize(os.path.join(args.out, f)))
    print(json.dumps(meta))


if __name__ == "__main__":
    main()
