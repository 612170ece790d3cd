//! Per-query latency of the MFOS model (random weights) on this device, next to
//! the PyTorch reference measured in the same run
//! (weights_convert/bench_torch_model.py: paper formulation with memory
//! projections recomputed per query, and the same caching as here).
//!
//!     cargo run --release --example bench_model [-- --k 16 64 --reps 2 --config base --packed 8]
//!     ... -- --torch-device cuda --torch-amp none bf16 --json out/bench.json   (GPU machine)
//!
//! Stages are timed by wall clock with a device wait after each (submit, then
//! poll until idle). The K-reference memory is built by tiling a few encoded
//! references, as the PyTorch script does: decoder cost does not depend on values.
//! Also printed: dispatches per query and the CPU time spent recording them
//! (record = building and submitting the command buffers, wall = until the
//! device is idle), packed decoding of `--packed` queries per query, and the
//! f16 weight path (weights MiB and speed-up) where the adapter has SHADER_F16.

use std::process::Command;
use std::time::Instant;

use clap::Parser;
use mfos::gpu::ops;
use mfos::gpu::{Gpu, Recorder, Tensor};
use mfos::model::{Checkpoint, Mfos, MfosConfig, ReferenceSet, WeightPrecision};
use serde_json::{json, Value};

#[derive(Parser)]
struct Args {
    #[arg(long, num_args = 1.., default_values_t = [16usize, 64])]
    k: Vec<usize>,
    #[arg(long, default_value_t = 2)]
    reps: usize,
    /// References encoded to time the per-reference cost.
    #[arg(long, default_value_t = 2)]
    ref_batch: usize,
    /// Queries decoded together for the packed figure (0: skip).
    #[arg(long, default_value_t = 8)]
    packed: usize,
    /// base | base_width | tiny | demo (the shipped demo model's shape; no PyTorch baseline)
    #[arg(long, default_value = "base")]
    config: String,
    #[arg(long)]
    python: Option<String>,
    #[arg(long)]
    no_torch: bool,
    /// Where PyTorch runs: cpu | cuda.
    #[arg(long, default_value = "cpu")]
    torch_device: String,
    /// PyTorch precisions, each a separate run: none (fp32) | bf16 (autocast).
    /// Ratios are against the first.
    #[arg(long, num_args = 1.., default_values_t = ["none".to_string()])]
    torch_amp: Vec<String>,
    /// Also write every figure as JSON here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

fn wait(gpu: &Gpu) {
    gpu.device().poll(wgpu::PollType::wait_indefinitely()).expect("device poll");
}

/// Medians over the timed runs of one recorded stage.
#[derive(Clone, Copy, Default)]
struct Timing {
    /// Recorded, submitted and waited for (s).
    wall: f64,
    /// Recording and submitting alone (CPU, s).
    record: f64,
    dispatches: usize,
}

impl Timing {
    fn ms(&self) -> f64 {
        self.wall * 1e3
    }

    fn us_per_dispatch(&self) -> f64 {
        self.record * 1e6 / self.dispatches.max(1) as f64
    }

    fn json(&self) -> Value {
        json!({"wall_ms": self.wall * 1e3, "record_ms": self.record * 1e3, "dispatches": self.dispatches,
               "record_us_per_dispatch": self.us_per_dispatch(), "record_fraction": self.record / self.wall})
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// `f` recorded, submitted and waited for `reps` times after one warm-up (none when reps = 0).
fn timed<T>(gpu: &Gpu, reps: usize, mut f: impl FnMut(&mut Recorder) -> T) -> (Timing, T) {
    let (mut walls, mut records) = (Vec::new(), Vec::new());
    let mut last = None;
    let mut dispatches = 0;
    for i in 0..=reps {
        wait(gpu);
        let mut rec = Recorder::new(gpu);
        let t0 = Instant::now();
        let out = f(&mut rec);
        rec.submit().expect("submit");
        let t_rec = t0.elapsed().as_secs_f64();
        wait(gpu);
        if i > 0 || reps == 0 {
            walls.push(t0.elapsed().as_secs_f64());
            records.push(t_rec);
        }
        dispatches = rec.dispatches;
        last = Some(out);
    }
    (Timing { wall: median(walls), record: median(records), dispatches }, last.expect("at least one run"))
}

fn random_images(model: &Mfos, count: usize, seed: u32) -> Tensor {
    let n = model.config().img_size;
    let data = mfos::seeded_uniform(count * 3 * n * n, -2.0, 2.0, seed as u64);
    model.upload_images("bench", &data, count).expect("upload")
}

/// One whole query with a cached reference set: encoder, decoder, head.
fn query(model: &Mfos, rec: &mut Recorder, q: &Tensor, refs: &ReferenceSet) -> Tensor {
    let fq = model.encode_images(rec, q).unwrap();
    let z = model.decode(rec, &fq, refs).unwrap();
    model.run_head(rec, &z).unwrap()
}

fn torch(python: &str, args: &Args, amp: &str) -> Option<Value> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/weights_convert/bench_torch_model.py");
    let ks: Vec<String> = args.k.iter().map(|k| k.to_string()).collect();
    eprintln!("running the PyTorch baseline ({python}, {}, amp {amp}) ...", args.torch_device);
    let out = Command::new(python)
        .arg(script)
        .arg("--k")
        .args(&ks)
        .args(["--reps", &args.reps.to_string(), "--paper-reps", "1", "--config", &args.config])
        .args(["--ref-batch", &args.ref_batch.to_string(), "--packed", &args.packed.to_string()])
        .args(["--device", &args.torch_device, "--amp", amp])
        .stderr(std::process::Stdio::inherit())
        .output();
    match out {
        Ok(o) if o.status.success() => serde_json::from_slice(&o.stdout).ok(),
        Ok(_) => None,
        Err(e) => {
            eprintln!("could not run {python}: {e} (set --python or MFOS_PYTHON)");
            None
        }
    }
}

fn main() {
    let args = Args::parse();
    let config = match args.config.as_str() {
        "base" => MfosConfig::base(),
        "tiny" => MfosConfig::tiny(),
        "base_width" => {
            MfosConfig { enc_depth: 1, pose_depth: 1, pose_dec_depth: 1, dec_depth: 2, ..MfosConfig::base() }
        }
        // The shipped demo model's shape (random weights all the same: speed does not depend on values).
        "demo" => {
            let path = concat!(env!("CARGO_MANIFEST_DIR"), "/demo/mfos_demo.safetensors");
            Checkpoint::from_file(std::path::Path::new(path)).expect("demo weights").config.clone()
        }
        other => {
            eprintln!("unknown --config {other}: base | base_width | tiny | demo");
            std::process::exit(2)
        }
    };
    let gpu = pollster::block_on(Gpu::new()).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(1)
    });
    println!("device: {}", gpu.describe());
    eprintln!("generating random {} weights ...", args.config);
    let ckpt = Checkpoint::random(&config, 0).expect("random weights");
    let model = Mfos::load_with(&gpu, &ckpt, WeightPrecision::F32).expect("load");
    let (weights_bytes, _) = gpu.memory_usage();
    gpu.reset_peak_memory();

    // Reference encoding, per reference.
    let r = args.ref_batch;
    let (imgs, pms) = (random_images(&model, r, 1), random_images(&model, r, 2));
    eprintln!("encoding {r} references ...");
    let (t_enc, fr) = timed(&gpu, args.reps, |rec| model.encode_images(rec, &imgs).unwrap());
    let (t_pose, (_, f_aug)) = timed(&gpu, args.reps, |rec| model.encode_pose(rec, &fr, &pms).unwrap());
    let (t_cache, _) = timed(&gpu, args.reps, |rec| model.build_memory(rec, &f_aug).unwrap());
    let per_ref_ms = (t_enc.ms() + t_pose.ms() + t_cache.ms()) / r as f64;

    let q = random_images(&model, 1, 3);
    let qs = (args.packed > 0).then(|| random_images(&model, args.packed, 4));
    let (t_qenc, fq) = timed(&gpu, args.reps, |rec| model.encode_images(rec, &q).unwrap());
    let mut rows = Vec::new();
    let mut first_refs = None;
    for &k in &args.k {
        eprintln!("K = {k} ...");
        let mem = {
            let mut rec = Recorder::new(&gpu);
            let parts: Vec<Tensor> = (0..k).map(|i| ops::slice_batch(&mut rec, &f_aug, i % r, 1).unwrap()).collect();
            let m = ops::concat_batch(&mut rec, &parts, "tiled F'").unwrap();
            rec.submit().unwrap();
            m
        };
        gpu.reset_peak_memory();
        let (t_build, refs) = timed(&gpu, 0, |rec| model.build_memory(rec, &mem).unwrap());
        let (t_dec, z) = timed(&gpu, args.reps, |rec| model.decode(rec, &fq, &refs).unwrap());
        let (t_head, _) = timed(&gpu, args.reps, |rec| model.run_head(rec, &z).unwrap());
        let (t_paper, _) = timed(&gpu, 0, |rec| model.decode_uncached(rec, &fq, &mem).unwrap());
        // The whole query in one recorder (what the estimator submits).
        let (t_query, _) = timed(&gpu, args.reps, |rec| query(&model, rec, &q, &refs));
        let t_packed = qs.as_ref().map(|qs| timed(&gpu, args.reps, |rec| query(&model, rec, qs, &refs)).0);
        let (_, peak) = gpu.memory_usage();
        rows.push((k, t_build, t_dec, t_head, t_paper, t_query, t_packed, refs.bytes(), peak));
        if first_refs.is_none() {
            first_refs = Some(refs);
        }
    }

    // f16 weights: the same checkpoint rounded to f16, the first K.
    let f16 = (gpu.has_f16() && first_refs.is_some()).then(|| {
        let before = gpu.memory_usage().0;
        let m16 = Mfos::load_with(&gpu, &ckpt, WeightPrecision::F16).expect("f16 load");
        let bytes16 = gpu.memory_usage().0 - before;
        let refs = first_refs.as_ref().unwrap();
        let (t32, _) = timed(&gpu, args.reps, |rec| query(&model, rec, &q, refs));
        let (t16, _) = timed(&gpu, args.reps, |rec| query(&m16, rec, &q, refs));
        (bytes16, t32, t16)
    });
    drop(ckpt);

    let py = args.python.clone().or_else(|| std::env::var("MFOS_PYTHON").ok()).unwrap_or_else(|| {
        let v = format!("{}/.cache/mfos/venv/bin/python", std::env::var("HOME").unwrap_or_default());
        if std::path::Path::new(&v).exists() {
            v
        } else {
            "python3".into()
        }
    });
    let torch_runs: Vec<(String, Value)> = if args.no_torch || args.config == "demo" {
        Vec::new()
    } else {
        args.torch_amp.iter().filter_map(|amp| torch(&py, &args, amp).map(|t| (amp.clone(), t))).collect()
    };
    let t = torch_runs.first().map(|(_, t)| t);
    let tk_of = |t: Option<&Value>, k: usize, key: &str| -> Option<f64> {
        t?["per_k"].as_array()?.iter().find(|e| e["k"].as_u64() == Some(k as u64))?["per_query"][key].as_f64()
    };
    let tk = |k: usize, key: &str| tk_of(t, k, key);
    let packed_of = |t: Option<&Value>, k: usize| -> Option<f64> {
        t?["per_k"].as_array()?.iter().find(|e| e["k"].as_u64() == Some(k as u64))?["packed"]["per_query_ms"].as_f64()
    };
    let ratio =
        |ours: f64, theirs: Option<f64>| theirs.map(|x| format!("{:.2}x", ours / x)).unwrap_or_else(|| "-".into());
    let fmt = |v: Option<f64>| v.map(|v| format!("{v:.1}")).unwrap_or("-".into());
    let torch_label = |i: usize| {
        let (amp, _) = &torch_runs[i];
        format!("torch {}{}", args.torch_device, if amp == "none" { String::new() } else { format!(" {amp}") })
    };

    println!("\nconfig {} ({} MiB of f32 weights on the device)", args.config, weights_bytes >> 20);
    let torch_ref = t.and_then(|t| t["reference_encoding"]["per_reference"]["total_ms"].as_f64());
    println!(
        "reference encoding per reference: {:.1} ms (encoder {:.1}, pose encoder {:.1}, cache {:.1}); torch {} -> {} (goal <= 2.5x)",
        per_ref_ms,
        t_enc.ms() / r as f64,
        t_pose.ms() / r as f64,
        t_cache.ms() / r as f64,
        fmt(torch_ref),
        ratio(per_ref_ms, torch_ref),
    );
    println!("\nper query (Nq = 1), ms          ours     torch  ours/torch");
    let mut rows_json = Vec::new();
    for (k, t_build, t_dec, t_head, t_paper, t_query, t_packed, bytes, peak) in &rows {
        let k = *k;
        let total = t_qenc.ms() + t_dec.ms() + t_head.ms();
        println!(
            "K = {k}: memory {} tokens, cache {:.0} MiB, built in {:.0} ms, peak {:.0} MiB",
            k * config.tokens(),
            *bytes as f64 / 1048576.0,
            t_build.ms(),
            *peak as f64 / 1048576.0
        );
        let line = |label: &str, ours: f64, key: &str| {
            println!("  {label:<26}{ours:>9.1} {:>9} {:>10}", fmt(tk(k, key)), ratio(ours, tk(k, key)));
        };
        line("encoder", t_qenc.ms(), "encoder_ms");
        line("decoder (cached)", t_dec.ms(), "decoder_cached_ms");
        line("decoder (paper, uncached)", t_paper.ms(), "decoder_paper_ms");
        line("head", t_head.ms(), "head_ms");
        println!(
            "  total (cached)            {:>9.1} {:>9} {:>10}   vs torch paper formulation: {}{}",
            total,
            fmt(tk(k, "total_cached_ms")),
            ratio(total, tk(k, "total_cached_ms")),
            ratio(total, tk(k, "total_paper_ms")),
            if k == 16 { "   (goal <= 2.5x torch CPU; <= 5 ms and <= 1.5x torch CUDA fp32 on a GPU)" } else { "" }
        );
        println!(
            "  one recorder, whole query {:>9.1}   {} dispatches, recording {:.1} ms = {:.1} us/dispatch, {:.0} % of the wall time",
            t_query.ms(),
            t_query.dispatches,
            t_query.record * 1e3,
            t_query.us_per_dispatch(),
            100.0 * t_query.record / t_query.wall
        );
        for (i, (_, other)) in torch_runs.iter().enumerate().skip(1) {
            let other = Some(other);
            println!(
                "  {:<26}{:>9} {:>9} {:>10}",
                format!("total (cached), {}", torch_label(i)),
                "",
                fmt(tk_of(other, k, "total_cached_ms")),
                ratio(total, tk_of(other, k, "total_cached_ms"))
            );
        }
        if let Some(tp) = t_packed {
            let per = tp.ms() / args.packed as f64;
            println!(
                "  packed {} queries, per query {:>9.1} {:>9} {:>10}   ({} dispatches for all {})",
                args.packed,
                per,
                fmt(packed_of(t, k)),
                ratio(per, packed_of(t, k)),
                tp.dispatches,
                args.packed
            );
        }
        rows_json.push(json!({
            "k": k, "memory_tokens": k * config.tokens(), "cache_mib": *bytes as f64 / 1048576.0,
            "cache_build_ms": t_build.ms(), "peak_mib": *peak as f64 / 1048576.0,
            "encoder_ms": t_qenc.ms(), "decoder_cached_ms": t_dec.ms(), "decoder_paper_ms": t_paper.ms(),
            "head_ms": t_head.ms(), "total_cached_ms": total, "query_one_recorder": t_query.json(),
            "packed": t_packed.map(|tp| json!({"queries": args.packed, "total": tp.json(),
                                                "per_query_ms": tp.ms() / args.packed as f64})),
            "torch_total_cached_ms": tk(k, "total_cached_ms"),
            "ratio_total_vs_torch": tk(k, "total_cached_ms").map(|x| total / x),
        }));
    }
    let f16_json = f16.map(|(bytes16, t32, t16)| {
        println!(
            "\nf16 weights (K = {}, whole query): weights {:.1} -> {:.1} MiB (saves {:.1} MiB), {:.1} -> {:.1} ms = {:.2}x speed-up",
            args.k[0],
            weights_bytes as f64 / 1048576.0,
            bytes16 as f64 / 1048576.0,
            (weights_bytes as f64 - bytes16 as f64) / 1048576.0,
            t32.ms(),
            t16.ms(),
            t32.wall / t16.wall
        );
        json!({"weights_mib_f32": weights_bytes as f64 / 1048576.0, "weights_mib_f16": bytes16 as f64 / 1048576.0,
               "query_ms_f32": t32.ms(), "query_ms_f16": t16.ms(), "speedup": t32.wall / t16.wall})
    });
    for (amp, t) in &torch_runs {
        println!(
            "\n(torch {} {} amp {amp} on {} threads, peak RSS {:.0} MB; load avg {:.1} -> {:.1})",
            t["torch_version"].as_str().unwrap_or("?"),
            t["device_name"].as_str().unwrap_or("cpu"),
            t["threads"],
            t["peak_rss_mb"].as_f64().unwrap_or(0.0),
            t["load_avg_start"].as_f64().unwrap_or(0.0),
            t["load_avg_end"].as_f64().unwrap_or(0.0)
        );
    }
    if let Some(path) = &args.json {
        let out = json!({
            "device": gpu.describe(), "config": args.config, "weights_mib": weights_bytes as f64 / 1048576.0,
            "reference_encoding_per_ref_ms": per_ref_ms,
            "reference_encoding": {"encoder": t_enc.json(), "pose": t_pose.json(), "cache": t_cache.json(), "batch": r},
            "per_k": rows_json, "f16": f16_json,
            "torch": torch_runs.iter().map(|(amp, t)| json!({"amp": amp, "result": t})).collect::<Vec<_>>(),
        });
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).expect("json folder");
        }
        std::fs::write(path, serde_json::to_string_pretty(&out).unwrap()).expect("write json");
        println!("wrote {}", path.display());
    }
}
