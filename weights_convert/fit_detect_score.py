#!/usr/bin/env python3
"""Fit a candidate score for detection from `evaluate --detect` records.

`evaluate --detect '{}' --json R.json` keeps every first-stage candidate of
every query with its features (`CandidateFeatures` in
src/estimator/detect.rs) and the IoU with `bbox_obj` of the box its estimate
points at (`target_iou`). This script fits a logistic regression of
"the estimate points at the object" (target IoU >= 0.5) on those features,
on records of a *training* scatter set, and compares, on other records
(validation), how often the object is among the candidates the detector
would refine (the best `--refine` after suppression on the grid boxes)
under the default score (kept share x inlier share) and under the fitted one.

    python weights_convert/fit_detect_score.py --fit train.s0.json train.s1.json \\
        --check val.s0.json val.s1.json

`--picks R.json ...` compares instead the final pick among the *refined*
candidates: for each rule (the shipped kept x inliers, the best IoU that no
score can know, and the variants demo/MODEL.md reports) how many queries it
detects (IoU >= 0.5 with `bbox_obj`) and how many of its poses are correct
by ADD(S)-0.1d (the refined candidates' `metrics`, kept by `evaluate
--detect-candidates`).

    python weights_convert/fit_detect_score.py --picks val.s0.json val.s1.json val.s2.json val.s3.json

`--gt-boxes G.json ...` (with `--picks`: plain `evaluate --json` reports of
the same queries from their ground-truth boxes) also splits the detection
rate by how well the network poses each query from its ground-truth box
(rotation error under 15 deg, 15-45, 45 or more, no pose): whether the
detector misses the objects the network can pose, or the ones it cannot.
"""
import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

NAMES = ["kept", "inliers", "confidence", "scale", "fit", "shift", "spread", "colour"]


def records(paths):
    """Every query record of `evaluate --json` reports (or their journals)."""
    out = []
    for p in paths:
        text = Path(p).read_text()
        if p.endswith(".jsonl"):
            out += [json.loads(x)["record"] for x in text.splitlines() if '"record"' in x]
        else:
            out += json.loads(text)["records"]
    return out


def load(paths):
    """Per query: (first-stage candidates, refined candidates, detect_iou)."""
    return by_query(records(paths))


def by_query(recs):
    """`load` of records already read: the queries with candidates."""
    out = []
    for r in recs:
        c = r.get("candidates") or []
        if c:
            out.append(([x for x in c if not x["refined"]], [x for x in c if x["refined"]], r.get("detect_iou")))
    return out


def base_score(c):
    """The detector's own score: kept share x inlier share."""
    return c["features"]["kept"] * c["features"]["inliers"]


def design(cands):
    """Feature matrix: the raw features, the default score, log fit (0 without a pose)."""
    rows = []
    for c in cands:
        f = c["features"]
        fit = math.log(f["fit"]) if f["fit"] > 0 else 0.0
        rows.append([f[n] for n in NAMES] + [base_score(c), fit, float(f["fit"] > 0)])
    return np.array(rows, dtype=np.float64)


def fit_logistic(x, y, l2=1e-2, iters=200):
    """Newton's method on the L2-regularized logistic loss; x standardized inside."""
    mu, sd = x.mean(0), x.std(0) + 1e-9
    z = np.hstack([(x - mu) / sd, np.ones((len(x), 1))])
    w = np.zeros(z.shape[1])
    for _ in range(iters):
        p = 1 / (1 + np.exp(-z @ w))
        g = z.T @ (p - y) / len(y) + l2 * np.r_[w[:-1], 0]
        h = (z * (p * (1 - p))[:, None]).T @ z / len(y) + l2 * np.diag(np.r_[np.ones(len(w) - 1), 0])
        step = np.linalg.solve(h, g)
        w -= step
        if np.abs(step).max() < 1e-8:
            break
    return mu, sd, w


def score_with(model):
    mu, sd, w = model
    return lambda x: np.hstack([(x - mu) / sd, np.ones((len(x), 1))]) @ w


def iou(a, b):
    ax1, ay1, bx1, by1 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw = max(0.0, min(ax1, bx1) - max(a[0], b[0]))
    ih = max(0.0, min(ay1, by1) - max(a[1], b[1]))
    inter = iw * ih
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


def refined_slots(cands, scores, refine=5, nms=0.5, eligible=None):
    """The candidates the detector refines: best first, suppressed on the grid
    boxes, among the `eligible` ones (a mask; default: those with inliers)."""
    if eligible is None:
        eligible = [c["features"]["inliers"] > 0 for c in cands]
    order = [i for i in np.argsort(-scores, kind="stable") if eligible[i]]
    keep = []
    for i in order:
        if len(keep) >= refine:
            break
        if all(iou(cands[i]["bbox"], cands[j]["bbox"]) <= nms for j in keep):
            keep.append(i)
    return keep


def found(cands, keep):
    """Some refined slot points at the object (or its grid box overlaps it)."""
    return any((cands[i]["target_iou"] or 0) >= 0.5 or (cands[i]["iou"] or 0) >= 0.5 for i in keep)


def _map_box(ref):
    """The objectness map's box (the refined candidate that started from it), or None."""
    return next((c["bbox"] for c in ref if c.get("proposal")), None)


def pick_rules():
    """(name, key(candidate, map box, refined list)): the pick is the refined
    candidate with the largest key. The first is the detector's own."""
    f = lambda c: c["features"]  # noqa: E731
    rules = [("kept x inliers (shipped)", lambda c, pb, r: base_score(c)),
             ("best IoU (oracle)", lambda c, pb, r: c["iou"] or 0.0)]
    for w in (0.25, 0.5, 1.0, 2.0):
        rules.append((f"x objectness^{w:g}", lambda c, pb, r, w=w: base_score(c) * f(c)["objectness"] ** w))
    for a in (0.5, 1.0, 2.0, 4.0):
        rules.append((f"x (1 + {a:g} IoU with the map's box)",
                      lambda c, pb, r, a=a: base_score(c) * (1 + a * (iou(c["bbox"], pb) if pb else 0.0))))
    for a in (1.0, 2.0, 4.0):
        rules.append((f"x (1 + {a:g} IoU with the map's box), that box itself unweighted",
                      lambda c, pb, r, a=a: base_score(c) * (1 + a * (iou(c["bbox"], pb) if pb and not c.get("proposal")
                                                               else 0.0))))
    for w in (0.5, 1.0, 2.0):
        rules.append((f"x confidence^{w:g}", lambda c, pb, r, w=w: base_score(c) * f(c)["confidence"] ** w))
    rules.append(("the map's box whenever there is one", lambda c, pb, r: (float(bool(c.get("proposal"))), base_score(c))))
    for a in (1.0, 2.0, 4.0):
        rules.append((f"x (1 + {a:g} max IoU with the other refined)",
                      lambda c, pb, r, a=a: base_score(c) * (1 + a * max([iou(c["bbox"], o["bbox"]) for o in r if o is not c]
                                                                  + [0.0]))))
        rules.append((f"x (1 + {a:g} summed IoU with the other refined)",
                      lambda c, pb, r, a=a: base_score(c) * (1 + a * sum(iou(c["bbox"], o["bbox"]) for o in r if o is not c))))
    for sc in (0.1, 0.2, 0.3):
        rules.append((f"x exp(-|ln fit| / {sc:g})",
                      lambda c, pb, r, sc=sc: base_score(c) * math.exp(-abs(math.log(max(f(c)["fit"], 1e-3))) / sc)))
    for sc in (0.1, 0.2, 0.3):
        rules.append((f"x exp(-shift / {sc:g})", lambda c, pb, r, sc=sc: base_score(c) * math.exp(-f(c)["shift"] / sc)))
    return rules


def picks(data):
    """Per rule: (name, detected, ADD(S) correct, queries). `data` as `load` returns it."""
    out = []
    for name, key in pick_rules():
        hit = add = 0
        for _, ref, _ in data:
            if not ref:
                continue
            pb = _map_box(ref)
            best = max(ref, key=lambda c: key(c, pb, ref))  # the first of equal keys, as the detector ranks
            hit += (best["iou"] or 0.0) >= 0.5
            add += bool((best.get("metrics") or {}).get("add_correct"))
        out.append((name, hit, add, len(data)))
    return out


def misses(data):
    """Why the shipped detection missed (its IoU < 0.5), per query:
    -> {"refined": a refined candidate is on the object (IoU >= 0.5) but not
    picked, "grid": none is, but a grid candidate is (not sent to refinement),
    "none": no candidate is on the object}."""
    out = {"refined": 0, "grid": 0, "none": 0}
    for first, ref, det in data:
        if (det or 0) >= 0.5:
            continue
        if any((c["iou"] or 0) >= 0.5 for c in ref):
            out["refined"] += 1
        elif any((c["iou"] or 0) >= 0.5 for c in first):
            out["grid"] += 1
        else:
            out["none"] += 1
    return out


GT_POSE_BUCKETS = ("under 15 deg", "15-45 deg", "45 deg or more", "no pose")


def by_gt_pose(detected, gt):
    """Detection rate per bucket of the ground-truth-box pose's rotation error:
    {bucket: (detected, queries)} over the detection records (`records`) whose
    query (`index`) is in the ground-truth-box records, and the count of those
    that are not."""
    err = {}
    for r in gt:
        m = r.get("metrics") or {}
        err[r["index"]] = m.get("rotation_error_deg") if r.get("pose") is not None else None
    out = {b: [0, 0] for b in GT_POSE_BUCKETS}
    unmatched = 0
    for r in detected:
        if r["index"] not in err:
            unmatched += 1
            continue
        e = err[r["index"]]
        b = GT_POSE_BUCKETS[3] if e is None else GT_POSE_BUCKETS[0 if e < 15 else 1 if e < 45 else 2]
        out[b][0] += (r.get("detect_iou") or 0.0) >= 0.5
        out[b][1] += 1
    return {b: tuple(v) for b, v in out.items()}, unmatched


def print_by_gt_pose(detected, gt):
    rows, unmatched = by_gt_pose(detected, gt)
    print("| pose from the ground-truth box (rotation error) | detected (IoU >= 0.5) |")
    print("|---|---:|")
    for b, (hit, n) in rows.items():
        print(f"| {b} | {hit} of {n}" + (f" ({100 * hit / n:.1f} %)" if n else "") + " |")
    if unmatched:
        print(f"{unmatched} detection records have no ground-truth-box record of the same query")


def print_picks(data):
    with_metrics = sum(any(c.get("metrics") for c in ref) for _, ref, _ in data)
    print(f"{len(data)} queries ({with_metrics} with the refined candidates' pose metrics)")
    print("| pick among the refined candidates | detected (IoU >= 0.5) | ADD(S)-0.1d correct |")
    print("|---|---:|---:|")
    for name, hit, add, n in picks(data):
        print(f"| {name} | {hit} of {n} | {add} of {n} |")
    m = misses(data)
    print(f"missed by the shipped detection: {sum(m.values())}; a refined candidate on the object but not picked "
          f"{m['refined']}, only a grid candidate on it (not refined) {m['grid']}, no candidate on it {m['none']}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fit", nargs="+", help="evaluate --json reports (or journals) to fit on")
    ap.add_argument("--check", nargs="+", help="reports to compare the scores on")
    ap.add_argument("--picks", nargs="+", help="reports whose refined candidates' picks to compare (no fit)")
    ap.add_argument("--gt-boxes", nargs="+", help="with --picks: ground-truth-box reports of the same queries")
    ap.add_argument("--l2", type=float, default=1e-2)
    ap.add_argument("--refine", type=int, default=5)
    args = ap.parse_args(argv)
    if args.picks:
        if args.fit or args.check:
            ap.error("--picks compares the refined picks only; give it without --fit / --check")
        recs = records(args.picks)
        data = by_query(recs)
        if not data:
            sys.exit("fit_detect_score: no detection candidates in the records (run evaluate --detect-candidates)")
        print_picks(data)
        if args.gt_boxes:
            print_by_gt_pose(recs, records(args.gt_boxes))
        return 0
    if args.gt_boxes:
        ap.error("--gt-boxes goes with --picks")
    if not (args.fit and args.check):
        ap.error("give --fit and --check (or --picks)")
    train, check = load(args.fit), load(args.check)
    if not train or not check:
        sys.exit("fit_detect_score: no detection candidates in the records (run evaluate --detect)")
    x = np.vstack([design(c) for c, _, _ in train])
    y = np.concatenate([[float((k["target_iou"] or 0) >= 0.5) for k in c] for c, _, _ in train])
    print(f"fit: {len(train)} queries, {len(y)} candidates, {int(y.sum())} point at the object")
    model = fit_logistic(x, y, args.l2)
    names = NAMES + ["kept*inliers", "log fit", "has pose"]
    print("weights (standardized):", ", ".join(f"{n} {v:+.2f}" for n, v in zip(names + ["bias"], model[2])))
    learned = score_with(model)
    for name, data in (("fit set", train), ("check set", check)):
        base = sum(found(c, refined_slots(c, design(c)[:, 8], args.refine)) for c, _, _ in data)
        new = sum(found(c, refined_slots(c, learned(design(c)), args.refine)) for c, _, _ in data)
        det = sum((d or 0) >= 0.5 for _, _, d in data)
        print(f"{name}: {len(data)} queries; object among the {args.refine} refined: default score {base}, "
              f"fitted {new} (detected with the default: {det})")
    # The final pick among the refined candidates: score x colour^a.
    for name, data in (("fit set", train), ("check set", check)):
        row = []
        for a in (0.0, 0.5, 1.0, 2.0, 3.0, 4.0):
            hit = 0
            for _, ref, _ in data:
                if ref:
                    best = max(ref, key=lambda c: base_score(c) * c["features"]["colour"] ** a)
                    hit += (best["iou"] or 0) >= 0.5
            row.append(f"a={a:g}: {hit}")
        print(f"{name}: detected with the refined pick by score x colour^a: " + ", ".join(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
