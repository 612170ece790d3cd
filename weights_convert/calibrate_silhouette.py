"""Calibrate `EstimatorOptions::silhouette_scale` (SPEC 6.6) on a BOP dataset.

The silhouette box is the proxy box projected at an estimated pose, shrunk
about its centre by `silhouette_scale`, so that it matches the box the query
crop rule expects: BOP's `bbox_obj`, the box the network's training crops are
cut around. The default (DEFAULT_SILHOUETTE_SCALE = 0.88, src/estimator/options.rs)
is the median ratio bbox_obj / projected models_info cuboid over the
reference views of the validation set, both sides pooled:

    python weights_convert/calibrate_silhouette.py ~/.cache/mfos/data/val [--split train] [--json OUT]

Only annotations are read (models_info.json, scene_gt.json,
scene_gt_info.json, scene_camera.json), never images. Views whose cuboid has
a corner behind the camera, or whose object box touches the image border
(the box is then clipped, not the object's), are skipped. Calibrate on
training or validation data only, never on the evaluation captures.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Dict, List

import numpy as np

import train_data


def projected_cuboid(k, R, t, mn, size):
    """x0, y0, x1, y1 (edge coordinates) of the 8 projected corners, or None.

    As `projected_proxy_rect` in src/geometry/crop.rs: pixel-centre
    projections + 0.5."""
    corners = train_data.proxy_corners(np.asarray(mn) + 0.5 * np.asarray(size), size)
    pc = corners @ np.asarray(R, np.float64).T + np.asarray(t, np.float64)
    if np.any(pc[:, 2] <= 0):
        return None
    fx, fy, cx, cy = k
    u = fx * pc[:, 0] / pc[:, 2] + cx + 0.5
    v = fy * pc[:, 1] / pc[:, 2] + cy + 0.5
    return u.min(), v.min(), u.max(), v.max()


def ratios(root: Path, split: str) -> Dict[int, np.ndarray]:
    """Per object: [V, 2] bbox_obj width / cuboid width, height / cuboid height."""
    infos = json.loads((root / "models" / "models_info.json").read_text())
    out: Dict[int, List[List[float]]] = {}
    cam_file = root / "camera.json"
    im_wh = None
    if cam_file.exists():
        c = json.loads(cam_file.read_text())
        im_wh = (c["width"], c["height"]) if "width" in c and "height" in c else None
    split_dir = root / split
    if not split_dir.is_dir():
        raise SystemExit(f"{split_dir}: no such split folder")
    for sd in sorted(p for p in split_dir.iterdir() if p.is_dir()):
        cams = json.loads((sd / "scene_camera.json").read_text())
        gts = json.loads((sd / "scene_gt.json").read_text())
        gt_infos = json.loads((sd / "scene_gt_info.json").read_text())
        for im, anns in gts.items():
            cam = cams[im]
            kk = cam["cam_K"]
            k = (kk[0], kk[4], kk[2], kk[5])
            for g, gi in zip(anns, gt_infos[im]):
                obj = int(g["obj_id"])
                info = infos[str(obj)]
                mn = np.array([info["min_x"], info["min_y"], info["min_z"]], np.float64) / 1000.0
                size = np.array([info["size_x"], info["size_y"], info["size_z"]], np.float64) / 1000.0
                R = np.array(g["cam_R_m2c"], np.float64).reshape(3, 3)
                t = np.array(g["cam_t_m2c"], np.float64) / 1000.0
                rect = projected_cuboid(k, R, t, mn, size)
                bx, by, bw, bh = gi["bbox_obj"]
                if rect is None or bw <= 0 or bh <= 0 or bx <= 0 or by <= 0:
                    continue
                if im_wh is not None and (bx + bw >= im_wh[0] - 1 or by + bh >= im_wh[1] - 1):
                    continue
                # bop_toolkit boxes: w = xmax - xmin over pixel indices -> +1 in edge coordinates.
                out.setdefault(obj, []).append([(bw + 1) / (rect[2] - rect[0]), (bh + 1) / (rect[3] - rect[1])])
    return {o: np.array(v, np.float64) for o, v in out.items()}


def calibrate(root, split: str = "train") -> dict:
    per_obj = ratios(Path(root), split)
    if not per_obj:
        raise SystemExit(f"{root}/{split}: no usable views")
    pooled = np.concatenate(list(per_obj.values()))
    return {
        "dataset": str(root),
        "split": split,
        "views": int(len(pooled)),
        "median_width": float(np.median(pooled[:, 0])),
        "median_height": float(np.median(pooled[:, 1])),
        # The suggested silhouette_scale: both sides pooled.
        "silhouette_scale": float(np.median(pooled.ravel())),
        "objects": {str(o): {"views": int(len(r)), "median": float(np.median(r.ravel()))}
                    for o, r in sorted(per_obj.items())},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", type=Path, help="BOP dataset root")
    ap.add_argument("--split", default="train", help="split with the reference views (default train)")
    ap.add_argument("--json", type=Path, help="also write the result here")
    a = ap.parse_args(argv)
    res = calibrate(a.dataset, a.split)
    for o, r in res["objects"].items():
        print(f"object {o:>4}: {r['views']:4d} views, median {r['median']:.3f}")
    print(f"{res['views']} views: median width {res['median_width']:.3f}, height {res['median_height']:.3f}; "
          f"silhouette_scale {res['silhouette_scale']:.3f}")
    if a.json:
        a.json.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
