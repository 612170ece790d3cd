"""Average the weights of training runs (same config, same lineage) into one
f16 checkpoint the Rust side loads: `python weights_convert/average.py
RUN_A/last.pt RUN_B/last.pt OUT.safetensors [--weights 0.5 0.5]`; an input
may also be a full f16 `.safetensors` (e.g. the shipped file, whose run states
are not kept). The shipped demo model is the average of stage 4 and stage 5
(demo/MODEL.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mfos_ref as ref  # noqa: E402
import train  # noqa: E402


def load_state(path: str) -> dict:
    """A run's `.pt`, or a converted `.safetensors` as {"model", "config"}."""
    if not path.endswith(".safetensors"):
        return torch.load(path, map_location="cpu", weights_only=False)
    model = train.load_model(path)
    return {"model": model.state_dict(), "config": model.cfg.to_dict()}


def average(states, weights):
    """Element-wise weighted mean of the float tensors; integer buffers from the last state."""
    keys = states[-1]["model"].keys()
    for s in states:
        if s["model"].keys() != keys or s["config"] != states[-1]["config"]:
            raise SystemExit("average.py: the runs differ in config or tensors")
    out = {}
    for k in keys:
        last = states[-1]["model"][k]
        out[k] = sum(w * s["model"][k].float() for s, w in zip(states, weights)) if last.is_floating_point() else last
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("runs", nargs="+", help="run states (.pt from train.py) or full .safetensors, then the output .safetensors")
    ap.add_argument("--weights", type=float, nargs="+", help="one per run (default: equal)")
    a = ap.parse_args(argv)
    *runs, out = a.runs
    if len(runs) < 2 or not out.endswith(".safetensors"):
        ap.error("give at least two runs (.pt or .safetensors) and an output .safetensors")
    w = a.weights or [1.0 / len(runs)] * len(runs)
    if len(w) != len(runs) or abs(sum(w) - 1.0) > 1e-6:
        ap.error("--weights: one per run, summing to 1")
    states = [load_state(r) for r in runs]
    model = ref.MFOS(ref.MfosConfig.from_dict(states[-1]["config"]))
    model.load_state_dict(average(states, w))
    train.export_f16(model, Path(out))
    print(f"average of {len(runs)} runs (weights {w}) -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
