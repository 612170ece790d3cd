//! Per-query latency of the MFOS base model (random weights) on this device,
//! next to the PyTorch reference on CPU measured in the same run
//! (weights_convert/bench_torch_model.py: paper formulation with memory
//! projections recomputed per query, and the same caching as here).
//!
//!     cargo run --release --example bench_model [-- --k 16 64 --reps 2 --config base]
//!
//! Stages are timed by wall clock with a device wait after each (submit, then
//! poll until idle). The K-reference memory is built by tiling a few encoded
//! references, as the PyTorch script does: decoder cost does not depend on values.

use std::process::Command;
use std::time::Instant;

use clap::Parser;
use mfos::gpu::ops;
use mfos::gpu::{Gpu, Recorder, Tensor};
use mfos::model::{Checkpoint, Mfos, MfosConfig};

#[derive(Parser)]
struct Args {
    #[arg(long, num_args = 1.., default_values_t = [16usize, 64])]
    k: Vec<usize>,
    #[arg(long, default_value_t = 2)]
    reps: usize,
    /// References encoded to time the per-reference cost.
    #[arg(long, default_value_t = 2)]
    ref_batch: usize,
    /// base | base_width | tiny
    #[arg(long, default_value = "base")]
    config: String,
    #[arg(long)]
    python: Option<String>,
    #[arg(long)]
    no_torch: bool,
}

fn wait(gpu: &Gpu) {
    gpu.device().poll(wgpu::PollType::wait_indefinitely()).expect("device poll");
}

/// Median wall time (s) of `f` recorded, submitted and waited for; first run is warm-up.
fn timed<T>(gpu: &Gpu, reps: usize, mut f: impl FnMut(&mut Recorder) -> T) -> (f64, T) {
    let mut times = Vec::new();
    let mut last = None;
    for i in 0..=reps {
        let mut rec = Recorder::new(gpu);
        let t0 = Instant::now();
        let out = f(&mut rec);
        rec.submit().expect("submit");
        wait(gpu);
        if i > 0 || reps == 0 {
            times.push(t0.elapsed().as_secs_f64());
        }
        last = Some(out);
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (times[times.len() / 2], last.expect("at least one run"))
}

fn random_images(model: &Mfos, count: usize, seed: u32) -> Tensor {
    let n = model.config().img_size;
    let data = mfos::seeded_uniform(count * 3 * n * n, -2.0, 2.0, seed as u64);
    model.upload_images("bench", &data, count).expect("upload")
}

fn torch(python: &str, args: &Args) -> Option<serde_json::Value> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/weights_convert/bench_torch_model.py");
    let ks: Vec<String> = args.k.iter().map(|k| k.to_string()).collect();
    eprintln!("running the PyTorch baseline ({python}) ...");
    let out = Command::new(python)
        .arg(script)
        .arg("--k")
        .args(&ks)
        .args([
            "--reps",
            &args.reps.to_string(),
            "--paper-reps",
            "1",
            "--config",
            &args.config,
            "--ref-batch",
            &args.ref_batch.to_string(),
        ])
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
        other => {
            eprintln!("unknown --config {other}: base | base_width | tiny");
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
    let model = Mfos::load(&gpu, &ckpt).expect("load");
    drop(ckpt);
    let (weights_bytes, _) = gpu.memory_usage();
    gpu.reset_peak_memory();

    // Reference encoding, per reference.
    let r = args.ref_batch;
    let (imgs, pms) = (random_images(&model, r, 1), random_images(&model, r, 2));
    eprintln!("encoding {r} references ...");
    let (t_enc, fr) = timed(&gpu, args.reps, |rec| model.encode_images(rec, &imgs).unwrap());
    let (t_pose, (_, f_aug)) = timed(&gpu, args.reps, |rec| model.encode_pose(rec, &fr, &pms).unwrap());
    let (t_cache, _) = timed(&gpu, args.reps, |rec| model.build_memory(rec, &f_aug).unwrap());
    let per_ref_ms = (t_enc + t_pose + t_cache) / r as f64 * 1e3;

    let q = random_images(&model, 1, 3);
    let (t_qenc, fq) = timed(&gpu, args.reps, |rec| model.encode_images(rec, &q).unwrap());
    let mut rows = Vec::new();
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
        let (_, peak) = gpu.memory_usage();
        rows.push((k, t_build, t_dec, t_head, t_paper, refs.bytes(), peak));
    }

    let py = args.python.clone().or_else(|| std::env::var("MFOS_PYTHON").ok()).unwrap_or_else(|| {
        let v = format!("{}/.cache/mfos/venv/bin/python", std::env::var("HOME").unwrap_or_default());
        if std::path::Path::new(&v).exists() {
            v
        } else {
            "python3".into()
        }
    });
    let t = if args.no_torch { None } else { torch(&py, &args) };
    let tk = |k: usize, key: &str| -> Option<f64> {
        t.as_ref()?["per_k"].as_array()?.iter().find(|e| e["k"].as_u64() == Some(k as u64))?["per_query"][key].as_f64()
    };
    let ms = |s: f64| s * 1e3;
    let ratio =
        |ours: f64, theirs: Option<f64>| theirs.map(|x| format!("{:.2}x", ours / x)).unwrap_or_else(|| "-".into());

    println!("\nconfig {} ({} MiB of weights on the device)", args.config, weights_bytes >> 20);
    println!(
        "reference encoding per reference: {:.0} ms (encoder {:.0}, pose encoder {:.0}, cache {:.0}); torch {}",
        per_ref_ms,
        ms(t_enc) / r as f64,
        ms(t_pose) / r as f64,
        ms(t_cache) / r as f64,
        t.as_ref()
            .and_then(|t| t["reference_encoding"]["per_reference"]["total_ms"].as_f64())
            .map(|v| format!("{v:.0} ms"))
            .unwrap_or("-".into())
    );
    println!("\nper query (Nq = 1), ms          ours     torch  ours/torch");
    for (k, t_build, t_dec, t_head, t_paper, bytes, peak) in rows {
        let total = ms(t_qenc + t_dec + t_head);
        println!(
            "K = {k}: memory {} tokens, cache {:.0} MiB, built in {:.0} ms, peak {:.0} MiB",
            k * config.tokens(),
            bytes as f64 / 1048576.0,
            ms(t_build),
            peak as f64 / 1048576.0
        );
        println!(
            "  encoder                   {:>9.0} {:>9} {:>10}",
            ms(t_qenc),
            tk(k, "encoder_ms").map(|v| format!("{v:.0}")).unwrap_or("-".into()),
            ratio(ms(t_qenc), tk(k, "encoder_ms"))
        );
        println!(
            "  decoder (cached)          {:>9.0} {:>9} {:>10}",
            ms(t_dec),
            tk(k, "decoder_cached_ms").map(|v| format!("{v:.0}")).unwrap_or("-".into()),
            ratio(ms(t_dec), tk(k, "decoder_cached_ms"))
        );
        println!(
            "  decoder (paper, uncached) {:>9.0} {:>9} {:>10}",
            ms(t_paper),
            tk(k, "decoder_paper_ms").map(|v| format!("{v:.0}")).unwrap_or("-".into()),
            ratio(ms(t_paper), tk(k, "decoder_paper_ms"))
        );
        println!(
            "  head                      {:>9.1} {:>9} {:>10}",
            ms(t_head),
            tk(k, "head_ms").map(|v| format!("{v:.1}")).unwrap_or("-".into()),
            ratio(ms(t_head), tk(k, "head_ms"))
        );
        println!(
            "  total (cached)            {:>9.0} {:>9} {:>10}   vs torch paper formulation: {}",
            total,
            tk(k, "total_cached_ms").map(|v| format!("{v:.0}")).unwrap_or("-".into()),
            ratio(total, tk(k, "total_cached_ms")),
            ratio(total, tk(k, "total_paper_ms"))
        );
    }
    if let Some(t) = &t {
        println!(
            "\n(torch {} on {} threads, peak RSS {:.0} MB; load avg {:.1} -> {:.1})",
            t["torch_version"].as_str().unwrap_or("?"),
            t["threads"],
            t["peak_rss_mb"].as_f64().unwrap_or(0.0),
            t["load_avg_start"].as_f64().unwrap_or(0.0),
            t["load_avg_end"].as_f64().unwrap_or(0.0)
        );
    }
}
