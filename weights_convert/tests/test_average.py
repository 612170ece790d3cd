"""weights_convert/average.py: the average of two runs is the element-wise mean."""

import numpy as np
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
