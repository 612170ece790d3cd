"""PyTorch reference implementation of the MFOS network (SPEC section 5).

This module is the numerical ground truth for the Rust/wgpu port: the
golden files under tests/golden/ are produced from it, and its `state_dict`
keys are the tensor names of the converted safetensors checkpoints.

Module tree (state_dict prefixes):
    patch_embed.proj, enc_blocks.{i}, enc_norm            image encoder
    pose_embed.proj, pose_blocks.{i}, pose_norm,
    pose_dec_blocks.{i}, pose_dec_norm                    pose encoder
    decoder_embed, dec_blocks.{i}, dec_norm               decoder
    head                                                  linear head

Everything is written from the SPEC; it is deliberately plain (explicit
softmax, no fused kernels) so that it also runs in float64 for goldens.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = [
    "MfosConfig", "base", "tiny", "base_width",
    "RoPE2D", "PatchEmbed", "Mlp", "Attention", "CrossAttention", "Block",
    "DecoderBlock", "PixelHead", "MFOS", "MemoryCache",
    "grid_positions", "attention_core", "set_attention_impl", "unpatchify", "init_random_", "expected_shapes",
]


# --------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------

CONF_MODES = ("exp", "1+exp")


@dataclass
class MfosConfig:
    """SPEC 5.1. Field names are the JSON keys of the `mfos_config` metadata."""

    img_size: int = 224
    patch_size: int = 16
    enc_embed_dim: int = 768
    enc_depth: int = 12
    enc_num_heads: int = 12
    pose_depth: int = 1
    pose_dec_depth: int = 4
    dec_embed_dim: int = 768
    dec_depth: int = 12
    dec_num_heads: int = 12
    mlp_ratio: float = 4
    rope_freq: float = 100.0
    norm_eps: float = 1e-6
    conf_mode: str = "exp"
    # A per-token objectness logit from the decoder output (SPEC 5.3b), for
    # detection; fitted after training by train_objectness.py.
    objectness: bool = False

    def __post_init__(self):
        self.validate()

    # -- derived sizes ---------------------------------------------------
    @property
    def grid(self) -> int:
        return self.img_size // self.patch_size

    @property
    def num_tokens(self) -> int:
        return self.grid * self.grid

    def validate(self) -> None:
        def need(cond, msg):
            if not cond:
                raise ValueError(f"invalid MfosConfig: {msg}")

        need(self.img_size % self.patch_size == 0, "img_size must be a multiple of patch_size")
        for name in ("enc", "dec"):
            dim = getattr(self, f"{name}_embed_dim")
            heads = getattr(self, f"{name}_num_heads")
            need(heads > 0 and dim % heads == 0, f"{name}_embed_dim % {name}_num_heads != 0")
            # RoPE 2D splits each head into two halves, each rotated in pairs.
            need((dim // heads) % 4 == 0, f"{name} head_dim must be a multiple of 4 (RoPE 2D)")
        need(self.conf_mode in CONF_MODES, f"conf_mode must be one of {CONF_MODES}")
        hidden = self.enc_embed_dim * self.mlp_ratio
        need(float(hidden).is_integer(), "mlp_ratio * dim must be an integer")

    # -- (de)serialisation -------------------------------------------------
    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        # Emit 4 rather than 4.0 so integer-typed readers accept it too.
        if float(d["mlp_ratio"]).is_integer():
            d["mlp_ratio"] = int(d["mlp_ratio"])
        d["rope_freq"] = float(d["rope_freq"])
        d["norm_eps"] = float(d["norm_eps"])
        if not d["objectness"]:
            del d["objectness"]  # configs without the head read as before
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d: dict) -> "MfosConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown MfosConfig fields: {unknown}")
        return cls(**d)

    @classmethod
    def from_json(cls, s: str) -> "MfosConfig":
        return cls.from_dict(json.loads(s))

    def replace(self, **kw) -> "MfosConfig":
        return dataclasses.replace(self, **kw)

    # -- presets -------------------------------------------------------------
    @classmethod
    def base(cls) -> "MfosConfig":
        return cls()

    @classmethod
    def tiny(cls) -> "MfosConfig":
        return cls(img_size=32, patch_size=8,
                   enc_embed_dim=32, enc_depth=2, enc_num_heads=2,
                   pose_depth=1, pose_dec_depth=1,
                   dec_embed_dim=48, dec_depth=2, dec_num_heads=2, objectness=True)

    @classmethod
    def base_width(cls) -> "MfosConfig":
        return cls(enc_depth=1, pose_depth=1, pose_dec_depth=1, dec_depth=2, objectness=True)


def base() -> MfosConfig:
    return MfosConfig.base()


def tiny() -> MfosConfig:
    return MfosConfig.tiny()


def base_width() -> MfosConfig:
    return MfosConfig.base_width()


# --------------------------------------------------------------------------
# Building blocks
# --------------------------------------------------------------------------

def grid_positions(grid: int, device=None) -> torch.Tensor:
    """Integer (y, x) of each token of a `grid` x `grid` patch grid, [S, 2].

    Token n = y * grid + x (row-major), matching PatchEmbed's output order.
    """
    ys, xs = torch.meshgrid(torch.arange(grid, device=device),
                            torch.arange(grid, device=device), indexing="ij")
    return torch.stack([ys.reshape(-1), xs.reshape(-1)], dim=-1)


class RoPE2D(nn.Module):
    """2D rotary position embedding (SPEC 5.2), no parameters.

    A head vector of size D is split into a y-half [0, D/2) rotated with the
    token's y and an x-half [D/2, D) rotated with its x. Within a half of
    size H, the pair (j, j + H/2) turns by theta = p * freq^(-2j/H).
    """

    def __init__(self, freq: float = 100.0):
        super().__init__()
        self.freq = float(freq)

    def _rotate(self, t: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        # t: [B, heads, T, H]; p: [B, T] integer positions.
        half = t.shape[-1] // 2
        j = torch.arange(half, dtype=torch.float64, device=t.device)
        inv_freq = self.freq ** (-2.0 * j / t.shape[-1])
        # Angles in float64 so the float32 module is as exact as possible.
        theta = p.to(torch.float64)[..., None] * inv_freq          # [B, T, half]
        cos = torch.cos(theta).to(t.dtype)[:, None]                 # [B, 1, T, half]
        sin = torch.sin(theta).to(t.dtype)[:, None]
        a, b = t[..., :half], t[..., half:]
        return torch.cat([a * cos - b * sin, b * cos + a * sin], dim=-1)

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """x: [B, heads, T, D]; pos: [B, T, 2] integer (y, x)."""
        d = x.shape[-1]
        if d % 4 != 0:
            raise ValueError(f"RoPE 2D needs head_dim % 4 == 0, got {d}")
        if pos.dim() == 2:
            pos = pos[None].expand(x.shape[0], -1, -1)
        y_half = self._rotate(x[..., : d // 2], pos[..., 0])
        x_half = self._rotate(x[..., d // 2:], pos[..., 1])
        return torch.cat([y_half, x_half], dim=-1)


def split_heads(t: torch.Tensor, heads: int) -> torch.Tensor:
    """[B, T, heads*hd] -> [B, heads, T, hd]; head h = columns h*hd..(h+1)*hd."""
    b, n, d = t.shape
    return t.reshape(b, n, heads, d // heads).transpose(1, 2)


def merge_heads(t: torch.Tensor) -> torch.Tensor:
    """[B, heads, T, hd] -> [B, T, heads*hd] (heads concatenated)."""
    b, h, n, hd = t.shape
    return t.transpose(1, 2).reshape(b, n, h * hd)


# "plain": explicit softmax (the reference; works in float64 everywhere).
# "sdpa": torch's fused scaled_dot_product_attention, for the benchmarks.
ATTENTION_IMPL = "plain"


def set_attention_impl(name: str) -> None:
    global ATTENTION_IMPL
    if name not in ("plain", "sdpa"):
        raise ValueError(f"unknown attention implementation {name!r}")
    ATTENTION_IMPL = name


def attend_heads(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """softmax(q k^T / sqrt(hd)) v on already split (and rotated) heads."""
    if ATTENTION_IMPL == "sdpa":
        return F.scaled_dot_product_attention(q, k, v)
    # Scaling q (Tq*hd products) is cheaper than scaling the Tq*Tk logits.
    logits = (q * q.shape[-1] ** -0.5) @ k.transpose(-2, -1)
    return torch.softmax(logits, dim=-1) @ v


def attention_core(q, k, v, heads: int, qpos=None, kpos=None,
                   rope: Optional[RoPE2D] = None,
                   rope_q: bool = True, rope_k: bool = True) -> torch.Tensor:
    """Multi-head attention on projected q [B,Tq,dim], k/v [B,Tk,dim].

    This is exactly what the "attention" kernel golden tests: RoPE on q and/or
    k (rope_k=False is the cached-memory case, keys already rotated), per head
    softmax, heads concatenated. Returns [B, Tq, dim].
    """
    qh, kh, vh = split_heads(q, heads), split_heads(k, heads), split_heads(v, heads)
    if rope is not None and rope_q:
        qh = rope(qh, qpos)
    if rope is not None and rope_k:
        kh = rope(kh, kpos)
    return merge_heads(attend_heads(qh, kh, vh))


class PatchEmbed(nn.Module):
    """Stride-p convolution; tokens in row-major grid order."""

    def __init__(self, in_chans: int, dim: int, patch: int):
        super().__init__()
        self.patch = patch
        self.proj = nn.Conv2d(in_chans, dim, kernel_size=patch, stride=patch)

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        return self.proj(img).flatten(2).transpose(1, 2)   # [B, S, dim]


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x), approximate="none"))


class Attention(nn.Module):
    """Self-attention with a fused qkv projection (q, k, v stacked by rows)."""

    def __init__(self, dim: int, heads: int, rope: RoPE2D):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.rope = rope

    def forward(self, x, pos):
        q, k, v = self.qkv(x).chunk(3, dim=-1)
        return self.proj(attention_core(q, k, v, self.heads, pos, pos, self.rope))


class CrossAttention(nn.Module):
    def __init__(self, dim: int, heads: int, rope: RoPE2D):
        super().__init__()
        self.heads = heads
        self.projq = nn.Linear(dim, dim)
        self.projk = nn.Linear(dim, dim)
        self.projv = nn.Linear(dim, dim)
        self.proj = nn.Linear(dim, dim)
        self.rope = rope

    def forward(self, query, key, value, qpos, kpos):
        out = attention_core(self.projq(query), self.projk(key), self.projv(value),
                             self.heads, qpos, kpos, self.rope)
        return self.proj(out)

    # Cached path: keys/values of a fixed memory are projected (and the keys
    # rotated) once, then reused for any number of queries.
    def project_memory(self, memory, mpos) -> Tuple[torch.Tensor, torch.Tensor]:
        k = self.rope(split_heads(self.projk(memory), self.heads), mpos)
        v = split_heads(self.projv(memory), self.heads)
        return k, v

    def forward_cached(self, query, qpos, k, v):
        q = self.rope(split_heads(self.projq(query), self.heads), qpos)
        return self.proj(merge_heads(attend_heads(q, k, v)))


class Block(nn.Module):
    """Pre-norm ViT block: x += attn(norm1 x); x += mlp(norm2 x)."""

    def __init__(self, dim, heads, mlp_ratio, eps, rope):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = Attention(dim, heads, rope)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x, pos):
        x = x + self.attn(self.norm1(x), pos)
        return x + self.mlp(self.norm2(x))


class DecoderBlock(nn.Module):
    """Self-attention, cross-attention to a memory `y` (not modified), MLP."""

    def __init__(self, dim, heads, mlp_ratio, eps, rope):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = Attention(dim, heads, rope)
        self.norm_y = nn.LayerNorm(dim, eps=eps)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.cross_attn = CrossAttention(dim, heads, rope)
        self.norm3 = nn.LayerNorm(dim, eps=eps)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x, y, xpos, ypos):
        x = x + self.attn(self.norm1(x), xpos)
        y_ = self.norm_y(y)
        x = x + self.cross_attn(self.norm2(x), y_, y_, xpos, ypos)
        return x + self.mlp(self.norm3(x))

    def memory_kv(self, y, ypos):
        """The part of the block that depends on the memory only."""
        return self.cross_attn.project_memory(self.norm_y(y), ypos)

    def forward_cached(self, x, xpos, k, v):
        """x: [Nq, S, dim] batch of queries; k, v: [1, heads, Tm, hd] cached.

        Self-attention and MLP run batched over queries; cross-attention packs
        the queries on the sequence axis ([1, Nq*S, dim]) so the shared memory
        is used once, never copied per query.
        """
        nq, s, d = x.shape
        x = x + self.attn(self.norm1(x), xpos)
        packed = self.norm2(x).reshape(1, nq * s, d)
        packed_pos = xpos.reshape(1, nq * s, 2)
        x = x + self.cross_attn.forward_cached(packed, packed_pos, k, v).reshape(nq, s, d)
        return x + self.mlp(self.norm3(x))


def unpatchify(tokens: torch.Tensor, patch: int, channels: int) -> torch.Tensor:
    """[B, S, p*p*C] -> [B, C, G*p, G*p].

    out[c, gy*p + r, gx*p + q] = token(gy*G + gx)[(r*p + q)*C + c].
    """
    b, s, _ = tokens.shape
    g = math.isqrt(s)
    if g * g != s:
        raise ValueError(f"token count {s} is not a square grid")
    t = tokens.reshape(b, g, g, patch, patch, channels)      # b, gy, gx, r, q, c
    return t.permute(0, 5, 1, 3, 2, 4).reshape(b, channels, g * patch, g * patch)


class PixelHead(nn.Linear):
    """Linear(dec -> p*p*4) followed by unpatchify and the confidence map.

    Z [Nq, S, dec] -> coords [Nq, 3, N, N], conf [Nq, 1, N, N].
    """

    def __init__(self, dim: int, patch: int, conf_mode: str = "exp"):
        super().__init__(dim, patch * patch * 4)
        self.patch = patch
        self.conf_mode = conf_mode

    def raw(self, z: torch.Tensor) -> torch.Tensor:
        """[Nq, 4, N, N]: 3 coordinates + confidence logit, before the transform."""
        return unpatchify(super().forward(z), self.patch, 4)

    def forward(self, z: torch.Tensor):
        out = self.raw(z)
        conf = torch.exp(out[:, 3:4])
        if self.conf_mode == "1+exp":
            conf = 1.0 + conf
        return out[:, :3], conf


# --------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------

@dataclass
class MemoryCache:
    """Per decoder block (k, v) of the reference memory, keys already rotated.

    k, v: [1, dec_heads, K*S, head_dim]. Built once per reference set.
    """

    kv: List[Tuple[torch.Tensor, torch.Tensor]]
    num_refs: int


class MFOS(nn.Module):
    def __init__(self, cfg: MfosConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        rope = RoPE2D(cfg.rope_freq)   # parameter-free, shared by all attentions
        eps, r = cfg.norm_eps, cfg.mlp_ratio
        enc, dec = cfg.enc_embed_dim, cfg.dec_embed_dim

        # image encoder
        self.patch_embed = PatchEmbed(3, enc, cfg.patch_size)
        self.enc_blocks = nn.ModuleList(
            [Block(enc, cfg.enc_num_heads, r, eps, rope) for _ in range(cfg.enc_depth)])
        self.enc_norm = nn.LayerNorm(enc, eps=eps)

        # pose encoder
        self.pose_embed = PatchEmbed(3, enc, cfg.patch_size)
        self.pose_blocks = nn.ModuleList(
            [Block(enc, cfg.enc_num_heads, r, eps, rope) for _ in range(cfg.pose_depth)])
        self.pose_norm = nn.LayerNorm(enc, eps=eps)
        self.pose_dec_blocks = nn.ModuleList(
            [DecoderBlock(enc, cfg.enc_num_heads, r, eps, rope) for _ in range(cfg.pose_dec_depth)])
        self.pose_dec_norm = nn.LayerNorm(enc, eps=eps)

        # decoder
        self.decoder_embed = nn.Linear(enc, dec)
        self.dec_blocks = nn.ModuleList(
            [DecoderBlock(dec, cfg.dec_num_heads, r, eps, rope) for _ in range(cfg.dec_depth)])
        self.dec_norm = nn.LayerNorm(dec, eps=eps)

        # head: per token p*p pixels x (3 coordinates + 1 confidence logit).
        # `self.head(Z)` returns (coords, conf); its state_dict keys are
        # head.weight / head.bias because it is a Linear.
        self.head = PixelHead(dec, cfg.patch_size, cfg.conf_mode)
        # objectness: Z -> one logit per token, "this patch shows the
        # references' object" (SPEC 5.3b); its state_dict keys are
        # objectness.weight / objectness.bias.
        self.objectness = nn.Linear(dec, 1) if cfg.objectness else None

    # -- positions -------------------------------------------------------------
    def _pos(self, batch: int, device) -> torch.Tensor:
        return grid_positions(self.cfg.grid, device)[None].expand(batch, -1, -1)

    def memory_positions(self, num_refs: int, device=None) -> torch.Tensor:
        """[1, K*S, 2]: each reference's own grid, repeated per reference."""
        return grid_positions(self.cfg.grid, device).repeat(num_refs, 1)[None]

    # -- stages ------------------------------------------------------------------
    def encode_image(self, imgs: torch.Tensor) -> torch.Tensor:
        """imgs [B, 3, N, N] -> F [B, S, enc_dim]."""
        x = self.patch_embed(imgs)
        pos = self._pos(x.shape[0], x.device)
        for blk in self.enc_blocks:
            x = blk(x, pos)
        return self.enc_norm(x)

    def encode_pose(self, feats: torch.Tensor, pointmaps: torch.Tensor):
        """F [K, S, enc], pointmaps [K, 3, N, N] -> (P, F'), both [K, S, enc]."""
        pos = self._pos(feats.shape[0], feats.device)
        p = self.pose_embed(pointmaps)
        for blk in self.pose_blocks:
            p = blk(p, pos)
        p = self.pose_norm(p)
        x = feats
        for blk in self.pose_dec_blocks:
            x = blk(x, p, pos, pos)
        return p, self.pose_dec_norm(x)

    def embed_memory(self, ref_aug: torch.Tensor) -> torch.Tensor:
        """F' [K, S, enc] -> M [1, K*S, dec] (references concatenated)."""
        m = self.decoder_embed(ref_aug)
        return m.reshape(1, -1, m.shape[-1])

    def decode(self, fq: torch.Tensor, ref_aug: torch.Tensor) -> torch.Tensor:
        """Paper formulation: every query attends to the concatenated memory
        M = [K*S, dec], whose norm_y / projk / projv are recomputed for each
        query (the memory is broadcast over the query batch).

        Fq [Nq, S, enc], F' [K, S, enc] -> Z [Nq, S, dec].
        """
        nq = fq.shape[0]
        x = self.decoder_embed(fq)
        xpos = self._pos(nq, x.device)
        mem = self.embed_memory(ref_aug).expand(nq, -1, -1)
        mpos = self.memory_positions(ref_aug.shape[0], x.device).expand(nq, -1, -1)
        for blk in self.dec_blocks:
            x = blk(x, mem, xpos, mpos)
        return self.dec_norm(x)

    def build_memory_cache(self, ref_aug: torch.Tensor) -> MemoryCache:
        """Per decoder block norm_y -> projk + RoPE(k), projv, once per reference set."""
        mem = self.embed_memory(ref_aug)
        mpos = self.memory_positions(ref_aug.shape[0], mem.device)
        return MemoryCache(kv=[blk.memory_kv(mem, mpos) for blk in self.dec_blocks],
                           num_refs=ref_aug.shape[0])

    def decode_cached(self, fq: torch.Tensor, cache: MemoryCache) -> torch.Tensor:
        """Same result as `decode`, with the cached memory and packed queries."""
        x = self.decoder_embed(fq)
        xpos = self._pos(x.shape[0], x.device)
        for blk, (k, v) in zip(self.dec_blocks, cache.kv):
            x = blk.forward_cached(x, xpos, k, v)
        return self.dec_norm(x)

    def forward(self, query_images, ref_images, ref_pointmaps) -> Dict[str, torch.Tensor]:
        fq = self.encode_image(query_images)
        fr = self.encode_image(ref_images)
        p, fr_aug = self.encode_pose(fr, ref_pointmaps)
        z = self.decode(fq, fr_aug)
        coords, conf = self.head(z)
        out = {
            "query_features": fq,
            "ref_features": fr,
            "pose_tokens": p,
            "ref_augmented": fr_aug,
            "decoder_out": z,
            "coords": coords,
            "conf": conf,
        }
        if self.objectness is not None:
            out["objectness"] = self.objectness(z)[..., 0]  # [Nq, S] logits
        return out


# --------------------------------------------------------------------------
# Random initialisation for goldens and benchmarks
# --------------------------------------------------------------------------

@torch.no_grad()
def init_random_(model: nn.Module, seed: int = 0, linear_std: Optional[float] = None,
                 patch_std: float = 0.05) -> nn.Module:
    """Deterministic random weights that give non-trivial activations.

    - Linear weights ~ N(0, std) with std = 1/sqrt(fan_in) by default, so that
      attention logits are O(1) and softmaxes are far from uniform even at
      tiny widths (a 0.02 std would make a RoPE or head-split bug nearly
      invisible at 32 dims); biases ~ U(-0.05, 0.05).
    - LayerNorm weights ~ 1 + U(-0.1, 0.1), biases ~ U(-0.05, 0.05), so a
      kernel that ignores the affine parameters fails.
    - Patch-embedding convolutions ~ N(0, patch_std), biases ~ U(-0.05, 0.05).
    Parameters are visited in state_dict order, so the result depends on the
    seed and the config only.
    """
    g = torch.Generator().manual_seed(seed)

    def uniform(t, lo, hi):
        t.copy_(torch.rand(t.shape, generator=g, dtype=torch.float64) * (hi - lo) + lo)

    def normal(t, std):
        t.copy_(torch.randn(t.shape, generator=g, dtype=torch.float64) * std)

    for m in model.modules():
        if isinstance(m, nn.Linear):
            normal(m.weight, linear_std if linear_std is not None else m.in_features ** -0.5)
            uniform(m.bias, -0.05, 0.05)
        elif isinstance(m, nn.LayerNorm):
            uniform(m.weight, 0.9, 1.1)
            uniform(m.bias, -0.05, 0.05)
        elif isinstance(m, nn.Conv2d):
            normal(m.weight, patch_std)
            uniform(m.bias, -0.05, 0.05)
    return model


def expected_shapes(cfg: MfosConfig) -> Dict[str, Tuple[int, ...]]:
    """state_dict key -> shape for a config, without allocating weights."""
    with torch.device("meta"):
        model = MFOS(cfg)
    return {k: tuple(v.shape) for k, v in model.state_dict().items()}
