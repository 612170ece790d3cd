"""Compare `evaluate --json` reports of the same queries, query by query.

    python weights_convert/compare_reports.py BASE.json OTHER.json [...] [--gt-crops GT.json]

For each report: ADD(S)-0.1d count, rotation errors under 5 / 10 / 15 deg,
poses within 10 deg and 10 cm, the pooled median rotation and translation
errors, and the paired counts against the first report (queries right only
in the first, only in this one: what the means hide). With `--gt-crops`
(a report made from the ground-truth boxes, whose records' `bbox` is
`bbox_obj`), also how far each report's final crops (`crop`, written since
session 2026-12-24 #18) lie from the crop rule around `bbox_obj`: the median
centre shift and side change relative to that crop, the count within 5 %
of both, and the ADD(S) share per distance band.

Reports are matched by query index (`index`); a query missing from one of
them is an error, so that runs over different queries are not compared.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Dict, List, Optional

from train_data import CropBox  # the crop rule (SPEC 3), as the estimator cuts it

BANDS = [(0.0, 0.03), (0.03, 0.06), (0.06, 0.10), (0.10, math.inf)]
MISSING = 999.0  # error of a query without a pose: counted as wrong everywhere


def load(path: str) -> Dict[int, dict]:
    try:
        records = json.loads(Path(path).read_text())["records"]
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"compare_reports: {path}: not an evaluate --json report ({e})")
    return {int(r["index"]): r for r in records}


def correct(r: dict) -> bool:
    return bool(r.get("metrics") and r["metrics"]["add_correct"])


def errors(r: dict):
    m = r.get("metrics")
    return (m["rotation_error_deg"], m["translation_error_cm"]) if m else (MISSING, MISSING)


def summary(base: Dict[int, dict], rep: Dict[int, dict]) -> dict:
    idx = sorted(base)
    rot = [errors(rep[i])[0] for i in idx]
    tr = [errors(rep[i])[1] for i in idx]
    return {
        "queries": len(idx),
        "add": sum(correct(rep[i]) for i in idx),
        "rot5": sum(a < 5 for a in rot),
        "rot10": sum(a < 10 for a in rot),
        "rot15": sum(a < 15 for a in rot),
        "within_10deg_10cm": sum(a < 10 and b < 10 for a, b in zip(rot, tr)),
        "median_rot_deg": statistics.median(rot),
        "median_trans_cm": statistics.median(tr),
        "only_base": sum(correct(base[i]) and not correct(rep[i]) for i in idx),
        "only_this": sum(correct(rep[i]) and not correct(base[i]) for i in idx),
    }


def rule_crop(bbox) -> List[float]:
    """[x0, y0, side] of the crop rule around a box (SPEC 3, the default scale)."""
    c = CropBox.from_bbox(bbox)
    return [c.x0, c.y0, c.side]


def crop_distance(crop, gt) -> tuple:
    """(centre shift, log side ratio) of `crop` against `gt`, relative to gt's side."""
    shift = max(abs((crop[0] + 0.5 * crop[2]) - (gt[0] + 0.5 * gt[2])),
                abs((crop[1] + 0.5 * crop[2]) - (gt[1] + 0.5 * gt[2]))) / gt[2]
    return shift, math.log(crop[2] / gt[2])


def crop_summary(gt: Dict[int, dict], rep: Dict[int, dict]) -> Optional[dict]:
    rows = []
    for i, g in gt.items():
        c = rep[i].get("crop")
        if c is None or g.get("bbox") is None:
            continue
        shift, side = crop_distance(c, rule_crop(g["bbox"]))
        rows.append((shift, side, correct(rep[i])))
    if not rows:
        return None
    bands = []
    for lo, hi in BANDS:
        sel = [r for r in rows if lo <= max(r[0], abs(r[1])) < hi]
        bands.append({"from": lo, "to": hi, "queries": len(sel),
                      "add_share": sum(r[2] for r in sel) / len(sel) if sel else None})
    return {
        "crops": len(rows),
        "median_shift": statistics.median(r[0] for r in rows),
        "median_abs_log_side": statistics.median(abs(r[1]) for r in rows),
        "within_5pct": sum(r[0] < 0.05 and abs(r[1]) < 0.05 for r in rows),
        "bands": bands,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("reports", nargs="+", help="evaluate --json reports; the first is the base of the paired counts")
    ap.add_argument("--gt-crops", help="a report from ground-truth boxes (its records' bbox is bbox_obj)")
    ap.add_argument("--json", type=Path, help="also write the comparison here")
    a = ap.parse_args(argv)
    reps = [load(p) for p in a.reports]
    base = reps[0]
    gt = load(a.gt_crops) if a.gt_crops else None
    for p, r in zip(a.reports, reps):
        if set(r) != set(base):
            raise SystemExit(f"compare_reports: {p} holds other queries than {a.reports[0]}")
    if gt is not None and not set(base) <= set(gt):
        raise SystemExit(f"compare_reports: {a.gt_crops} lacks queries of {a.reports[0]}")
    out = []
    for p, r in zip(a.reports, reps):
        s = summary(base, r)
        line = (f"{p}: ADD(S) {s['add']}/{s['queries']}, rot < 5/10/15 deg {s['rot5']}/{s['rot10']}/{s['rot15']}, "
                f"10 deg 10 cm {s['within_10deg_10cm']}, median {s['median_rot_deg']:.2f} deg "
                f"{s['median_trans_cm']:.2f} cm")
        if r is not base:
            line += f"; right only in the first {s['only_base']}, only here {s['only_this']}"
        print(line)
        if gt is not None:
            c = crop_summary(gt, r)
            s["crop"] = c
            if c is None:
                print("    no crops recorded (a report from before the `crop` field)")
            else:
                print(f"    crops vs the rule around bbox_obj: median shift {100 * c['median_shift']:.1f} %, "
                      f"median |log side| {100 * c['median_abs_log_side']:.1f} %, "
                      f"within 5 % {c['within_5pct']}/{c['crops']}")
                for b in c["bands"]:
                    if b["queries"]:
                        print(f"    distance {b['from']:.2f}-{b['to']:.2f}: {b['queries']} queries, "
                              f"ADD(S) {100 * b['add_share']:.0f} %")
        out.append({"report": p, **s})
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
