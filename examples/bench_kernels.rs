//! Kernel throughput at ViT-B shapes, each variant next to PyTorch CPU measured
//! in the same run (weights_convert/bench_torch_kernels.py).
//!
//!     cargo run --release --example bench_kernels [-- --reps 5 --python PATH]
//!
//! GFLOP/s: matmul 2*M*N*K, attention 4*Tq*Tk*H*hd. Times are medians of
//! `reps` runs after one warm-up (which also compiles the pipelines). Each
//! kernel is also printed as a fraction of the adapter's arithmetic ceiling,
//! measured in the same run by shaders/peak.wgsl (independent FMA chains, no
//! memory traffic), against the goals of issue 23 (fast matmul >= 60 %, fast
//! attention >= 50 %, portable >= 25 %). `scripts/lavapipe_profile.sh CASE`
//! shows, instruction by instruction, where lavapipe spends a case's time.

use std::process::Command;
use std::time::Instant;

use clap::Parser;
use mfos::gpu::kernelgen;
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
    /// Reps of the ceiling measurement (default: --reps); profiling runs
    /// (scripts/lavapipe_profile.sh) keep it short and the case long.
    #[arg(long)]
    ceiling_reps: Option<usize>,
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

/// The adapter's FMA ceiling: the best GFLOP/s of the peak microkernel over
/// 8, 16 and 32 independent chains per invocation (each the median of `reps`).
fn ceiling_gflops(gpu: &Gpu, reps: usize) -> f64 {
    let mut best = 0.0f64;
    for chains in [8, 16, 32] {
        let g = peak_gflops(gpu, reps, chains);
        println!("  peak microkernel, {chains} chains: {g:.1} GFLOP/s");
        best = best.max(g);
    }
    best
}

/// GFLOP/s of shaders/peak.wgsl with `chains` chains (median of `reps`).
fn peak_gflops(gpu: &Gpu, reps: usize, chains: i64) -> f64 {
    use wgpu::util::DeviceExt;
    let device = gpu.device();
    let source = kernelgen::generate(&kernelgen::PEAK, &[("CHAINS", chains)]).expect("peak kernel");
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("peak"),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("peak"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    // Enough invocations to fill every core and SIMD lane many times over.
    let (groups, iters) = (1024u32, 2048u32);
    let out = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("peak-out"),
        size: groups as u64 * 64 * 16,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let params = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("peak-params"),
        contents: bytemuck::cast_slice(&[iters, 0, 0, 0]),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("peak"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry { binding: 0, resource: params.as_entire_binding() },
            wgpu::BindGroupEntry { binding: 1, resource: out.as_entire_binding() },
        ],
    });
    let mut times = Vec::new();
    for i in 0..=reps {
        let t0 = Instant::now();
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(groups, 1, 1);
        }
        gpu.queue().submit([enc.finish()]);
        wait(gpu);
        if i > 0 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    let flops = 2.0 * 4.0 * chains as f64 * iters as f64 * groups as f64 * 64.0;
    flops / median(times) / 1e9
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

    let ceiling = ceiling_gflops(&gpu, args.ceiling_reps.unwrap_or(args.reps));
    println!("arithmetic ceiling (shaders/peak.wgsl, independent FMA chains): {ceiling:.1} GFLOP/s");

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
    print!("{:<34}", "GFLOP/s (% of ceiling)");
    for n in &names {
        print!("{n:>18}");
    }
    println!("{:>12}{:>14}", "torch-cpu", "best/torch");
    let mut goals = Vec::new();
    for (name, _, g) in &rows {
        print!("{name:<34}");
        for (v, variant) in g.iter().zip(&names) {
            print!("{:>18}", format!("{v:.1} ({:.0} %)", 100.0 * v / ceiling));
            // Issue 23's bars; on lavapipe (Mesa 22.3) per-lane loads keep
            // every variant far below them (README, "What limits the kernels").
            let goal = match (variant.as_str(), name.starts_with("attention")) {
                ("Fast", false) => 60.0,
                ("Fast", true) => 50.0,
                _ => 25.0,
            };
            goals.push((format!("{name} [{variant}]"), 100.0 * v / ceiling, goal));
        }
        let best = g.iter().cloned().fold(0.0, f64::max);
        match torch_gflops(name) {
            Some(t) => println!("{t:>12.1}{:>14.2}", best / t),
            None => println!("{:>12}{:>14}", "-", "-"),
        }
    }
    println!("\ngoals (fraction of the ceiling):");
    for (what, got, goal) in &goals {
        let verdict = if got >= goal { "met" } else { "NOT met" };
        println!("  {what:<50} {got:>5.1} % (goal >= {goal:.0} %): {verdict}");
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
