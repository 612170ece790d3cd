#!/usr/bin/env python3
"""PyTorch latency of the MFOS base model (random weights), as one JSON object.

    python weights_convert/bench_torch_model.py [--k 16 64] [--threads 2] [--reps 3]
                                                [--paper-reps 2] [--ref-batch 2] [--config base]
                                                [--packed 8] [--device cpu|cuda] [--amp none|bf16]

Measures
  * reference-set encoding, per reference: image encoder, pose encoder,
    decoder_embed, and the decoder memory cache (norm_y -> projk + RoPE, projv
    for every decoder block), on a batch of --ref-batch references;
  * for each K: building the cache of K references, then per query (Nq = 1):
    image encoder, decoder in the paper formulation (memory projections
    recomputed for the query) and with the cache, and the head; then --packed
    queries encoded and decoded together (cached), reported per query;
  * peak resident memory (ru_maxrss) after each stage.
The K-reference memory is made by tiling the encoded batch: decoder cost does
not depend on the values. Times are medians; progress goes to stderr and
stdout is the JSON only (for the Rust examples that call this script).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mfos_ref as ref  # noqa: E402


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # KiB on Linux


SYNC = lambda: None   # noqa: E731  (torch.cuda.synchronize on --device cuda)


def timed(fn, reps: int, warmup: int = 0):
    """(median seconds, last result); the device is idle before and after each run."""
    out = None

    run = fn
    for _ in range(warmup):
        out = run()
    times = []
    for _ in range(max(reps, 1)):
        SYNC()
        t0 = time.perf_counter()
        out = run()
        SYNC()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--k", type=int, nargs="+", default=[16, 64], help="reference-set sizes")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=3, help="timed reps for the cheap stages")
    ap.add_argument("--paper-reps", type=int, default=2, help="timed reps of the paper decoder")
    ap.add_argument("--ref-batch", type=int, default=2, help="references encoded to time per-reference cost")
    ap.add_argument("--config", default="base", choices=["base", "base_width", "tiny"])
    ap.add_argument("--attention", default="sdpa", choices=["sdpa", "plain"],
                    help="torch SDPA or the reference's explicit softmax")
    ap.add_argument("--packed", type=int, default=8, help="queries decoded together (0: skip)")
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--amp", default="none", choices=["none", "bf16"], help="autocast (cuda)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    ref.set_attention_impl(args.attention)
    global SYNC
    dev = torch.device(args.device)
    if args.device == "cuda":
        SYNC = torch.cuda.synchronize
    # Everything below runs under the autocast (also the untimed set-up calls,
    # whose bf16 outputs feed the timed ones).
    amp = (torch.autocast(args.device, dtype=torch.bfloat16) if args.amp == "bf16"
           else contextlib.nullcontext())

    rss_import = peak_rss_mb()   # torch alone; the rest is the model's working set
    cfg = getattr(ref, args.config)()
    model = ref.init_random_(ref.MFOS(cfg), seed=0).eval().to(dev)
    n, r = cfg.img_size, args.ref_batch
    g = torch.Generator().manual_seed(0)
    query = torch.randn(1, 3, n, n, generator=g).to(dev)
    refs = torch.randn(r, 3, n, n, generator=g).to(dev)
    pointmaps = (torch.rand(r, 3, n, n, generator=g) * 2 - 1).to(dev)
    queries = torch.randn(max(args.packed, 1), 3, n, n, generator=g).to(dev)
    result = {"backend": f"pytorch-{args.device}", "torch_version": torch.__version__,
              "device_name": torch.cuda.get_device_name() if args.device == "cuda" else "cpu",
              "threads": torch.get_num_threads(),
              "dtype": "float32" if args.amp == "none" else "bf16 autocast",
              "config_name": args.config, "config": cfg.to_dict(),
              "attention": args.attention, "load_avg_start": os.getloadavg()[0],
              "reps": args.reps, "paper_reps": args.paper_reps,
              "rss_after_import_mb": rss_import}

    with torch.inference_mode(), amp:
        # -- reference encoding, per reference --------------------------------
        log(f"encoding {r} references ...")
        model.encode_image(query)   # warm-up (thread pool, allocator)
        t_enc, fr = timed(lambda: model.encode_image(refs), args.reps)
        t_pose, (_, fr_aug) = timed(lambda: model.encode_pose(fr, pointmaps), args.reps)
        t_embed, _ = timed(lambda: model.embed_memory(fr_aug), args.reps)
        # build_memory_cache includes decoder_embed; report the cache part alone
        t_cache, _ = timed(lambda: model.build_memory_cache(fr_aug), args.reps)
        per_ref = {"encoder_ms": t_enc / r * 1e3, "pose_encoder_ms": t_pose / r * 1e3,
                   "decoder_embed_ms": t_embed / r * 1e3,
                   "cache_ms": max(t_cache - t_embed, 0.0) / r * 1e3}
        per_ref["total_ms"] = sum(per_ref.values())
        result["reference_encoding"] = {"batch": r, "per_reference": per_ref,
                                        "peak_rss_mb": peak_rss_mb()}
        log(f"  per reference: {per_ref['total_ms']:.0f} ms")

        # -- per query, for each K ------------------------------------------
        t_qenc, fq = timed(lambda: model.encode_image(query), args.reps)
        z0 = model.decode_cached(fq, model.build_memory_cache(fr_aug))
        t_head, _ = timed(lambda: model.head(z0), args.reps, warmup=1)
        per_k = []
        for k in args.k:
            log(f"K = {k} ...")
            mem = fr_aug.repeat((k + r - 1) // r, 1, 1)[:k].contiguous()
            t_build, cache = timed(lambda: model.build_memory_cache(mem), 1)
            t_cached, z_cached = timed(lambda: model.decode_cached(fq, cache), args.reps, warmup=1)
            t_paper, z_paper = timed(lambda: model.decode(fq, mem), args.paper_reps)
            q = {"encoder_ms": t_qenc * 1e3, "decoder_paper_ms": t_paper * 1e3,
                 "decoder_cached_ms": t_cached * 1e3, "head_ms": t_head * 1e3}
            q["total_paper_ms"] = q["encoder_ms"] + q["decoder_paper_ms"] + q["head_ms"]
            q["total_cached_ms"] = q["encoder_ms"] + q["decoder_cached_ms"] + q["head_ms"]
            packed = None
            if args.packed > 0:
                b = args.packed

                def packed_query():
                    return model.head(model.decode_cached(model.encode_image(queries), cache))
                t_packed, _ = timed(packed_query, args.reps, warmup=1)
                packed = {"queries": b, "total_ms": t_packed * 1e3, "per_query_ms": t_packed / b * 1e3}
            per_k.append({
                "k": k, "memory_tokens": k * cfg.num_tokens,
                "cache_build_ms": t_build * 1e3,
                "cache_mb": sum(a.numel() + b.numel() for a, b in cache.kv) * 4 / 2 ** 20,
                "per_query": q,
                "packed": packed,
                "max_abs_diff_paper_vs_cached": float((z_paper - z_cached).abs().max()),
                "peak_rss_mb": peak_rss_mb(),
            })
            log(f"  decoder paper {q['decoder_paper_ms']:.0f} ms, cached {q['decoder_cached_ms']:.0f} ms")
            del cache, z_cached, z_paper, mem
        result["per_k"] = per_k
    result["peak_rss_mb"] = peak_rss_mb()
    # 1-minute load average: other processes on the machine inflate the times
    result["load_avg_end"] = os.getloadavg()[0]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
