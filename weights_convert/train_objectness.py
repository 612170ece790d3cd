#!/usr/bin/env python3
"""Fit the objectness head (SPEC 5.3b) of a trained MFOS checkpoint.

The network stays frozen. For every query image of scatter sets (`synth
--scatter`: the object at a random place and scale among distractors) the
detector's candidate grid (src/estimator/detect.rs `candidate_boxes`) is
cropped, run through the encoder and the packed decoder against the object's
references (16 by farthest-point sampling, as the estimator picks them), and
each decoder token gets the label "its patch is mostly the object" (share of
the object's `mask_visib` pixels in the patch > 0.5). A logistic regression
on the standardized decoder outputs is fitted to those labels, the
standardization is folded into one Linear(dec_dim -> 1), and the checkpoint
is written again with that layer as `objectness.weight` / `objectness.bias`
and `"objectness": true` in its config (matrices stay f16 when they were).

    python weights_convert/train_objectness.py demo/mfos_demo.safetensors \\
        ~/.cache/mfos/data/train_scatter --out demo/mfos_demo.safetensors \\
        --cache ~/.cache/mfos/objectness/train_scatter.npz --check ~/.cache/mfos/data/val_scatter

`--probe-mlp 128:15` also fits a small MLP on the same tokens and reports it
beside the linear head on the `--check` sets (demo/MODEL.md: it ranks tokens
a little better but does not change the detector; nothing of it is written).

`--cache` keeps the decoder outputs of a set (they take minutes to compute on
2 cores) and reuses them when the file exists. `--check` reports the token
AUC and how often the peak of the image's objectness map lies on the object,
on other scatter sets (validation: not fitted on).
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fit_detect_score as fds  # noqa: E402
import st_io  # noqa: E402
import train  # noqa: E402
import train_data as td  # noqa: E402

SCALES = (0.9, 0.6, 0.4, 0.27)  # DetectOptions::default()
STRIDE = 0.5


def candidate_boxes(w, h, scales=SCALES, stride=STRIDE, crop_scale=td.CROP_SCALE):
    """The detector's grid (detect.rs `candidate_boxes`): x, y, w, h boxes."""
    out = []
    for s in scales:
        side = s * min(w, h)

        def starts(extent):
            room = max(extent - side, 0.0)
            n = int(np.ceil(room / (stride * side))) + 1
            return [0.5 * room] if n == 1 else [room * i / (n - 1) for i in range(n)]

        b = side / crop_scale
        for y in starts(h):
            for x in starts(w):
                out.append([x + 0.5 * side - 0.5 * b, y + 0.5 * side - 0.5 * b, b, b])
    return out


def _read_mask(path: Path) -> np.ndarray:
    import cv2
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise SystemExit(f"train_objectness: cannot read the mask {path} (a scatter set from `synth --scatter` has one per query)")
    return m


@torch.no_grad()
def extract(model, root: Path, max_queries=None, progress=True):
    """-> dict of arrays: z [C, S, dec] f16, lab [C, S] (mask share), q [C]
    (query index), box [C, 4], bbox [Q, 4] (`bbox_obj`, edge coordinates)."""
    n, p = model.cfg.img_size, model.cfg.patch_size
    g = n // p
    refs = {o.obj_id: o for o in td.load_bop(root, splits=("train",))}
    tests = {o.obj_id: o for o in td.load_bop(root, splits=("test",))}
    if not tests:
        raise SystemExit(f"train_objectness: no test split in {root}")
    zs, labs, qs, boxes, bboxes = [], [], [], [], []
    t0, qi = time.time(), 0
    for obj in sorted(tests):
        if obj not in refs:
            raise SystemExit(f"train_objectness: object {obj} of {root} has no reference (train) views")
        ov, rv = tests[obj], refs[obj]
        ri = [td.reference_input(rv, v, n) for v in td.fps(rv.view_dirs(), 16, 0)]
        fr = model.encode_image(torch.from_numpy(np.stack([r[0] for r in ri])))
        _, fa = model.encode_pose(fr, torch.from_numpy(np.stack([r[1] for r in ri])))
        cache = model.build_memory_cache(fa)
        gts = json.loads((root / "test" / f"{obj:06d}" / "scene_gt.json").read_text())
        for j, im in enumerate(sorted(gts, key=int)):
            if max_queries is not None and qi >= max_queries:
                break
            img = ov.images[j]
            h, w = img.shape[:2]
            mask = _read_mask(root / "test" / f"{obj:06d}" / "mask_visib" / f"{int(im):06d}_000000.png")
            mask3 = np.repeat(mask[..., None], 3, 2)
            bx = candidate_boxes(w, h)
            crops = [td.CropBox.from_bbox(b) for b in bx]
            x = torch.from_numpy(np.stack([td.normalize_chw(td.crop_image(img, c, n)) for c in crops]))
            z = model.decode_cached(model.encode_image(x), cache)
            lab = np.stack([td.crop_image(mask3, c, n)[..., 0].reshape(g, p, g, p).mean((1, 3)).reshape(-1) / 255.0
                            for c in crops])
            zs.append(z.numpy().astype(np.float16))
            labs.append(lab.astype(np.float16))
            qs.append(np.full(len(crops), qi))
            boxes.append(np.array(bx))
            bboxes.append(ov.bbox[j])
            qi += 1
        if progress:
            print(f"  {root.name}: object {obj}, {qi} queries, {time.time() - t0:.0f} s", flush=True)
    return {"z": np.concatenate(zs), "lab": np.concatenate(labs), "q": np.concatenate(qs),
            "box": np.concatenate(boxes), "bbox": np.array(bboxes, np.float64)}


def features(model, root, cache_path, max_queries=None):
    if cache_path and Path(cache_path).exists():
        d = dict(np.load(cache_path))
        print(f"decoder outputs of {root} from {cache_path}")
        return d
    d = extract(model, Path(root), max_queries)
    if cache_path:
        Path(cache_path).parent.mkdir(parents=True, exist_ok=True)
        np.savez(cache_path, **d)
    return d


def _train_bce(net, z, y, epochs, lr, batch, min_steps=0, cosine=False):
    """Train `net` (already built after the seed was set) on standardized
    features with the BCE loss, positives weighted by sqrt(neg/pos), AdamW;
    at least `min_steps` steps. Returns the standardization (mu, sd)."""
    zt = torch.from_numpy(z.astype(np.float32))
    yt = torch.from_numpy(y.astype(np.float32))
    mu, sd = zt.mean(0), zt.std(0) + 1e-6
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    pos = float(yt.sum())
    if pos == 0 or pos == len(yt):
        raise SystemExit("train_objectness: the labels are all one class (no object pixels in the crops?)")
    pw = torch.tensor(((len(yt) - pos) / pos) ** 0.5)
    per_epoch = -(-len(yt) // batch)
    epochs = max(epochs, -(-min_steps // per_epoch))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs * per_epoch) if cosine else None
    for _ in range(epochs):
        perm = torch.randperm(len(yt))
        for i in range(0, len(yt), batch):
            b = perm[i:i + batch]
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net((zt[b] - mu) / sd)[:, 0], yt[b], pos_weight=pw)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if sched:
                sched.step()
    return mu, sd


def fit(z: np.ndarray, y: np.ndarray, epochs=6, lr=3e-3, seed=0, min_steps=1500, batch=8192):
    """Logistic regression on standardized features (AdamW, positives weighted
    by sqrt(neg/pos)) -> (weight [dec], bias) acting on the raw features.
    At least `min_steps` steps: a small set gets more epochs (the shipped fit,
    2.2 M tokens, is 6 epochs of 264 steps)."""
    torch.manual_seed(seed)
    lin = torch.nn.Linear(z.shape[1], 1)
    mu, sd = _train_bce(lin, z, y, epochs, lr, batch, min_steps)
    w = (lin.weight.detach()[0] / sd).numpy().astype(np.float64)
    b = float(lin.bias.detach()[0] - (lin.weight.detach()[0] * mu / sd).sum())
    return w, b


def fit_mlp(z: np.ndarray, y: np.ndarray, hidden: int, epochs: int, lr=2e-3, seed=0, batch=8192):
    """A small MLP in the head's place, for comparison only (never written):
    Linear(dec -> hidden), GELU, Linear(hidden -> 1) on standardized
    features, AdamW with a cosine schedule, the linear fit's loss weighting.
    Returns a function raw features -> probability."""
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(z.shape[1], hidden), torch.nn.GELU(), torch.nn.Linear(hidden, 1))
    mu, sd = _train_bce(net, z, y, epochs, lr, batch, cosine=True)

    def predict(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            xt = torch.from_numpy(x.reshape(-1, x.shape[-1]).astype(np.float32))
            p = torch.sigmoid(net((xt - mu) / sd)[:, 0]).numpy().astype(np.float64)
        return p.reshape(x.shape[:-1])

    return predict


def _probe_spec(s: str):
    try:
        h, e = (int(v) for v in s.split(":"))
        if h > 0 and e > 0:
            return h, e
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected HIDDEN:EPOCHS (two positive integers), got {s!r}")


def auc(score, label) -> float:
    score, label = np.asarray(score, np.float64), np.asarray(label, bool)
    ranks = np.argsort(np.argsort(score, kind="stable"), kind="stable").astype(np.float64)
    npos = label.sum()
    return float((ranks[label].sum() - npos * (npos - 1) / 2) / (npos * (len(label) - npos)))


def heat_peaks(d, prob, ds=4):
    """Per query: the image's objectness map (mean over the tokens covering
    each pixel, as detect.rs builds it) and whether its peak lies in `bbox_obj`."""
    g = int(round(np.sqrt(prob.shape[1])))
    hits = []
    for qi, gt in enumerate(d["bbox"]):
        idx = np.where(d["q"] == qi)[0]
        boxes = d["box"][idx]
        w = int(round(max(b[0] + b[2] / 2 + 0.6 * b[2] for b in boxes)))
        h = int(round(max(b[1] + b[3] / 2 + 0.6 * b[3] for b in boxes)))
        acc = np.zeros((h // ds + 1, w // ds + 1))
        cnt = np.zeros_like(acc)
        for i, b in zip(idx, boxes):
            side = td.CROP_SCALE * b[2]
            x0, y0, st = b[0] + b[2] / 2 - side / 2, b[1] + b[3] / 2 - side / 2, side / g
            for k in range(g * g):
                r, c = divmod(k, g)
                a0, b0 = max(0, int((x0 + c * st) / ds)), max(0, int((y0 + r * st) / ds))
                a1, b1 = int(np.ceil((x0 + (c + 1) * st) / ds)), int(np.ceil((y0 + (r + 1) * st) / ds))
                acc[b0:b1, a0:a1] += prob[i, k]
                cnt[b0:b1, a0:a1] += 1
        heat = acc / np.maximum(cnt, 1)
        y, x = np.unravel_index(np.argmax(heat), heat.shape)
        px, py = (x + 0.5) * ds, (y + 0.5) * ds
        hits.append(gt[0] <= px <= gt[0] + gt[2] and gt[1] <= py <= gt[1] + gt[3])
    return np.array(hits)


def box_objectness(prob: np.ndarray, crop_scale=td.CROP_SCALE) -> np.ndarray:
    """[C, S] token probabilities -> [C]: the mean over the tokens inside the
    crop's box (detect.rs `box_objectness`)."""
    g = int(round(np.sqrt(prob.shape[1])))
    half = 0.5 / max(crop_scale, 1.0)
    inside = np.array([abs((i + 0.5) / g - 0.5) <= half + 1e-9 for i in range(g)])
    return prob[:, (inside[:, None] & inside[None, :]).reshape(-1)].mean(1)


def _grid_records(root: Path, reports, d):
    """The dumped grid candidates of `evaluate --detect --detect-candidates`
    reports on the set at `root`, each with the rows of `d` (its decoder
    outputs) that are its candidates: [(candidates, rows)]."""
    order = [(int(o.name), int(im)) for o in sorted((root / "test").iterdir()) if o.is_dir()
             for im in sorted(json.loads((o / "scene_gt.json").read_text()), key=int)]
    index = {k: i for i, k in enumerate(order)}
    out = []
    for path in reports:
        for r in json.loads(Path(path).read_text())["records"]:
            grid = [c for c in r.get("candidates") or [] if not c["refined"]]
            qi = index.get((r["scene_id"], r["im_id"]))
            if not grid or qi is None:
                continue
            rows = np.where(d["q"] == qi)[0]
            if len(rows) != len(grid) or not np.allclose(d["box"][rows], [c["bbox"] for c in grid], atol=1e-3):
                raise SystemExit(f"train_objectness: {path}: scene {r['scene_id']} image {r['im_id']}: its grid "
                                 f"candidates are not the decoder outputs' of {root} (another set or grid?)")
            out.append((grid, rows))
    if not out:
        raise SystemExit(f"train_objectness: no detection candidates of {root} in {', '.join(map(str, reports))} "
                         "(run evaluate --detect --detect-candidates on it)")
    return out


def rerank(grids, box_obj, refine=5, nms=0.5):
    """The detector's first stage with another box objectness: score = kept x
    inliers x objectness, the best `refine` after suppression. -> (queries whose
    best candidate has IoU >= 0.5, whose refined slots hold a box with IoU >= 0.5,
    whose slots hold an estimate pointing at one (target IoU >= 0.5))."""
    top1 = box = target = 0
    for grid, rows in grids:
        sc = np.array([fds.base_score(c) for c in grid]) * box_obj[rows]
        keep = fds.refined_slots(grid, sc, refine, nms, eligible=sc > 0)  # the detector's scores > 0
        top1 += bool(keep) and (grid[keep[0]]["iou"] or 0) >= 0.5
        box += any((grid[j]["iou"] or 0) >= 0.5 for j in keep)
        target += any((grid[j]["target_iou"] or 0) >= 0.5 for j in keep)
    return top1, box, target


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("weights", help="full MFOS .safetensors (its network is not changed)")
    ap.add_argument("data", nargs="+", help="scatter sets (synth --scatter) to fit on")
    ap.add_argument("--out", required=True, help="output .safetensors (may be the input)")
    ap.add_argument("--cache", nargs="*", default=[], help="one .npz per data set: decoder outputs, reused when present")
    ap.add_argument("--check", nargs="*", default=[], help="scatter sets to report on (not fitted on)")
    ap.add_argument("--check-cache", nargs="*", default=[])
    ap.add_argument("--max-queries", type=int, help="per set (tests)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--probe-mlp", nargs="*", type=_probe_spec, default=[], metavar="HIDDEN:EPOCHS",
                    help="also fit an MLP head of each size on the same tokens and report it on --check "
                         "(comparison only: the written head stays linear)")
    ap.add_argument("--rerank", nargs="*", default=[], metavar="REPORT",
                    help="evaluate --detect --detect-candidates reports of the one --check set: re-rank their "
                         "grid candidates with each head's box objectness (the detector's first stage)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.rerank and len(args.check) != 1:
        ap.error("--rerank: give exactly one --check set (the one the reports were made on)")
    if not args.weights.endswith(".safetensors") or not args.out.endswith(".safetensors"):
        ap.error("weights and --out must be .safetensors files")
    for name, sets, caches in (("--cache", args.data, args.cache), ("--check-cache", args.check, args.check_cache)):
        if caches and len(caches) != len(sets):
            ap.error(f"{name}: give one file per data set ({len(sets)}), got {len(caches)}")
    model = train.load_model(args.weights)
    cache = args.cache or [None] * len(args.data)
    sets = [features(model, r, c, args.max_queries) for r, c in zip(args.data, cache)]
    z = np.concatenate([s["z"].reshape(-1, s["z"].shape[-1]) for s in sets])
    y = np.concatenate([(s["lab"].reshape(-1) > 0.5) for s in sets])
    print(f"fit: {len(y)} tokens of {sum(len(s['bbox']) for s in sets)} queries, {int(y.sum())} on the object")
    w, b = fit(z, y)
    prob = lambda s: 1 / (1 + np.exp(-(s["z"].astype(np.float64) @ w + b)))  # noqa: E731
    print(f"fit set: token AUC {auc(prob(sets[0]).reshape(-1), sets[0]['lab'].reshape(-1) > 0.5):.4f}")
    probes = []
    for h, e in args.probe_mlp:
        t0 = time.time()
        probes.append((f"MLP probe (hidden {h}, {e} epochs)", fit_mlp(z, y, h, e)))
        print(f"fitted the MLP probe (hidden {h}, {e} epochs) in {time.time() - t0:.0f} s")
    check_cache = args.check_cache or [None] * len(args.check)
    for root, c in zip(args.check, check_cache):
        d = features(model, root, c, args.max_queries)
        heads = [("linear head", prob(d))] + [(name, f(d["z"])) for name, f in probes]
        for name, pr in heads:
            a = auc(pr.reshape(-1), d["lab"].reshape(-1) > 0.5)
            peaks = heat_peaks(d, pr)
            print(f"check {root}: {name}: token AUC {a:.4f}; objectness peak on the object in {peaks.sum()} of "
                  f"{len(peaks)} queries")
        if args.rerank:
            grids = _grid_records(Path(root), args.rerank, d)
            box_obj = [box_objectness(pr) for _, pr in heads]
            diff = np.concatenate([np.abs(box_obj[0][rows] - [c["features"]["objectness"] for c in grid])
                                   for grid, rows in grids])
            print(f"re-ranking the grid candidates of {len(grids)} queries (box objectness here against the "
                  f"reports' own: median |difference| {np.median(diff):.4f})")
            for (name, _), bo in zip(heads, box_obj):
                top1, box, target = rerank(grids, bo)
                print(f"  {name}: best candidate on the object (IoU >= 0.5) in {top1}; among the 5 refined a box "
                      f"on it in {box}, an estimate pointing at it in {target}")

    from safetensors.numpy import load_file
    from safetensors import safe_open
    tensors = load_file(args.weights)
    with safe_open(args.weights, framework="np") as f:
        meta = dict(f.metadata() or {})
    cfg = json.loads(meta["mfos_config"])
    cfg["objectness"] = True
    meta["mfos_config"] = json.dumps(cfg)
    dtype = tensors["head.weight"].dtype  # f16 matrices stay f16
    tensors["objectness.weight"] = w[None].astype(dtype)
    tensors["objectness.bias"] = np.array([b], tensors["head.bias"].dtype)
    st_io.save_file(args.out, tensors, meta)
    print(f"wrote {args.out} (objectness head: {w.size} weights, bias {b:+.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
