"""weights_convert/average.py: the average of two runs is the element-wise mean."""

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

import average
import mfos_ref as ref
import train


def test_average_of_two_runs_is_the_mean(tmp_path):
    cfg = ref.MfosConfig(**train.PRESETS["tiny"])
    states = []
    for seed in (1, 2):
        torch.manual_seed(seed)
        m = ref.MFOS(cfg)
        torch.save({"config": cfg.to_dict(), "model": m.state_dict()}, tmp_path / f"run{seed}.pt")
        states.append(m.state_dict())
    out = tmp_path / "avg.safetensors"
    assert average.main([str(tmp_path / "run1.pt"), str(tmp_path / "run2.pt"), str(out)]) == 0
    got = load_file(out)
    names = [k for k, v in states[0].items() if v.dim() == 2 and k in got]
    assert names, sorted(got)[:5]
    for name in names[:3]:
        want = (0.5 * (states[0][name] + states[1][name])).numpy()
        assert np.allclose(got[name].astype(np.float32), want, atol=1e-3, rtol=1e-3), name
        assert not np.allclose(want, states[0][name].numpy()), "the runs differ"


def test_average_takes_a_converted_safetensors(tmp_path):
    """The shipped file exists only as f16 safetensors: it averages with a run's .pt."""
    cfg = ref.MfosConfig(**train.PRESETS["tiny"])
    torch.manual_seed(1)
    a = ref.MFOS(cfg)
    train.export_f16(a, tmp_path / "a.safetensors")
    torch.manual_seed(2)
    b = ref.MFOS(cfg)
    torch.save({"config": cfg.to_dict(), "model": b.state_dict()}, tmp_path / "b.pt")
    out = tmp_path / "avg.safetensors"
    assert average.main([str(tmp_path / "a.safetensors"), str(tmp_path / "b.pt"), str(out),
                         "--weights", "0.25", "0.75"]) == 0
    got = load_file(out)
    name = next(k for k, v in b.state_dict().items() if v.dim() == 2 and k in got)
    want = (0.25 * a.state_dict()[name].half().float() + 0.75 * b.state_dict()[name]).numpy()
    assert np.allclose(got[name].astype(np.float32), want, atol=2e-3, rtol=2e-3), name
    assert not np.allclose(want, b.state_dict()[name].numpy(), atol=2e-3)


def test_average_refuses_a_safetensors_without_config(tmp_path):
    from safetensors.numpy import save_file
    save_file({"w": np.zeros(2, np.float32)}, str(tmp_path / "x.safetensors"))
    with pytest.raises(SystemExit, match="not a full MFOS checkpoint"):
        average.load_state(str(tmp_path / "x.safetensors"))
