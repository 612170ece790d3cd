"""Train MFOS (the reference module `mfos_ref.MFOS`) on synthetic multi-view data.

    # data: the project's renderer, rich style, all views as one split
    cargo run --release --example synth -- --style rich --out D/train --seed 100 \\
        --objects 800 --views 48 --refs 48 --size 128 --min-fill 0.45 --max-fill 0.85 --quiet
    cargo run --release --example synth -- --style rich --out D/val --seed 200 \\
        --objects 12 --views 80 --refs 64 --size 128 --min-fill 0.45 --max-fill 0.85 --quiet
    python weights_convert/train.py --data D/train --val D/val --run ~/.cache/mfos/train/demo \\
        --model demo --steps 20000 [--resume] [--device cuda] [--max-minutes 9]

Everything of a run lives in `--run` (outside the clone): `last.pt` (model,
optimizer, step, RNG states: `--resume` continues exactly), `best.pt`,
`best_f16.safetensors` (converted with convert.py, as the Rust side loads it),
`log.jsonl` (one line per log interval and per validation) and `curve.png`.

Loss (SPEC 10): per query pixel `tau * |y^ - y| - log tau`, `|y^ - y|`
replaced by E = 1 off the proxy. The decoder cannot find the right reference
tokens by itself from scratch within a CPU budget (measured: it stays on the
trivial solution), so training adds a direct matching signal as a substitute
for CroCo pretraining: **cross-attention supervision**. For every query token
on the proxy, the reference tokens whose proxy coordinates lie within
`--match-radius` of the query token's own target coordinates are the ones
whose pointmap values the decoder should read; the loss is `-log` of the
attention mass (heads averaged, every decoder block) that falls on them. It
needs no depth and no object model: it is computed from the pointmaps alone.
A curriculum (`STAGES`) starts with few references, one of which shows the
query's own view (the copy task), then its nearest view, then FPS-selected
references only, as at inference. These terms only shape training; inference
is the paper's network unchanged.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
import augment  # noqa: E402
import mfos_ref as ref  # noqa: E402
import train_data as td  # noqa: E402

# --------------------------------------------------------------------------
# Model sizes
# --------------------------------------------------------------------------

PRESETS = {
    # CI smoke training.
    "tiny": dict(img_size=32, patch_size=8, enc_embed_dim=32, enc_depth=2, enc_num_heads=2,
                 pose_depth=1, pose_dec_depth=1, dec_embed_dim=48, dec_depth=2, dec_num_heads=2),
    # The shipped demo model: 2.8M parameters, 64 px crops, 64 tokens.
    "demo": dict(img_size=64, patch_size=8, enc_embed_dim=128, enc_depth=4, enc_num_heads=4,
                 pose_depth=1, pose_dec_depth=2, dec_embed_dim=128, dec_depth=4, dec_num_heads=4),
    # A wider one for GPU runs.
    "small": dict(img_size=96, patch_size=8, enc_embed_dim=192, enc_depth=6, enc_num_heads=6,
                  pose_depth=1, pose_dec_depth=2, dec_embed_dim=192, dec_depth=6, dec_num_heads=6),
}

# Curriculum: (fraction of the run where the stage starts, K references,
# queries per object, P(query view itself among the refs), P(nearest view among the refs)).
STAGES = [
    (0.00, 2, 2, 0.6, 0.4),
    (0.06, 4, 2, 0.2, 0.6),
    (0.18, 8, 4, 0.05, 0.5),
    (0.40, 12, 4, 0.0, 0.3),
    (0.70, 12, 4, 0.0, 0.1),
]


def stage_at(frac: float):
    cur = STAGES[0]
    for s in STAGES:
        if frac >= s[0]:
            cur = s
    return cur


# --------------------------------------------------------------------------
# Batches
# --------------------------------------------------------------------------

# Query crops (not loose): side 1.1-1.4x the box's longer side, centre +-8 % of the side.
CROP_JITTER = (1.1, 1.4, 0.08)
# Zoomed-in query crops (`--zoom-in`): side 0.5-1.0x the box's longer side,
# centre anywhere that keeps the crop inside the box (+-10 % of the side
# beyond it), so the network sees part views with their true coordinates:
# on a photo the object fills, every crop a detector tries is such a view.
ZOOM_IN = (0.5, 1.0, 0.1)


def parse_jitter(v) -> Tuple[float, float, float]:
    """`--crop-jitter` as "MIN,MAX,SHIFT" (or a 3-tuple) -> checked floats."""
    parts = v.split(",") if isinstance(v, str) else list(v)
    try:
        lo, hi, sh = (float(x) for x in parts)
    except (TypeError, ValueError):
        raise ValueError(f"--crop-jitter wants MIN,MAX,SHIFT (three numbers), got {v!r}") from None
    if not (0 < lo <= hi and 0 <= sh < 0.5):
        raise ValueError(f"--crop-jitter {v!r}: need 0 < MIN <= MAX and 0 <= SHIFT < 0.5")
    return lo, hi, sh


def check_shares(p_loose: float, p_zoom: float, p_neg: float = 0.0) -> None:
    """The loose-box and zoom-in shares pick one query crop kind each; the
    negatives share is drawn apart from them (a slot of another object)."""
    if not (0 <= p_loose and 0 <= p_zoom and p_loose + p_zoom <= 1):
        raise ValueError(f"--loose-box {p_loose} and --zoom-in {p_zoom}: shares need 0 <= each and a sum <= 1")
    if not 0 <= p_neg < 1:
        raise ValueError(f"--negatives {p_neg}: the share must be in [0, 1)")


class Sampler:
    """Builds training batches from in-memory views, with the inference crops
    for references and jittered crops for queries."""

    def __init__(self, objs: List[td.ObjectViews], n: int, seed: int,
                 aug: Optional[augment.AugmentConfig] = None, p_loose: float = 0.0,
                 jitter: Tuple[float, float, float] = CROP_JITTER, p_zoom: float = 0.0,
                 p_neg: float = 0.0):
        """`aug`: phone-capture augmentation (queries: all ops; references:
        the photometric ones, their pointmap is the estimator's); `p_loose`:
        share of queries cropped from a loose user box; `jitter`: the other
        queries' crop (min and max side over the box's longer side, centre
        shift as a share of the side); `p_zoom`: share of queries cropped
        inside the object (ZOOM_IN); `p_neg`: share of query slots that show
        another object of the pool (a crop of one of its views, cropped like
        a query) with no target: every pixel is off the proxy (E = 1), so
        the network learns low confidence on objects the references do not
        show, the distractors a detector's candidates land on."""
        check_shares(p_loose, p_zoom, p_neg)
        distinct = len({id(o) for o in objs})
        if p_neg > 0 and distinct < 2:
            # Without a second object there is nothing to show as a negative:
            # say so rather than train without any.
            raise ValueError(f"--negatives {p_neg} needs at least two distinct objects in --data, "
                             f"the pool has {distinct} ({len(objs)} entries; FOLDER*N repeats one object)")
        self.objs, self.n = objs, n
        self.rng = np.random.default_rng(seed)
        self.dirs = [o.view_dirs() for o in objs]
        self.aug, self.p_loose, self.p_zoom, self.p_neg = aug, p_loose, p_zoom, p_neg
        self.jitter = parse_jitter(jitter)
        if aug is not None:
            self.ref_aug = dataclasses.replace(aug, p_distort=0.0, p_trunc=0.0)

    def _query_crop(self, ov, v):
        r = self.rng
        x, y, w, h = ov.bbox[v]
        u = r.random()  # one draw picks the kind: p_zoom = 0 draws as before
        if u < self.p_loose:
            # A user's box: 0.85-1.6x the object, its centre off by up to 15 %.
            side = r.uniform(0.85, 1.6) * 1.2 * max(w, h)
            cx = x + 0.5 * w + r.uniform(-0.15, 0.15) * side
            cy = y + 0.5 * h + r.uniform(-0.15, 0.15) * side
        elif u < self.p_loose + self.p_zoom:
            lo, hi, sh = ZOOM_IN
            side = r.uniform(lo, hi) * max(w, h)
            cx = x + 0.5 * w + r.uniform(-0.5, 0.5) * max(w - side, 0.0) + r.uniform(-sh, sh) * side
            cy = y + 0.5 * h + r.uniform(-0.5, 0.5) * max(h - side, 0.0) + r.uniform(-sh, sh) * side
        else:
            lo, hi, sh = self.jitter
            side = r.uniform(lo, hi) * max(w, h)
            cx = x + 0.5 * w + r.uniform(-sh, sh) * side
            cy = y + 0.5 * h + r.uniform(-sh, sh) * side
        return td.CropBox(cx - 0.5 * side, cy - 0.5 * side, side)

    def _other(self, ov):
        """A random pool entry that is not `ov` (`FOLDER*N` repeats hold the
        same object N times, so compare identity; the constructor made sure
        there is one)."""
        others = [o for o in self.objs if o is not ov]
        return others[int(self.rng.integers(len(others)))]

    def _aug(self, cfg):
        if cfg is None:
            return None
        return lambda img, pm, mask: augment.augment(img, pm, mask, self.rng, cfg)

    def batch(self, b: int, k: int, q: int, p_copy: float, p_near: float) -> Dict[str, np.ndarray]:
        r, n = self.rng, self.n
        # Every object must supply q queries + k references: cap k by the smallest object.
        k = max(1, min(k, min(len(d) for d in self.dirs) - q))
        oi = r.choice(len(self.objs), size=b, replace=len(self.objs) < b)
        out = {name: [] for name in ("q_img", "q_pm", "q_mask", "r_img", "r_pm", "r_mask")}
        for o in oi:
            ov, dirs = self.objs[o], self.dirs[o]
            nv = len(dirs)
            qv = r.choice(nv, size=q, replace=False)
            cands = np.setdiff1d(np.arange(nv), qv)
            refs = [int(cands[i]) for i in td.fps(dirs[cands], k, int(r.integers(len(cands))))]
            for i, v in enumerate(qv[: min(q, k)]):
                u = r.random()
                if u < p_copy:
                    refs[i] = int(v)
                elif u < p_copy + p_near:
                    ang = dirs[cands] @ dirs[v]
                    near = int(cands[int(np.argmax(ang))])
                    if near not in refs:
                        refs[i] = near
            r.shuffle(refs)
            raug, qaug = self._aug(self.aug and self.ref_aug), self._aug(self.aug)
            for v in refs:
                img, pm, mask, _ = td.reference_input(ov, v, n, raug)
                out["r_img"].append(img), out["r_pm"].append(pm), out["r_mask"].append(mask)
            for v in qv:
                # Share 0 makes no draw, so the batches are those of before the option.
                if self.p_neg > 0 and r.random() < self.p_neg:
                    ov2 = self._other(ov)
                    v2 = int(r.integers(len(ov2.images)))
                    img, pm, mask, _ = td.query_input(ov2, v2, n, self._query_crop(ov2, v2), qaug)
                    pm, mask = np.zeros_like(pm), np.zeros_like(mask)
                else:
                    img, pm, mask, _ = td.query_input(ov, int(v), n, self._query_crop(ov, int(v)), qaug)
                out["q_img"].append(img), out["q_pm"].append(pm), out["q_mask"].append(mask)
        res = {key: np.stack(val) for key, val in out.items()}
        for key, per in (("q", q), ("r", k)):
            for name in ("img", "pm", "mask"):
                a = res[f"{key}_{name}"]
                res[f"{key}_{name}"] = a.reshape(b, per, *a.shape[1:])
        return res


# --------------------------------------------------------------------------
# Batched forward (packed queries per object), with the attention maps
# --------------------------------------------------------------------------

def forward_train(model: ref.MFOS, q_img, r_img, r_pm, want_attn: bool = False):
    """Queries [B, Q, 3, N, N] against their object's references [B, K, 3, N, N].

    Equal to `model.forward` per object (tests/test_train.py checks it); the
    B objects run as one batch. Returns (raw head output [B*Q, 4, N, N],
    per decoder block the head-averaged cross-attention [B, Q*S, K*S] or []).
    """
    b, q = q_img.shape[:2]
    k = r_img.shape[1]
    n = q_img.shape[-1]
    feats = model.encode_image(torch.cat([q_img.reshape(b * q, 3, n, n), r_img.reshape(b * k, 3, n, n)]))
    fq, fr = feats[: b * q], feats[b * q:]
    _, fr_aug = model.encode_pose(fr, r_pm.reshape(b * k, 3, n, n))
    s, dev = fq.shape[1], fq.device
    mem = model.decoder_embed(fr_aug).reshape(b, k * s, -1)
    x = model.decoder_embed(fq)
    grid = ref.grid_positions(model.cfg.grid, dev)
    xpos = grid[None].expand(b * q, -1, -1)
    qpos = grid.repeat(q, 1)[None].expand(b, -1, -1)
    mpos = grid.repeat(k, 1)[None].expand(b, -1, -1)
    attn_maps = []
    for blk in model.dec_blocks:
        x = x + blk.attn(blk.norm1(x), xpos)
        y_ = blk.norm_y(mem)
        ca = blk.cross_attn
        d = x.shape[-1]
        xq = blk.norm2(x).reshape(b, q * s, d)
        qh = ca.rope(ref.split_heads(ca.projq(xq), ca.heads), qpos)
        kh = ca.rope(ref.split_heads(ca.projk(y_), ca.heads), mpos)
        vh = ref.split_heads(ca.projv(y_), ca.heads)
        logits = (qh * qh.shape[-1] ** -0.5) @ kh.transpose(-2, -1)
        p = torch.softmax(logits, dim=-1)
        if want_attn:
            attn_maps.append(p.mean(dim=1))
        out = ca.proj(ref.merge_heads(p @ vh)).reshape(b * q, s, d)
        x = x + out
        x = x + blk.mlp(blk.norm3(x))
    z = model.dec_norm(x)
    return model.head.raw(z), attn_maps, fr_aug


def token_coords(pm: torch.Tensor, mask: torch.Tensor, patch: int):
    """Pointmap [M, 3, N, N] + mask [M, N, N] -> per token mean coords [M, S, 3]
    and validity (at least half of the token's pixels on the proxy) [M, S]."""
    m = mask.float()[:, None]
    num = F.avg_pool2d(pm * m, patch)
    den = F.avg_pool2d(m, patch)
    c = (num / den.clamp_min(1e-6)).flatten(2).transpose(1, 2)
    return c, den.flatten(1) >= 0.5


def losses(model, batch, match_radius: float, attn_weight: float, aux=None, aux_weight: float = 0.0):
    """-> (total, dict of scalars). `aux`: the training-only linear probe that
    reads each reference's own pointmap back from its pose-injected tokens."""
    cfg = model.cfg
    b, q = batch["q_img"].shape[:2]
    k = batch["r_img"].shape[1]
    raw, maps, fr_aug = forward_train(model, batch["q_img"], batch["r_img"], batch["r_pm"],
                                      want_attn=attn_weight > 0)
    pred, logc = raw[:, :3], raw[:, 3]
    n = cfg.img_size
    tgt = batch["q_pm"].reshape(b * q, 3, n, n)
    mask = batch["q_mask"].reshape(b * q, n, n)
    err = torch.linalg.vector_norm(pred - tgt, dim=1)
    e = torch.where(mask, err, torch.ones_like(err))
    logc = logc.clamp(-8.0, 8.0)  # keeps exp finite early on; the optimum is far inside
    tau = torch.exp(logc)
    if cfg.conf_mode == "1+exp":
        tau = 1.0 + tau
    pix = tau * e - torch.log(tau)
    l_pix = pix.mean()
    stats = {"pix": float(l_pix.detach()), "err": float(err.detach()[mask].median()) if mask.any() else float("nan")}
    total = l_pix
    if aux is not None and aux_weight > 0:
        # Reference tokens must carry their coordinates for the decoder to copy:
        # an L1 read-out of the reference pointmap from F' (on-proxy pixels).
        rp = ref.unpatchify(aux(fr_aug), cfg.patch_size, 3)
        rt = batch["r_pm"].reshape(b * k, 3, n, n)
        rm = batch["r_mask"].reshape(b * k, 1, n, n).float()
        l_aux = ((rp - rt).abs() * rm).sum() / (3 * rm.sum()).clamp_min(1.0)
        total = total + aux_weight * l_aux
        stats["aux"] = float(l_aux.detach())
    if maps:
        qc, qv = token_coords(tgt, mask, cfg.patch_size)                      # [B*Q, S, 3]
        rc, rv = token_coords(batch["r_pm"].reshape(b * k, 3, n, n),
                              batch["r_mask"].reshape(b * k, n, n), cfg.patch_size)
        s = qc.shape[1]
        qc, qv = qc.reshape(b, q * s, 3), qv.reshape(b, q * s)
        rc, rv = rc.reshape(b, k * s, 3), rv.reshape(b, k * s)
        dist = torch.cdist(qc, rc)                                          # [B, Q*S, K*S]
        target = (dist < match_radius) & rv[:, None, :] & qv[:, :, None]
        rows = target.any(-1)
        if rows.any():
            l_att = 0.0
            for p in maps:
                mass = (p * target).sum(-1)
                l_att = l_att + (-torch.log(mass.clamp_min(1e-6)))[rows].mean()
            l_att = l_att / len(maps)
            total = total + attn_weight * l_att
            stats["att"] = float(l_att.detach())
            # Share of query tokens whose strongest last-block attention is on a right token.
            top = maps[-1].argmax(-1, keepdim=True)
            stats["hit"] = float(torch.gather(target, 2, top)[..., 0][rows].float().mean())
    stats["loss"] = float(total.detach())
    return total, stats


class BatchStream(torch.utils.data.IterableDataset):
    """Endless batches of one curriculum stage, built in DataLoader workers
    (each worker its own RNG stream)."""

    def __init__(self, sampler: "Sampler", b: int, stage, seed: int):
        self.sampler, self.b, self.stage, self.seed = sampler, b, stage, seed

    def __iter__(self):
        info = torch.utils.data.get_worker_info()
        wid = info.id if info else 0
        self.sampler.rng = np.random.default_rng([self.seed, wid])
        _, k, q, p_copy, p_near = self.stage
        while True:
            yield {key: torch.from_numpy(v) for key, v in self.sampler.batch(self.b, k, q, p_copy, p_near).items()}


def to_torch(batch, device):
    return {key: torch.from_numpy(v).to(device) for key, v in batch.items()}


# --------------------------------------------------------------------------
# Validation: coordinate error, PnP rotation error, nearest-ref baseline
# --------------------------------------------------------------------------

def rot_err_deg(ra, rb) -> float:
    c = (np.trace(ra @ rb.T) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def nearest_ref_rotation(r_ref: np.ndarray, r_gt: np.ndarray) -> np.ndarray:
    """The reference rotation turned about the optical axis to best match r_gt."""
    m = r_ref @ r_gt.T
    th = math.atan2(m[0, 1] - m[1, 0], m[0, 0] + m[1, 1])
    c, s = math.cos(th), math.sin(th)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return rz @ r_ref


def have_cv2() -> bool:
    try:
        import cv2  # noqa: F401
        return True
    except ImportError:
        return False


def pnp(coords, conf, kc, centre, size, tau_min=1.5, seed=0, px=5.0):
    import cv2
    keep = conf > tau_min
    if keep.sum() < 6:
        return None
    v, u = np.nonzero(keep)
    w = conf[keep].astype(np.float64)
    rng = np.random.default_rng(seed)
    if len(u) > 1024:
        idx = rng.choice(len(u), 1024, replace=False, p=w / w.sum())
        u, v = u[idx], v[idx]
    obj = (np.asarray(centre) + coords[:, v, u].T.astype(np.float64) * np.asarray(size) / 2)
    img = np.stack([u, v], 1).astype(np.float64)
    fx, fy, cx, cy = kc
    km = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], np.float64)
    ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, km, None, iterationsCount=1000, reprojectionError=px,
                                             confidence=0.999, flags=cv2.SOLVEPNP_SQPNP)
    if not ok or inl is None or len(inl) < 4:
        return None
    return cv2.Rodrigues(rvec)[0], tvec[:, 0]


@torch.no_grad()
def object_maps(model, ov, k: int, max_queries: int, device="cpu"):
    """The network on one validation object as at inference: K FPS references
    from the `train` split, the first `max_queries` `test` views cropped around
    bbox_obj. -> (FPS-selected reference views, query views, query inputs, raw
    head output [Q, 4, N, N] as numpy)."""
    n = model.cfg.img_size
    refs_all = [i for i, s in enumerate(ov.split_of) if s == "train"]
    queries = [i for i, s in enumerate(ov.split_of) if s == "test"][:max_queries]
    sel = [refs_all[i] for i in td.fps(ov.view_dirs()[refs_all], k, 0)]
    ri, rp = zip(*[td.reference_input(ov, v, n)[:2] for v in sel])
    qs = [td.query_input(ov, v, n) for v in queries]
    qi = torch.from_numpy(np.stack([x[0] for x in qs]))[None].to(device)
    raw, _, _ = forward_train(model, qi, torch.from_numpy(np.stack(ri))[None].to(device),
                              torch.from_numpy(np.stack(rp))[None].to(device))
    return sel, queries, qs, raw.cpu().numpy()


@torch.no_grad()
def validate(model, val_objs, k: int, device, max_queries: int = 4, tau_min: float = 1.5):
    model.eval()
    use_pnp = have_cv2()   # a GPU machine may lack OpenCV: coordinate error only there
    rot, trans, base, cerr, acc, bacc = [], [], [], [], [], []
    for ov in val_objs:
        sel, queries, qs, raw = object_maps(model, ov, k, max_queries, device)
        dirs = ov.view_dirs()
        for j, v in enumerate(queries):
            coords, conf = raw[j, :3], np.exp(np.clip(raw[j, 3], -30, 30))
            _, tgt, mask, kc = qs[j]
            if mask.any():
                cerr.append(float(np.median(np.linalg.norm(coords - tgt, axis=0)[mask])))
            res = pnp(coords, conf, kc, ov.centre, ov.size, tau_min) if use_pnp else None
            if res is None:
                re, te = 180.0, 1.0
            else:
                re, te = rot_err_deg(res[0], ov.R[v]), float(np.linalg.norm(res[1] - ov.t[v]))
            rot.append(re), trans.append(te), acc.append(re < 10 and te < 0.10)
            near = sel[int(np.argmax(dirs[sel] @ dirs[v]))]
            be = rot_err_deg(nearest_ref_rotation(ov.R[near], ov.R[v]), ov.R[v])
            base.append(be), bacc.append(be < 10)
    model.train()
    return {"val_rot_med": float(np.median(rot)), "val_trans_med": float(np.median(trans)),
            "val_acc10": 100 * float(np.mean(acc)), "val_coord_err": float(np.median(cerr)),
            "base_rot_med": float(np.median(base)), "base_acc10": 100 * float(np.mean(bacc))}


# --------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------

def export_f16(model, path: Path):
    import convert
    tmp = path.with_suffix(".tmp.pth")
    torch.save({"model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
                "config": model.cfg.to_dict()}, tmp)
    convert.convert(tmp, path, f16=True, log=lambda *a, **k: None)
    tmp.unlink()


T_START = time.time()  # wall-clock origin of the run (moved back on --resume)


def save_state(path: Path, model, opt, step, sampler, best, extra):
    tmp = path.with_suffix(".tmp")
    torch.save({"model": model.state_dict(), "config": model.cfg.to_dict(), "opt": opt.state_dict(),
                "step": step, "elapsed_s": time.time() - T_START, "np_rng": sampler.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                "best": best, **extra}, tmp)
    os.replace(tmp, path)


def plot_curve(log_path: Path, out: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [json.loads(x) for x in log_path.read_text().splitlines() if x.strip()]
    tr = [r for r in rows if "loss" in r]
    va = [r for r in rows if "val_rot_med" in r]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    if tr:
        ax[0].plot([r["step"] for r in tr], [r["pix"] for r in tr], label="pixel loss (SPEC 10)")
        if "att" in tr[-1]:
            ax[0].plot([r["step"] for r in tr], [r.get("att", np.nan) for r in tr], label="attention loss")
        ax[0].set_xlabel("step"), ax[0].legend(), ax[0].set_title("training loss")
        ax[1].plot([r["step"] for r in tr], [r["err"] for r in tr], label="train median coord error")
    if va:
        ax[1].plot([r["step"] for r in va], [r["val_coord_err"] for r in va], "o-", label="val median coord error")
        ax[2].plot([r["step"] for r in va], [r["val_rot_med"] for r in va], "o-", label="network: median rot err (deg)")
        ax[2].plot([r["step"] for r in va], [r["base_rot_med"] for r in va], "--", label="nearest-ref baseline")
        ax[2].plot([r["step"] for r in va], [r["val_acc10"] for r in va], "s-", label="network: 10deg/10cm acc (%)")
        ax[2].set_ylim(0, 180)
    ax[1].set_xlabel("step"), ax[1].set_title("normalized coordinate error")
    ax[2].set_xlabel("step"), ax[2].set_title("validation (unseen objects, K=16)")
    for a in ax:
        if a.get_legend_handles_labels()[0]:
            a.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)


# --------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------

def load_init(model: torch.nn.Module, path: str) -> dict:
    """Load MFOS weights from a `.safetensors` file or a run's `.pt` (its
    "model"); returns the rest of the `.pt` state ({} for safetensors)."""
    if path.endswith(".safetensors"):
        from safetensors.torch import load_file
        model.load_state_dict({k: v.float() for k, v in load_file(path).items()})
        return {}
    state = torch.load(path, map_location="cpu", weights_only=False)
    model.load_state_dict(state["model"])
    return state


def load_model(path: str) -> ref.MFOS:
    """An MFOS with its own config, in eval mode, from a run's `.pt` ("config",
    "model") or a full converted `.safetensors` (its `mfos_config` metadata)."""
    if not path.endswith(".safetensors"):
        state = torch.load(path, map_location="cpu", weights_only=False)
        model = ref.MFOS(ref.MfosConfig.from_dict(state["config"]))
        model.load_state_dict(state["model"])
        return model.eval()
    from safetensors import safe_open
    with safe_open(path, framework="pt") as f:
        meta = f.metadata() or {}
    if meta.get("mfos_contents", "full") != "full" or "mfos_config" not in meta:
        raise SystemExit(f"{path}: not a full MFOS checkpoint (no mfos_config metadata, or partial)")
    model = ref.MFOS(ref.MfosConfig.from_json(meta["mfos_config"]))
    load_init(model, path)
    return model.eval()


def adamw(named_params, lr: float, wd: float, no_decay=lambda name, p: p.dim() < 2):
    """AdamW (0.9, 0.95) with weight decay on the matrices only (`no_decay`
    picks the parameters without it: biases and norms by default)."""
    decay = [p for nm, p in named_params if not no_decay(nm, p)]
    rest = [p for nm, p in named_params if no_decay(nm, p)]
    return torch.optim.AdamW([{"params": decay, "weight_decay": wd}, {"params": rest, "weight_decay": 0.0}],
                             lr=lr, betas=(0.9, 0.95))


def run_fraction(args, step: int, t_start: float) -> float:
    """How far a run is, 0..1: by steps, or by wall time when it is scheduled
    by time (`--schedule-by-time --max-minutes`), whichever is further."""
    f = step / args.steps
    if args.schedule_by_time and args.max_minutes:
        f = max(f, (time.time() - t_start) / (60 * args.max_minutes))
    return min(1.0, f)


def cosine_lr(args, step: int, t_start: float) -> float:
    """Linear warmup over `--warmup` steps, then cosine from `--lr` to `--min-lr`."""
    if step < args.warmup:
        return args.lr * (step + 1) / args.warmup
    w = args.warmup / args.steps
    f = min(1.0, max(0.0, (run_fraction(args, step, t_start) - w) / max(1e-9, 1 - w)))
    return args.min_lr + 0.5 * (args.lr - args.min_lr) * (1 + math.cos(math.pi * f))


def load_pool(folders: List[str]) -> List[td.ObjectViews]:
    """Training objects of every folder, in order. `FOLDER*N` repeats a folder's
    objects N times in the pool (loaded once), so a small source such as a few
    real captures is drawn as often as N times its size."""
    objs = []
    for d in folders:
        path, _, times = d.rpartition("*") if "*" in d else (d, "", "1")
        if not times.isdigit() or int(times) < 1:
            raise SystemExit(f"--data {d}: a repeat count after '*' must be a positive integer")
        objs += td.load_bop(path, splits=("train", "test")) * int(times)
    return objs


def build_config(args) -> ref.MfosConfig:
    d = dict(PRESETS[args.model])
    if args.img_size:
        d["img_size"] = args.img_size
    if args.config:
        d.update(json.loads(args.config))
    return ref.MfosConfig(**d)


def init_weights(model: torch.nn.Module, seed: int):
    """ViT-style init: truncated-normal 0.02 linears, xavier patch embeddings."""
    torch.manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.Linear):
            torch.nn.init.trunc_normal_(m.weight, std=0.02)
            torch.nn.init.zeros_(m.bias)
        elif isinstance(m, torch.nn.Conv2d):
            w = m.weight.data
            torch.nn.init.xavier_uniform_(w.view(w.shape[0], -1))
            torch.nn.init.zeros_(m.bias)
        elif isinstance(m, torch.nn.LayerNorm):
            torch.nn.init.ones_(m.weight)
            torch.nn.init.zeros_(m.bias)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, nargs="+",
                    help="training BOP folders (synth renders, capture import --bop); FOLDER*N repeats one N times")
    ap.add_argument("--val", help="validation BOP folder (train split = references, test = queries)")
    ap.add_argument("--run", required=True, help="run folder (state, logs, weights); outside the clone")
    ap.add_argument("--model", default="demo", choices=sorted(PRESETS))
    ap.add_argument("--img-size", type=int, default=0)
    ap.add_argument("--config", help="JSON of MfosConfig fields overriding the preset")
    ap.add_argument("--init", help="start from these weights (.pt state or .safetensors)")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--batch", type=int, default=4, help="objects per step")
    ap.add_argument("--lr", type=float, default=6e-4)
    ap.add_argument("--min-lr", type=float, default=1e-5)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--wd", type=float, default=0.05)
    ap.add_argument("--attn-weight", type=float, default=0.5)
    ap.add_argument("--match-radius", type=float, default=0.2)
    ap.add_argument("--aux-weight", type=float, default=1.0,
                    help="weight of the reference pointmap read-out from F' (training only)")
    ap.add_argument("--stages", help="JSON list of [start_fraction, K, queries, p_copy, p_near] (default STAGES)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--augment", type=float, default=0.0,
                    help="phone-capture augmentation (augment.py): its probabilities times this (0: off, 1: defaults)")
    ap.add_argument("--loose-box", type=float, default=0.0,
                    help="share of queries cropped from a loose user box (size 0.85-1.6x, centre +-15 %%)")
    ap.add_argument("--crop-jitter", default=",".join(map(str, CROP_JITTER)),
                    help="the other queries' crop: MIN,MAX,SHIFT (side MIN-MAX x the box's longer side, "
                         "centre +-SHIFT x the side; default %(default)s)")
    ap.add_argument("--zoom-in", type=float, default=0.0,
                    help="share of queries cropped inside the object (side 0.5-1.0x its box, "
                         "the crop inside the box): part views, as on photos the object fills")
    ap.add_argument("--negatives", type=float, default=0.0,
                    help="share of queries showing another object of the pool, every pixel off the proxy: "
                         "low confidence on objects the references do not show (detection's distractors)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--max-minutes", type=float, default=0, help="stop (and save) after this wall time")
    ap.add_argument("--log-every", type=int, default=25)
    ap.add_argument("--val-every", type=int, default=500)
    ap.add_argument("--save-every", type=int, default=200)
    ap.add_argument("--val-k", type=int, default=16)
    ap.add_argument("--val-objects", type=int, default=12)
    ap.add_argument("--max-objects", type=int, default=0, help="use only the first N training objects")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--workers", type=int, default=0,
                    help="batch-building processes (GPU runs; 0 = in the training process, exactly resumable)")
    ap.add_argument("--schedule-by-time", action="store_true",
                    help="curriculum and LR follow elapsed/--max-minutes instead of step/--steps")
    args = ap.parse_args(argv)
    try:
        args.crop_jitter = parse_jitter(args.crop_jitter)
        check_shares(args.loose_box, args.zoom_in, args.negatives)
    except ValueError as e:
        ap.error(str(e))

    global T_START
    t_start = T_START = time.time()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    if args.device == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    run = Path(args.run).expanduser()
    run.mkdir(parents=True, exist_ok=True)
    last = run / "last.pt"

    state = torch.load(last, map_location="cpu", weights_only=False) if args.resume and last.exists() else None
    cfg = ref.MfosConfig.from_dict(state["config"]) if state else build_config(args)
    model = ref.MFOS(cfg)
    init_weights(model, args.seed)
    init_aux = None
    if state:
        model.load_state_dict(state["model"])
    elif args.init:
        # A run's .pt also holds the auxiliary head: keep it, so its loss
        # does not restart from random and push on the encoder.
        init_aux = load_init(model, args.init).get("aux")
    model.to(device).train()
    nparam = sum(p.numel() for p in model.parameters())

    if args.stages:
        STAGES[:] = [tuple(x) for x in json.loads(args.stages)]
    aux = torch.nn.Linear(cfg.enc_embed_dim, cfg.patch_size ** 2 * 3)
    torch.nn.init.trunc_normal_(aux.weight, std=0.02), torch.nn.init.zeros_(aux.bias)
    if state and "aux" in state:
        aux.load_state_dict(state["aux"])
    elif init_aux is not None:
        aux.load_state_dict(init_aux)
    aux.to(device)
    params = list(model.named_parameters()) + [("aux." + k, v) for k, v in aux.named_parameters()]
    opt = adamw(params, args.lr, args.wd)
    if state:
        opt.load_state_dict(state["opt"])

    t0 = time.time()
    objs = load_pool(args.data)
    if args.max_objects:
        objs = objs[: args.max_objects]
    val_objs = td.load_bop(args.val)[: args.val_objects] if args.val else []
    print(f"train: {len(objs)} objects x {len(objs[0].images)} views from {args.data}; "
          f"val: {len(val_objs)} objects{'' if have_cv2() else ' (no OpenCV: no PnP in validation)'}; loaded in {time.time() - t0:.1f} s", flush=True)
    print(f"model: {nparam / 1e6:.2f}M parameters, config {cfg.to_json()}", flush=True)

    aug = augment.AugmentConfig.scaled(args.augment) if args.augment > 0 else None
    try:
        sampler = Sampler(objs, cfg.img_size, args.seed, aug, args.loose_box, args.crop_jitter, args.zoom_in,
                          args.negatives)
    except ValueError as e:
        ap.error(str(e))
    step, best = 0, None
    if state:
        step, best = state["step"], state["best"]
        # A time-scheduled run continues its schedule where it stopped.
        t_start = T_START = t_start - state.get("elapsed_s", 0.0)
        sampler.rng.bit_generator.state = state["np_rng"]
        torch.set_rng_state(state["torch_rng"])
        print(f"resumed from {last} at step {step} (best val {best})", flush=True)
    log = open(run / "log.jsonl", "a")

    def progress_frac(i):
        return run_fraction(args, i, t_start)

    def lr_at(i):
        return cosine_lr(args, i, t_start)

    def do_val(i):
        nonlocal best
        if not val_objs:
            return
        tv = time.time()
        v = validate(model, val_objs, args.val_k, device)
        v.update(step=i, val_s=round(time.time() - tv, 1))
        log.write(json.dumps(v) + "\n"), log.flush()
        print(f"\n[val @ {i}] " + " ".join(f"{k}={v[k]:.3g}" for k in v if k != "step"), flush=True)
        score = (v["val_acc10"], -v["val_rot_med"], -v["val_coord_err"])
        if best is None or tuple(score) > tuple(best):
            best = list(score)
            torch.save({"model": model.state_dict(), "config": cfg.to_dict(), "step": i, "val": v}, run / "best.pt")
            export_f16(model, run / "best_f16.safetensors")
            (run / "best_val.json").write_text(json.dumps(v, indent=1))

    bar = None
    if not args.no_progress:
        from tqdm import tqdm
        bar = tqdm(total=args.steps, initial=step, dynamic_ncols=True, smoothing=0.05)
    data_s, data_n, acc = 0.0, 0, {}
    stopped_early = False
    loader, loader_stage = None, None
    while step < args.steps:
        stage = stage_at(progress_frac(step))
        _, k, q, p_copy, p_near = stage
        td0 = time.time()
        if args.workers > 0:
            if stage != loader_stage:
                loader = iter(torch.utils.data.DataLoader(
                    BatchStream(sampler, args.batch, stage, args.seed + step), batch_size=None,
                    num_workers=args.workers, persistent_workers=False, prefetch_factor=4))
                loader_stage = stage
            batch = {key: v.to(device, non_blocking=True) for key, v in next(loader).items()}
        else:
            batch = to_torch(sampler.batch(args.batch, k, q, p_copy, p_near), device)
        data_s += time.time() - td0
        data_n += args.batch * (k + q)
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        loss, st = losses(model, batch, args.match_radius, args.attn_weight, aux, args.aux_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for _, p in params], 1.0)
        opt.step()
        step += 1
        for key, val in st.items():
            acc.setdefault(key, []).append(val)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"K={k} loss={st['loss']:.3f} err={st['err']:.3f} att={st.get('att', 0):.2f} hit={st.get('hit', 0):.2f} "
                                f"views/s(data)={data_n / max(data_s, 1e-9):.0f}")
        if step % args.log_every == 0:
            row = {key: float(np.nanmean(v)) for key, v in acc.items()}
            row.update(step=step, k=k, lr=lr_at(step), elapsed_s=round(time.time() - t_start, 1),
                       data_views_per_s=round(data_n / max(data_s, 1e-9), 1))
            log.write(json.dumps(row) + "\n"), log.flush()
            if bar is None:
                print(json.dumps(row), flush=True)
            acc = {}
        if step % args.save_every == 0:
            save_state(last, model, opt, step, sampler, best, {"aux": aux.state_dict()})
        if step % args.val_every == 0:
            do_val(step)
        if args.max_minutes and time.time() - t_start > 60 * args.max_minutes:
            stopped_early = True
            break
    if bar is not None:
        bar.close()
    save_state(last, model, opt, step, sampler, best, {"aux": aux.state_dict()})
    if step % args.val_every != 0 or stopped_early:
        do_val(step)
    log.close()
    try:
        plot_curve(run / "log.jsonl", run / "curve.png")
    except Exception as e:  # plotting is a convenience
        print(f"(no curve: {e})")
    print(f"stopped at step {step}; best {best}; run folder {run}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
