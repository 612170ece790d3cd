#!/usr/bin/env python3
"""The real-capture table from scripts/eval_captures.sh's reports.

Reads OUT/<capture>/<task>/<method>.json (evaluate --json reports) and prints,
for the held-out task and the copy task, one Markdown table: per capture and
as the mean over captures, network / nearest-ref / oracle with ADD(S)-0.1d,
Proj2D@5px, 5cm-5deg (scale-free captures: cm are capture units x 100),
median rotation error, and queries without a pose.

Usage: python weights_convert/capture_table.py OUT
"""
import json
import os
import sys

CAPTURES = ["ethiopian_head", "milk", "tensorf_mydata", "beer_can"]
METHODS = [("network", "network"), ("baseline", "nearest-ref"), ("oracle", "oracle")]


def main():
    out = sys.argv[1]
    for task, title in [("held_out", "held-out frames (every 4th from the 3rd), K = 16 FPS references"),
                        ("copy", "copy task: the 16 FPS references are the queries")]:
        print(f"### {title}\n")
        print("| capture | method | queries | no pose | ADD(S)-0.1d | Proj2D@5px | med. rot (deg) |")
        print("|---|---|---:|---:|---:|---:|---:|")
        means = {m: [] for m, _ in METHODS}
        for cap in CAPTURES:
            for m, label in METHODS:
                p = os.path.join(out, cap, task, m + ".json")
                if not os.path.exists(p):
                    continue
                row = json.load(open(p))["summary"]["mean"]
                rot = row["median_rotation_deg"]
                means[m].append(row)
                print(f"| {cap} | {label} | {row['queries']} | {row['failures']} | {row['add_01d']:.1f} | "
                      f"{row['proj2d_5px']:.1f} | {'inf' if rot is None else f'{rot:.1f}'} |")
        for m, label in METHODS:
            rows = means[m]
            if not rows:
                continue
            avg = lambda k: sum(r[k] for r in rows) / len(rows)
            rots = [r["median_rotation_deg"] for r in rows]
            rot = "inf" if any(r is None for r in rots) else f"{sum(rots) / len(rots):.1f}"
            print(f"| **mean of {len(rows)}** | {label} | {sum(r['queries'] for r in rows)} | "
                  f"{sum(r['failures'] for r in rows)} | {avg('add_01d'):.1f} | {avg('proj2d_5px'):.1f} | {rot} |")
        print()
    print("(medians: the mean over captures of each capture's median rotation error)")


if __name__ == "__main__":
    main()
