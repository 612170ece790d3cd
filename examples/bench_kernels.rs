//! Kernel throughput at ViT-B shapes, each variant next to PyTorch CPU measured
//! in the same run (weights_convert/bench_torch_kernels.py).
//!
//!     cargo run --release --example bench_kernels [-- --reps 5 --python PATH]
//!
//! GFLOP/s: matmul 2*M*N*K, attention 4*Tq*Tk*H*hd. Times are medians of
//! `reps` runs after one warm-up (which also compiles the pipelines).

use std::process::Command;
use std::time::Instant;

use clap::Parser;
use mfos::gpu::ops::{self, AttnView};
use mfos::gpu::{Act, Gpu, Recorder, Tensor, Variant};

#[derive(Parser)]
struct Args {
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Python with torch; default: $MFOS_PYTHON, then the CI venv, then python3.
    #[arg(long)]
    python: Option<String>,
    /// Skip the PyTorch baseline.
    #[arg(long)]
    no_torch: bool,
    /// Only run cases whose name contains this substring.
    #[arg(long)]
    only: Option<String>,
    /// Only the fast (subgroup) variant.
    #[arg(long)]
    fast_only: bool,
}

fn random(gpu: &Gpu, name: &str, shape: &[usize], seed: u32) -> Tensor {
    let n: usize = shape.iter().product();
    let data = mfos::seeded_uniform(n, -0.1, 0.1, seed as u64);
    gpu.upload(name, shape, &data).expect("upload")
}

fn wait(gpu: &Gpu) {
    gpu.device().poll(wgpu::PollType::wait_indefinitely()).expect("poll");
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn time_op(gpu: &Gpu, reps: usize, mut f: impl FnMut(&mut Recorder)) -> f64 {
    let mut times = Vec::new();
    for i in 0..=reps {
        let mut rec = Recorder::new(gpu);
        let t0 = Instant::now();
        f(&mut rec);
        rec.submit().expect("submit");
        wait(gpu);
        if i > 0 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    median(times)
}

fn default_python() -> String {
    std::env::var("MFOS_PYTHON").ok().unwrap_or_else(|| {
        let venv = format!("{}/.cache/mfos/venv/bin/python", std::env::var("HOME").unwrap_or_default());
        if std::path::Path::new(&venv).exists() {
            venv
        } else {
            "python3".into()
        }
    })
}

fn torch_baseline(python: &str, reps: usize) -> Option<serde_json::Value> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/weights_convert/bench_torch_kernels.py");
    let out = Command::new(python).arg(script).args(["--reps", &reps.to_string()]).output();
    match out {
        Ok(o) if o.status.success() => serde_json::from_slice(&o.stdout).ok(),
        Ok(o) => {
            eprintln!("PyTorch baseline failed: {}", String::from_utf8_lossy(&o.stderr));
            None
        }
        Err(e) => {
            eprintln!("could not run {python}: {e} (set --python or MFOS_PYTHON to a Python with torch)");
            None
        }
    }
}

fn main() {
    let args = Args::parse();
    let gpu = pollster::block_on(Gpu::new()).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(1)
    });
    println!("device: {}", gpu.describe());
    let mut variants = vec![];
    if !args.fast_only {
        variants.push(gpu.with_variant(Variant::Portable).unwrap());
    }
    variants.extend(gpu.with_variant(Variant::Fast));
    let wanted = |name: &str| args.only.as_deref().is_none_or(|o| name.contains(o));

    // (name, flops, GFLOP/s per variant)
    let mut rows: Vec<(String, f64, Vec<f64>)> = Vec::new();
    for (m, k, n) in [(196usize, 768usize, 2304usize), (3136, 768, 768), (196, 3072, 768)] {
        if !wanted(&format!("matmul_bias_{m}x{k}x{n}")) {
            continue;
        }
        let flops = 2.0 * (m * n * k) as f64;
        let mut g = Vec::new();
        for v in &variants {
            let x = random(v, "x", &[m, k], 1);
            let w = random(v, "w", &[n, k], 2);
            let b = random(v, "b", &[n], 3);
            let t = time_op(v, args.reps, |rec| {
                ops::linear(rec, &x, &w, &b, Act::None, None).expect("linear");
            });
            g.push(flops / t / 1e9);
        }
        rows.push((format!("matmul_bias_{m}x{k}x{n}"), flops, g));
    }
    let (tq, tk, h, hd) = (196usize, 3136usize, 12usize, 64usize);
    let flops = 4.0 * (tq * tk * h * hd) as f64;
    let mut g = Vec::new();
    for v in variants.iter().filter(|_| wanted("attention")) {
        let q = random(v, "q", &[1, tq, h * hd], 4);
        let k = random(v, "k", &[1, tk, h * hd], 5);
        let vv = random(v, "v", &[1, tk, h * hd], 6);
        let t = time_op(v, args.reps, |rec| {
            let (qv, kv, vv) = (
                AttnView::dense(&q, false).unwrap(),
                AttnView::dense(&k, false).unwrap(),
                AttnView::dense(&vv, false).unwrap(),
            );
            ops::attention(rec, qv, kv, vv, 1, h, hd).expect("attention");
        });
        g.push(flops / t / 1e9);
    }
    if !g.is_empty() {
        rows.push((format!("attention_{tq}x{tk}_h{h}_hd{hd}"), flops, g));
    }

    let torch = if args.no_torch {
        None
    } else {
        torch_baseline(&args.python.clone().unwrap_or_else(default_python), args.reps)
    };
    let torch_gflops = |name: &str| -> Option<f64> {
        let res = torch.as_ref()?["results"].as_array()?;
        let key = if name.starts_with("attention") { "attention_sdpa" } else { name };
        res.iter().find(|r| r["name"].as_str().is_some_and(|n| n.starts_with(key)))?["gflops"].as_f64()
    };

    let names: Vec<String> = variants.iter().map(|v| format!("{:?}", v.variant())).collect();
    println!();
    print!("{:<34}", "GFLOP/s");
    for n in &names {
        print!("{n:>10}");
    }
    println!("{:>12}{:>18}", "torch-cpu", "best/torch");
    for (name, _, g) in &rows {
        print!("{name:<34}");
        for v in g {
            print!("{v:>10.1}");
        }
        let best = g.iter().cloned().fold(0.0, f64::max);
        match torch_gflops(name) {
            Some(t) => println!("{t:>12.1}{:>18.2}", best / t),
            None => println!("{:>12}{:>18}", "-", "-"),
        }
    }
    if let Some(t) = &torch {
        println!(
            "\n(torch {} on {} threads; attention baseline = scaled_dot_product_attention; load avg {:.1})",
            t["torch_version"].as_str().unwrap_or("?"),
            t["threads"],
            t["load_avg"].as_f64().unwrap_or(0.0)
        );
    }
}
