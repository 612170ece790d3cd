"""convert.py: reference checkpoints, CroCo-style checkpoints, f16, refusals."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import convert
import mfos_ref as ref
import st_io

HERE = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def tiny_sd():
    return ref.init_random_(ref.MFOS(ref.tiny()), seed=5).state_dict()


def _quiet(*a, **k):
    pass


def test_reference_checkpoint_with_config(tmp_path, tiny_sd):
    src, dst = tmp_path / "m.pth", tmp_path / "m.safetensors"
    torch.save({"model": tiny_sd, "config": ref.tiny().to_dict()}, src)
    rep = convert.convert(src, dst, log=_quiet)
    assert rep["layout"] == "mfos" and rep["contents"] == "full" and rep["absent"] == []
    tensors, meta = st_io.load_file(dst)
    assert meta["format"] == "pt" and meta["mfos_format_version"] == "1"
    assert meta["mfos_contents"] == "full"
    assert ref.MfosConfig.from_json(meta["mfos_config"]) == ref.tiny()
    assert set(tensors) == set(tiny_sd)
    for k, v in tiny_sd.items():
        assert tensors[k].dtype == np.float32
        np.testing.assert_array_equal(tensors[k], v.numpy())


def test_bare_state_dict_needs_heads(tmp_path, tiny_sd):
    src, dst = tmp_path / "m.pth", tmp_path / "m.safetensors"
    torch.save(tiny_sd, src)
    with pytest.raises(convert.ConversionError) as err:
        convert.convert(src, dst, log=_quiet)
    msg = str(err.value)
    assert "enc_num_heads" in msg and "dec_num_heads" in msg and "img_size" in msg
    assert "--config" in msg
    # shapes give the rest
    rep = convert.convert(src, dst, config={"img_size": 32, "enc_num_heads": 2, "dec_num_heads": 2},
                          log=_quiet)
    assert ref.MfosConfig.from_dict(rep["config"]) == ref.tiny()
    assert rep["config_source"]["enc_depth"] == "shapes"


def test_mismatched_config_reports_by_name(tmp_path, tiny_sd):
    src = tmp_path / "m.pth"
    sd = dict(tiny_sd)
    sd["dec_norm.weight"] = torch.ones(47)
    del sd["head.bias"]
    sd["extra.weight"] = torch.ones(1)
    torch.save({"model": sd, "config": ref.tiny().to_dict()}, src)
    with pytest.raises(convert.ConversionError) as err:
        convert.convert(src, tmp_path / "o.safetensors", log=_quiet)
    msg = str(err.value)
    assert "head.bias" in msg and "extra.weight" in msg and "dec_norm.weight" in msg


def _croco_ckpt(tiny_sd, **kwargs):
    cfg = ref.tiny()
    model = {k: v for k, v in tiny_sd.items() if k.startswith(convert.SHARED_PREFIXES)}
    model["mask_token"] = torch.zeros(1, 1, cfg.dec_embed_dim)
    model["prediction_head.weight"] = torch.zeros(cfg.patch_size ** 2 * 3, cfg.dec_embed_dim)
    model["prediction_head.bias"] = torch.zeros(cfg.patch_size ** 2 * 3)
    kw = dict(img_size=32, patch_size=8, enc_embed_dim=32, enc_depth=2, enc_num_heads=2,
              dec_embed_dim=48, dec_depth=2, dec_num_heads=2, mlp_ratio=4, pos_embed="RoPE100")
    kw.update(kwargs)
    return {"model": model, "croco_kwargs": kw}


def test_croco_checkpoint(tmp_path, tiny_sd):
    src, dst = tmp_path / "croco.pth", tmp_path / "init.safetensors"
    torch.save(_croco_ckpt(tiny_sd), src)
    rep = convert.convert(src, dst, config={"pose_dec_depth": 1}, log=_quiet)
    assert rep["layout"] == "croco" and rep["contents"] == "croco_init"
    assert rep["dropped"] == ["mask_token", "prediction_head.bias", "prediction_head.weight"]
    tensors, meta = st_io.load_file(dst)
    assert meta["mfos_contents"] == "croco_init"
    cfg = ref.MfosConfig.from_json(meta["mfos_config"])
    assert cfg == ref.tiny().replace(objectness=False)  # a CroCo release has no objectness head
    absent = json.loads(meta["mfos_absent"])
    assert absent == rep["absent"]
    assert {k.split(".")[0] for k in absent} == {"pose_embed", "pose_blocks", "pose_norm",
                                                 "pose_dec_blocks", "pose_dec_norm", "head"}
    assert set(tensors) | set(absent) == set(ref.expected_shapes(cfg))
    assert "mask_token" not in tensors
    np.testing.assert_array_equal(tensors["dec_blocks.1.cross_attn.projk.weight"],
                                  tiny_sd["dec_blocks.1.cross_attn.projk.weight"].numpy())


def test_croco_img_size_tuple_and_rope_freq(tmp_path, tiny_sd):
    src = tmp_path / "croco.pth"
    torch.save(_croco_ckpt(tiny_sd, img_size=(32, 32), pos_embed="RoPE10"), src)
    rep = convert.convert(src, tmp_path / "o.safetensors", log=_quiet)
    assert rep["config"]["img_size"] == 32 and rep["config"]["rope_freq"] == 10.0
    assert rep["config"]["pose_dec_depth"] == 4       # SPEC base default


def test_croco_cosine_refused(tmp_path, tiny_sd):
    src = tmp_path / "croco.pth"
    torch.save(_croco_ckpt(tiny_sd, pos_embed="cosine"), src)
    with pytest.raises(convert.ConversionError, match="not RoPE"):
        convert.convert(src, tmp_path / "o.safetensors", log=_quiet)


def test_f16(tmp_path, tiny_sd):
    src, dst = tmp_path / "m.pth", tmp_path / "m16.safetensors"
    torch.save({"model": tiny_sd, "config": ref.tiny().to_dict()}, src)
    rep = convert.convert(src, dst, f16=True, log=_quiet)
    assert rep["dtype"] == "float16"
    tensors, _ = st_io.load_file(dst)
    for k, v in tiny_sd.items():
        assert tensors[k].dtype == np.float16
        np.testing.assert_allclose(tensors[k].astype(np.float32), v.numpy(), rtol=1e-3, atol=1e-4)


@pytest.mark.parametrize("obj", [
    {"foo.weight": torch.ones(2)},
    {"model": {"encoder.layer.0.weight": torch.ones(2)}},
    {"optimizer": {"lr": 0.1}},
    [torch.ones(2)],
])
def test_unknown_layout_refused(tmp_path, obj):
    src = tmp_path / "x.pth"
    torch.save(obj, src)
    with pytest.raises(convert.ConversionError, match="unknown checkpoint layout"):
        convert.convert(src, tmp_path / "o.safetensors", log=_quiet)
    assert not (tmp_path / "o.safetensors").exists()


def test_cli(tmp_path, tiny_sd):
    src, dst = tmp_path / "m.pth", tmp_path / "m.safetensors"
    torch.save(tiny_sd, src)
    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(json.dumps({"img_size": 32, "enc_num_heads": 2, "dec_num_heads": 2}))
    run = subprocess.run([sys.executable, str(HERE / "convert.py"), str(src), str(dst),
                          "--config", str(cfg_file), "--f16"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "MFOS reference checkpoint" in run.stdout and "float16" in run.stdout
    bad = tmp_path / "bad.pth"
    torch.save({"w": torch.ones(1)}, bad)
    run = subprocess.run([sys.executable, str(HERE / "convert.py"), str(bad), str(dst)],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "unknown checkpoint layout" in run.stderr
