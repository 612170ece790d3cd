#!/usr/bin/env python3
"""Downscale an LLFF capture (images/, masks/, poses_bounds.npy) for `capture import`.

    python scripts/llff_downscale.py SRC OUT [--scale 0.25]

Photogrammetry captures such as the NeRD datasets (vork/*-photogrammetry on
GitHub) come as 4000-6000 px JPEGs; `capture import --max-side 512` reads
them all at full size. This writes OUT/images and OUT/masks resized by
--scale and OUT/poses_bounds.npy with (H, W, f) scaled to match.

poses_bounds.npy has one row per image of the *whole* capture in file-name
order. Where only some images are at hand (a partial download: the masks are
complete, some photos are missing), the rows are matched to the names of
masks/ (or of images/ when there are no masks) and the frames without a
photo are dropped with their rows, so the poses stay with their photos.
Used for the blowtorch validation capture (demo/MODEL.md).
"""
import argparse
import os
import sys

import numpy as np
from PIL import Image


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src")
    ap.add_argument("out")
    ap.add_argument("--scale", type=float, default=0.25)
    a = ap.parse_args()
    if not 0 < a.scale <= 1:
        sys.exit(f"--scale must be in (0, 1], got {a.scale}")
    poses = np.load(os.path.join(a.src, "poses_bounds.npy"))
    if poses.ndim != 2 or poses.shape[1] != 17:
        sys.exit(f"{a.src}/poses_bounds.npy: expected N x 17, got {poses.shape}")
    has_masks = os.path.isdir(os.path.join(a.src, "masks"))
    names = sorted(os.listdir(os.path.join(a.src, "masks" if has_masks else "images")))
    if len(names) != len(poses):
        sys.exit(f"{len(names)} {'masks' if has_masks else 'images'} but {len(poses)} pose rows")
    os.makedirs(os.path.join(a.out, "images"), exist_ok=True)
    if has_masks:
        os.makedirs(os.path.join(a.out, "masks"), exist_ok=True)
    kept = []
    for row, name in zip(poses, names):
        src = os.path.join(a.src, "images", name)
        if not os.path.isfile(src):
            continue
        im = Image.open(src).convert("RGB")
        size = (round(im.width * a.scale), round(im.height * a.scale))
        im.resize(size, Image.LANCZOS).save(os.path.join(a.out, "images", name), quality=92)
        if has_masks:
            mask = Image.open(os.path.join(a.src, "masks", name)).convert("L")
            mask.resize(size, Image.BILINEAR).save(os.path.join(a.out, "masks", name), quality=95)
        row = row.copy()
        # [R | t | hwf] row-major 3 x 5: H, W, f are entries 4, 9, 14; f
        # follows the new width against the width the poses were made for.
        row[4], row[9], row[14] = size[1], size[0], row[14] * size[0] / row[9]
        kept.append(row)
    if len(kept) < 2:
        sys.exit(f"only {len(kept)} frames have a photo in {a.src}/images")
    np.save(os.path.join(a.out, "poses_bounds.npy"), np.array(kept))
    print(f"{len(kept)} of {len(poses)} frames -> {a.out} (scale {a.scale})")


if __name__ == "__main__":
    main()
