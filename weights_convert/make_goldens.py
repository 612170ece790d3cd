#!/usr/bin/env python3
"""Write the golden safetensors files the Rust tests compare against.

    python weights_convert/make_goldens.py [--out-dir tests/golden] [--large] [--seed 0]

Small (committed):
    kernels.safetensors        per-kernel cases with awkward shapes
    tiny.safetensors           weights of the tiny model (state_dict keys)
    tiny_io.safetensors        its inputs and every intermediate tap
With --large (into OUT_DIR/generated/, ignored by git):
    kernels_large.safetensors  kernel cases at ViT-B shapes
    base_width.safetensors, base_width_io.safetensors

Inputs are float32 (positions int32). References are computed in float64 from
those float32 values and rounded once to float32, so they are the exact
answer for the stored inputs up to one rounding.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mfos_ref as ref  # noqa: E402
import st_io  # noqa: E402

FORMAT_VERSION = "1"
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406])
IMAGENET_STD = np.array([0.229, 0.224, 0.225])


# --------------------------------------------------------------------------
# Kernel references (float64)
# --------------------------------------------------------------------------

def _t(a):
    return torch.from_numpy(np.asarray(a)).to(torch.float64)


def _pos(a):
    return torch.from_numpy(np.asarray(a)).to(torch.int64)


def ref_linear(x, w, b, res=None, gelu=False):
    y = _t(x) @ _t(w).T + _t(b)
    if gelu:
        y = F.gelu(y, approximate="none")
    if res is not None:
        y = y + _t(res)
    return y


def ref_layernorm(x, w, b, eps):
    x = _t(x)
    return F.layer_norm(x, (x.shape[-1],), _t(w), _t(b), eps)


def ref_attention(q, k, v, qpos, kpos, heads, rope_q, rope_k, rope_freq):
    rope = ref.RoPE2D(rope_freq)
    return ref.attention_core(_t(q), _t(k), _t(v), heads, _pos(qpos), _pos(kpos),
                              rope, rope_q, rope_k)


def ref_rope(x, pos, heads, rope_freq):
    xh = ref.split_heads(_t(x), heads)
    return ref.merge_heads(ref.RoPE2D(rope_freq)(xh, _pos(pos)))


def ref_patch_embed(img, w, b, patch):
    return F.conv2d(_t(img), _t(w), _t(b), stride=patch).flatten(2).transpose(1, 2)


def ref_unpatchify(tokens, patch, channels):
    return ref.unpatchify(_t(tokens), patch, channels)


# --------------------------------------------------------------------------
# Kernel cases
# --------------------------------------------------------------------------

class CaseWriter:
    """Collects cases as {"name", "kernel", "params"} + "{name}.{tensor}" arrays."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        self.cases = []
        self.tensors = {}

    def randn(self, *shape, scale=1.0, offset=0.0):
        return (self.rng.standard_normal(shape) * scale + offset).astype(np.float32)

    def _add(self, name, kernel, params, inputs, outputs):
        assert all(c["name"] != name for c in self.cases), name
        self.cases.append({"name": name, "kernel": kernel, "params": params})
        for k, v in {**inputs, **outputs}.items():
            v = st_io.to_numpy(v)
            if v.dtype.kind == "f":
                v = v.astype(np.float32)
            else:
                v = v.astype(np.int32)
            self.tensors[f"{name}.{k}"] = v

    # -- kernels -------------------------------------------------------------
    def linear(self, name, m, k, n, gelu=False, residual=False):
        x = self.randn(m, k)
        w = self.randn(n, k, scale=k ** -0.5)
        b = self.randn(n, scale=0.1)
        inputs = {"x": x, "w": w, "b": b}
        if residual:
            inputs["res"] = self.randn(m, n)
        y = ref_linear(x, w, b, inputs.get("res"), gelu)
        self._add(name, "linear", {"gelu": gelu, "residual": residual}, inputs, {"y": y})

    def layernorm(self, name, m, d, eps=1e-6, offset=0.0, scale=1.0):
        x = self.randn(m, d, scale=scale, offset=offset)
        w = (1.0 + self.randn(d, scale=0.1)).astype(np.float32)
        b = self.randn(d, scale=0.1)
        y = ref_layernorm(x, w, b, eps)
        self._add(name, "layernorm", {"eps": eps}, {"x": x, "w": w, "b": b}, {"y": y})

    def attention(self, name, b, tq, tk, heads, hd, qpos, kpos,
                  rope_q=True, rope_k=True, rope_freq=100.0, q_scale=1.0):
        dim = heads * hd
        q = self.randn(b, tq, dim, scale=q_scale)
        k = self.randn(b, tk, dim)
        v = self.randn(b, tk, dim)
        qpos = np.broadcast_to(qpos, (b, tq, 2)).astype(np.int32)
        kpos = np.broadcast_to(kpos, (b, tk, 2)).astype(np.int32)
        out = ref_attention(q, k, v, qpos, kpos, heads, rope_q, rope_k, rope_freq)
        params = {"heads": heads, "rope_q": rope_q, "rope_k": rope_k, "rope_freq": rope_freq}
        self._add(name, "attention", params,
                  {"q": q, "k": k, "v": v, "qpos": qpos, "kpos": kpos}, {"out": out})

    def rope(self, name, b, t, heads, hd, pos, rope_freq=100.0):
        x = self.randn(b, t, heads * hd)
        pos = np.broadcast_to(pos, (b, t, 2)).astype(np.int32)
        y = ref_rope(x, pos, heads, rope_freq)
        self._add(name, "rope", {"heads": heads, "rope_freq": rope_freq},
                  {"x": x, "pos": pos}, {"y": y})

    def patch_embed(self, name, b, c, n, p, d):
        img = self.randn(b, c, n, n)
        w = self.randn(d, c, p, p, scale=(c * p * p) ** -0.5)
        bias = self.randn(d, scale=0.1)
        out = ref_patch_embed(img, w, bias, p)
        self._add(name, "patch_embed", {"patch": p}, {"img": img, "w": w, "b": bias}, {"out": out})

    def unpatchify(self, name, b, g, p, c):
        tokens = self.randn(b, g * g, p * p * c)
        out = ref_unpatchify(tokens, p, c)
        self._add(name, "unpatchify", {"patch": p, "channels": c}, {"tokens": tokens}, {"out": out})

    def add(self, name, n):
        a, b = self.randn(n), self.randn(n)
        self._add(name, "add", {}, {"a": a, "b": b}, {"out": _t(a) + _t(b)})

    # -- positions -----------------------------------------------------------
    def grid(self, g, repeat=1):
        return ref.grid_positions(g).repeat(repeat, 1).numpy()

    def random_pos(self, b, t, hi):
        return self.rng.integers(0, hi, size=(b, t, 2))

    def save(self, path):
        meta = {"cases": json.dumps(self.cases), "format": "pt",
                "mfos_format_version": FORMAT_VERSION}
        return st_io.save_file(path, self.tensors, meta)


def small_kernel_cases(w: CaseWriter):
    # linear: tile-unfriendly sizes, single row, activations and residual.
    w.linear("linear_awkward", 37, 33, 65)
    w.linear("linear_awkward_gelu", 37, 33, 65, gelu=True)
    w.linear("linear_awkward_res", 37, 33, 65, residual=True)
    w.linear("linear_gelu_res", 5, 48, 17, gelu=True, residual=True)
    w.linear("linear_single_row", 1, 7, 3)
    w.linear("linear_single_row_gelu_res", 1, 768, 5, gelu=True, residual=True)
    w.linear("linear_196_qkv", 196, 32, 96)
    w.linear("linear_wide_k", 3, 768, 129, residual=True)
    w.linear("linear_tall", 257, 16, 1)

    # layernorm: awkward width, single row, other eps, and a mean offset of 40
    # standard deviations: a float32 one-pass E[x^2]-E[x]^2 variance misses a
    # 1e-5 + 1e-4 rel tolerance, a two-pass kernel (sequential or tree sums)
    # stays within it.
    w.layernorm("layernorm_awkward", 37, 33)
    w.layernorm("layernorm_single_row", 1, 768)
    w.layernorm("layernorm_196_eps1e-5", 196, 48, eps=1e-5)
    w.layernorm("layernorm_offset", 9, 100, offset=20.0, scale=0.5)
    w.layernorm("layernorm_tiny_var", 3, 64, scale=1e-3)

    # attention
    w.attention("attention_single_token", 1, 1, 1, 1, 8, [[3, 5]], [[2, 7]])
    w.attention("attention_single_key", 2, 5, 1, 2, 8,
                w.random_pos(2, 5, 14), w.random_pos(2, 1, 14))
    w.attention("attention_self_196", 1, 196, 196, 2, 16, w.grid(14), w.grid(14))
    w.attention("attention_self_196_b2", 2, 196, 196, 3, 4, w.grid(14), w.grid(14))
    # decoder memory of 16 references (16 x 196 tokens), small heads
    w.attention("attention_mem_3136", 1, 7, 3136, 2, 8,
                w.random_pos(1, 7, 14), w.grid(14, repeat=16))
    w.attention("attention_heads12_hd64", 2, 3, 5, 12, 64,
                w.random_pos(2, 3, 14), w.random_pos(2, 5, 14))
    w.attention("attention_cross", 2, 9, 13, 3, 12,
                w.random_pos(2, 9, 20), w.random_pos(2, 13, 20))
    # cached memory: keys were rotated when the cache was built
    w.attention("attention_rope_q_only", 1, 4, 6, 2, 8,
                w.random_pos(1, 4, 14), w.random_pos(1, 6, 14), rope_k=False)
    w.attention("attention_no_rope", 1, 6, 11, 2, 6,
                np.zeros((1, 6, 2)), np.zeros((1, 11, 2)), rope_q=False, rope_k=False)
    # peaky softmax: needs the running-max subtraction
    w.attention("attention_large_logits", 1, 5, 40, 2, 16,
                w.random_pos(1, 5, 14), w.random_pos(1, 40, 14), q_scale=12.0)
    w.attention("attention_freq10", 3, 4, 9, 2, 8,
                w.random_pos(3, 4, 30), w.random_pos(3, 9, 30), rope_freq=10.0)

    # rope
    w.rope("rope_basic", 1, 10, 2, 8, w.random_pos(1, 10, 14))
    w.rope("rope_grid_b2", 2, 196, 2, 16, np.stack([w.grid(14), w.grid(14) + 3]))
    w.rope("rope_hd64_far", 1, 5, 12, 64, w.random_pos(1, 5, 200))
    w.rope("rope_freq10000", 1, 6, 1, 12, w.random_pos(1, 6, 50), rope_freq=10000.0)

    # patch embedding
    w.patch_embed("patch_embed_tiny", 2, 3, 32, 8, 32)
    w.patch_embed("patch_embed_awkward", 1, 3, 24, 8, 20)
    w.patch_embed("patch_embed_p16", 1, 3, 48, 16, 24)

    # unpatchify
    w.unpatchify("unpatchify_head_tiny", 2, 4, 8, 4)
    w.unpatchify("unpatchify_c3", 1, 3, 4, 3)
    w.unpatchify("unpatchify_single", 1, 1, 2, 4)

    # add
    w.add("add_single", 1)
    w.add("add_awkward", 37)
    w.add("add_4099", 4099)

    # (appended last so the earlier cases keep their random values)
    w.attention("attention_no_rope_hd8", 2, 6, 11, 2, 8,
                w.random_pos(2, 6, 14), w.random_pos(2, 11, 14), rope_q=False, rope_k=False)
    # head dims of the generated attention kernels (any multiple of 4 up to 256;
    # attention_sg takes 1 query per lane past 64), awkward token counts
    w.attention("attention_hd32", 2, 21, 27, 2, 32, w.random_pos(2, 21, 14), w.random_pos(2, 27, 14))
    w.attention("attention_hd80", 1, 37, 45, 2, 80, w.random_pos(1, 37, 14), w.random_pos(1, 45, 14))
    w.attention("attention_hd128", 1, 33, 70, 2, 128, w.random_pos(1, 33, 14), w.random_pos(1, 70, 14))
    w.attention("attention_hd256", 1, 9, 20, 1, 256, w.random_pos(1, 9, 14), w.random_pos(1, 20, 14))


def large_kernel_cases(w: CaseWriter):
    w.linear("linear_qkv_196x768x2304", 196, 768, 2304)
    w.linear("linear_mem_3136x768x768", 3136, 768, 768)
    w.linear("linear_fc2_196x3072x768_res", 196, 3072, 768, residual=True)
    w.linear("linear_fc1_196x768x3072_gelu", 196, 768, 3072, gelu=True)
    w.layernorm("layernorm_3136x768", 3136, 768)
    w.attention("attention_cross_196x3136_h12", 1, 196, 3136, 12, 64,
                w.grid(14), w.grid(14, repeat=16))
    w.attention("attention_self_b4_196_h12", 4, 196, 196, 12, 64, w.grid(14), w.grid(14))
    w.patch_embed("patch_embed_224_p16_768", 2, 3, 224, 16, 768)


# --------------------------------------------------------------------------
# Model goldens
# --------------------------------------------------------------------------

def make_inputs(cfg: ref.MfosConfig, nq: int, k: int, seed: int):
    """Normalized random images and blob-shaped pointmaps (zeros outside)."""
    rng = np.random.default_rng(seed)
    n = cfg.img_size

    def images(count):
        u = rng.random((count, 3, n, n))
        return ((u - IMAGENET_MEAN[:, None, None]) / IMAGENET_STD[:, None, None]).astype(np.float32)

    def pointmaps(count):
        yy, xx = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n, indexing="ij")
        out = np.zeros((count, 3, n, n), np.float32)
        for i in range(count):
            cy, cx = rng.uniform(0.35, 0.65, 2)
            ry, rx = rng.uniform(0.2, 0.35, 2)
            d2 = ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2
            inside = d2 < 1.0
            # smooth coordinates (like a rendered proxy) plus a little noise
            coords = np.stack([(xx - cx) / rx, (yy - cy) / ry, np.sqrt(np.clip(1 - d2, 0, 1))])
            coords = np.clip(coords + rng.normal(0, 0.05, coords.shape), -1, 1)
            out[i] = np.where(inside[None], coords, 0.0)
        return out

    return {"query_images": images(nq), "ref_images": images(k), "ref_pointmaps": pointmaps(k)}


def make_model_golden(cfg, nq, k, seed, weights_path, io_path, f16_io_path=None):
    model = ref.init_random_(ref.MFOS(cfg), seed=seed)
    state = {name: t.detach().float().contiguous() for name, t in model.state_dict().items()}
    meta = {"format": "pt", "mfos_config": cfg.to_json(), "mfos_format_version": FORMAT_VERSION}
    size = st_io.save_file(weights_path, state, meta)

    inputs = make_inputs(cfg, nq, k, seed + 1)
    model64 = copy.deepcopy(model).double().eval()
    with torch.no_grad():
        taps = model64(*(torch.from_numpy(inputs[n]).double()
                         for n in ("query_images", "ref_images", "ref_pointmaps")))
    tensors = dict(inputs)
    tensors.update({name: t.float() for name, t in taps.items()})
    io_meta = {"format": "pt", "mfos_config": cfg.to_json(), "mfos_format_version": FORMAT_VERSION,
               "seed": str(seed), "weights": Path(weights_path).name}
    size += st_io.save_file(io_path, tensors, io_meta)
    if f16_io_path is not None:
        # The f16 weight path (WeightPrecision::F16): the matrices ops::linear
        # reads (Linear and the patch Conv2d weights) rounded to f16, then the
        # same float64 forward; the GPU rounds them the same way on upload.
        model16 = copy.deepcopy(model64)
        with torch.no_grad():
            for m in model16.modules():
                if isinstance(m, (torch.nn.Linear, torch.nn.Conv2d)):
                    m.weight.copy_(m.weight.float().half().double())
            taps16 = model16(*(torch.from_numpy(inputs[n]).double()
                               for n in ("query_images", "ref_images", "ref_pointmaps")))
        tensors16 = dict(inputs)
        tensors16.update({name: t.float() for name, t in taps16.items()})
        size += st_io.save_file(f16_io_path, tensors16, dict(io_meta, weight_storage="f16 matrices"))
    return size


# --------------------------------------------------------------------------

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out-dir", default=str(Path(__file__).resolve().parent.parent / "tests" / "golden"))
    ap.add_argument("--large", action="store_true", help="also write ViT-B sized goldens to OUT_DIR/generated/")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def report(path, nbytes, t0):
        print(f"wrote {path} ({nbytes / 1e6:.2f} MB, {time.time() - t0:.1f} s)")

    t0 = time.time()
    w = CaseWriter(args.seed)
    small_kernel_cases(w)
    report(out / "kernels.safetensors", w.save(out / "kernels.safetensors"), t0)

    t0 = time.time()
    n = make_model_golden(ref.tiny(), 2, 3, args.seed, out / "tiny.safetensors", out / "tiny_io.safetensors",
                          out / "tiny_f16_io.safetensors")
    report(out / "tiny{,_io,_f16_io}.safetensors", n, t0)

    if args.large:
        gen = out / "generated"
        gen.mkdir(exist_ok=True)
        t0 = time.time()
        w = CaseWriter(args.seed + 100)
        large_kernel_cases(w)
        report(gen / "kernels_large.safetensors", w.save(gen / "kernels_large.safetensors"), t0)
        t0 = time.time()
        n = make_model_golden(ref.base_width(), 2, 2, args.seed,
                              gen / "base_width.safetensors", gen / "base_width_io.safetensors")
        report(gen / "base_width{,_io}.safetensors", n, t0)


if __name__ == "__main__":
    main()
