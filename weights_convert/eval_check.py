"""Independent check of the evaluation CLI's numbers (SPEC 8).

Reads a report written by `cargo run --example evaluate -- ... --json REPORT`
(or a shard / merged report), re-reads the dataset's own files (models PLY,
models_info.json, scene_gt.json, scene_camera.json), recomputes every
per-query metric and the tables with numpy / OpenCV, and compares:

* ADD and ADD-S (brute-force nearest neighbours, numpy), metres;
* Proj2D with cv2.projectPoints on the full-image K, pixels;
* rotation error arccos((tr(R^ R^T) - 1) / 2) in degrees, translation error in cm,
  1/3/5 cm-deg, ADD(S)-0.1d (ADD-S where models_info lists a symmetry), Proj2D < 5 px;
* the per-object and mean rows (percentages, medians with failures as +inf).

    python weights_convert/eval_check.py REPORT.json [--dataset DIR] [--rtol 1e-6]

Floats agree when |a - b| <= rtol * max(|a|, |b|) + atol, rtol = 1e-6. The
absolute floor atol only matters for values that are zero up to rounding (the
oracle's errors): 1e-9 m for ADD/ADD-S and poses, 1e-6 px for Proj2D
(cv2.projectPoints goes through a Rodrigues vector), 1e-5 deg for the rotation
error (arccos near 1 amplifies rounding to ~1e-6 deg), 1e-7 cm for the
translation error; percentages and counts use 1e-9. A correctness flag may
differ only when its value is within tolerance of the threshold. Exit status
0 when everything agrees, 1 otherwise.
"""

import argparse
import json
import math
import os
import sys

import cv2
import numpy as np

MM = 1e-3

# Absolute floors per quantity (see the module docstring).
ATOL = {"add": 1e-9, "add_s": 1e-9, "add_used": 1e-9, "proj2d_px": 1e-6, "rotation_error_deg": 1e-5,
        "translation_error_cm": 1e-7, "median_rotation_deg": 1e-5, "median_translation_cm": 1e-7}


# ---------------------------------------------------------------- dataset files

def read_ply_vertices(path):
    """x, y, z of every vertex (ascii or binary little/big endian PLY)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header")
    end = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii").splitlines()
    fmt = None
    elements = []  # (name, count, [(type, name)])
    for line in header:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property":
            if parts[1] == "list":
                elements[-1][2].append(("list", parts[4], parts[2], parts[3]))
            else:
                elements[-1][2].append((parts[1], parts[2]))
    if not elements or elements[0][0] != "vertex":
        raise ValueError(f"{path}: the vertex element must come first")
    _, count, props = elements[0]
    names = [p[1] for p in props]
    if any(p[0] == "list" for p in props):
        raise ValueError(f"{path}: list property in vertex element")
    if fmt == "ascii":
        rows = data[end:].decode("ascii").split("\n")[:count]
        arr = np.array([[float(x) for x in r.split()[: len(names)]] for r in rows], dtype=np.float64)
        cols = {n: arr[:, i] for i, n in enumerate(names)}
    else:
        types = {"float": "f4", "float32": "f4", "double": "f8", "float64": "f8", "uchar": "u1", "uint8": "u1",
                 "char": "i1", "int8": "i1", "ushort": "u2", "uint16": "u2", "short": "i2", "int16": "i2",
                 "uint": "u4", "uint32": "u4", "int": "i4", "int32": "i4"}
        order = "<" if fmt == "binary_little_endian" else ">"
        dt = np.dtype([(n, order + types[t]) for t, n in props])
        rec = np.frombuffer(data, dtype=dt, count=count, offset=end)
        cols = {n: rec[n].astype(np.float64) for n in names}
    return np.stack([cols["x"], cols["y"], cols["z"]], axis=1)


class Dataset:
    def __init__(self, root):
        self.root = root
        with open(os.path.join(root, "models", "models_info.json")) as f:
            self.models_info = json.load(f)
        self._models = {}
        self._scenes = {}

    def model(self, obj_id):
        if obj_id not in self._models:
            path = os.path.join(self.root, "models", f"obj_{obj_id:06d}.ply")
            self._models[obj_id] = read_ply_vertices(path) * MM
        return self._models[obj_id]

    def diameter(self, obj_id):
        return self.models_info[str(obj_id)]["diameter"] * MM

    def symmetric(self, obj_id):
        info = self.models_info[str(obj_id)]
        return bool(info.get("symmetries_discrete")) or bool(info.get("symmetries_continuous"))

    def scene(self, split, scene_id):
        key = (split, scene_id)
        if key not in self._scenes:
            d = os.path.join(self.root, split, f"{scene_id:06d}")
            with open(os.path.join(d, "scene_gt.json")) as f:
                gt = json.load(f)
            with open(os.path.join(d, "scene_camera.json")) as f:
                cam = json.load(f)
            self._scenes[key] = (gt, cam)
        return self._scenes[key]

    def ground_truth(self, rec):
        gt, cam = self.scene(rec["split"], rec["scene_id"])
        ann = gt[str(rec["im_id"])][rec["gt_id"]]
        if ann["obj_id"] != rec["obj_id"]:
            raise ValueError(f"record {rec['index']}: gt_id {rec['gt_id']} is object {ann['obj_id']}")
        r = np.array(ann["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
        t = np.array(ann["cam_t_m2c"], dtype=np.float64) * MM
        k = np.array(cam[str(rec["im_id"])]["cam_K"], dtype=np.float64).reshape(3, 3)
        return r, t, k


# ---------------------------------------------------------------- metrics

def add(model, r_gt, t_gt, r_est, t_est):
    a = model @ r_gt.T + t_gt
    b = model @ r_est.T + t_est
    return float(np.linalg.norm(a - b, axis=1).mean())


def add_s(model, r_gt, t_gt, r_est, t_est, chunk=512):
    a = model @ r_gt.T + t_gt
    b = model @ r_est.T + t_est
    best = np.empty(len(a))
    for i in range(0, len(a), chunk):
        d = np.linalg.norm(a[i:i + chunk, None, :] - b[None, :, :], axis=2)
        best[i:i + chunk] = d.min(axis=1)
    return float(best.mean())


def project(model, r, t, k):
    z = (model @ r.T + t)[:, 2]
    rvec, _ = cv2.Rodrigues(r)
    px, _ = cv2.projectPoints(model, rvec, t.reshape(3, 1), k, None)
    return px.reshape(-1, 2), z


def proj2d(model, k, r_gt, t_gt, r_est, t_est):
    a, za = project(model, r_gt, t_gt, k)
    b, zb = project(model, r_est, t_est, k)
    if (za <= 0).any() or (zb <= 0).any():
        return math.inf
    return float(np.linalg.norm(a - b, axis=1).mean())


def rotation_error_deg(r_gt, r_est):
    c = (np.trace(r_est @ r_gt.T) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def query_metrics(ds, rec):
    r_gt, t_gt, k = ds.ground_truth(rec)
    est = rec["pose"]
    r_est = np.array(est["R"], dtype=np.float64).reshape(3, 3)
    t_est = np.array(est["t"], dtype=np.float64)
    model = ds.model(rec["obj_id"])
    m = {
        "add": add(model, r_gt, t_gt, r_est, t_est),
        "add_s": add_s(model, r_gt, t_gt, r_est, t_est),
        "proj2d_px": proj2d(model, k, r_gt, t_gt, r_est, t_est),
        "rotation_error_deg": rotation_error_deg(r_gt, r_est),
        "translation_error_cm": float(np.linalg.norm(t_est - t_gt)) * 100.0,
    }
    m["add_used"] = m["add_s"] if ds.symmetric(rec["obj_id"]) else m["add"]
    m["add_correct"] = m["add_used"] < 0.1 * ds.diameter(rec["obj_id"])
    m["proj2d_correct"] = m["proj2d_px"] < 5.0
    m["cm_deg"] = [m["translation_error_cm"] < n and m["rotation_error_deg"] < n for n in (1.0, 3.0, 5.0)]
    # Threshold of each flag, to excuse flips of values within tolerance of it.
    m["_thresholds"] = {"add_correct": ("add_used", 0.1 * ds.diameter(rec["obj_id"])),
                        "proj2d_correct": ("proj2d_px", 5.0)}
    return m, (r_gt, t_gt)


# ---------------------------------------------------------------- tables

def summarize(records, metrics):
    """Per-object rows and the mean row, as in the Rust summary."""
    by_obj = {}
    for rec in records:
        by_obj.setdefault(rec["obj_id"], []).append(rec["index"])

    def row(idx):
        ms = [metrics.get(i) for i in idx]
        n = len(idx)

        def pct(f):
            return 100.0 * sum(1 for m in ms if m is not None and f(m)) / n if n else 0.0

        def median(key):
            v = sorted(m[key] if m is not None else math.inf for m in ms)
            if not v:
                return None
            h = len(v) // 2
            med = v[h] if len(v) % 2 else 0.5 * (v[h - 1] + v[h])
            return med if math.isfinite(med) else None

        return {
            "queries": n,
            "failures": sum(1 for m in ms if m is None),
            "add_01d": pct(lambda m: m["add_correct"]),
            "proj2d_5px": pct(lambda m: m["proj2d_correct"]),
            "cm_deg_1": pct(lambda m: m["cm_deg"][0]),
            "cm_deg_3": pct(lambda m: m["cm_deg"][1]),
            "cm_deg_5": pct(lambda m: m["cm_deg"][2]),
            "median_rotation_deg": median("rotation_error_deg"),
            "median_translation_cm": median("translation_error_cm"),
        }

    rows = {obj: row(idx) for obj, idx in sorted(by_obj.items())}
    mean = row([r["index"] for r in records])
    if rows:
        for key in ("add_01d", "proj2d_5px", "cm_deg_1", "cm_deg_3", "cm_deg_5"):
            mean[key] = sum(r[key] for r in rows.values()) / len(rows)
    return rows, mean


# ---------------------------------------------------------------- comparison

class Checker:
    def __init__(self, rtol, atol):
        self.rtol, self.atol = rtol, atol
        self.compared = 0
        self.errors = []
        self.worst = 0.0

    def close(self, a, b, atol=None):
        if a is None or b is None:
            return a is None and b is None
        if math.isinf(a) or math.isinf(b):
            return a == b
        atol = self.atol if atol is None else atol
        return abs(a - b) <= self.rtol * max(abs(a), abs(b)) + atol

    def num(self, what, got, want, key=None):
        self.compared += 1
        atol = max(self.atol, ATOL.get(key, 0.0))
        if not self.close(got, want, atol):
            self.errors.append(f"{what}: report {got!r}, python {want!r}")
        elif got is not None and want is not None and math.isfinite(want) and abs(want) > 1e3 * atol:
            self.worst = max(self.worst, abs(got - want) / abs(want))

    def flag(self, what, got, want, value=None, threshold=None):
        self.compared += 1
        if got != want:
            if value is not None and threshold is not None and self.close(value, threshold):
                return  # borderline: the value equals the threshold up to tolerance
            self.errors.append(f"{what}: report {got!r}, python {want!r}")


def fmt(v):
    return "inf" if v is None else f"{v:.2f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("report")
    ap.add_argument("--dataset", help="dataset root (default: the report's config.dataset)")
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--atol", type=float, default=1e-9, help="absolute floor for counts, percentages, poses")
    args = ap.parse_args()

    with open(args.report) as f:
        report = json.load(f)
    ds = Dataset(args.dataset or report["config"]["dataset"])
    chk = Checker(args.rtol, args.atol)
    metrics = {}
    for rec in report["records"]:
        i = rec["index"]
        where = f"query {i} (obj {rec['obj_id']}, {rec['split']}/{rec['scene_id']:06d}/{rec['im_id']:06d})"
        r_gt, t_gt, _ = ds.ground_truth(rec)
        for j, (a, b) in enumerate(zip(rec["gt"]["R"], r_gt.reshape(-1))):
            chk.num(f"{where} gt R[{j}]", a, float(b))
        for j, (a, b) in enumerate(zip(rec["gt"]["t"], t_gt)):
            chk.num(f"{where} gt t[{j}]", a, float(b))
        if rec["pose"] is None:
            metrics[i] = None
            if rec["metrics"] is not None:
                chk.errors.append(f"{where}: metrics without a pose")
            continue
        m, _ = query_metrics(ds, rec)
        metrics[i] = m
        got = rec["metrics"]
        for key in ("add", "add_s", "add_used", "rotation_error_deg", "translation_error_cm"):
            chk.num(f"{where} {key}", got[key], m[key], key)
        p = got["proj2d_px"]
        chk.num(f"{where} proj2d_px", math.inf if p is None else p, m["proj2d_px"], "proj2d_px")
        for key, (vkey, thr) in m["_thresholds"].items():
            chk.flag(f"{where} {key}", got[key], m[key], m[vkey], thr)
        for j, n in enumerate((1, 3, 5)):
            borderline = (chk.close(m["translation_error_cm"], n, ATOL["translation_error_cm"])
                          or chk.close(m["rotation_error_deg"], n, ATOL["rotation_error_deg"]))
            if not borderline:
                chk.flag(f"{where} {n}cm-{n}deg", got["cm_deg"][j], m["cm_deg"][j])

    rows, mean = summarize(report["records"], metrics)
    summary = report["summary"]
    keys = ("add_01d", "proj2d_5px", "cm_deg_1", "cm_deg_3", "cm_deg_5", "median_rotation_deg", "median_translation_cm")
    got_rows = {r["obj_id"]: r for r in summary["objects"]}
    if sorted(got_rows) != sorted(rows):
        chk.errors.append(f"objects in the table: report {sorted(got_rows)}, python {sorted(rows)}")
    for obj, want in rows.items():
        got = got_rows.get(obj)
        if got is None:
            continue
        for key in ("queries", "failures") + keys:
            chk.num(f"object {obj} {key}", got[key], want[key], key)
    for key in ("queries", "failures") + keys:
        chk.num(f"mean {key}", summary["mean"][key], mean[key], key)

    print("| object | queries | no pose | ADD(S)-0.1d | Proj2D@5px | 1cm-1deg | 3cm-3deg | 5cm-5deg | med. rot (deg) | med. trans (cm) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, r in list(rows.items()) + [("**mean**", mean)]:
        print(f"| {name} | {r['queries']} | {r['failures']} | {r['add_01d']:.1f} | {r['proj2d_5px']:.1f} | "
              f"{r['cm_deg_1']:.1f} | {r['cm_deg_3']:.1f} | {r['cm_deg_5']:.1f} | "
              f"{fmt(r['median_rotation_deg'])} | {fmt(r['median_translation_cm'])} |")
    if chk.errors:
        print(f"MISMATCH: {len(chk.errors)} of {chk.compared} values differ "
              f"(rtol {args.rtol:g}, atol {args.atol:g}):", file=sys.stderr)
        for e in chk.errors[:50]:
            print("  " + e, file=sys.stderr)
        return 1
    print(f"OK: {len(report['records'])} queries, {chk.compared} values agree "
          f"(rtol {args.rtol:g}, atol {args.atol:g}; worst relative difference {chk.worst:.2e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
