"""The Python package against the Rust tools, on lavapipe or any GPU.

* the demo query through Python equals the Rust `estimate` example's JSON;
* references given as arrays equal the reference-set file; a batch equals single calls;
* the oracle path reaches e2e_oracle's accuracy on e2e_oracle's synthetic data,
  and equals the Rust `estimate --oracle` pose;
* bad inputs raise the documented exceptions with the input named;
* the metrics agree with the project's independent checker (eval_check.py);
* the README's Python example runs as written.

The Rust examples come from `cargo test --release` / `cargo build --release
--examples` (scripts/test.sh runs it first); without them these tests fail when
CI is set and skip otherwise.
"""

import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

import mfos

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "demo"
WEIGHTS = DEMO / "mfos_demo.safetensors"
REFSET = DEMO / "refsets" / "obj_000001.json"
EXAMPLES = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "examples"

sys.path.insert(0, str(ROOT / "weights_convert"))
import eval_check  # noqa: E402  (the project's independent metric checker)


def example(name):
    exe = EXAMPLES / name
    if not exe.is_file():
        msg = f"{exe} missing: build it with cargo build --release --example {name}"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return exe


def run_json(args):
    out = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def est():
    return mfos.Estimator(WEIGHTS)


@pytest.fixture(scope="module")
def refs(est):
    return est.encode_references(REFSET)


@pytest.fixture(scope="module")
def demo_queries():
    ds = mfos.bop.load(DEMO)
    return [(cv2.imread(v["rgb_path"]), v) for v in ds.views("test", 1)]


def max_pose_diff(r, t, pose):
    return max(float(np.abs(r.reshape(9) - np.array(pose["R"])).max()),
               float(np.abs(t - np.array(pose["t"])).max()))


# ---------------------------------------------------------------- Python vs Rust

def test_demo_query_equals_the_rust_estimate_example(est, refs, demo_queries):
    rust = run_json([str(example("estimate"))])
    net = rust["network"]
    assert "pose" in net, net
    image, v = demo_queries[0]
    assert v["im_id"] == 0
    assert list(v["bbox_obj"]) == net["box"]
    r = est.estimate(refs, image, v["K"], v["bbox_obj"], bgr=True)
    assert r.ok, r.reason
    diff = max_pose_diff(r.R, r.t, net["pose"])
    print(f"\nPython vs Rust estimate (demo query 0, {est.adapter.kernels} kernels): max |pose diff| = {diff:.3e}; "
          f"inliers {r.inliers} vs {net['inliers']}; per-query binding overhead {r.timings_ms['binding']:.2f} ms "
          f"of {r.timings_ms['total'] + r.timings_ms['binding']:.1f} ms")
    assert diff <= 1e-9
    assert (r.inliers, r.kept_pixels, r.sampled_points) == (net["inliers"], net["kept_pixels"], net["sampled_points"])
    assert r.mean_confidence == pytest.approx(net["mean_confidence"], rel=1e-12)
    re, te = mfos.metrics.re_te(v["R"], v["t"], r.R, r.t)
    assert re == pytest.approx(net["errors"]["rotation_deg"], abs=1e-9)
    assert te * 100 == pytest.approx(net["errors"]["translation_cm"], abs=1e-9)


def test_views_given_as_arrays_equal_the_reference_set_file(est, refs, demo_queries):
    spec = json.loads(REFSET.read_text())
    views = []
    for v in spec["views"]:
        views.append({"image": cv2.imread(str(REFSET.parent / v["image"])), "K": np.array(v["K"]).reshape(3, 3),
                      "R": np.array(v["R"]).reshape(3, 3), "t": np.array(v["t"]), "box": v.get("box")})
    mem = est.encode_references(views, proxy=spec["proxy"], bgr=True)
    assert mem.source_indices == refs.source_indices and mem.count == refs.count == 16
    assert np.array_equal(mem.corners(), refs.corners())
    image, v = demo_queries[1]
    a = est.estimate(refs, image, v["K"], v["bbox_obj"], bgr=True)
    b = est.estimate(mem, image, v["K"], v["bbox_obj"], bgr=True)
    assert a.ok and b.ok
    assert np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t)


def test_a_batch_equals_single_queries_and_returns_maps(est, refs, demo_queries):
    images = [q[0] for q in demo_queries]
    Ks = [q[1]["K"] for q in demo_queries]
    boxes = [q[1]["bbox_obj"] for q in demo_queries]
    batch = est.estimate_batch(refs, images, Ks, boxes, bgr=True, maps=True)
    n = est.img_size
    for (image, v), b in zip(demo_queries, batch):
        s = est.estimate(refs, image, v["K"], v["bbox_obj"], bgr=True)
        assert b.ok and s.ok
        assert np.array_equal(b.R, s.R) and np.array_equal(b.t, s.t)
        assert b.coords.shape == (3, n, n) and b.conf.shape == (n, n) and b.coords.dtype == np.float32
        assert s.coords is None
        # RGB without bgr=True is another image: another pose.
        other = est.estimate(refs, image, v["K"], v["bbox_obj"])
        assert not (other.ok and np.array_equal(other.R, s.R))


def test_depth_calibration_divides_the_translation(est, refs, demo_queries):
    """The option depth_calibration reaches the Rust estimator: the set's depth
    scale appears with the first estimate, and the pose is the plain one with
    its translation divided by it (Rust: tests/demo_weights.rs checks the scale)."""
    cal = mfos.Estimator(WEIGHTS, depth_calibration=4)
    crefs = cal.encode_references(REFSET)
    assert crefs.depth_scale is None
    image, v = demo_queries[0]
    a = est.estimate(refs, image, v["K"], v["bbox_obj"], bgr=True)
    b = cal.estimate(crefs, image, v["K"], v["bbox_obj"], bgr=True)
    assert a.ok and b.ok
    s = crefs.depth_scale
    print(f"\ndepth scale of the demo references (4 calibration views): {s:.4f}")
    assert s is not None and s != 1.0 and 0.5 < s < 2.0
    assert np.array_equal(a.R, b.R)
    assert np.abs(a.t / s - b.t).max() < 1e-12
    assert refs.depth_scale == 1.0, "off by default"


def test_keypoint_options_reach_the_rust_estimator():
    """The nested option keypoints goes through as JSON: the estimator holds it,
    and a bad field is refused by its Rust name (the localization itself is
    tested on a real capture in tests/demo_weights.rs)."""
    on = mfos.Estimator(WEIGHTS, keypoints={"enabled": True, "min_inliers": 20})
    assert on.options["keypoints"]["enabled"] is True
    assert on.options["keypoints"]["min_inliers"] == 20
    assert mfos.DEFAULTS["keypoints"]["enabled"] == "auto"  # on for photos, off for small renders
    with pytest.raises(ValueError, match="keypoints.ratio"):
        mfos.Estimator(WEIGHTS, keypoints={"enabled": True, "ratio": 2.0})


def test_the_gil_is_released_while_estimating(est, refs, demo_queries):
    image, v = demo_queries[0]
    done = threading.Event()
    ticks = 0

    def work():
        est.estimate(refs, image, v["K"], v["bbox_obj"], bgr=True)
        done.set()

    th = threading.Thread(target=work)
    t0 = time.perf_counter()
    th.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    th.join()
    wall = time.perf_counter() - t0
    print(f"\nmain thread ran {ticks} times during a {wall * 1e3:.0f} ms estimate")
    # With the GIL held for the whole call the loop would run about once.
    assert ticks >= 10 and ticks >= 0.1 * wall / 0.001


# ---------------------------------------------------------------- oracle

def synth(tmp_path_factory):
    """e2e_oracle's dataset (tests/e2e_oracle.rs small_config) through the synth example."""
    out = tmp_path_factory.mktemp("e2e_oracle")
    subprocess.run([str(example("synth")), "--out", str(out), "--seed", "3", "--objects", "4", "--views", "10",
                    "--refs", "2", "--size", "96", "--focal", "110", "--min-fill", "0.4", "--max-fill", "0.7",
                    "--quiet"], check=True, timeout=600)
    return out


def test_oracle_reaches_e2e_oracles_accuracy(tmp_path_factory):
    ds = mfos.bop.load(synth(tmp_path_factory))
    for kind, n in [("cuboid", 64), ("cuboid", 32), ("ellipsoid", 64)]:
        total = ok_cm = ok_add = 0
        for obj in ds.object_ids():
            info = ds.model_info(obj)
            pts = ds.model_vertices(obj)
            proxy = dict(ds.proxy(obj), kind=kind)
            for v in ds.views("test", obj):
                image = cv2.imread(v["rgb_path"])
                e = mfos.estimate_oracle(proxy, image, v["K"], v["bbox_obj"], v["R"], v["t"], img_size=n, bgr=True)
                total += 1
                if not e.ok:
                    continue
                re, te = mfos.metrics.re_te(v["R"], v["t"], e.R, e.t)
                ok_cm += re < 5 and te < 0.05
                add = (mfos.metrics.add_s if info["symmetric"] else mfos.metrics.add)(pts, v["R"], v["t"], e.R, e.t)
                ok_add += add < 0.1 * info["diameter"]
        cm5, addp = 100 * ok_cm / total, 100 * ok_add / total
        print(f"\noracle {kind} N={n}: {total} queries, 5cm-5deg {cm5:.1f} %, ADD-0.1d {addp:.1f} %")
        # tests/e2e_oracle.rs's bars on the same data.
        assert total >= 30
        assert cm5 >= 95 and addp >= 95


def test_oracle_equals_the_rust_oracle(demo_queries):
    rust = run_json([str(example("estimate")), "--oracle", "--bop", "demo", "--scene", "1", "--obj", "1",
                     "--bop-image", "1", "--out", str(ROOT / "out" / "python_oracle.png")])
    image, v = demo_queries[1]
    assert v["im_id"] == 1
    assert rust["mode"] == "oracle"
    # The Rust run takes the proxy from models_info.json (--bop), as ds.proxy does.
    e = mfos.estimate_oracle(mfos.bop.load(DEMO).proxy(1), image, v["K"], v["bbox_obj"], v["R"], v["t"], bgr=True)
    assert e.ok and e.coords.shape == (3, 224, 224)
    # The reference-set path form gives the same box.
    f = mfos.estimate_oracle(REFSET, image, v["K"], v["bbox_obj"], v["R"], v["t"], bgr=True)
    assert f.ok and np.allclose(f.R, e.R, atol=1e-9)
    diff = max_pose_diff(e.R, e.t, rust["pose"])
    print(f"\nPython vs Rust oracle (demo query 1): max |pose diff| = {diff:.3e}")
    assert diff <= 1e-9


# ---------------------------------------------------------------- bad inputs

def test_bad_inputs_raise_the_documented_exceptions(est, refs, demo_queries, tmp_path):
    image, v = demo_queries[0]
    K, box = v["K"], v["bbox_obj"]
    cases = [
        (lambda: est.estimate(refs, image.astype(np.float32), K, box), ValueError, "dtype uint8"),
        (lambda: est.estimate(refs, image[:, :, 0], K, box), ValueError, "shape (H, W, 3)"),
        (lambda: est.estimate(refs, image.tolist(), K, box), ValueError, "NumPy uint8 array"),
        (lambda: est.estimate(refs, image, np.full((3, 3), np.nan), box), ValueError, "query K: not finite"),
        (lambda: est.estimate(refs, image, K, [1, 2, 3]), ValueError, "query box"),
        (lambda: est.estimate(refs, image, K, [0, 0, -5, 10]), ValueError, "width and height must be positive"),
        (lambda: est.estimate("refs", image, K, box), ValueError, "refs: expected the References"),
        (lambda: mfos.estimate_oracle(REFSET, image, K, box, np.diag([1.0, 1.0, 2.0]), v["t"]),
         ValueError, "ground truth R: not a rotation"),
        (lambda: mfos.estimate_oracle(REFSET, image, K, box, np.diag([1.0, 1.0, -1.0]), v["t"]),
         ValueError, "determinant is -1"),
        (lambda: mfos.estimate_oracle(REFSET, image, K, box, [0.1, 0.2, 0.3], v["t"]), ValueError, "cv2.Rodrigues"),
        (lambda: est.encode_references([{"image": image, "K": K, "R": 2 * np.eye(3), "t": [0, 0, 1]}],
                                       proxy={"centre": [0, 0, 0], "size": [0.1, 0.1, 0.1]}),
         ValueError, "views[0] R: not a rotation"),
        (lambda: est.encode_references([{"image": image, "K": K, "R": np.eye(3), "t": [0, 0, 1]}],
                                       proxy={"centre": [0, 0, 0], "size": [0.1, -1, 0.1]}),
         ValueError, "proxy size: sizes must be positive"),
        (lambda: est.encode_references([{"image": image}], proxy={"centre": [0, 0, 0], "size": [1, 1, 1]}),
         ValueError, "views[0]: missing K, R, t"),
        (lambda: mfos.Estimator(tmp_path / "missing.safetensors"), FileNotFoundError, "missing.safetensors"),
        (lambda: est.encode_references(tmp_path / "missing.json"), FileNotFoundError, "missing.json"),
        (lambda: mfos.Estimator(WEIGHTS, kernels="turbo"), ValueError, "kernels"),
        (lambda: mfos.Estimator(WEIGHTS, num_refs=0), ValueError, "num_refs"),
        (lambda: mfos.Estimator(WEIGHTS, tau_mn=1.5), ValueError, "unknown field `tau_mn`"),
        (lambda: mfos.Estimator(WEIGHTS, ransac={"threshold_px": "five"}), ValueError, "ransac.threshold_px"),
        (lambda: mfos.Estimator(WEIGHTS, tau_min=float("nan")), ValueError, "estimator options"),
        (lambda: mfos.estimate_oracle(REFSET, image, K, box, np.eye(3), v["t"], max_points=2), ValueError, "max_points"),
        (lambda: mfos.metrics.add(np.zeros((5, 2)), np.eye(3), [0, 0, 1], np.eye(3), [0, 0, 1]), ValueError, "N x 3"),
        (lambda: mfos.bop.load(tmp_path / "nope"), FileNotFoundError, "nope"),
    ]
    # A reference set whose selected image is missing: the Rust reader's error, as FileNotFoundError.
    spec = json.loads(REFSET.read_text())
    for view in spec["views"]:
        view["image"] = str(REFSET.parent / view["image"]) if not view["image"].endswith("000003.png") else "gone.png"
    spec["views"] = spec["views"][:4]
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps(spec))
    cases.append((lambda: est.encode_references(broken), FileNotFoundError, "gone.png"))
    bad_weights = tmp_path / "bad.safetensors"
    bad_weights.write_bytes(WEIGHTS.read_bytes()[:1000])
    cases.append((lambda: mfos.Estimator(bad_weights), ValueError, "bad.safetensors"))
    for i, (call, exc, words) in enumerate(cases):
        with pytest.raises(exc) as info:
            call()
        assert words in str(info.value), f"case {i}: {info.value!r} does not mention {words!r}"
    # A box far outside the image is a result, not an exception.
    r = est.estimate(refs, image, K, [5000, 5000, 10, 10])
    assert not r.ok and r.no_pose == "invalid_query" and "does not overlap" in r.reason, r


# ---------------------------------------------------------------- metrics

def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_metrics_agree_with_the_python_checker():
    rng = np.random.default_rng(5)
    pts = mfos.bop.load(DEMO).model_vertices(1)
    K = np.array([[140.8, 0, 63.5], [0, 140.8, 63.5], [0, 0, 1.0]])
    worst = {"add": 0.0, "add_s": 0.0, "proj2d": 0.0, "re": 0.0, "te": 0.0}
    for _ in range(20):
        r_gt, r = random_rotation(rng), random_rotation(rng)
        t_gt = np.array([0, 0, 0.4]) + rng.normal(scale=0.02, size=3)
        t = t_gt + rng.normal(scale=0.01, size=3)
        got = {"add": mfos.metrics.add(pts, r_gt, t_gt, r, t), "add_s": mfos.metrics.add_s(pts, r_gt, t_gt, r, t),
               "proj2d": mfos.metrics.proj2d(pts, K, r_gt, t_gt, r, t)}
        got["re"], got["te"] = mfos.metrics.re_te(r_gt, t_gt, r, t)
        want = {"add": eval_check.add(pts, r_gt, t_gt, r, t), "add_s": eval_check.add_s(pts, r_gt, t_gt, r, t),
                "proj2d": eval_check.proj2d(pts, K, r_gt, t_gt, r, t),
                "re": eval_check.rotation_error_deg(r_gt, r), "te": float(np.linalg.norm(t - t_gt))}
        for k in worst:
            worst[k] = max(worst[k], abs(got[k] - want[k]) / max(abs(want[k]), 1.0))
    print("\nmetrics vs eval_check.py, max relative difference: "
          + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert max(worst.values()) <= 1e-9


def test_options_are_the_rust_structs():
    """Keyword arguments reach the Rust EstimatorOptions through one JSON
    conversion and come back unchanged; the rest keep the Rust defaults."""
    d = mfos.DEFAULTS
    assert {"num_refs", "tau_min", "crop_scale", "max_points", "min_points", "ransac", "seed", "query_batch",
            "weight_precision"} <= set(d) and {"threshold_px", "max_iterations", "refine_lm"} <= set(d["ransac"])
    e = mfos.Estimator(WEIGHTS, num_refs=np.int64(8), ransac={"threshold_px": 7.0, "refine_lm": True})
    want = {**d, "num_refs": 8, "ransac": {**d["ransac"], "threshold_px": 7.0, "refine_lm": True}}
    assert e.options == want, e.options


def test_track_follows_the_first_box_and_then_the_pose(est, refs, demo_queries):
    """est.track: frame 0 is cropped from the given box and estimated exactly as
    est.estimate does; frame 1 from the (shrunk) box projected at frame 0's pose."""
    (img0, v0), (img1, v1) = demo_queries[:2]
    # (redetect off: frame 1 must come from frame 0's pose even if it is weak)
    out = est.track(refs, [img0, img1], v0["K"], v0["bbox_obj"], bgr=True, redetect=False)
    assert len(out) == 2 and out[0].box == pytest.approx(list(v0["bbox_obj"]))
    assert not out[0].redetected and not out[1].redetected
    single = est.estimate(refs, img0, v0["K"], v0["bbox_obj"], bgr=True)
    assert out[0].ok and np.array_equal(out[0].R, single.R) and np.array_equal(out[0].t, single.t)
    assert not out[0].lost and out[1].box != out[0].box
    # The second box is frame 0's proxy box projected at its pose, shrunk about
    # its centre by silhouette_scale, clipped to the image.
    c = refs.corners() @ out[0].R.T + out[0].t
    K = np.asarray(v0["K"], float).reshape(3, 3)
    uv = (c @ K.T)[:, :2] / (c @ K.T)[:, 2:]
    mid, half = (uv.min(0) + uv.max(0)) / 2 + 0.5, (uv.max(0) - uv.min(0)) / 2 * mfos.DEFAULTS["silhouette_scale"]
    lo = np.maximum(mid - half, 0)
    hi = np.minimum(mid + half, img0.shape[1::-1])
    assert out[1].box == pytest.approx([lo[0], lo[1], *(hi - lo)], abs=1e-6)
    with pytest.raises(ValueError, match="min_inlier"):
        est.track(refs, [img0], v0["K"], v0["bbox_obj"], bgr=True, min_inlier=3)
    with pytest.raises(ValueError, match="detect option scales"):
        est.track(refs, [img0], v0["K"], bgr=True, detect={"scales": []})


def test_track_without_a_box_detects_the_first_frame(est, refs, demo_queries):
    """est.track with no box: frame 0 comes from a detection in the whole frame
    (the same as est.detect's best with the same grid), frame 1 is tracked."""
    img0, v0 = demo_queries[0]
    grid = {"scales": [0.9, 0.6]}
    out = est.track(refs, [img0, img0], v0["K"], bgr=True, detect=grid)
    best = est.detect(refs, img0, v0["K"], bgr=True, **grid)[0]
    assert out[0].redetected and not out[0].lost and out[0].box == pytest.approx(best.box)
    assert np.array_equal(out[0].R, best.R) and np.array_equal(out[0].t, best.t)
    assert not out[1].redetected and not out[1].lost


def test_detect_finds_the_object_without_a_box(est, refs, demo_queries):
    """est.detect: the best detection overlaps bbox_obj; est.estimate without a box
    returns that detection; unknown detect options are a ValueError naming them."""
    img, v = demo_queries[0]
    found = est.detect(refs, img, v["K"], bgr=True, scales=[0.9, 0.6])
    assert found and found[0].ok and found[0].score > 0
    assert all(isinstance(d.proposal, bool) for d in found)
    assert sum(d.proposal for d in found) == 1  # the shipped weights have the objectness head: one proposal
    assert all(a.score >= b.score for a, b in zip(found, found[1:]))
    x, y, w, h = found[0].box
    gx, gy, gw, gh = v["bbox_obj"]
    ix = max(0.0, min(x + w, gx + gw) - max(x, gx))
    iy = max(0.0, min(y + h, gy + gh) - max(y, gy))
    iou = ix * iy / (w * h + gw * gh - ix * iy)
    assert iou >= 0.5, (found[0].box, v["bbox_obj"])
    # Without a box, estimate is detection with the default grid: its best result.
    best = est.estimate(refs, img, v["K"], bgr=True)
    default = est.detect(refs, img, v["K"], bgr=True)
    assert best.ok and best.box == default[0].box and np.array_equal(best.R, default[0].R)
    with pytest.raises(ValueError, match="strid"):
        est.detect(refs, img, v["K"], bgr=True, strid=0.5)


def test_native_stubs_match_the_extension():
    """_native.pyi names the parameters the compiled extension takes."""
    import ast
    import inspect
    from mfos import _native
    tree = ast.parse((ROOT / "python/mfos/_native.pyi").read_text())
    checked = 0
    for node in tree.body:
        items = [(node.name, node, getattr(_native, node.name))] if isinstance(node, ast.FunctionDef) else []
        if isinstance(node, ast.ClassDef):
            cls = getattr(_native, node.name)
            items = [(f"{node.name}.{f.name}", f, cls if f.name == "__init__" else getattr(cls, f.name))
                     for f in node.body if isinstance(f, ast.FunctionDef) and not f.decorator_list]
        for name, fn, obj in items:
            stub = [a.arg for a in fn.args.args + fn.args.kwonlyargs if a.arg != "self"]
            try:
                real = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls", "$self", "$cls")]
            except (TypeError, ValueError):
                continue
            assert stub == real, f"{name}: stub {stub} vs extension {real}"
            checked += 1
    assert checked >= 8, f"only {checked} signatures could be checked"


def test_adapter_and_config(est):
    a = est.adapter
    assert a.kernels in ("fast", "portable") and a.backend and a.name
    assert est.config["img_size"] == est.img_size
    assert mfos.DEFAULTS["num_refs"] == 16 and not math.isnan(mfos.DEFAULTS["tau_min"])


def test_the_readme_example_runs_as_written():
    text = (ROOT / "README.md").read_text()
    code = text.split("## Python", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    assert len(code.strip().splitlines()) <= 12, "the README promises a short example"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    print("\nREADME example:", out.stdout.strip())
    assert out.stdout.startswith("R = ") and "deg" in out.stdout


CAPTURES = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "captures"


@pytest.mark.skipif(not CAPTURES.is_dir() and not os.environ.get("CI"), reason="no shared captures here")
def test_capture_import_equals_the_rust_example(tmp_path):
    """mfos.capture.import_ writes the same reference set as the capture example."""
    src = CAPTURES / "milk"
    ours = tmp_path / "py" / "refset.json"
    summary = mfos.capture.import_(src, ours, max_side=256, every=4)
    subprocess.run([str(example("capture")), "import", str(src), "--out", str(tmp_path / "rs" / "refset.json"),
                    "--max-side", "256", "--every", "4"], check=True, capture_output=True)
    a = json.loads(ours.read_text())
    b = json.loads((tmp_path / "rs" / "refset.json").read_text())
    assert a["proxy"] == b["proxy"]
    assert [(v["K"], v["R"], v["t"]) for v in a["views"]] == [(v["K"], v["R"], v["t"]) for v in b["views"]]
    assert len(a["views"]) == 32 and summary["box"]["source"].startswith("visual hull")
    assert summary["mask_coverage"]["min"] >= 0.995
    roles = [f["role"] for f in summary["frames"]]
    assert roles.count("query") == 11
    with pytest.raises(ValueError, match="--box"):
        mfos.capture.import_(src, tmp_path / "bad" / "r.json", box=[0, 0, 0, -1, 1, 1])
    with pytest.raises(FileNotFoundError):
        mfos.capture.import_(tmp_path / "missing", tmp_path / "r.json")
