//! End-to-end GPU smoke test, built for the browser (WebGPU) by
//! `scripts/webgpu_test.sh` and runnable natively as a cross-check:
//!
//! - `linear` (GELU + residual) and `attention` (3 heads, 2D RoPE through
//!   `rope_table` + `rope_inplace`) on small deterministic inputs, against an
//!   f64 CPU reference computed here;
//! - the whole tiny network (`tests/golden/tiny.safetensors`) on the inputs of
//!   `tests/golden/tiny_io.safetensors` through `compute_taps`, every tap
//!   against the PyTorch goldens with the tolerances of `tests/model.rs`.
//!
//! Prints one JSON line `{"ok", "adapter", "kernels", "linear_max_err", ...}`;
//! in the browser it goes into `<pre id="result">` (the goldens are fetched
//! over HTTP from the page's folder).
//!
//!     cargo run --release --example webgpu_smoke          # native (lavapipe or a GPU)

use libm::erf;
use mfos::conformance::{ErrStats, Tolerance};
use mfos::gpu::ops::{self, Act, AttnView};
use mfos::gpu::{Gpu, Recorder};
use mfos::model::{compute_taps, Checkpoint, HostTensor, Mfos, TAP_NAMES};

fn pseudo_random(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    mfos::seeded_uniform(n, -scale, scale, seed)
}

fn json_f(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3e}")
    } else {
        "null".into()
    }
}

fn json_s(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"?\"".into())
}

/// `linear` with GELU and a residual, `[3, 21, 64] x [96, 64]^T`.
async fn check_linear(gpu: &Gpu) -> Result<ErrStats, String> {
    let (b, t, k, n) = (3usize, 21usize, 64usize, 96usize);
    let x = pseudo_random(b * t * k, 1, 1.0);
    let w = pseudo_random(n * k, 2, 0.25);
    let bias = pseudo_random(n, 3, 0.5);
    let res = pseudo_random(b * t * n, 4, 1.0);
    let e = |e: mfos::gpu::GpuError| e.to_string();
    let xt = gpu.upload("x", &[b, t, k], &x).map_err(e)?;
    let wt = gpu.upload("w", &[n, k], &w).map_err(e)?;
    let bt = gpu.upload("b", &[n], &bias).map_err(e)?;
    let rt = gpu.upload("res", &[b, t, n], &res).map_err(e)?;
    let mut rec = Recorder::new(gpu);
    let y = ops::linear(&mut rec, &xt, &wt, &bt, Act::Gelu, Some(&rt)).map_err(e)?;
    rec.submit().map_err(e)?;
    let got = y.read(gpu).await.map_err(e)?;
    let mut want = vec![0f64; b * t * n];
    for r in 0..b * t {
        for o in 0..n {
            let mut acc = bias[o] as f64;
            for i in 0..k {
                acc += x[r * k + i] as f64 * w[o * k + i] as f64;
            }
            let g = 0.5 * acc * (1.0 + erf(acc / std::f64::consts::SQRT_2));
            want[r * n + o] = g + res[r * n + o] as f64;
        }
    }
    Ok(ErrStats::of(&got, &want, Tolerance::KERNEL))
}

/// 2D RoPE on one head vector in place (SPEC 5.2; the layout of `shaders/rope.wgsl`).
fn rope_cpu(v: &mut [f64], pos: [i32; 2], base: f64) {
    let hd = v.len();
    let half = hd / 2;
    let quarter = half / 2;
    for (axis, &p) in pos.iter().enumerate() {
        for j in 0..quarter {
            let theta = p as f64 * base.powf(-((2 * j) as f64) / half as f64);
            let (c, s) = (theta.cos(), theta.sin());
            let i0 = axis * half + j;
            let (a, bb) = (v[i0], v[i0 + quarter]);
            v[i0] = a * c - bb * s;
            v[i0 + quarter] = bb * c + a * s;
        }
    }
}

/// Self-attention with RoPE on a fused qkv buffer `[2, 70, 3*48]` (3 heads of 16,
/// tokens on a 7 x 10 grid: more than one 64-query tile).
async fn check_attention(gpu: &Gpu) -> Result<ErrStats, String> {
    let (batch, heads, hd, (gh, gw)) = (2usize, 3usize, 16usize, (7usize, 10usize));
    let (tokens, dim, base) = (gh * gw, heads * hd, 100.0f32);
    let width = 3 * dim;
    let qkv = pseudo_random(batch * tokens * width, 5, 1.5);
    let positions: Vec<[i32; 2]> = (0..tokens).map(|i| [(i / gw) as i32, (i % gw) as i32]).collect();
    let e = |e: mfos::gpu::GpuError| e.to_string();
    let t = gpu.upload("qkv", &[batch, tokens, width], &qkv).map_err(e)?;
    let table = ops::rope_table(gpu, &positions, hd, base).map_err(e)?;
    let mut rec = Recorder::new(gpu);
    // q and k are the first 2*heads heads of each row.
    ops::rope_inplace(&mut rec, &t, 0, 2 * heads, hd, &table).map_err(e)?;
    let view = |offset| AttnView { t: &t, offset, row_stride: width, batch_stride: tokens * width, tokens };
    let out = ops::attention(&mut rec, view(0), view(dim), view(2 * dim), batch, heads, hd).map_err(e)?;
    rec.submit().map_err(e)?;
    let got = out.read(gpu).await.map_err(e)?;

    let mut want = vec![0f64; batch * tokens * dim];
    let row = |b: usize, i: usize| &qkv[(b * tokens + i) * width..(b * tokens + i + 1) * width];
    for b in 0..batch {
        for h in 0..heads {
            let head = |i: usize, which: usize, rope: bool| {
                let mut v: Vec<f64> =
                    row(b, i)[which * dim + h * hd..which * dim + (h + 1) * hd].iter().map(|&f| f as f64).collect();
                if rope {
                    rope_cpu(&mut v, positions[i], base as f64);
                }
                v
            };
            let ks: Vec<Vec<f64>> = (0..tokens).map(|j| head(j, 1, true)).collect();
            let vs: Vec<Vec<f64>> = (0..tokens).map(|j| head(j, 2, false)).collect();
            for i in 0..tokens {
                let q = head(i, 0, true);
                let scores: Vec<f64> =
                    ks.iter().map(|k| q.iter().zip(k).map(|(a, b)| a * b).sum::<f64>() / (hd as f64).sqrt()).collect();
                let m = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let p: Vec<f64> = scores.iter().map(|s| (s - m).exp()).collect();
                let z: f64 = p.iter().sum();
                for d in 0..hd {
                    let acc: f64 = p.iter().zip(&vs).map(|(p, v)| p * v[d]).sum();
                    want[(b * tokens + i) * dim + h * hd + d] = acc / z;
                }
            }
        }
    }
    Ok(ErrStats::of(&got, &want, Tolerance::KERNEL))
}

/// The f32 tensors of a safetensors file (the library's reader).
fn read_safetensors(bytes: &[u8], what: &str) -> Result<Vec<(String, HostTensor)>, String> {
    mfos::model::read_f32_tensors(bytes, what).map_err(|e| e.to_string())
}

/// The tiny network on the golden inputs: (tap, error) in TAP_NAMES order,
/// with the tolerances of `tests/model.rs` (`mfos::conformance`).
async fn check_network(gpu: &Gpu, weights: &[u8], io: &[u8]) -> Result<Vec<(&'static str, ErrStats)>, String> {
    let ckpt = Checkpoint::from_bytes(weights, "tiny.safetensors").map_err(|e| e.to_string())?;
    let model = Mfos::load(gpu, &ckpt).map_err(|e| e.to_string())?;
    let io = read_safetensors(io, "tiny_io.safetensors")?;
    let inputs: Vec<(String, HostTensor)> = io
        .iter()
        .filter(|(n, _)| ["query_images", "ref_images", "ref_pointmaps"].contains(&n.as_str()))
        .cloned()
        .collect();
    let mut taps = compute_taps(&model, &inputs).await.map_err(|e| e.to_string())?;
    taps.retain(|(n, _)| TAP_NAMES.contains(&n.as_str()));
    let reports = mfos::conformance::check_taps(&taps, &io, |n| Tolerance::tap(n, Tolerance::NETWORK_TINY_ATOL))?;
    TAP_NAMES
        .iter()
        .map(|name| {
            let r = reports.iter().find(|r| r.label == *name).ok_or(format!("tap {name} not computed"))?;
            Ok((*name, r.stats))
        })
        .collect()
}

/// Every check; returns the result JSON (one line). `files` is None when the
/// goldens could not be loaded (reported as a failure).
///
/// `browser_adapter` is the page's `GPUAdapterInfo` as JSON (wgpu's browser
/// backend leaves `AdapterInfo::name` empty): the adapter name falls back to it.
async fn run(files: Result<(Vec<u8>, Vec<u8>), String>, browser_adapter: Option<String>) -> String {
    let gpu = match Gpu::new().await {
        Ok(g) => g,
        Err(e) => return format!("{{\"ok\": false, \"error\": {}}}", json_s(&format!("no device: {e}"))),
    };
    let info = gpu.adapter_info();
    let mut browser: Option<serde_json::Value> = browser_adapter.as_deref().and_then(|s| serde_json::from_str(s).ok());
    if let Some(serde_json::Value::Object(m)) = &mut browser {
        m.remove("features"); // long; the runner prints them on their own line
    }
    let mut name = info.name.clone();
    if name.is_empty() {
        if let Some(b) = &browser {
            let part = |k: &str| b.get(k).and_then(|v| v.as_str()).unwrap_or("").to_string();
            let parts = [part("vendor"), part("architecture"), part("description")];
            name = parts.iter().filter(|p| !p.is_empty()).cloned().collect::<Vec<_>>().join(" ");
        }
    }
    let mut fields = vec![
        format!("\"adapter\": {}", json_s(&name)),
        format!("\"backend\": {}", json_s(&format!("{:?}", info.backend))),
        format!("\"kernels\": {}", json_s(&format!("{:?}", gpu.variant()))),
        format!("\"describe\": {}", json_s(&gpu.describe())),
        // What wgpu reports, from which the library picks the kernel variant.
        format!(
            "\"wgpu_subgroups\": {{\"feature\": {}, \"min\": {}, \"max\": {}}}",
            gpu.device().features().contains(wgpu::Features::SUBGROUP),
            info.subgroup_min_size,
            info.subgroup_max_size
        ),
    ];
    if let Some(b) = &browser {
        fields.push(format!("\"browser_adapter\": {b}"));
    }
    let mut ok = true;
    let mut errors = Vec::new();
    for (label, res) in [("linear", check_linear(&gpu).await), ("attention", check_attention(&gpu).await)] {
        match res {
            Ok(e) => {
                ok &= e.ok();
                fields.push(format!("\"{label}_max_err\": {}", json_f(e.max_abs as f64)));
                fields.push(format!("\"{label}_ok\": {}", e.ok()));
            }
            Err(msg) => {
                ok = false;
                errors.push(format!("{label}: {msg}"));
            }
        }
    }
    match files {
        Ok((w, io)) => match check_network(&gpu, &w, &io).await {
            Ok(taps) => {
                let mut worst_tap = 0f64;
                let per: Vec<String> = taps
                    .iter()
                    .map(|(n, e)| {
                        ok &= e.ok();
                        worst_tap = worst_tap.max(e.max_abs as f64);
                        format!("\"{n}\": {}", json_f(if e.nonfinite > 0 { f64::NAN } else { e.max_abs as f64 }))
                    })
                    .collect();
                let coords =
                    taps.iter().find(|(n, _)| *n == "coords").map(|(_, e)| e.max_abs as f64).unwrap_or(f64::NAN);
                fields.push(format!("\"network_coords_max_err\": {}", json_f(coords)));
                fields.push(format!("\"network_ok\": {}", taps.iter().all(|(_, e)| e.ok())));
                fields.push(format!("\"network_taps_max_err\": {{{}}}", per.join(", ")));
            }
            Err(msg) => {
                ok = false;
                errors.push(format!("network: {msg}"));
            }
        },
        Err(msg) => {
            ok = false;
            errors.push(format!("goldens: {msg}"));
        }
    }
    if let Err(e) = gpu.check_errors("webgpu_smoke") {
        ok = false;
        errors.push(e.to_string());
    }
    if !errors.is_empty() {
        let list: Vec<String> = errors.iter().map(|e| json_s(e)).collect();
        fields.push(format!("\"errors\": [{}]", list.join(", ")));
    }
    format!("{{\"ok\": {ok}, {}}}", fields.join(", "))
}

#[cfg(not(target_arch = "wasm32"))]
fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let read = |f: &str| std::fs::read(dir.join(f)).map_err(|e| format!("{f}: {e}"));
    let files = read("tiny.safetensors").and_then(|w| Ok((w, read("tiny_io.safetensors")?)));
    let line = pollster::block_on(run(files, None));
    println!("{line}");
    if !line.starts_with("{\"ok\": true") {
        std::process::exit(1);
    }
}

#[cfg(target_arch = "wasm32")]
mod web {
    use wasm_bindgen::JsCast;
    use wasm_bindgen_futures::JsFuture;

    /// Write the result into `<pre id="result">` (and the console).
    pub fn report(text: &str) {
        web_sys::console::log_1(&text.into());
        if let Some(el) = web_sys::window().and_then(|w| w.document()).and_then(|d| d.get_element_by_id("result")) {
            el.set_text_content(Some(text));
        }
    }

    pub async fn fetch(url: &str) -> Result<Vec<u8>, String> {
        let window = web_sys::window().ok_or("no window")?;
        let resp = JsFuture::from(window.fetch_with_str(url)).await.map_err(|e| format!("fetch {url}: {e:?}"))?;
        let resp: web_sys::Response = resp.dyn_into().map_err(|_| format!("fetch {url}: not a Response"))?;
        if !resp.ok() {
            return Err(format!("fetch {url}: HTTP {}", resp.status()));
        }
        let buf = JsFuture::from(resp.array_buffer().map_err(|e| format!("{url}: {e:?}"))?)
            .await
            .map_err(|e| format!("{url}: {e:?}"))?;
        Ok(js_sys::Uint8Array::new(&buf).to_vec())
    }
}

#[cfg(target_arch = "wasm32")]
fn main() {
    std::panic::set_hook(Box::new(|info| {
        web::report(&format!("{{\"ok\": false, \"error\": {}}}", json_s(&format!("panic: {info}"))));
    }));
    wasm_bindgen_futures::spawn_local(async {
        let files =
            async { Ok((web::fetch("tiny.safetensors").await?, web::fetch("tiny_io.safetensors").await?)) }.await;
        let adapter = web_sys::window()
            .and_then(|w| w.document())
            .and_then(|d| d.get_element_by_id("adapter"))
            .and_then(|e| e.text_content())
            .filter(|t| !t.is_empty());
        web::report(&run(files, adapter).await);
    });
}
