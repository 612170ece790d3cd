"""Tune the PnP options (tau_min, RANSAC threshold) of a trained model on the
validation set only.

    python weights_convert/tune_pnp.py --weights demo/mfos_demo.safetensors --val ~/.cache/mfos/data/val

The network runs once per object (PyTorch, same inputs as the Rust estimator:
FPS K references from the `train` split, queries from `test` cropped around
bbox_obj x 1.2); then every (tau_min, threshold) pair runs OpenCV's SQPnP
RANSAC on the same maps (weighted sampling of up to 1024 pixels, as SPEC 6).
Prints a table of median rotation error, median translation error and
10 deg / 10 cm accuracy per setting, and the best setting (highest accuracy,
then lowest median rotation error). Confirm the choice with the Rust
`evaluate` on the validation set (`--tau-min`, `--ransac-px`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train  # noqa: E402
import train_data as td  # noqa: E402


def network_maps(model, objs, k: int, max_queries: int):
    """-> list of (coords [3,N,N], conf [N,N], crop K, ObjectViews, view index)."""
    out = []
    for ov in objs:
        _, queries, qs, raw = train.object_maps(model, ov, k, max_queries)
        for j, v in enumerate(queries):
            out.append((raw[j, :3], np.exp(np.clip(raw[j, 3], -30, 30)), qs[j][3], ov, v))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--max-queries", type=int, default=16)
    ap.add_argument("--tau", default="0.8,1.0,1.1,1.2,1.3,1.5")
    ap.add_argument("--px", default="2,3,5")
    ap.add_argument("--json", help="write the table as JSON")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    model = train.load_model(args.weights)
    objs = td.load_bop(args.val)
    maps = network_maps(model, objs, args.k, args.max_queries)
    rows = []
    for tau, px in itertools.product(map(float, args.tau.split(",")), map(float, args.px.split(","))):
        rot, trans = [], []
        for coords, conf, kc, ov, v in maps:
            res = train.pnp(coords, conf, kc, ov.centre, ov.size, tau, px=px)
            if res is None:
                rot.append(180.0), trans.append(1.0)
            else:
                rot.append(train.rot_err_deg(res[0], ov.R[v])), trans.append(float(np.linalg.norm(res[1] - ov.t[v])))
        rot, trans = np.array(rot), np.array(trans)
        rows.append({"tau_min": tau, "ransac_px": px, "median_rot_deg": float(np.median(rot)),
                     "median_trans_cm": 100 * float(np.median(trans)),
                     "acc_10deg_10cm": 100 * float(np.mean((rot < 10) & (trans < 0.10))),
                     "acc_5deg_5cm": 100 * float(np.mean((rot < 5) & (trans < 0.05)))})
    print(f"{len(maps)} validation queries of {len(objs)} objects, K = {args.k}")
    print("| tau_min | ransac px | med. rot (deg) | med. trans (cm) | 10deg-10cm | 5cm-5deg |\n|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['tau_min']} | {r['ransac_px']} | {r['median_rot_deg']:.2f} | {r['median_trans_cm']:.2f} | "
              f"{r['acc_10deg_10cm']:.1f} | {r['acc_5deg_5cm']:.1f} |")
    best = max(rows, key=lambda r: (r["acc_10deg_10cm"], -r["median_rot_deg"]))
    print(f"best: tau_min {best['tau_min']}, ransac_px {best['ransac_px']}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "best": best}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
