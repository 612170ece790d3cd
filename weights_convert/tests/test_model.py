"""Shapes, cached/packed decode == paper decode, head layout."""

import pytest
import torch

import mfos_ref as ref


@pytest.fixture(scope="module")
def tiny_model():
    return ref.init_random_(ref.MFOS(ref.tiny()), seed=3).double().eval()


def _inputs(cfg, nq, k, seed=0):
    g = torch.Generator().manual_seed(seed)
    n = cfg.img_size
    return (torch.randn(nq, 3, n, n, generator=g, dtype=torch.float64),
            torch.randn(k, 3, n, n, generator=g, dtype=torch.float64),
            torch.rand(k, 3, n, n, generator=g, dtype=torch.float64) * 2 - 1)


def test_config_presets_and_json():
    for cfg in (ref.base(), ref.tiny(), ref.base_width()):
        assert ref.MfosConfig.from_json(cfg.to_json()) == cfg
    assert ref.tiny().grid == 4 and ref.base().num_tokens == 196
    d = ref.base().to_dict()
    assert list(d) == ["img_size", "patch_size", "enc_embed_dim", "enc_depth", "enc_num_heads",
                       "pose_depth", "pose_dec_depth", "dec_embed_dim", "dec_depth",
                       "dec_num_heads", "mlp_ratio", "rope_freq", "norm_eps", "conf_mode"]
    assert d["mlp_ratio"] == 4 and isinstance(d["mlp_ratio"], int)
    with pytest.raises(ValueError):
        ref.MfosConfig(enc_embed_dim=36, enc_num_heads=2)   # head_dim 18 not % 4
    with pytest.raises(ValueError):
        ref.MfosConfig.from_dict({"img_size": 224, "bogus": 1})


def test_state_dict_keys():
    keys = set(ref.MFOS(ref.tiny()).state_dict())
    for k in ("patch_embed.proj.weight", "enc_blocks.1.attn.qkv.weight", "enc_norm.bias",
              "pose_embed.proj.bias", "pose_blocks.0.mlp.fc2.weight", "pose_norm.weight",
              "pose_dec_blocks.0.norm_y.weight", "pose_dec_blocks.0.cross_attn.projk.bias",
              "pose_dec_norm.weight", "decoder_embed.weight", "dec_blocks.1.norm3.weight",
              "dec_blocks.0.cross_attn.proj.weight", "dec_norm.bias", "head.weight", "head.bias",
              "objectness.weight", "objectness.bias"):
        assert k in keys, k
    assert not any("rope" in k for k in keys)


def test_forward_shapes(tiny_model):
    cfg = tiny_model.cfg
    with torch.no_grad():
        out = tiny_model(*_inputs(cfg, 2, 3))
    s, e, d, n = cfg.num_tokens, cfg.enc_embed_dim, cfg.dec_embed_dim, cfg.img_size
    expect = {"query_features": (2, s, e), "ref_features": (3, s, e), "pose_tokens": (3, s, e),
              "ref_augmented": (3, s, e), "decoder_out": (2, s, d),
              "coords": (2, 3, n, n), "conf": (2, 1, n, n), "objectness": (2, s)}
    assert {k: tuple(v.shape) for k, v in out.items()} == expect
    # Without the head the forward has no objectness tap.
    plain = ref.MFOS(cfg.replace(objectness=False)).double().eval()
    with torch.no_grad():
        assert "objectness" not in plain(*_inputs(cfg, 1, 1))
    assert (out["conf"] > 0).all()


@pytest.mark.parametrize("nq,k", [(1, 1), (3, 2), (2, 5)])
def test_cached_packed_decode_equals_paper(tiny_model, nq, k):
    cfg = tiny_model.cfg
    g = torch.Generator().manual_seed(nq * 10 + k)
    fq = torch.randn(nq, cfg.num_tokens, cfg.enc_embed_dim, generator=g, dtype=torch.float64)
    fr = torch.randn(k, cfg.num_tokens, cfg.enc_embed_dim, generator=g, dtype=torch.float64)
    with torch.no_grad():
        z_paper = tiny_model.decode(fq, fr)
        cache = tiny_model.build_memory_cache(fr)
        z_cached = tiny_model.decode_cached(fq, cache)
        # decoding queries one at a time gives the same rows as the batch
        z_single = torch.cat([tiny_model.decode_cached(fq[i:i + 1], cache) for i in range(nq)])
    torch.testing.assert_close(z_cached, z_paper, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(z_single, z_paper, rtol=1e-12, atol=1e-12)
    assert cache.kv[0][0].shape == (1, cfg.dec_num_heads, k * cfg.num_tokens,
                                    cfg.dec_embed_dim // cfg.dec_num_heads)


def test_cached_decode_float32_close():
    model = ref.init_random_(ref.MFOS(ref.tiny()), seed=1).eval()
    fq, fr = torch.randn(2, 16, 32), torch.randn(4, 16, 32)
    with torch.no_grad():
        torch.testing.assert_close(model.decode_cached(fq, model.build_memory_cache(fr)),
                                   model.decode(fq, fr), rtol=1e-5, atol=1e-5)


def test_memory_is_order_equivariant(tiny_model):
    # Memory positions are per-reference grids, so the references are a set:
    # permuting them must not change the decoder output.
    cfg = tiny_model.cfg
    fq = torch.randn(1, cfg.num_tokens, cfg.enc_embed_dim, dtype=torch.float64)
    fr = torch.randn(3, cfg.num_tokens, cfg.enc_embed_dim, dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(tiny_model.decode(fq, fr), tiny_model.decode(fq, fr[[2, 0, 1]]))


def test_head_unpatchify_layout():
    cfg = ref.tiny()
    p, g = cfg.patch_size, cfg.grid
    model = ref.MFOS(cfg)
    # A head that copies a one-hot token back out: token t = (gy, gx), entry
    # (r*p + q)*4 + c must land at [c, gy*p + r, gx*p + q].
    tokens = torch.zeros(1, g * g, p * p * 4)
    gy, gx, r, q, c = 2, 1, 5, 3, 2
    tokens[0, gy * g + gx, (r * p + q) * 4 + c] = 7.0
    out = ref.unpatchify(tokens, p, 4)
    assert out[0, c, gy * p + r, gx * p + q] == 7.0 and out.abs().sum() == 7.0
    # conf modes
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias.fill_(0.5)
        z = torch.zeros(1, g * g, cfg.dec_embed_dim)
        coords, conf = model.head(z)
        assert torch.allclose(conf, torch.exp(torch.tensor(0.5)))
        model.head.conf_mode = "1+exp"
        assert torch.allclose(model.head(z)[1], 1 + torch.exp(torch.tensor(0.5)))
    assert coords.shape == (1, 3, cfg.img_size, cfg.img_size)


def test_patch_embed_token_order():
    pe = ref.PatchEmbed(3, 4, 8)
    with torch.no_grad():
        pe.proj.weight.zero_()
        pe.proj.weight[0, 0] = 1.0 / 64   # channel 0 mean of the patch
        pe.proj.bias.zero_()
    img = torch.zeros(1, 3, 32, 32)
    img[0, 0, 8:16, 24:32] = 1.0          # patch at (y=1, x=3) -> token 1*4 + 3
    tok = pe(img)
    assert tok.shape == (1, 16, 4)
    assert tok[0, :, 0].argmax() == 7 and torch.isclose(tok[0, 7, 0], torch.tensor(1.0))


def test_positions():
    pos = ref.grid_positions(3)
    assert pos.tolist()[:4] == [[0, 0], [0, 1], [0, 2], [1, 0]]
    m = ref.MFOS(ref.tiny()).memory_positions(2)
    assert m.shape == (1, 32, 2) and torch.equal(m[0, :16], m[0, 16:])


def test_sdpa_matches_plain(tiny_model):
    cfg = tiny_model.cfg
    fq = torch.randn(2, cfg.num_tokens, cfg.enc_embed_dim, dtype=torch.float64)
    fr = torch.randn(3, cfg.num_tokens, cfg.enc_embed_dim, dtype=torch.float64)
    with torch.no_grad():
        plain = tiny_model.decode(fq, fr)
        try:
            ref.set_attention_impl("sdpa")
            fused = tiny_model.decode_cached(fq, tiny_model.build_memory_cache(fr))
        finally:
            ref.set_attention_impl("plain")
    torch.testing.assert_close(fused, plain, rtol=1e-10, atol=1e-10)
