"""make_goldens.py is deterministic, follows the file contract, and the
committed goldens are what it produces."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import make_goldens
import mfos_ref as ref
import st_io

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "tests" / "golden"
FILES = ("kernels.safetensors", "tiny.safetensors", "tiny_io.safetensors")

KERNEL_TENSORS = {
    "linear": ({"x", "w", "b", "y"}, {"gelu", "residual"}),
    "layernorm": ({"x", "w", "b", "y"}, {"eps"}),
    "attention": ({"q", "k", "v", "qpos", "kpos", "out"}, {"heads", "rope_q", "rope_k", "rope_freq"}),
    "rope": ({"x", "pos", "y"}, {"heads", "rope_freq"}),
    "patch_embed": ({"img", "w", "b", "out"}, {"patch"}),
    "unpatchify": ({"tokens", "out"}, {"patch", "channels"}),
    "add": ({"a", "b", "out"}, set()),
}


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    dirs = []
    for i in range(2):
        d = tmp_path_factory.mktemp(f"gold{i}")
        make_goldens.main(["--out-dir", str(d)])
        dirs.append(d)
    return dirs


def test_deterministic_bytes(generated):
    a, b = generated
    for name in FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_committed_goldens_up_to_date(generated):
    for name in FILES:
        assert (COMMITTED / name).exists(), f"{name} not committed"
        assert (COMMITTED / name).read_bytes() == (generated[0] / name).read_bytes(), \
            f"tests/golden/{name} is stale: rerun weights_convert/make_goldens.py"


def test_kernel_file_contract(generated):
    path = generated[0] / "kernels.safetensors"
    assert path.stat().st_size < 3_000_000
    tensors, meta = st_io.load_file(path)
    cases = json.loads(meta["cases"])
    seen = set()
    for case in cases:
        name, kernel, params = case["name"], case["kernel"], case["params"]
        names, param_keys = KERNEL_TENSORS[kernel]
        if kernel == "linear" and params["residual"]:
            names = names | {"res"}
        assert set(params) == param_keys, name
        present = {k[len(name) + 1:] for k in tensors if k.startswith(name + ".")}
        assert present == names, name
        for t in names:
            arr = tensors[f"{name}.{t}"]
            assert arr.dtype == (np.int32 if t in ("qpos", "kpos", "pos") else np.float32)
        seen.add(kernel)
        seen |= {k for k in names}
    assert seen >= set(KERNEL_TENSORS)
    # every tensor belongs to a case
    assert sum(len(KERNEL_TENSORS[c["kernel"]][0]) + (c["params"].get("residual") is True)
               for c in cases) == len(tensors)


def test_kernel_shapes_are_awkward(generated):
    tensors, meta = st_io.load_file(generated[0] / "kernels.safetensors")
    cases = {c["name"]: c for c in json.loads(meta["cases"])}
    assert tensors["linear_awkward.x"].shape == (37, 33) and tensors["linear_awkward.w"].shape == (65, 33)
    assert tensors["attention_single_token.q"].shape[1] == 1
    assert tensors["attention_mem_3136.k"].shape[1] == 3136
    assert tensors["attention_heads12_hd64.q"].shape[-1] == 768
    assert cases["attention_heads12_hd64"]["params"]["heads"] == 12
    assert tensors["attention_self_196.q"].shape[1] == 196


def test_model_goldens_match_reference(generated):
    weights, meta = st_io.load_file(generated[0] / "tiny.safetensors")
    assert meta["format"] == "pt" and meta["mfos_format_version"] == "1"
    cfg = ref.MfosConfig.from_json(meta["mfos_config"])
    assert cfg == ref.tiny()
    io, _ = st_io.load_file(generated[0] / "tiny_io.safetensors")
    assert io["query_images"].shape == (2, 3, 32, 32)
    assert io["ref_images"].shape == (3, 3, 32, 32)
    pm = io["ref_pointmaps"]
    assert pm.shape == (3, 3, 32, 32) and pm.min() >= -1 and pm.max() <= 1
    outside = (pm == 0).all(axis=1)
    assert 0.2 < outside.mean() < 0.9
    model = ref.MFOS(cfg)
    model.load_state_dict({k: torch.from_numpy(v) for k, v in weights.items()})
    with torch.no_grad():
        out = model(*(torch.from_numpy(io[n]) for n in ("query_images", "ref_images", "ref_pointmaps")))
    for k, v in out.items():
        assert io[k].dtype == np.float32
        np.testing.assert_allclose(v.numpy(), io[k], rtol=1e-4, atol=1e-4, err_msg=k)
