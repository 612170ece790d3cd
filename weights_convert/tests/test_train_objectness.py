"""train_objectness.py: the detector's grid, the fit, and the written checkpoint."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import mfos_ref as ref
import train
import train_objectness as to

ROOT = Path(__file__).resolve().parents[2]


def test_grid_is_the_detectors():
    # detect.rs documents 78 candidates on a square image and 103 on 4:3.
    assert len(to.candidate_boxes(384, 384)) == 78
    boxes = to.candidate_boxes(640, 480)
    assert len(boxes) == 103
    for x, y, w, h in boxes:
        assert w == h
        side = 1.2 * w  # the estimator's crop stays in the image
        assert x + w / 2 - side / 2 > -1e-9 and x + w / 2 + side / 2 < 640 + 1e-9
        assert y + h / 2 - side / 2 > -1e-9 and y + h / 2 + side / 2 < 480 + 1e-9


def test_fit_separates_and_folds_the_standardization():
    rng = np.random.default_rng(0)
    y = rng.random(20000) < 0.1
    z = rng.normal(0, 1, (20000, 8)) * np.array([5, 1, 1, 1, 1, 1, 1, 0.01]) + np.array([100, 0, 0, 0, 0, 0, 0, 3])
    z[:, 1] += 2.5 * y  # only dimension 1 tells the classes apart
    w, b = to.fit(z, y.astype(np.float64))
    logits = z @ w + b  # acts on the raw features: mean 100, scale 5 folded in
    assert to.auc(logits, y) > 0.95
    assert np.argmax(np.abs(w * z.std(0))) == 1
    p = 1 / (1 + np.exp(-logits))
    assert 0.05 < p.mean() < 0.5
    with pytest.raises(SystemExit, match="one class"):
        to.fit(z, np.zeros(len(z)))


def test_writes_the_head_into_a_copy_of_the_checkpoint(tmp_path, capsys):
    cfg = ref.tiny().replace(objectness=False)
    model = ref.init_random_(ref.MFOS(cfg), seed=2).eval()
    src = tmp_path / "w.safetensors"
    train.export_f16(model, src)
    out = tmp_path / "w_obj.safetensors"
    cache = tmp_path / "demo.npz"
    argv = [str(src), str(ROOT / "demo"), "--out", str(out), "--max-queries", "2", "--cache", str(cache),
            "--check", str(ROOT / "demo"), "--probe-mlp", "4:1"]
    assert to.main(argv) == 0
    log = capsys.readouterr().out
    assert "fit: " in log and "check " in log and "objectness peak on the object in" in log
    assert "MLP probe (hidden 4, 1 epochs): token AUC" in log, log
    d = np.load(cache)
    s = cfg.num_tokens
    assert d["z"].shape == (2 * len(to.candidate_boxes(128, 128)), s, cfg.dec_embed_dim)  # demo images: 128 px
    assert d["lab"].min() >= 0 and d["lab"].max() <= 1 and (d["lab"] > 0.5).any()

    from safetensors import safe_open
    from safetensors.numpy import load_file
    a, b = load_file(src), load_file(out)
    assert set(b) == set(a) | {"objectness.weight", "objectness.bias"}
    assert all(np.array_equal(a[k], b[k]) for k in a)  # the network is untouched
    assert b["objectness.weight"].shape == (1, cfg.dec_embed_dim) and b["objectness.weight"].dtype == np.float16
    with safe_open(str(out), framework="np") as f:
        assert json.loads(f.metadata()["mfos_config"])["objectness"] is True
    # The written head gives the fitted logits on the cached decoder outputs.
    m = train.load_model(str(out))
    assert m.objectness is not None
    with torch.no_grad():
        z = torch.from_numpy(d["z"][:3].astype(np.float32))
        got = m.objectness(z)[..., 0].numpy()
    w = b["objectness.weight"].astype(np.float64)[0]
    want = d["z"][:3].astype(np.float64) @ w + float(b["objectness.bias"][0])
    np.testing.assert_allclose(got, want, atol=1e-3)
    # Running it again reads the cache instead of the images.
    assert to.main(argv) == 0
    assert "from " + str(cache) in capsys.readouterr().out


def test_refuses_other_files(tmp_path):
    with pytest.raises(SystemExit):
        to.main([str(tmp_path / "w.pt"), str(ROOT / "demo"), "--out", str(tmp_path / "o.safetensors")])


def test_mlp_probe_separates_what_the_linear_head_cannot():
    # The label is the XOR of two features' signs: no linear score ranks it.
    rng = np.random.default_rng(1)
    z = rng.normal(0, 1, (20000, 6))
    y = (z[:, 0] > 0) ^ (z[:, 1] > 0)
    w, b = to.fit(z, y.astype(np.float64))
    lin = to.auc(z @ w + b, y)
    mlp = to.fit_mlp(z, y.astype(np.float64), hidden=16, epochs=8, batch=512)
    p = mlp(z.reshape(100, 200, 6))  # token grids in, probabilities of the same shape out
    assert p.shape == (100, 200) and 0 < p.min() and p.max() < 1
    a = to.auc(p.reshape(-1), y)
    assert lin < 0.6 and a > 0.9, (lin, a)


def test_probe_spec_names_the_bad_value():
    assert to._probe_spec("64:6") == (64, 6)
    for bad in ("64", "0:3", "a:b"):
        with pytest.raises(Exception, match="HIDDEN:EPOCHS"):
            to._probe_spec(bad)


def test_rerank_is_the_detectors_first_stage(tmp_path):
    def c(x, iou, tgt, kept):
        return {"refined": False, "bbox": [x, 0.0, 10.0, 10.0], "iou": iou, "target_iou": tgt,
                "features": {"kept": kept, "inliers": 1.0, "objectness": 0.5}}
    # Side by side: a distractor (0) scores 0.5 by kept x inliers, the object (2) 0.3.
    grid = [c(0.0, 0.0, 0.0, 0.5), c(20.0, 0.0, 0.0, 0.0), c(40.0, 0.8, 0.6, 0.3), c(42.0, 0.6, 0.7, 0.3)]
    grids = [(grid, np.arange(4))]
    assert to.rerank(grids, np.full(4, 0.5), refine=1) == (0, 0, 0)
    assert to.rerank(grids, np.full(4, 0.5), refine=2) == (0, 1, 1)  # the zero score is never refined
    assert to.rerank(grids, np.array([0.1, 0.5, 0.9, 0.9]), refine=1) == (1, 1, 1)
    # The box objectness is the mean over the tokens inside the crop's box (the central 1/1.2).
    p = np.zeros((1, 64))
    p[0, 27] = 1.0  # row 3, column 3 of 8: inside; the 6x6 centre holds 36 tokens
    p[0, 0] = 1.0  # a corner: outside
    assert to.box_objectness(p)[0] == pytest.approx(1 / 36)
    # A report whose grid is not the decoder outputs' is refused, naming the image.
    (tmp_path / "test" / "000001").mkdir(parents=True)
    (tmp_path / "test" / "000001" / "scene_gt.json").write_text(json.dumps({"0": []}))
    rep = tmp_path / "r.json"
    rep.write_text(json.dumps({"records": [{"scene_id": 1, "im_id": 0, "candidates": grid}]}))
    d = {"q": np.zeros(4, int), "box": np.array([g["bbox"] for g in grid])}
    assert len(to._grid_records(tmp_path, [rep], d)) == 1
    d["box"][3, 0] += 5
    with pytest.raises(SystemExit, match="scene 1 image 0"):
        to._grid_records(tmp_path, [rep], d)
