"""Cross-view completion pretraining of MFOS's encoder and decoder: a small
substitute for CroCo (SPEC 10; the paper's LINEMOD ADD falls to 16.6 without it).

    python weights_convert/pretrain.py --photos ../shared/data --data D/train_photo \\
        --run ~/.cache/mfos/train/xvc --model demo --img-size 96 --max-minutes 30
    python weights_convert/train.py --init ~/.cache/mfos/train/xvc/last.pt ...   # the MFOS fine-tune

The objective is CroCo's: hide most patches of view 1 (`--mask-ratio`, 0.9 as
in CroCo), encode its visible patches and all of view 2 with the same
encoder, and let the decoder (self-attention over view 1's tokens,
cross-attention to view 2's) rebuild the hidden pixels. The modules are
MFOS's own, so the fine-tune starts from them unchanged:

* encoder: `patch_embed`, `enc_blocks`, `enc_norm`, each visible token at its
  own grid position (RoPE), so dropping tokens changes nothing else;
* decoder: `decoder_embed`, `dec_blocks`, `dec_norm`; its memory is view 2's
  encoder output through `decoder_embed` (a photo pair has no pointmap, so
  the pose encoder sits out and the fine-tune trains it as before);
* training-only parts (not in the shipped weights): a learned mask token in
  the decoder width and a linear head to p*p*3 pixels per token.

Targets are per-patch normalised pixels (MAE / CroCo); the loss is their mean
squared error on the hidden patches.

Pairs (`--p-views` of each batch from the first source when both exist):

* views: two views of one object from BOP folders (synth renders, imported
  real captures): the jittered query crop of one view and the inference crop
  of its nearest view, built by train.py's Sampler exactly as the MFOS
  training builds them;
* warps: a real photograph (BSDS500 backgrounds, DTD and Poly Haven textures
  under `--photos`) seen through two random homographies (rotation, scale,
  shift, perspective), each with its own exposure / white balance / gamma.

Everything lives in `--run`: `last.pt` (`--resume` continues; `train.py
--init` reads its "model"), `log.jsonl`, `curve.png` and `pairs.png` (view
1 masked, view 2, the reconstruction, view 1).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import List, Optional

import numpy as np
import torch
import torch.nn as nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mfos_ref as ref  # noqa: E402
import train  # noqa: E402
import train_data as td  # noqa: E402

PHOTO_DIRS = ("backgrounds/bsds500", "textures/dtd", "textures/polyhaven")


# --------------------------------------------------------------------------
# Pairs
# --------------------------------------------------------------------------

def list_photos(root: Path, limit: int = 0) -> List[Path]:
    """JPEG/PNG files under the photo folders of the shared data (sorted)."""
    out = []
    for sub in PHOTO_DIRS:
        d = root / sub
        if d.is_dir():
            out += sorted(p for p in d.rglob("*") if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    return out[:limit] if limit else out


def load_photos(paths: List[Path], short_side: int = 256) -> List[np.ndarray]:
    """Decode and shrink (shorter side `short_side`) every photo: uint8 HWC RGB."""
    import cv2
    imgs = []
    for p in paths:
        im = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if im is None:
            raise ValueError(f"{p}: cannot decode image")
        s = short_side / min(im.shape[:2])
        if s < 1:
            im = cv2.resize(im, (round(im.shape[1] * s), round(im.shape[0] * s)), interpolation=cv2.INTER_AREA)
        imgs.append(cv2.cvtColor(im, cv2.COLOR_BGR2RGB))
    return imgs


class WarpPairs:
    """Two homography-warped views of one photo, as normalised CHW float32."""

    def __init__(self, photos: List[np.ndarray], n: int, seed: int):
        if not photos:
            raise ValueError("no photos for warp pairs")
        self.photos, self.n = photos, n
        self.rng = np.random.default_rng(seed)

    def _corners(self, c, side, rot, persp):
        r = self.rng
        h = side / 2
        sq = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        cs, sn = math.cos(rot), math.sin(rot)
        sq = sq @ np.array([[cs, sn], [-sn, cs]])
        return (sq + c + r.uniform(-persp, persp, size=(4, 2)) * side).astype(np.float32)

    def _colour(self, img: np.ndarray) -> np.ndarray:
        r = self.rng
        x = img.astype(np.float32) / 255.0
        x = x * r.uniform(0.75, 1.25) * r.uniform(0.9, 1.1, size=3)
        x = np.clip(x, 0, 1) ** r.uniform(0.8, 1.25)
        return (np.clip(x, 0, 1) * 255.0 + 0.5).astype(np.uint8)

    def pair(self):
        import cv2
        r, n = self.rng, self.n
        img = self.photos[int(r.integers(len(self.photos)))]
        hgt, wid = img.shape[:2]
        side = r.uniform(0.35, 0.8) * min(hgt, wid)
        c = np.array([r.uniform(side / 2, wid - side / 2), r.uniform(side / 2, hgt - side / 2)])
        dst = np.array([[0, 0], [n, 0], [n, n], [0, n]], np.float32)
        views = []
        for i in range(2):
            rot = 0.0 if i == 0 else math.radians(r.uniform(-35, 35))
            s = side * (1.0 if i == 0 else r.uniform(0.75, 1.3))
            cc = c + (0 if i == 0 else r.uniform(-0.15, 0.15, size=2) * side)
            src = self._corners(cc, s, rot, 0.06 if i == 0 else 0.12)
            h = cv2.getPerspectiveTransform(src, dst)
            v = cv2.warpPerspective(img, h, (n, n), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            views.append(td.normalize_chw(self._colour(v)))
        return views


def view_pairs(sampler: "train.Sampler", b: int):
    """[b, 3, N, N] x 2: a query crop and the inference crop of its nearest view."""
    bt = sampler.batch(b, k=1, q=1, p_copy=0.0, p_near=1.0)
    return bt["q_img"][:, 0], bt["r_img"][:, 0]


class PairSource:
    """Batches of (view 1, view 2) from the sources that exist."""

    def __init__(self, sampler, warps: Optional[WarpPairs], p_views: float, seed: int):
        if sampler is None and warps is None:
            raise ValueError("pretraining needs --data (multi-view folders) or --photos (real photographs)")
        self.sampler, self.warps, self.p_views = sampler, warps, p_views
        self.rng = np.random.default_rng(seed + 1)

    def batch(self, b: int):
        nv = b if self.warps is None else 0 if self.sampler is None else int(self.rng.binomial(b, self.p_views))
        v1, v2 = [], []
        if nv:
            a, c = view_pairs(self.sampler, nv)
            v1.append(a), v2.append(c)
        if b - nv:
            ps = [self.warps.pair() for _ in range(b - nv)]
            v1.append(np.stack([p[0] for p in ps])), v2.append(np.stack([p[1] for p in ps]))
        return torch.from_numpy(np.concatenate(v1)), torch.from_numpy(np.concatenate(v2))


# --------------------------------------------------------------------------
# The objective
# --------------------------------------------------------------------------

class XvcHead(nn.Module):
    """The training-only parts: mask token (decoder width) and pixel head."""

    def __init__(self, cfg: ref.MfosConfig):
        super().__init__()
        self.mask_token = nn.Parameter(torch.zeros(1, 1, cfg.dec_embed_dim))
        nn.init.trunc_normal_(self.mask_token, std=0.02)
        self.pred = nn.Linear(cfg.dec_embed_dim, cfg.patch_size ** 2 * 3)
        nn.init.trunc_normal_(self.pred.weight, std=0.02), nn.init.zeros_(self.pred.bias)


def patchify(img: torch.Tensor, p: int) -> torch.Tensor:
    """[B, 3, N, N] -> [B, S, p*p*3], token order = PatchEmbed's (row-major),
    pixel order = `ref.unpatchify`'s ((r*p + q)*C + c)."""
    b, c, n, _ = img.shape
    g = n // p
    return img.reshape(b, c, g, p, g, p).permute(0, 2, 4, 3, 5, 1).reshape(b, g * g, p * p * c)


def encode_visible(model: ref.MFOS, imgs: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """The encoder on the tokens `keep` [B, V] only, each at its grid position."""
    x = model.patch_embed(imgs)
    pos = ref.grid_positions(model.cfg.grid, x.device)[None].expand(x.shape[0], -1, -1)
    x = torch.gather(x, 1, keep[..., None].expand(-1, -1, x.shape[-1]))
    pos = torch.gather(pos, 1, keep[..., None].expand(-1, -1, 2))
    for blk in model.enc_blocks:
        x = blk(x, pos)
    return model.enc_norm(x)


def random_keep(b: int, s: int, mask_ratio: float, gen: torch.Generator):
    """-> (kept token indices [B, V], hidden mask [B, S])."""
    nvis = max(1, int(round(s * (1.0 - mask_ratio))))
    keep = torch.argsort(torch.rand(b, s, generator=gen), dim=1)[:, :nvis]
    hidden = torch.ones(b, s, dtype=torch.bool)
    hidden.scatter_(1, keep, False)
    return keep, hidden


def xvc_forward(model: ref.MFOS, head: XvcHead, v1, v2, keep):
    """-> predicted pixels [B, S, p*p*3] of view 1, from its `keep` tokens and view 2."""
    b = v1.shape[0]
    f1 = encode_visible(model, v1, keep)
    f2 = model.encode_image(v2)
    s = model.cfg.num_tokens
    x = head.mask_token.expand(b, s, -1).clone()
    e1 = model.decoder_embed(f1)
    x = x.scatter(1, keep[..., None].expand(-1, -1, x.shape[-1]), e1)
    mem = model.decoder_embed(f2)
    pos = ref.grid_positions(model.cfg.grid, x.device)[None].expand(b, -1, -1)
    for blk in model.dec_blocks:
        x = blk(x, mem, pos, pos)
    return head.pred(model.dec_norm(x))


def normalised_targets(v1: torch.Tensor, p: int) -> torch.Tensor:
    t = patchify(v1, p)
    mu, var = t.mean(-1, keepdim=True), t.var(-1, keepdim=True)
    return (t - mu) / (var + 1e-6).sqrt()


def xvc_loss(model, head, v1, v2, keep, hidden):
    pred = xvc_forward(model, head, v1, v2, keep)
    per_tok = ((pred - normalised_targets(v1, model.cfg.patch_size)) ** 2).mean(-1)
    return per_tok[hidden].mean()


# --------------------------------------------------------------------------
# Pictures
# --------------------------------------------------------------------------

def _to_u8(chw: np.ndarray) -> np.ndarray:
    x = chw.transpose(1, 2, 0) * td.IMAGENET_STD + td.IMAGENET_MEAN
    return (np.clip(x, 0, 1) * 255 + 0.5).astype(np.uint8)


@torch.no_grad()
def pairs_figure(model, head, v1, v2, keep, hidden, out: Path):
    """Rows: view 1 with its hidden patches grey, view 2, the reconstruction
    (hidden patches predicted, de-normalised with the true patch statistics as
    MAE shows them; visible ones as given), view 1."""
    import cv2
    p = model.cfg.patch_size
    pred = xvc_forward(model, head, v1, v2, keep)
    t = patchify(v1, p)
    mu, sd = t.mean(-1, keepdim=True), (t.var(-1, keepdim=True) + 1e-6).sqrt()
    rec = torch.where(hidden[..., None], pred * sd + mu, t)
    rec = ref.unpatchify(rec, p, 3)
    masked = ref.unpatchify(torch.where(hidden[..., None], torch.zeros_like(t), t), p, 3)
    rows = []
    for i in range(min(6, v1.shape[0])):
        rows.append(np.concatenate([_to_u8(a[i].numpy()) for a in (masked, v2, rec, v1)], axis=1))
    cv2.imwrite(str(out), cv2.cvtColor(np.concatenate(rows, axis=0), cv2.COLOR_RGB2BGR))


def plot_curve(log_path: Path, out: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [json.loads(x) for x in log_path.read_text().splitlines() if x.strip()]
    tr = [r for r in rows if "loss" in r]
    va = [r for r in rows if "val_loss" in r]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r["step"] for r in tr], [r["loss"] for r in tr], label="train (hidden-patch MSE)")
    if va:
        ax.plot([r["step"] for r in va], [r["val_loss"] for r in va], "o-", label="held-out pairs")
    ax.axhline(1.0, ls="--", c="grey", lw=0.8, label="predicting the patch mean")
    ax.set_xlabel("step"), ax.set_title("cross-view completion"), ax.legend()
    fig.tight_layout(), fig.savefig(out, dpi=80), plt.close(fig)


# --------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", nargs="*", default=[],
                    help="multi-view BOP folders (synth renders, imported captures); FOLDER*N as in train.py")
    ap.add_argument("--photos", help="the shared data folder (backgrounds/bsds500, textures/dtd, textures/polyhaven)")
    ap.add_argument("--max-photos", type=int, default=0)
    ap.add_argument("--p-views", type=float, default=0.5, help="share of view pairs when both sources exist")
    ap.add_argument("--run", required=True)
    ap.add_argument("--model", default="demo", choices=sorted(train.PRESETS))
    ap.add_argument("--img-size", type=int, default=0)
    ap.add_argument("--config", help="JSON of MfosConfig fields overriding the preset")
    ap.add_argument("--init", help="start from these MFOS weights (.pt state or .safetensors)")
    ap.add_argument("--mask-ratio", type=float, default=0.9)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--batch", type=int, default=16, help="pairs per step")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--min-lr", type=float, default=1e-5)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--wd", type=float, default=0.05)
    ap.add_argument("--max-minutes", type=float, default=0)
    ap.add_argument("--schedule-by-time", action="store_true")
    ap.add_argument("--log-every", type=int, default=25)
    ap.add_argument("--val-every", type=int, default=250)
    ap.add_argument("--val-pairs", type=int, default=64)
    ap.add_argument("--save-every", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    run = Path(args.run).expanduser()
    run.mkdir(parents=True, exist_ok=True)
    last = run / "last.pt"
    state = torch.load(last, map_location="cpu", weights_only=False) if args.resume and last.exists() else None
    cfg = ref.MfosConfig.from_dict(state["config"]) if state else train.build_config(args)
    model = ref.MFOS(cfg)
    train.init_weights(model, args.seed)
    if state:
        model.load_state_dict(state["model"])
    elif args.init:
        train.load_init(model, args.init)
    head = XvcHead(cfg)
    if state:
        head.load_state_dict(state["xvc"])
    model.train()

    t0 = time.time()
    objs = train.load_pool(args.data)
    photos = load_photos(list_photos(Path(args.photos), args.max_photos)) if args.photos else []
    if args.photos and not photos:
        raise SystemExit(f"--photos {args.photos}: no JPEG/PNG under {', '.join(PHOTO_DIRS)}")
    sampler = train.Sampler(objs, cfg.img_size, args.seed) if objs else None
    warps = WarpPairs(photos, cfg.img_size, args.seed) if photos else None
    src = PairSource(sampler, warps, args.p_views, args.seed)
    print(f"pairs: {len(objs)} multi-view objects, {len(photos)} photos; loaded in {time.time() - t0:.1f} s", flush=True)

    # Held-out pairs: a fixed batch from separate RNG streams, the same every run.
    vsrc = PairSource(train.Sampler(objs, cfg.img_size, 12345) if objs else None,
                      WarpPairs(photos, cfg.img_size, 12345) if photos else None, args.p_views, 12345)
    val_v1, val_v2 = vsrc.batch(args.val_pairs)
    val_keep, val_hidden = random_keep(args.val_pairs, cfg.num_tokens, args.mask_ratio, torch.Generator().manual_seed(7))

    params = list(model.named_parameters()) + [("xvc." + k, v) for k, v in head.named_parameters()]
    opt = train.adamw(params, args.lr, args.wd, no_decay=lambda nm, p: p.dim() < 2 or "mask_token" in nm)
    gen = torch.Generator().manual_seed(args.seed)
    step, t_start = 0, time.time()
    if state:
        opt.load_state_dict(state["opt"])
        step = state["step"]
        t_start -= state.get("elapsed_s", 0.0)
        gen.set_state(state["gen"])
        if sampler is not None:
            sampler.rng.bit_generator.state = state["np_rng"]
        if warps is not None:
            warps.rng.bit_generator.state = state["warp_rng"]
        src.rng.bit_generator.state = state["src_rng"]
        print(f"resumed from {last} at step {step}", flush=True)

    def lr_at(i):
        return train.cosine_lr(args, i, t_start)

    def save():
        tmp = last.with_suffix(".tmp")
        torch.save({"model": model.state_dict(), "config": cfg.to_dict(), "xvc": head.state_dict(),
                    "opt": opt.state_dict(), "step": step, "elapsed_s": time.time() - t_start,
                    "gen": gen.get_state(), "np_rng": sampler.rng.bit_generator.state if sampler else None,
                    "warp_rng": warps.rng.bit_generator.state if warps else None,
                    "src_rng": src.rng.bit_generator.state}, tmp)
        os.replace(tmp, last)

    @torch.no_grad()
    def val():
        model.eval()
        v = float(xvc_loss(model, head, val_v1, val_v2, val_keep, val_hidden))
        model.train()
        return v

    log = open(run / "log.jsonl", "a")
    if step == 0:
        v = val()
        log.write(json.dumps({"step": 0, "val_loss": v}) + "\n")
        print(f"[val @ 0] {v:.4f}", flush=True)
    acc = []
    while step < args.steps:
        v1, v2 = src.batch(args.batch)
        keep, hidden = random_keep(v1.shape[0], cfg.num_tokens, args.mask_ratio, gen)
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        loss = xvc_loss(model, head, v1, v2, keep, hidden)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for _, p in params], 1.0)
        opt.step()
        step += 1
        acc.append(float(loss.detach()))
        if step % args.log_every == 0:
            row = {"step": step, "loss": float(np.mean(acc)), "lr": lr_at(step),
                   "elapsed_s": round(time.time() - t_start, 1)}
            log.write(json.dumps(row) + "\n"), log.flush()
            print(json.dumps(row), flush=True)
            acc = []
        if step % args.save_every == 0:
            save()
        if step % args.val_every == 0:
            v = val()
            log.write(json.dumps({"step": step, "val_loss": v}) + "\n"), log.flush()
            print(f"[val @ {step}] {v:.4f}", flush=True)
        if args.max_minutes and time.time() - t_start > 60 * args.max_minutes:
            break
    save()
    v = val()
    log.write(json.dumps({"step": step, "val_loss": v}) + "\n")
    log.close()
    model.eval()
    pairs_figure(model, head, val_v1[:6], val_v2[:6], val_keep[:6], val_hidden[:6], run / "pairs.png")
    try:
        plot_curve(run / "log.jsonl", run / "curve.png")
    except Exception as e:  # plotting is a convenience
        print(f"(no curve: {e})")
    print(f"stopped at step {step}; held-out loss {v:.4f}; run folder {run}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
