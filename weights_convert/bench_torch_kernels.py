#!/usr/bin/env python3
"""PyTorch CPU throughput of the kernels that dominate MFOS, as one JSON object.

    python weights_convert/bench_torch_kernels.py [--threads 2] [--reps 5] [--warmup 2]

Cases (ViT-B shapes): matmul + bias (M, K, N) = (196, 768, 2304) qkv,
(3136, 768, 768) memory projections for 16 references, (196, 3072, 768) fc2;
attention 196 queries x 3136 keys x 12 heads x 64, once with
torch's scaled_dot_product_attention and once as plain softmax(q k^T) v.
Flops: matmul 2*M*N*K, attention 4*Tq*Tk*H*hd. Reported time is the median
over `reps` timed runs after `warmup` untimed ones. Progress goes to stderr;
stdout is the JSON only (for the Rust examples that call this script).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import torch
import torch.nn.functional as F


def median_time(fn, reps: int, warmup: int) -> tuple:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def bench_matmul(m, k, n, reps, warmup):
    g = torch.Generator().manual_seed(0)
    x = torch.randn(m, k, generator=g)
    w = torch.randn(n, k, generator=g)
    b = torch.randn(n, generator=g)
    wt = w.t()   # nn.Linear layout [N, K], used transposed as Linear does
    med, times = median_time(lambda: torch.addmm(b, x, wt), reps, warmup)
    flops = 2 * m * n * k
    return {"name": f"matmul_bias_{m}x{k}x{n}", "kind": "matmul_bias",
            "shape": {"M": m, "K": k, "N": n}, "flops": flops,
            "median_s": med, "times_s": times, "gflops": flops / med / 1e9}


def bench_attention(tq, tk, heads, hd, impl, reps, warmup):
    g = torch.Generator().manual_seed(1)
    q = torch.randn(1, heads, tq, hd, generator=g)
    k = torch.randn(1, heads, tk, hd, generator=g)
    v = torch.randn(1, heads, tk, hd, generator=g)
    scale = hd ** -0.5

    if impl == "sdpa":
        def fn():
            return F.scaled_dot_product_attention(q, k, v)
    else:
        def fn():
            return torch.softmax((q @ k.transpose(-2, -1)) * scale, dim=-1) @ v

    med, times = median_time(fn, reps, warmup)
    flops = 4 * tq * tk * heads * hd
    return {"name": f"attention_{impl}_{tq}x{tk}_h{heads}_hd{hd}", "kind": f"attention_{impl}",
            "shape": {"Tq": tq, "Tk": tk, "H": heads, "hd": hd}, "flops": flops,
            "median_s": med, "times_s": times, "gflops": flops / med / 1e9}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    results = []
    with torch.inference_mode():
        for m, k, n in ((196, 768, 2304), (3136, 768, 768), (196, 3072, 768)):
            results.append(bench_matmul(m, k, n, args.reps, args.warmup))
            print(f"{results[-1]['name']}: {results[-1]['gflops']:.1f} GFLOP/s", file=sys.stderr)
        for impl in ("sdpa", "plain"):
            results.append(bench_attention(196, 3136, 12, 64, impl, args.reps, args.warmup))
            print(f"{results[-1]['name']}: {results[-1]['gflops']:.1f} GFLOP/s", file=sys.stderr)

    print(json.dumps({
        "backend": "pytorch-cpu", "torch_version": torch.__version__,
        "threads": torch.get_num_threads(), "dtype": "float32",
        "reps": args.reps, "warmup": args.warmup, "results": results,
        "load_avg": os.getloadavg()[0],   # other processes inflate the times
    }))


if __name__ == "__main__":
    main()
