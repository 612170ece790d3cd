"""Estimate the demo object's pose from Python with OpenCV, and draw it.

    python python/examples/estimate.py                  # from the repository root
    python python/examples/estimate.py --out box.png --num-refs 8

Reads the demo reference set (demo/refsets/obj_000001.json: proxy box and 64
posed views) with OpenCV, encodes 16 of them, estimates the pose in the demo
query (demo/test, image 0), and draws the proxy box at the estimate (green)
and at the ground truth (blue) with cv2.projectPoints + cv2.polylines.
"""

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

import mfos

ROOT = Path(__file__).resolve().parents[2]


def draw_box(img, corners, R, t, K, color):
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    px, _ = cv2.projectPoints(corners, rvec, np.asarray(t, dtype=np.float64), K, None)
    px = px.reshape(-1, 2)
    for a, b in mfos.BOX_EDGES:
        seg = np.round(px[[a, b]] * 4).astype(np.int32).reshape(-1, 1, 2)  # 2 bits of subpixel
        cv2.polylines(img, [seg], False, color, 1, cv2.LINE_AA, shift=2)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default=ROOT / "demo/mfos_demo.safetensors")
    ap.add_argument("--refset", default=ROOT / "demo/refsets/obj_000001.json")
    ap.add_argument("--num-refs", type=int, default=16)
    ap.add_argument("--out", default=ROOT / "out/python_estimate.png")
    a = ap.parse_args()

    est = mfos.Estimator(a.weights, num_refs=a.num_refs)
    print(f"adapter: {est.adapter}")

    # The reference views as arrays, read with OpenCV (BGR).
    spec = json.loads(Path(a.refset).read_text())
    base = Path(a.refset).parent
    views = [{"image": cv2.imread(str(base / v["image"])), "K": np.reshape(v["K"], (3, 3)),
              "R": np.reshape(v["R"], (3, 3)), "t": v["t"], "box": v.get("box")} for v in spec["views"]]
    refs = est.encode_references(views, proxy=spec["proxy"], bgr=True)
    print(f"encoded {refs.count} of {len(views)} views in {refs.encode_ms:.0f} ms")

    # The query: demo test image 0, its K, box and ground truth from the BOP files.
    q = mfos.bop.load(ROOT / "demo").views("test", 1)[0]
    image = cv2.imread(q["rgb_path"])
    t0 = time.perf_counter()
    r = est.estimate(refs, image, q["K"], q["bbox_obj"], bgr=True)
    ms = (time.perf_counter() - t0) * 1e3
    if not r.ok:
        raise SystemExit(f"no pose: {r.no_pose}: {r.reason}")
    re, te = mfos.metrics.re_te(q["R"], q["t"], r.R, r.t)
    print(f"pose in {ms:.0f} ms ({r.inliers} inliers): rotation error {re:.2f} deg, translation error {te * 100:.2f} cm")
    print("R =", np.array2string(r.R, precision=4), "\nt =", np.array2string(r.t, precision=4), "m")

    out = cv2.resize(image, None, fx=4, fy=4, interpolation=cv2.INTER_NEAREST)
    K4 = np.diag([4.0, 4.0, 1.0]) @ q["K"] + np.array([[0, 0, 1.5], [0, 0, 1.5], [0, 0, 0]])  # pixel centres
    draw_box(out, refs.corners(), q["R"], q["t"], K4, (255, 128, 0))  # ground truth, blue (BGR)
    draw_box(out, refs.corners(), r.R, r.t, K4, (0, 220, 0))  # estimate, green
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(a.out), out)
    print(f"figure: {a.out}")


if __name__ == "__main__":
    main()
