//! The whole network against PyTorch goldens (every tap), plus the exact
//! reformulations the GPU path relies on (cached memory, packed queries).
//!
//! Tolerance: coordinates within 1e-4 absolute on the tiny config, 1e-3 on
//! the base-width config; every tap prints its max abs / rel error.

mod common;

use common::*;
use mfos::gpu::{ops, Gpu, Recorder, Tensor};
use mfos::model::{
    compute_taps, expected_tensors, read_f32_tensors, Checkpoint, Contents, HostTensor, Mfos, MfosConfig, ModelError,
    WeightPrecision, TAP_NAMES as TAPS,
};

fn read(gpu: &Gpu, t: &Tensor) -> Vec<f32> {
    t.read_blocking(gpu).unwrap()
}

/// The taps a model gives: all of TAPS, `objectness` only with that head.
fn model_taps(model: &Mfos) -> Vec<&'static str> {
    TAPS.iter().copied().filter(|n| *n != "objectness" || model.objectness.is_some()).collect()
}

/// Every tap through the public conformance entry point, in [`model_taps`] order.
fn run_taps(model: &Mfos, io: &Golden) -> Vec<Vec<f32>> {
    let inputs: Vec<(String, HostTensor)> = ["query_images", "ref_images", "ref_pointmaps"]
        .iter()
        .map(|n| (n.to_string(), HostTensor { shape: io.get(n).shape.clone(), data: io.get(n).f32().to_vec() }))
        .collect();
    let taps = pollster::block_on(compute_taps(model, &inputs)).unwrap();
    model_taps(model)
        .iter()
        .map(|n| taps.iter().find(|(t, _)| t == n).unwrap_or_else(|| panic!("tap {n} missing")).1.data.clone())
        .collect()
}

fn check_goldens(weights: &str, io: &str, coords_atol: f32) -> bool {
    let dir = golden_dir();
    let (Some(_), Some(io)) = (std::fs::metadata(dir.join(weights)).ok(), load_golden(&dir.join(io))) else {
        absent(&format!("{weights} / {io} absent (generate with `python weights_convert/make_goldens.py --large`)"));
        return false;
    };
    let ckpt = Checkpoint::from_file(&dir.join(weights)).unwrap();
    let mut failures = Vec::new();
    for (variant, gpu) in variants() {
        let model = Mfos::load(&gpu, &ckpt).unwrap();
        let taps = run_taps(&model, &io);
        for (name, got) in model_taps(&model).iter().zip(&taps) {
            let want = io.get(name).f32();
            // Features pass through many layers: report them with a looser rule,
            // gate on the coordinates (the output the pose is computed from).
            let Tolerance { atol, rtol } = Tolerance::tap(name, coords_atol);
            let s = compare(got, want, atol, rtol);
            if !report(&format!("{weights} {name} [{variant:?}]"), &s, atol, rtol) {
                failures.push(format!("{name} [{variant:?}]"));
            }
        }
    }
    assert!(failures.is_empty(), "{weights}: taps out of tolerance: {failures:?}");
    true
}

#[test]
fn tiny_model_matches_torch_on_every_tap() {
    // The tiny config carries the objectness head, so its tap is checked too.
    assert!(MfosConfig::tiny().objectness);
    assert!(
        check_goldens("tiny.safetensors", "tiny_io.safetensors", Tolerance::NETWORK_TINY_ATOL),
        "committed tiny goldens must exist"
    );
}

#[test]
fn base_width_model_matches_torch() {
    check_goldens(
        "generated/base_width.safetensors",
        "generated/base_width_io.safetensors",
        Tolerance::NETWORK_BASE_ATOL,
    );
}

fn random_inputs(n: usize, count: usize, seed: u64) -> Vec<f32> {
    mfos::seeded_uniform(count * 3 * n * n, -2.0, 2.0, seed)
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn cached_memory_equals_paper_formulation_and_packing_equals_one_by_one() {
    let gpu = gpu();
    let cfg = MfosConfig::tiny();
    let model = Mfos::load(gpu, &Checkpoint::random(&cfg, 7).unwrap()).unwrap();
    let n = cfg.img_size;
    for k in [1usize, 3, 16] {
        let nq = 3;
        let q = model.upload_images("q", &random_inputs(n, nq, 1), nq).unwrap();
        let ri = model.upload_images("ri", &random_inputs(n, k, 2), k).unwrap();
        let rp = model.upload_images("rp", &random_inputs(n, k, 3), k).unwrap();
        let mut rec = Recorder::new(gpu);
        let fq = model.encode_images(&mut rec, &q).unwrap();
        let fr = model.encode_images(&mut rec, &ri).unwrap();
        let (_, f_aug) = model.encode_pose(&mut rec, &fr, &rp).unwrap();
        let refs = model.build_memory(&mut rec, &f_aug).unwrap();
        let packed = model.decode(&mut rec, &fq, &refs).unwrap();
        let uncached = model.decode_uncached(&mut rec, &fq, &f_aug).unwrap();
        let singles: Vec<Tensor> = (0..nq)
            .map(|i| {
                let one = mfos::gpu::ops::slice_batch(&mut rec, &fq, i, 1).unwrap();
                model.decode(&mut rec, &one, &refs).unwrap()
            })
            .collect();
        rec.submit().unwrap();
        let p = read(gpu, &packed);
        assert!(p.iter().all(|v| v.is_finite()), "K={k}: non-finite decoder output");
        let d_cache = max_diff(&p, &read(gpu, &uncached));
        let one_by_one: Vec<f32> = singles.iter().flat_map(|t| read(gpu, t)).collect();
        let d_pack = max_diff(&p, &one_by_one);
        eprintln!(
            "K={k:>2}: |cached - paper| = {d_cache:.2e}, |packed - one-by-one| = {d_pack:.2e}, cache {} KiB",
            refs.bytes() / 1024
        );
        assert!(d_cache <= 1e-5, "K={k}: cached vs uncached differ by {d_cache}");
        assert!(d_pack <= 1e-5, "K={k}: packed vs one-by-one differ by {d_pack}");
        assert_eq!(refs.bytes(), model.reference_set_bytes(k));
    }
}

/// A pruned memory is exactly the memory of the kept tokens: keeping only
/// reference 1's tokens of a 3-reference set gives the decoder output of a set
/// built from reference 1 alone (positions travel with the keys), and keeping
/// all tokens changes nothing.
#[test]
fn pruned_memory_equals_the_memory_of_the_kept_tokens() {
    let gpu = gpu();
    let cfg = MfosConfig::tiny();
    let model = Mfos::load(gpu, &Checkpoint::random(&cfg, 7).unwrap()).unwrap();
    let (n, s, k) = (cfg.img_size, cfg.tokens(), 3);
    let (imgs, pms) = (random_inputs(n, k, 2), random_inputs(n, k, 3));
    let q = model.upload_images("q", &random_inputs(n, 2, 1), 2).unwrap();
    let full = model.reference_set(&imgs, &pms, k).unwrap();
    let mut keep = vec![false; k * s];
    keep[s..2 * s].iter_mut().for_each(|x| *x = true);
    let pruned = model.reference_set_pruned(&imgs, &pms, k, Some(&keep)).unwrap();
    let one = (n * n * 3..2 * n * n * 3, 1);
    let alone = model.reference_set(&imgs[one.0.clone()], &pms[one.0], one.1).unwrap();
    let all = model.reference_set_pruned(&imgs, &pms, k, Some(&vec![true; k * s])).unwrap();
    assert_eq!((full.tokens(), pruned.tokens(), alone.tokens(), all.tokens()), (k * s, s, s, k * s));
    let mut rec = Recorder::new(gpu);
    let fq = model.encode_images(&mut rec, &q).unwrap();
    let outs: Vec<Tensor> =
        [&full, &pruned, &alone, &all].iter().map(|r| model.decode(&mut rec, &fq, r).unwrap()).collect();
    rec.submit().unwrap();
    let o: Vec<Vec<f32>> = outs.iter().map(|t| read(gpu, t)).collect();
    let (d_alone, d_all, d_full) = (max_diff(&o[1], &o[2]), max_diff(&o[0], &o[3]), max_diff(&o[0], &o[1]));
    eprintln!("|pruned to ref 1 - ref 1 alone| = {d_alone:.2e}, |all kept - full| = {d_all:.2e}, |full - pruned| = {d_full:.2e}");
    assert!(d_alone <= 1e-5, "pruned memory differs from the kept tokens' own memory by {d_alone}");
    assert_eq!(d_all, 0.0, "keeping every token must not change the memory");
    assert!(d_full > 1e-3, "pruning two of three references should change the output (got {d_full})");
    assert!(
        model.reference_set_pruned(&imgs, &pms, k, Some(&vec![false; k * s])).is_err(),
        "an empty memory is an error"
    );
    assert!(
        model.reference_set_pruned(&imgs, &pms, k, Some(&keep[..s])).is_err(),
        "a mask of the wrong length is an error"
    );
}

/// A subset of a reference set is the memory of those references encoded on
/// their own: references 2 and 0 of a 4-reference set give the decoder output
/// of a set built from references 0 and 2 alone (the order of the memory
/// rows does not matter to attention). Bad subsets are errors that say why.
#[test]
fn reference_subset_equals_the_memory_of_those_references() {
    let gpu = gpu();
    let cfg = MfosConfig::tiny();
    let model = Mfos::load(gpu, &Checkpoint::random(&cfg, 7).unwrap()).unwrap();
    let (n, s, k) = (cfg.img_size, cfg.tokens(), 4);
    let (imgs, pms) = (random_inputs(n, k, 2), random_inputs(n, k, 3));
    let q = model.upload_images("q", &random_inputs(n, 2, 1), 2).unwrap();
    let full = model.reference_set(&imgs, &pms, k).unwrap();
    let sub = model.reference_subset(&full, &[2, 0]).unwrap();
    let pick = |x: &[f32]| -> Vec<f32> {
        let per = 3 * n * n;
        [0, 2].iter().flat_map(|&r| x[r * per..(r + 1) * per].to_vec()).collect()
    };
    let alone = model.reference_set(&pick(&imgs), &pick(&pms), 2).unwrap();
    assert_eq!((sub.num_refs, sub.tokens(), alone.tokens()), (2, 2 * s, 2 * s));
    let mut rec = Recorder::new(gpu);
    let fq = model.encode_images(&mut rec, &q).unwrap();
    let outs: Vec<Tensor> = [&full, &sub, &alone].iter().map(|r| model.decode(&mut rec, &fq, r).unwrap()).collect();
    rec.submit().unwrap();
    let o: Vec<Vec<f32>> = outs.iter().map(|t| read(gpu, t)).collect();
    let (d_alone, d_full) = (max_diff(&o[1], &o[2]), max_diff(&o[0], &o[1]));
    eprintln!("|subset {{2, 0}} - refs 0, 2 alone| = {d_alone:.2e}, |full - subset| = {d_full:.2e}");
    assert!(d_alone <= 1e-5, "the subset differs from its references' own memory by {d_alone}");
    assert!(d_full > 1e-3, "dropping two of four references should change the output (got {d_full})");
    let err = |refs: &[usize]| model.reference_subset(&full, refs).unwrap_err().to_string();
    assert!(err(&[]).contains("no reference chosen"), "{}", err(&[]));
    assert!(err(&[1, 4]).contains("reference 4 of a set of 4"), "{}", err(&[1, 4]));
    assert!(err(&[3, 3]).contains("reference 3 chosen twice"), "{}", err(&[3, 3]));
    let mut keep = vec![true; k * s];
    keep[0] = false;
    let pruned = model.reference_set_pruned(&imgs, &pms, k, Some(&keep)).unwrap();
    let e = model.reference_subset(&pruned, &[0]).unwrap_err().to_string();
    assert!(e.contains("pruned set"), "{e}");
}

/// The silhouette mask: a proxy that covers one pixel of one patch keeps that
/// patch, and with dilation 1 its 8 neighbours (fewer at the border).
#[test]
fn silhouette_tokens_follow_the_pointmap_and_the_dilation() {
    let cfg = MfosConfig::tiny();
    let model = Mfos::load(gpu(), &Checkpoint::random(&cfg, 7).unwrap()).unwrap();
    let (n, ps, g) = (cfg.img_size, cfg.patch_size, cfg.grid());
    let mut pm = vec![0.0f32; 2 * 3 * n * n];
    // Reference 0: a point in patch (1, 2) (only its z channel is non-zero); reference 1: a corner point.
    pm[2 * n * n + (ps + 3) * n + 2 * ps + 5] = 0.7;
    pm[3 * n * n] = -0.2;
    let count = |keep: &[bool], r: usize| keep[r * g * g..(r + 1) * g * g].iter().filter(|&&x| x).count();
    let k0 = model.silhouette_tokens(&pm, 2, 0);
    assert_eq!((count(&k0, 0), count(&k0, 1)), (1, 1));
    assert!(k0[g + 2] && k0[g * g]);
    let k1 = model.silhouette_tokens(&pm, 2, 1);
    assert_eq!((count(&k1, 0), count(&k1, 1)), (9, 4));
    let big = model.silhouette_tokens(&pm, 2, g);
    assert!(big.iter().all(|&x| x), "a dilation of the grid size keeps everything");
}

#[test]
fn predict_api_gives_finite_maps_of_the_right_size() {
    let gpu = gpu();
    let cfg = MfosConfig::tiny();
    let model = Mfos::load(gpu, &Checkpoint::random(&cfg, 3).unwrap()).unwrap();
    let n = cfg.img_size;
    let refs = model.reference_set(&random_inputs(n, 2, 5), &random_inputs(n, 2, 6), 2).unwrap();
    let pred = pollster::block_on(model.predict(&random_inputs(n, 2, 9), 2, &refs)).unwrap();
    assert_eq!(pred.coords.len(), 2 * 3 * n * n);
    assert_eq!(pred.conf.len(), 2 * n * n);
    assert!(pred.conf.iter().all(|c| c.is_finite() && *c > 0.0), "exp confidence must be positive");
    // Bad input is an error naming the input.
    let err = pollster::block_on(model.predict(&[0.0; 10], 1, &refs)).unwrap_err();
    assert!(err.to_string().contains("query images") && err.to_string().contains("[1, 3, 32, 32]"), "{err}");
    let mut nan = random_inputs(n, 1, 1);
    nan[5] = f32::NAN;
    assert!(pollster::block_on(model.predict(&nan, 1, &refs)).unwrap_err().to_string().contains("non-finite"));
}

#[test]
fn reference_sets_over_the_memory_budget_are_refused_with_the_number() {
    let gpu = gpu();
    let cfg = MfosConfig::tiny();
    let mut model = Mfos::load(gpu, &Checkpoint::random(&cfg, 3).unwrap()).unwrap();
    model.memory_budget = 1000;
    let n = cfg.img_size;
    let err = model.reference_set(&random_inputs(n, 2, 5), &random_inputs(n, 2, 6), 2).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, ModelError::Memory { refs: 2, .. }), "{msg}");
    assert!(msg.contains("MiB"), "{msg}");
    eprintln!("{msg}");
}

// ---- checkpoint errors -------------------------------------------------------

fn golden_bytes() -> Vec<u8> {
    std::fs::read(golden_dir().join("tiny.safetensors")).unwrap()
}

/// Rewrite a checkpoint with edited tensors / metadata.
fn rewrite(
    edit: impl FnOnce(&mut Vec<(String, Vec<usize>, Vec<f32>)>, &mut std::collections::HashMap<String, String>),
) -> Vec<u8> {
    let bytes = golden_bytes();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta = meta.metadata().clone().unwrap();
    let mut tensors: Vec<(String, Vec<usize>, Vec<f32>)> =
        read_f32_tensors(&bytes, "tiny.safetensors").unwrap().into_iter().map(|(n, t)| (n, t.shape, t.data)).collect();
    edit(&mut tensors, &mut meta);
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, s, d)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), bytemuck::cast_slice(d))
                    .unwrap(),
            )
        })
        .collect();
    safetensors::serialize(views, Some(meta)).unwrap()
}

#[test]
fn checkpoint_errors_name_every_bad_tensor() {
    let bytes = rewrite(|t, _| {
        t.retain(|(n, _, _)| n != "head.weight" && n != "enc_norm.bias");
        t.push(("extra.tensor".into(), vec![2], vec![0.0, 1.0]));
        let (_, shape, data) = t.iter_mut().find(|(n, _, _)| n == "dec_norm.weight").unwrap();
        *shape = vec![data.len() - 1];
        data.pop();
    });
    let Err(err) = Checkpoint::from_bytes(&bytes, "edited.safetensors") else { panic!("must fail") };
    let msg = err.to_string();
    eprintln!("{msg}");
    for needle in [
        "edited.safetensors",
        "head.weight",
        "enc_norm.bias",
        "extra.tensor",
        "dec_norm.weight",
        "missing (2)",
        "unexpected (1)",
        "mis-shaped (1)",
    ] {
        assert!(msg.contains(needle), "`{needle}` not in: {msg}");
    }
}

#[test]
fn load_code_asks_for_exactly_the_pytorch_state_dict() {
    // `expected_tensors` runs the modules' `load` code without a GPU; the tiny
    // golden checkpoint is PyTorch's own state_dict, so the two lists must agree.
    let bytes = golden_bytes();
    let ckpt = Checkpoint::from_bytes(&bytes, "tiny.safetensors").unwrap();
    let mut from_torch: Vec<(String, Vec<usize>)> =
        read_f32_tensors(&bytes, "tiny.safetensors").unwrap().into_iter().map(|(n, t)| (n, t.shape)).collect();
    let mut asked = expected_tensors(&ckpt.config, Contents::Full).unwrap();
    eprintln!("{} tensors asked for by the load code, {} in the PyTorch file", asked.len(), from_torch.len());
    from_torch.sort();
    asked.sort();
    assert_eq!(asked, from_torch);
}

#[test]
fn upload_rejects_a_tensor_of_the_wrong_shape() {
    // A checkpoint built in memory skips `from_bytes`' header check; the
    // upload path checks each shape against what the module asks for.
    let mut ckpt = Checkpoint::random(&MfosConfig::tiny(), 5).unwrap();
    let t = ckpt.tensors.get_mut("dec_blocks.0.cross_attn.projv.weight").unwrap();
    t.shape = vec![t.shape[1], t.shape[0] * 2];
    t.data.extend(t.data.clone());
    let Err(err) = Mfos::load(gpu(), &ckpt) else { panic!("must fail") };
    let msg = err.to_string();
    assert!(msg.contains("dec_blocks.0.cross_attn.projv.weight") && msg.contains("mis-shaped"), "{msg}");
}

#[test]
fn malformed_files_are_errors_not_panics() {
    let good = golden_bytes();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty", vec![]),
        ("truncated header", good[..20].to_vec()),
        ("truncated data", good[..good.len() - 100].to_vec()),
        ("garbage header", {
            let mut b = good.clone();
            for x in &mut b[8..40] {
                *x = b'#';
            }
            b
        }),
        ("oversized header length", {
            let mut b = good.clone();
            b[..8].copy_from_slice(&u64::MAX.to_le_bytes());
            b
        }),
        (
            "no config",
            rewrite(|_, m| {
                m.remove("mfos_config");
            }),
        ),
        (
            "wrong version",
            rewrite(|_, m| {
                m.insert("mfos_format_version".into(), "99".into());
            }),
        ),
        (
            "config disagrees with shapes",
            rewrite(|_, m| {
                let c = m["mfos_config"].replace("\"enc_embed_dim\": 32", "\"enc_embed_dim\": 64");
                m.insert("mfos_config".into(), c);
            }),
        ),
        (
            "invalid config",
            rewrite(|_, m| {
                let c = m["mfos_config"].replace("\"patch_size\": 8", "\"patch_size\": 7");
                m.insert("mfos_config".into(), c);
            }),
        ),
    ];
    for (label, bytes) in cases {
        let err =
            Checkpoint::from_bytes(&bytes, "bad.safetensors").err().unwrap_or_else(|| panic!("{label}: accepted"));
        let msg = err.to_string();
        eprintln!("{label:<30} -> {msg}");
        assert!(msg.contains("bad.safetensors") || label == "invalid config", "{label}: {msg}");
    }
    assert!(Checkpoint::from_file("/nonexistent/w.safetensors".as_ref())
        .unwrap_err()
        .to_string()
        .contains("/nonexistent/w.safetensors"));
}

#[test]
fn croco_init_checkpoint_runs_the_image_encoder_alone() {
    // The tiny golden minus the MFOS-only tensors, flagged as a CroCo initialisation.
    let bytes = rewrite(|t, m| {
        t.retain(|(n, _, _)| !(n.starts_with("pose_") || n.starts_with("head.") || n.starts_with("objectness.")));
        m.insert("mfos_contents".into(), "croco_init".into());
    });
    let ckpt = Checkpoint::from_bytes(&bytes, "croco.safetensors").unwrap();
    let model = Mfos::load(gpu(), &ckpt).unwrap();
    let io = load_golden(&golden_dir().join("tiny_io.safetensors")).unwrap();
    let all: Vec<(String, HostTensor)> = ["query_images", "ref_images", "ref_pointmaps"]
        .iter()
        .map(|n| (n.to_string(), HostTensor { shape: io.get(n).shape.clone(), data: io.get(n).f32().to_vec() }))
        .collect();
    let taps = pollster::block_on(compute_taps(&model, &all)).unwrap();
    assert_eq!(taps.len(), 1, "encoder-only checkpoint gives query_features only");
    let s = compare(&taps[0].1.data, io.get("query_features").f32(), 1e-4, 1e-3);
    assert!(report("croco_init query_features", &s, 1e-4, 1e-3));
    // The missing parts are a clear error, not a panic.
    let err = model.reference_set(&all[1].1.data, &all[2].1.data, 3).unwrap_err();
    assert!(err.to_string().contains("pose encoder"), "{err}");
}

#[test]
fn f16_and_bf16_checkpoints_load_to_f32() {
    let bytes = golden_bytes();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let f32_ckpt = Checkpoint::from_bytes(&bytes, "f32").unwrap();
    for (dtype, label) in [(safetensors::Dtype::F16, "f16"), (safetensors::Dtype::BF16, "bf16")] {
        let halves: Vec<(String, Vec<usize>, Vec<u8>)> = st
            .tensors()
            .into_iter()
            .map(|(n, v)| {
                let vals: Vec<f32> = bytemuck::pod_collect_to_vec(v.data());
                let raw: Vec<u8> = vals
                    .iter()
                    .flat_map(|x| {
                        if label == "f16" {
                            half::f16::from_f32(*x).to_le_bytes()
                        } else {
                            half::bf16::from_f32(*x).to_le_bytes()
                        }
                    })
                    .collect();
                (n, v.shape().to_vec(), raw)
            })
            .collect();
        let views: Vec<(String, safetensors::tensor::TensorView)> = halves
            .iter()
            .map(|(n, s, d)| (n.clone(), safetensors::tensor::TensorView::new(dtype, s.clone(), d).unwrap()))
            .collect();
        let file = safetensors::serialize(views, meta.metadata().clone()).unwrap();
        let ckpt = Checkpoint::from_bytes(&file, label).unwrap();
        let mut worst = 0f32;
        for (name, t) in &f32_ckpt.tensors {
            let h = &ckpt.tensors[name];
            assert_eq!(h.shape, t.shape, "{label} {name}");
            for (a, b) in h.data.iter().zip(&t.data) {
                worst = worst.max((a - b).abs() / b.abs().max(1e-3));
            }
        }
        let bound = if label == "f16" { 1e-3 } else { 8e-3 };
        eprintln!("{label}: worst relative rounding {worst:.2e} (bound {bound:.0e})");
        assert!(worst <= bound, "{label}: {worst}");
        // And the network runs from it.
        let model = Mfos::load(gpu(), &ckpt).unwrap();
        let io = load_golden(&golden_dir().join("tiny_io.safetensors")).unwrap();
        let coords = &run_taps(&model, &io)[5];
        let s = compare(coords, io.get("coords").f32(), 5e-2, 0.0);
        assert!(report(&format!("{label} weights: coords vs f32 torch"), &s, 5e-2, 0.0));
    }
}

#[test]
fn chunked_batches_equal_one_batch() {
    // Encoder, pose encoder and decoder split large batches to fit the binding
    // limit; with a cap of 2 images per chunk the result must not change.
    let gpu = gpu();
    let cfg = MfosConfig::tiny();
    let ckpt = Checkpoint::random(&cfg, 11).unwrap();
    let n = cfg.img_size;
    let (k, nq) = (5, 3);
    let run = |cap: usize| {
        let mut model = Mfos::load(gpu, &ckpt).unwrap();
        model.batch_cap = cap;
        let refs = model.reference_set(&random_inputs(n, k, 2), &random_inputs(n, k, 3), k).unwrap();
        pollster::block_on(model.predict(&random_inputs(n, nq, 1), nq, &refs)).unwrap()
    };
    let (whole, chunked) = (run(usize::MAX), run(2));
    let d = max_diff(&whole.coords, &chunked.coords).max(max_diff(&whole.conf, &chunked.conf));
    eprintln!("|one batch - chunks of 2| = {d:.2e}");
    assert!(d <= 1e-5, "chunked differs by {d}");
}

#[test]
fn every_kernel_a_forward_pass_compiles_is_a_validated_specialization() {
    // tests/shaders_validate.rs validates `ops::specializations()`; here the
    // kernels really compiled by a forward pass (both variants) must be among them.
    let cfg = MfosConfig::tiny();
    let ckpt = Checkpoint::random(&cfg, 13).unwrap();
    let n = cfg.img_size;
    for (_, gpu) in variants() {
        let model = Mfos::load(&gpu, &ckpt).unwrap();
        let refs = model.reference_set(&random_inputs(n, 3, 2), &random_inputs(n, 3, 3), 3).unwrap();
        pollster::block_on(model.predict(&random_inputs(n, 2, 1), 2, &refs)).unwrap();
    }
    let known: std::collections::HashSet<String> = ops::specializations().iter().map(|s| s.key()).collect();
    let compiled = gpu().compiled_kernels();
    let specialized: Vec<&String> = compiled.iter().filter(|k| k.contains('=')).collect();
    eprintln!("{} kernels compiled, {} specialized: {specialized:?}", compiled.len(), specialized.len());
    assert!(!specialized.is_empty(), "the attention kernels are always specialized (HD)");
    for k in specialized {
        assert!(known.contains(k), "{k} was compiled but is not in ops::specializations()");
    }
}

/// The f16 weight path against PyTorch: the tiny checkpoint loaded with
/// `WeightPrecision::F16` (matrices rounded to f16 on upload) against a float64
/// PyTorch forward with the same matrices rounded (tiny_f16_io), at the f32
/// path's tolerance; the weights take about half the device memory.
#[test]
fn tiny_model_with_f16_weights_matches_torch() {
    let gpu0 = common::gpu();
    if !gpu0.has_f16() {
        absent("adapter without SHADER_F16: f16 weight path not run");
        return;
    }
    let dir = golden_dir();
    let io = load_golden(&dir.join("tiny_f16_io.safetensors")).expect("committed tests/golden/tiny_f16_io.safetensors");
    let io32 = load_golden(&dir.join("tiny_io.safetensors")).expect("committed tests/golden/tiny_io.safetensors");
    let ckpt = Checkpoint::from_file(&dir.join("tiny.safetensors")).unwrap();
    // Device memory on a device of its own: the shared test device's counters
    // also see the tests running beside this one.
    let own = pollster::block_on(Gpu::new()).unwrap();
    let m32 = Mfos::load_with(&own, &ckpt, WeightPrecision::F32).unwrap();
    let bytes32 = own.memory_usage().0;
    let m16 = Mfos::load_with(&own, &ckpt, WeightPrecision::F16).unwrap();
    let bytes16 = own.memory_usage().0 - bytes32;
    assert!(m16.f16_weights() && !m32.f16_weights());
    eprintln!("weights on the device: f32 {bytes32} B, f16 {bytes16} B");
    assert!(bytes16 * 10 < bytes32 * 6, "f16 weights take {bytes16} B against {bytes32} B");
    drop((m32, m16, own));
    let mut failures = Vec::new();
    for (variant, gpu) in variants() {
        let m16 = Mfos::load_with(&gpu, &ckpt, WeightPrecision::F16).unwrap();
        let taps = run_taps(&m16, &io);
        for (name, got) in model_taps(&m16).iter().zip(&taps) {
            let Tolerance { atol, rtol } = Tolerance::tap(name, Tolerance::NETWORK_TINY_ATOL);
            let s = compare(got, io.get(name).f32(), atol, rtol);
            if !report(&format!("tiny f16 weights {name} [{variant:?}]"), &s, atol, rtol) {
                failures.push(format!("{name} [{variant:?}]"));
            }
        }
        let coords = model_taps(&m16).iter().position(|n| *n == "coords").unwrap();
        let cost = compare(&taps[coords], io32.get("coords").f32(), 1.0, 0.0);
        eprintln!("[{variant:?}] f16 weights move coords by {:.3e} from the f32-weight golden", cost.max_abs);
    }
    assert!(failures.is_empty(), "f16 weight path out of tolerance: {failures:?}");
}
