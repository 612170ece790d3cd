"""Training pipeline: inputs, batched forward == reference forward, smoke training."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import mfos_ref as ref
import train
import train_data as td

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "demo"
FIXTURE = ROOT / "tests" / "fixtures" / "train_inputs.safetensors"


def test_fixture_is_what_train_data_writes(tmp_path):
    """tests/train_inputs.rs compares this fixture with the Rust estimator's
    inputs; this checks the Python pipeline still writes exactly it."""
    out = tmp_path / "fx.safetensors"
    td.write_fixture(DEMO, out, n=64, views=((1, 0), (1, 17)))
    assert out.read_bytes() == FIXTURE.read_bytes(), "regenerate with train_data.write_fixture (see tests/train_inputs.rs)"


def test_crop_matches_cv2_warp_affine():
    """The numpy crop equals OpenCV's warpAffine up to interpolation rounding (SPEC 3)."""
    import cv2
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (50, 70, 3), dtype=np.uint8)
    for x0, y0, side, n in [(5.3, -4.2, 40.7, 32), (-10, 20, 60, 16), (0, 0, 70, 64)]:
        c = td.CropBox(x0, y0, side)
        s = n / side
        m = np.array([[s, 0, (0.5 - x0) * s - 0.5], [0, s, (0.5 - y0) * s - 0.5]])
        want = cv2.warpAffine(img, m, (n, n), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        got = td.crop_image(img, c, n)
        # Interior pixels (OpenCV blends the border band with the black fill differently).
        inner = (slice(2, -2), slice(2, -2))
        diff = np.abs(got.astype(int) - want.astype(int))[inner]
        assert diff.mean() < 0.05 and diff.max() <= 2, (x0, y0, side, n, diff.max())


def test_cuboid_pointmap_hits_the_box_surface():
    centre, size = np.array([0.01, -0.02, 0.03]), np.array([0.08, 0.05, 0.12])
    R = torch.linalg.matrix_exp(torch.tensor([[0, -0.3, 0.5], [0.3, 0, -0.2], [-0.5, 0.2, 0]],
                                             dtype=torch.float64)).numpy()
    t = np.array([0.0, 0.0, 0.4])
    k = (120.0, 120.0, 31.5, 31.5)
    pm, mask = td.cuboid_pointmap(k, R, t, centre, size, 64)
    assert 100 < mask.sum() < 64 * 64
    n = pm[:, mask].T.astype(np.float64)
    # On the surface: some coordinate is +-1, all within [-1, 1].
    assert np.all(np.abs(n) <= 1 + 1e-6)
    assert np.allclose(np.abs(n).max(axis=1), 1.0, atol=1e-5)
    # Reprojects onto its pixel.
    x = centre + n * size / 2
    pc = x @ R.T + t
    v, u = np.nonzero(mask)
    assert np.allclose(k[0] * pc[:, 0] / pc[:, 2] + k[2], u, atol=1e-4)
    assert np.allclose(k[1] * pc[:, 1] / pc[:, 2] + k[3], v, atol=1e-4)
    assert np.all(pm[:, ~mask] == 0)


def test_batched_training_forward_equals_reference_forward():
    """forward_train (B objects at once, queries packed) == MFOS.forward per object."""
    model = ref.init_random_(ref.MFOS(ref.tiny()), seed=5).double().eval().requires_grad_(False)
    g = torch.Generator().manual_seed(1)
    n = model.cfg.img_size
    b, q, k = 3, 2, 4
    qi = torch.randn(b, q, 3, n, n, generator=g, dtype=torch.float64)
    ri = torch.randn(b, k, 3, n, n, generator=g, dtype=torch.float64)
    rp = torch.rand(b, k, 3, n, n, generator=g, dtype=torch.float64) * 2 - 1
    raw, maps, _ = train.forward_train(model, qi, ri, rp, want_attn=True)
    worst = 0.0
    for i in range(b):
        out = model(qi[i], ri[i], rp[i])
        want = model.head.raw(out["decoder_out"])
        worst = max(worst, float((raw[i * q:(i + 1) * q] - want).abs().max()))
    print(f"max abs diff batched vs per-object forward: {worst:.3e}")
    assert worst < 1e-10
    s = model.cfg.num_tokens
    assert len(maps) == model.cfg.dec_depth and maps[0].shape == (b, q * s, k * s)
    assert torch.allclose(maps[0].sum(-1), torch.ones(b, q * s, dtype=torch.float64))


def test_sampler_batches_are_inference_inputs():
    objs = td.load_bop(DEMO, splits=("train",))
    sm = train.Sampler(objs, 32, seed=0)
    bt = sm.batch(2, 3, 2, p_copy=1.0, p_near=0.0)
    assert bt["q_img"].shape == (2, 2, 3, 32, 32) and bt["r_pm"].shape == (2, 3, 3, 32, 32)
    assert bt["q_mask"].dtype == bool and bt["q_mask"].any()
    # A reference of the batch is exactly the estimator-style reference input of some view.
    ov = objs[0]
    refs = {td.reference_input(ov, v, 32)[0].tobytes() for v in range(len(ov.images))}
    assert bt["r_img"][0, 0].tobytes() in refs


def test_query_crop_follows_crop_jitter():
    objs = td.load_bop(DEMO, splits=("train",))
    x, y, w, h = objs[0].bbox[0]
    # A fixed jitter gives exactly that crop: 1.5x the longer side, centred.
    c = train.Sampler(objs, 32, seed=0, jitter=(1.5, 1.5, 0.0))._query_crop(objs[0], 0)
    assert abs(c.side - 1.5 * max(w, h)) < 1e-9
    assert abs(c.x0 + 0.5 * c.side - (x + 0.5 * w)) < 1e-9 and abs(c.y0 + 0.5 * c.side - (y + 0.5 * h)) < 1e-9
    # A range: every side and shift inside it, and the draws spread over it.
    sm = train.Sampler(objs, 32, seed=1, jitter="1.0,1.6,0.15")
    sides, shifts = [], []
    for _ in range(400):
        c = sm._query_crop(objs[0], 0)
        sides.append(c.side / max(w, h))
        shifts.append((c.x0 + 0.5 * c.side - (x + 0.5 * w)) / c.side)
    assert 1.0 <= min(sides) < 1.05 and 1.55 < max(sides) <= 1.6
    assert -0.15 <= min(shifts) < -0.13 and 0.13 < max(shifts) <= 0.15
    assert train.Sampler(objs, 32, seed=0).jitter == train.CROP_JITTER == (1.1, 1.4, 0.08)


def test_zoom_in_crops_stay_inside_the_object():
    objs = td.load_bop(DEMO, splits=("train",))
    x, y, w, h = objs[0].bbox[0]
    lo, hi, sh = train.ZOOM_IN
    sm = train.Sampler(objs, 32, seed=2, p_zoom=1.0)
    sides = []
    for _ in range(400):
        c = sm._query_crop(objs[0], 0)
        side = c.side
        sides.append(side / max(w, h))
        cx, cy = c.x0 + 0.5 * side, c.y0 + 0.5 * side
        # The centre keeps the crop inside the box, up to the shift beyond it.
        for centre, a, ext in ((cx, x, w), (cy, y, h)):
            half = 0.5 * max(ext - side, 0.0)
            assert abs(centre - (a + 0.5 * ext)) <= half + sh * side + 1e-9
    assert lo <= min(sides) < lo + 0.02 and hi - 0.02 < max(sides) <= hi
    # Mixed with loose boxes: each kind gets its share of the draws.
    mix = train.Sampler(objs, 32, seed=3, p_loose=0.3, p_zoom=0.4)
    kinds = [mix._query_crop(objs[0], 0).side / max(w, h) for _ in range(2000)]
    small = np.mean([k <= hi for k in kinds])  # zoomed (the others are >= 1.02x)
    assert 0.36 < small < 0.44, small
    # Share 0 draws exactly the crops it drew before the option existed.
    a, b = train.Sampler(objs, 32, seed=4, p_loose=0.3), train.Sampler(objs, 32, seed=4, p_loose=0.3, p_zoom=0.0)
    for _ in range(50):
        assert a._query_crop(objs[0], 0) == b._query_crop(objs[0], 0)


@pytest.mark.parametrize("loose,zoom", [(0.6, 0.5), (0.0, -0.1), (0.0, 1.5)])
def test_zoom_in_rejects_bad_shares(loose, zoom):
    objs = td.load_bop(DEMO, splits=("train",))
    with pytest.raises(ValueError, match="zoom-in"):
        train.Sampler(objs, 32, seed=0, p_loose=loose, p_zoom=zoom)
    with pytest.raises(SystemExit):
        train.main(["--data", "x", "--run", "/tmp/unused", "--loose-box", str(loose), "--zoom-in", str(zoom)])


def test_negatives_show_another_object_with_no_target():
    a = td.load_bop(DEMO, splits=("train",))[0]
    # A second object whose views are black like the crop padding: its crops are
    # one value per channel, the demo object's have many.
    b = dataclasses.replace(a, obj_id=2, images=np.zeros_like(a.images))
    flat = lambda img: max(len(np.unique(img[c])) for c in range(3)) == 1
    sm = train.Sampler([a, b], 32, seed=1, p_neg=0.4)
    empty, slots = 0, 0
    for _ in range(12):
        bt = sm.batch(2, 3, 4, p_copy=0.0, p_near=0.0)
        for i in range(2):
            own_flat = flat(bt["r_img"][i, 0])  # the references show the batch item's object
            for j in range(4):
                slots += 1
                if bt["q_mask"][i, j].any():
                    assert flat(bt["q_img"][i, j]) == own_flat  # a positive shows its own object
                else:
                    empty += 1
                    assert not bt["q_pm"][i, j].any()
                    assert flat(bt["q_img"][i, j]) != own_flat  # a negative shows the other one
    assert 0.25 < empty / slots < 0.55, empty / slots
    # A folder repeated in the pool (FOLDER*N) is one object: never its own
    # negative, and a pool of one object has none to give, which is an error.
    bt = train.Sampler([a, a, b], 32, seed=0, p_neg=0.9).batch(6, 3, 2, p_copy=0.0, p_near=0.0)
    for i in range(6):
        own_flat = flat(bt["r_img"][i, 0])
        for j in range(2):
            if not bt["q_mask"][i, j].any():
                assert flat(bt["q_img"][i, j]) != own_flat
    with pytest.raises(ValueError, match=r"--negatives 0.9 needs at least two distinct objects in --data.*has 1 \(3 entries"):
        train.Sampler([a, a, a], 32, seed=0, p_neg=0.9)
    train.Sampler([a, a, a], 32, seed=0, p_neg=0.0)  # no negatives asked: one object is fine
    # Share 0 builds exactly the batches of before the option.
    x = train.Sampler([a, b], 32, seed=5).batch(2, 3, 2, 0.5, 0.2)
    y = train.Sampler([a, b], 32, seed=5, p_neg=0.0).batch(2, 3, 2, 0.5, 0.2)
    assert all(np.array_equal(x[key], y[key]) for key in x)


@pytest.mark.parametrize("bad", ["1.0", "-0.1"])
def test_negatives_rejects_bad_shares(bad):
    objs = td.load_bop(DEMO, splits=("train",))
    with pytest.raises(ValueError, match="negatives"):
        train.Sampler(objs, 32, seed=0, p_neg=float(bad))
    with pytest.raises(SystemExit):
        train.main(["--data", "x", "--run", "/tmp/unused", "--negatives", bad])


@pytest.mark.parametrize("bad", ["1.4,1.1,0.1", "1,2", "a,b,c", "1,2,0.6", "0,1,0"])
def test_crop_jitter_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="crop-jitter"):
        train.parse_jitter(bad)
    with pytest.raises(SystemExit):
        train.main(["--data", "x", "--run", "/tmp/unused", "--crop-jitter", bad])


def test_load_model_reads_a_run_and_its_f16_export(tmp_path):
    cfg = ref.MfosConfig(**train.PRESETS["tiny"])
    torch.manual_seed(3)
    m = ref.MFOS(cfg)
    torch.save({"config": cfg.to_dict(), "model": m.state_dict()}, tmp_path / "run.pt")
    train.export_f16(m, tmp_path / "run.safetensors")
    a, b = train.load_model(str(tmp_path / "run.pt")), train.load_model(str(tmp_path / "run.safetensors"))
    assert a.cfg == b.cfg == cfg and not a.training and not b.training
    for k, v in m.state_dict().items():
        assert torch.equal(a.state_dict()[k], v), k
        assert torch.allclose(b.state_dict()[k].float(), v.float(), atol=2e-3, rtol=2e-3), k


def test_nearest_ref_rotation_undoes_a_roll():
    base = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))[0]
    base *= np.sign(np.linalg.det(base))
    a = math.radians(40)
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    assert train.rot_err_deg(train.nearest_ref_rotation(base, rz @ base), rz @ base) < 1e-6


def smoke_args(data, run, save_every):
    """60 steps of the tiny config, 2 objects a step, K = 2 with the query's own view."""
    return ["--data", str(data), "--run", str(run), "--model", "tiny", "--steps", "60", "--warmup", "5",
            "--lr", "2e-3", "--batch", "2", "--log-every", "10", "--save-every", str(save_every), "--val-every", "1000",
            "--stages", "[[0, 2, 2, 1.0, 0.0]]", "--no-progress", "--threads", "2", "--seed", "1"]


def smoke_losses(args, run, label):
    """Run train.py with `args`; the logged losses."""
    assert train.main(args) == 0
    rows = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in rows if "loss" in r]
    print(f"{label} losses:", [round(x, 3) for x in losses])
    return losses


def test_negatives_on_a_one_object_pool_is_a_clear_error(tmp_path, capsys):
    """The demo folder holds one object: `--negatives` stops before training, naming both options."""
    run = tmp_path / "run"
    with pytest.raises(SystemExit):
        train.main(smoke_args(DEMO, run, save_every=30) + ["--negatives", "0.2"])
    err = capsys.readouterr().err
    assert "--negatives 0.2 needs at least two distinct objects in --data" in err, err
    assert not (run / "last.pt").exists()


def test_smoke_training_loss_decreases(tmp_path):
    """A few dozen steps of the tiny config on the demo object: the loss falls,
    and the run resumes from its state and exports weights convert.py accepts."""
    run = tmp_path / "run"
    args = smoke_args(DEMO, run, save_every=30)
    losses = smoke_losses(args, run, "smoke")
    assert len(losses) == 6
    assert np.mean(losses[-2:]) < losses[0] - 0.1, losses
    st = torch.load(run / "last.pt", weights_only=False)
    assert st["step"] == 60
    # Resume for 10 more steps.
    assert train.main([a if a != "60" else "70" for a in args] + ["--resume"]) == 0
    assert torch.load(run / "last.pt", weights_only=False)["step"] == 70
    model = ref.MFOS(ref.MfosConfig.from_dict(st["config"]))
    model.load_state_dict(st["model"])
    train.export_f16(model, tmp_path / "w.safetensors")
    from safetensors.numpy import load_file
    w = load_file(tmp_path / "w.safetensors")
    assert w["head.weight"].dtype == np.float16


SHARED = ROOT.parent / "shared" / "data"


@pytest.mark.skipif(not (SHARED / "backgrounds" / "bsds500").is_dir() and not __import__("os").environ.get("CI"),
                    reason="no ../shared/data here")
@pytest.mark.parametrize("style", ["photo", "scan"])
def test_smoke_training_on_the_photo_styles_loss_decreases(tmp_path, style):
    """The photo style (real photo textures and backgrounds, camera defects) and the scan style
    (the YCB scans with their photo atlases) as training sources: rendered by the Rust synth
    example, read by train_data, a few dozen tiny steps: the loss falls."""
    import subprocess
    data = tmp_path / style
    subprocess.run(["cargo", "run", "-q", "--release", "--example", "synth", "--", "--style", style, "--out",
                    str(data), "--seed", "3", "--objects", "2", "--views", "12", "--refs", "12", "--size", "64",
                    "--min-fill", "0.45", "--max-fill", "0.85", "--quiet", "--photo-data", str(SHARED)],
                   cwd=ROOT, check=True, timeout=3000)  # a fresh clone compiles the release build here
    objs = td.load_bop(data, splits=("train",))
    assert len(objs) == 2 and len(objs[0].images) == 12
    # Its training inputs, for tests/train_inputs.rs (the input-equality guarantee for this source).
    import shutil
    pair = ROOT / "target" / "train_inputs" / style
    shutil.rmtree(pair, ignore_errors=True)
    shutil.copytree(data, pair / "bop")
    td.write_fixture(pair / "bop", pair / "fixture.safetensors", n=64, views=((1, 0), (2, 7)), with_images=True)
    run = tmp_path / "run"
    losses = smoke_losses(smoke_args(data, run, save_every=1000), run, f"{style} smoke")
    assert np.mean(losses[-2:]) < losses[0] - 0.1, losses
