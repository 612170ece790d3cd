"""Training sources beyond the rich renders: imported captures (the capture
import's BOP output) and the photo style. Each gets a smoke run or an input
check, and writes a (dataset, fixture) pair under target/train_inputs/ that
tests/train_inputs.rs compares with the Rust estimator's own inputs (the
guarantee of the committed demo fixture, for every source).

The four shared captures are evaluation data: no test trains on them. The
real-photo input check imports one (as the evaluation does) and only compares
inputs; the training smoke run on a capture uses the demo renders written out
as a NeRF capture.
"""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import train
import train_data as td

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "demo"
SHARED = ROOT.parent / "shared" / "data"
GEN = ROOT / "target" / "train_inputs"  # read by tests/train_inputs.rs
need_shared = pytest.mark.skipif(not (SHARED / "captures").is_dir() and not os.environ.get("CI"),
                                 reason="no ../shared/data here")


def cargo_example(*args):
    # A fresh clone compiles the release build here (shared with cargo test).
    subprocess.run(["cargo", "run", "-q", "--release", "--example", *args], cwd=ROOT, check=True, timeout=3000)


def write_pair(name: str, bop: Path, views):
    """Copy the set to target/train_inputs/NAME/bop and write its inputs beside it."""
    import shutil
    d = GEN / name
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(bop, d / "bop")
    td.write_fixture(d / "bop", d / "fixture.safetensors", n=64, views=views, with_images=True)


def export_nerf(bop_root: Path, out: Path, obj: int = 1):
    """The renders of one object of a BOP set as a NeRF capture folder:
    images/, transforms.json (camera-to-world in OpenGL axes, cx + 0.5)."""
    ov = td.load_bop(bop_root, splits=("train",), obj_ids=[obj])[0]
    (out / "images").mkdir(parents=True)
    import cv2
    frames = []
    for i, img in enumerate(ov.images):
        name = f"images/{i:04d}.png"
        cv2.imwrite(str(out / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        c2w = np.eye(4)
        c2w[:3, :3] = ov.R[i].T
        c2w[:3, 3] = -ov.R[i].T @ ov.t[i]
        c2w[:3, 1:3] *= -1  # OpenCV (y down, z forward) -> OpenGL (y up, z back)
        frames.append({"file_path": name, "transform_matrix": c2w.tolist()})
    fx, fy, cx, cy = ov.K[0]
    h, w = ov.images[0].shape[:2]
    meta = {"fl_x": fx, "fl_y": fy, "cx": cx + 0.5, "cy": cy + 0.5, "w": w, "h": h, "frames": frames}
    (out / "transforms.json").write_text(json.dumps(meta))
    return ov


def test_smoke_training_on_an_imported_capture(tmp_path):
    """A NeRF capture folder through the Rust capture import (undistort, resize,
    BOP output) into train_data: the views and box survive, the training inputs
    pair goes to tests/train_inputs.rs, and a few dozen tiny steps lower the loss."""
    cap = tmp_path / "capture"
    ov = export_nerf(DEMO, cap)
    box = ",".join(f"{v:.9f}" for v in (*ov.centre, *ov.size))
    out = tmp_path / "imported"
    cargo_example("capture", "--", "import", str(cap), "--out", str(out / "refset.json"), "--every", "2",
                  "--bop", str(out / "bop"), "--box", box, "--no-figure")
    objs = td.load_bop(out / "bop")
    assert len(objs) == 1 and len(objs[0].images) == len(ov.images)
    got = objs[0]
    assert np.allclose(got.size, ov.size, atol=1e-6) and np.allclose(got.centre, 0, atol=1e-6)
    # Same cameras: the imported pose of frame i (box frame) = the render's, up to the box shift.
    i = got.split_of.index("train")
    assert np.allclose(got.R[i], ov.R[0], atol=1e-6)
    write_pair("capture_nerf_demo", out / "bop", views=((1, 0), (1, 5)))
    run = tmp_path / "run"
    args = ["--data", str(out / "bop"), "--run", str(run), "--model", "tiny", "--steps", "60", "--warmup", "5",
            "--lr", "2e-3", "--batch", "2", "--log-every", "10", "--val-every", "1000",
            "--stages", "[[0, 2, 2, 1.0, 0.0]]", "--no-progress", "--threads", "2", "--seed", "1"]
    assert train.main(args) == 0
    rows = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in rows if "loss" in r]
    print("imported-capture smoke losses:", [round(x, 3) for x in losses])
    assert np.mean(losses[-2:]) < losses[0] - 0.1, losses


@need_shared
def test_real_capture_training_inputs(tmp_path):
    """Real photographs as a training source: a shared capture imported exactly as the
    evaluation imports it; only its inputs are written (for tests/train_inputs.rs),
    nothing is trained on it (the shared captures are evaluation data)."""
    out = tmp_path / "milk"
    cargo_example("capture", "--", "import", str(SHARED / "captures" / "milk"), "--out", str(out / "refset.json"),
                  "--max-side", "256", "--every", "4", "--bop", str(out / "bop"), "--no-figure")
    objs = td.load_bop(out / "bop", splits=("train",))
    assert len(objs) == 1 and len(objs[0].images) > 20
    assert objs[0].images[0].dtype == np.uint8 and max(objs[0].images[0].shape[:2]) == 256
    write_pair("capture_real_milk", out / "bop", views=((1, 0), (1, 9)))


def test_pool_repeats_a_folder_without_loading_it_twice():
    objs = train.load_pool([f"{DEMO}*3"])
    assert len(objs) == 3 and objs[0] is objs[2]
    with pytest.raises(SystemExit):
        train.load_pool([f"{DEMO}*0"])
