"""Cross-view completion pretraining (pretrain.py): its parts and a smoke run."""

import json
from pathlib import Path

import numpy as np
import torch

import mfos_ref as ref
import pretrain as pt
import train

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "demo"
SHARED = ROOT.parent / "shared" / "data"


def tiny():
    cfg = ref.MfosConfig(**train.PRESETS["tiny"])
    model = ref.MFOS(cfg)
    ref.init_random_(model, seed=3)
    return cfg, model.eval()


def test_patchify_is_unpatchify_inverted():
    x = torch.randn(2, 3, 32, 32)
    t = pt.patchify(x, 8)
    assert t.shape == (2, 16, 192)
    assert torch.equal(ref.unpatchify(t, 8, 3), x)


@torch.no_grad()
def test_encoder_on_all_tokens_in_any_order_equals_encode_image():
    """Dropping or permuting tokens must not change what a token sees of its own
    position: every kept token carries its grid position through RoPE."""
    cfg, model = tiny()
    x = torch.randn(2, 3, cfg.img_size, cfg.img_size)
    perm = torch.stack([torch.randperm(cfg.num_tokens, generator=torch.Generator().manual_seed(i)) for i in range(2)])
    got = pt.encode_visible(model, x, perm)
    want = torch.gather(model.encode_image(x), 1, perm[..., None].expand(-1, -1, cfg.enc_embed_dim))
    assert (got - want).abs().max() < 1e-5


def test_random_keep_hides_the_rest():
    keep, hidden = pt.random_keep(3, 16, 0.75, torch.Generator().manual_seed(0))
    assert keep.shape == (3, 4) and hidden.sum(1).tolist() == [12, 12, 12]
    assert not hidden.gather(1, keep).any()


def test_warp_pairs_are_two_different_views_of_one_photo():
    rng = np.random.default_rng(0)
    photo = (rng.random((120, 160, 3)) * 255).astype(np.uint8)
    a, b = pt.WarpPairs([photo], 32, 1).pair()
    assert a.shape == b.shape == (3, 32, 32) and a.dtype == np.float32
    assert np.abs(a - b).mean() > 0.05


def test_smoke_pretraining_loss_decreases_and_fine_tune_starts_from_it(tmp_path):
    """60 tiny steps on view pairs of the demo object (plus warped real photos when the
    shared data is here): the held-out loss falls; train.py --init reads the result."""
    run = tmp_path / "xvc"
    args = ["--data", str(DEMO), "--run", str(run), "--model", "tiny", "--steps", "60", "--warmup", "5",
            "--lr", "2e-3", "--batch", "8", "--log-every", "10", "--val-every", "30", "--threads", "2"]
    if (SHARED / "backgrounds" / "bsds500").is_dir():
        args += ["--photos", str(SHARED), "--max-photos", "30"]
    assert pt.main(args) == 0
    rows = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    val = [r["val_loss"] for r in rows if "val_loss" in r]
    print("pretrain held-out losses:", [round(v, 4) for v in val])
    assert val[-1] < val[0] - 0.05, val
    assert (run / "pairs.png").stat().st_size > 0
    st = torch.load(run / "last.pt", weights_only=False)
    assert st["step"] == 60
    # Resume: 10 more steps.
    assert pt.main([a if a != "60" else "70" for a in args] + ["--resume"]) == 0
    assert torch.load(run / "last.pt", weights_only=False)["step"] == 70
    # The MFOS fine-tune starts from the pretrained encoder/decoder.
    ft = tmp_path / "ft"
    assert train.main(["--data", str(DEMO), "--run", str(ft), "--model", "tiny", "--steps", "3", "--warmup", "1",
                       "--batch", "1", "--val-every", "1000", "--stages", "[[0, 2, 2, 1.0, 0.0]]", "--no-progress",
                       "--threads", "2", "--init", str(run / "last.pt")]) == 0
    pre = torch.load(run / "last.pt", weights_only=False)["model"]
    after = torch.load(ft / "last.pt", weights_only=False)["model"]
    # Three small steps move the weights a little from the pretrained ones, not from a fresh init.
    d = (after["enc_blocks.0.attn.qkv.weight"] - pre["enc_blocks.0.attn.qkv.weight"]).abs().max()
    assert 0 < d < 0.05, d
