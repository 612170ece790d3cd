//! Every kernel, both variants, against PyTorch goldens (weights_convert/make_goldens.py).
//!
//! Tolerance rule, per element (`mfos::conformance`): |gpu - torch| <= ATOL +
//! RTOL * |torch|, with ATOL = 1e-5 and RTOL = 1e-4 for the committed small
//! cases (`Tolerance::KERNEL`); the large ViT-B cases (generated in CI)
//! accumulate over K = 3072 and 3136 keys and use ATOL = 1e-4
//! (`Tolerance::KERNEL_LARGE`). Each case prints its measured max abs / rel error.

mod common;

use common::*;
use mfos::gpu::ops::{self, AttnView, LastChannel};
use mfos::gpu::{Act, Gpu, Recorder, Tensor};
use serde_json::Value;

const ATOL: f32 = Tolerance::KERNEL.atol;
const RTOL: f32 = Tolerance::KERNEL.rtol;
const ATOL_LARGE: f32 = Tolerance::KERNEL_LARGE.atol;

struct Case {
    name: String,
    kernel: String,
    params: Value,
    atol: f32,
}

fn cases(g: &Golden, atol: f32) -> Vec<Case> {
    let list: Vec<Value> = serde_json::from_str(&g.metadata["cases"]).expect("cases metadata");
    list.into_iter()
        .map(|c| Case {
            name: c["name"].as_str().unwrap().to_string(),
            kernel: c["kernel"].as_str().unwrap().to_string(),
            params: c["params"].clone(),
            atol,
        })
        .collect()
}

fn golden_files() -> Vec<(Golden, f32)> {
    let mut out =
        vec![(load_golden(&golden_dir().join("kernels.safetensors")).expect("tests/golden/kernels.safetensors"), ATOL)];
    match load_golden(&golden_dir().join("generated/kernels_large.safetensors")) {
        Some(g) => out.push((g, ATOL_LARGE)),
        None => absent("generated/kernels_large.safetensors absent (run `python weights_convert/make_goldens.py --large`): large cases"),
    }
    out
}

fn up(gpu: &Gpu, g: &Golden, name: &str) -> Tensor {
    let a = g.get(name);
    match &a.data {
        Data::F32(v) => gpu.upload(name, &a.shape, v).unwrap(),
        Data::I32(v) => gpu.upload_i32(name, &a.shape, v).unwrap(),
    }
}

fn positions(g: &Golden, name: &str) -> Vec<[i32; 2]> {
    g.get(name).i32().chunks(2).map(|c| [c[0], c[1]]).collect()
}

/// Run one golden case: `Some((output, golden name))`, or `None` for a case
/// the kernels refuse by design (checked here to be refused with a clear error).
fn run_case(gpu: &Gpu, g: &Golden, c: &Case) -> Option<(Vec<f32>, String)> {
    let t = |n: &str| format!("{}.{n}", c.name);
    let mut rec = Recorder::new(gpu);
    let p = &c.params;
    let (out, want) = match c.kernel.as_str() {
        "linear" => {
            let res = p["residual"].as_bool().unwrap().then(|| up(gpu, g, &t("res")));
            let act = if p["gelu"].as_bool().unwrap() { Act::Gelu } else { Act::None };
            let y = ops::linear(
                &mut rec,
                &up(gpu, g, &t("x")),
                &up(gpu, g, &t("w")),
                &up(gpu, g, &t("b")),
                act,
                res.as_ref(),
            )
            .unwrap();
            (y, t("y"))
        }
        "layernorm" => {
            let eps = p["eps"].as_f64().unwrap() as f32;
            let y = ops::layernorm(&mut rec, &up(gpu, g, &t("x")), &up(gpu, g, &t("w")), &up(gpu, g, &t("b")), eps)
                .unwrap();
            (y, t("y"))
        }
        "rope" => {
            let x = up(gpu, g, &t("x"));
            let heads = p["heads"].as_u64().unwrap() as usize;
            let hd = x.shape()[2] / heads;
            let table =
                ops::rope_table(gpu, &positions(g, &t("pos")), hd, p["rope_freq"].as_f64().unwrap() as f32).unwrap();
            ops::rope_inplace(&mut rec, &x, 0, heads, hd, &table).unwrap();
            (x, t("y"))
        }
        "attention" => {
            let (q, k, v) = (up(gpu, g, &t("q")), up(gpu, g, &t("k")), up(gpu, g, &t("v")));
            let heads = p["heads"].as_u64().unwrap() as usize;
            let (b, dim) = (q.shape()[0], q.shape()[2]);
            let base = p["rope_freq"].as_f64().unwrap() as f32;
            let hd = dim / heads;
            if !hd.is_multiple_of(4) {
                // Documented limit: RoPE needs head_dim % 4 == 0, and the kernels read vec4s.
                let err = ops::attention(
                    &mut rec,
                    AttnView::dense(&q, false).unwrap(),
                    AttnView::dense(&k, false).unwrap(),
                    AttnView::dense(&v, false).unwrap(),
                    b,
                    heads,
                    hd,
                );
                assert!(
                    matches!(err, Err(mfos::gpu::GpuError::Unsupported { .. })),
                    "{}: expected Unsupported",
                    c.name
                );
                eprintln!(
                    "note {}: head_dim {hd} is refused with a clear error (kernels need head_dim % 4 == 0)",
                    c.name
                );
                return None;
            }
            for (flag, x, pos) in [("rope_q", &q, "qpos"), ("rope_k", &k, "kpos")] {
                if p[flag].as_bool().unwrap() {
                    let table = ops::rope_table(gpu, &positions(g, &t(pos)), hd, base).unwrap();
                    ops::rope_inplace(&mut rec, x, 0, heads, hd, &table).unwrap();
                }
            }
            let o = ops::attention(
                &mut rec,
                AttnView::dense(&q, false).unwrap(),
                AttnView::dense(&k, false).unwrap(),
                AttnView::dense(&v, false).unwrap(),
                b,
                heads,
                dim / heads,
            )
            .unwrap();
            (o, t("out"))
        }
        "patch_embed" => {
            let o =
                ops::patch_embed(&mut rec, &up(gpu, g, &t("img")), &up(gpu, g, &t("w")), &up(gpu, g, &t("b"))).unwrap();
            (o, t("out"))
        }
        "unpatchify" => {
            let patch = p["patch"].as_u64().unwrap() as usize;
            let ch = p["channels"].as_u64().unwrap() as usize;
            let o = ops::unpatchify(&mut rec, &up(gpu, g, &t("tokens")), patch, ch, LastChannel::Identity).unwrap();
            (o, t("out"))
        }
        "add" => {
            let o = ops::add(&mut rec, &up(gpu, g, &t("a")), &up(gpu, g, &t("b"))).unwrap();
            (o, t("out"))
        }
        other => panic!("unknown kernel `{other}` in goldens"),
    };
    rec.submit().unwrap();
    let got = out.read_blocking(gpu).unwrap();
    assert_eq!(out.shape(), &g.get(&want).shape[..], "{}: output shape", c.name);
    Some((got, want))
}

fn check_kernel(kernel: &str) {
    let mut failures = Vec::new();
    let (mut n, mut refused) = (0, 0);
    for (g, atol) in golden_files() {
        for c in cases(&g, atol).into_iter().filter(|c| c.kernel == kernel) {
            for (variant, gpu) in variants() {
                let Some((got, want)) = run_case(&gpu, &g, &c) else {
                    refused += 1;
                    continue;
                };
                let s = compare(&got, g.get(&want).f32(), c.atol, RTOL);
                n += 1;
                if !report(&format!("{} [{variant:?}]", c.name), &s, c.atol, RTOL) {
                    failures.push(format!("{} [{variant:?}]", c.name));
                }
            }
        }
    }
    eprintln!("{kernel}: {n} cases compared, {refused} refused by design (not counted as comparisons)");
    assert!(n > 0, "no golden cases for kernel `{kernel}`");
    assert!(failures.is_empty(), "{kernel}: cases out of tolerance: {failures:?}");
}

#[test]
fn linear_matches_torch() {
    check_kernel("linear");
}

#[test]
fn layernorm_matches_torch() {
    check_kernel("layernorm");
}

#[test]
fn rope_matches_torch() {
    check_kernel("rope");
}

#[test]
fn attention_matches_torch() {
    check_kernel("attention");
}

#[test]
fn patch_embed_matches_torch() {
    check_kernel("patch_embed");
}

#[test]
fn unpatchify_matches_torch() {
    check_kernel("unpatchify");
}

#[test]
fn add_matches_torch() {
    check_kernel("add");
}

/// The f16 weight path of `linear` (both variants, every linear golden case):
/// W stored as f16 (rounded to nearest, as `WeightPrecision::F16` uploads
/// it) must give what the f32 kernel gives on the same rounded weights, to
/// 1e-6 + 1e-6|y| (the f16 -> f32 widening is exact, so only the driver's
/// instruction choice differs); and the error it adds against PyTorch's f32
/// weights is printed.
#[test]
fn linear_with_f16_weights_equals_f32_on_rounded_weights() {
    let gpu0 = common::gpu();
    if !gpu0.has_f16() {
        absent("adapter without SHADER_F16: f16 weight path not run");
        return;
    }
    let mut failures = Vec::new();
    let mut n = 0;
    let mut worst_vs_torch = 0.0f32;
    for (g, _) in golden_files() {
        for c in cases(&g, ATOL).into_iter().filter(|c| c.kernel == "linear") {
            for (variant, gpu) in variants() {
                let t = |s: &str| format!("{}.{s}", c.name);
                let w = g.get(&t("w"));
                let w16: Vec<half::f16> = w.f32().iter().map(|&v| half::f16::from_f32(v)).collect();
                let w_rounded: Vec<f32> = w16.iter().map(|h| h.to_f32()).collect();
                let p = &c.params;
                let act = if p["gelu"].as_bool().unwrap() { Act::Gelu } else { Act::None };
                let res = p["residual"].as_bool().unwrap().then(|| up(&gpu, &g, &t("res")));
                let (x, b) = (up(&gpu, &g, &t("x")), up(&gpu, &g, &t("b")));
                let run = |wt: Tensor| {
                    let mut rec = Recorder::new(&gpu);
                    let y = ops::linear(&mut rec, &x, &wt, &b, act, res.as_ref()).unwrap();
                    rec.submit().unwrap();
                    y.read_blocking(&gpu).unwrap()
                };
                let got = run(gpu.upload_f16("w16", &w.shape, &w16).unwrap());
                let want = run(gpu.upload("w_rounded", &w.shape, &w_rounded).unwrap());
                let s = compare(&got, &want, 1e-6, 1e-6);
                n += 1;
                if !report(&format!("{} f16 weights [{variant:?}]", c.name), &s, 1e-6, 1e-6) {
                    failures.push(format!("{} [{variant:?}]", c.name));
                }
                let vs_torch = compare(&got, g.get(&t("y")).f32(), 1.0, 0.0);
                worst_vs_torch = worst_vs_torch.max(vs_torch.max_abs);
            }
        }
    }
    eprintln!(
        "f16 weights: {n} cases; largest difference from PyTorch's f32 weights {worst_vs_torch:.3e} (weight rounding)"
    );
    assert!(n > 0);
    assert!(failures.is_empty(), "f16 weight path differs from f32 on the rounded weights: {failures:?}");
}
