//! Bad input at the GPU layer is an error naming the tensor and the expected
//! shape or the device limit, never a wgpu panic.

mod common;

use common::gpu;
use mfos::gpu::ops::{self, AttnView};
use mfos::gpu::{Act, GpuError, Recorder};

#[test]
fn shape_mismatch_names_the_tensor_and_expected_shape() {
    let g = gpu();
    let x = g.upload("x", &[4, 8], &[0.0; 32]).unwrap();
    let w = g.upload("w_bad", &[5, 7], &[0.0; 35]).unwrap();
    let b = g.upload("b", &[5], &[0.0; 5]).unwrap();
    let mut rec = Recorder::new(g);
    let err = ops::linear(&mut rec, &x, &w, &b, Act::None, None).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, GpuError::Shape { .. }) && msg.contains("w_bad") && msg.contains("[_, 8]"), "{msg}");
    let w = g.upload("w", &[5, 8], &[0.0; 40]).unwrap();
    let res = g.upload("res_bad", &[4, 4], &[0.0; 16]).unwrap();
    let msg = ops::linear(&mut rec, &x, &w, &b, Act::None, Some(&res)).unwrap_err().to_string();
    assert!(msg.contains("res_bad") && msg.contains("[4, 5]"), "{msg}");
    let bad_b = g.upload("ln_bias", &[3], &[0.0; 3]).unwrap();
    let msg = ops::layernorm(&mut rec, &x, &bad_b, &bad_b, 1e-6).unwrap_err().to_string();
    assert!(msg.contains("ln_bias") && msg.contains("[8]"), "{msg}");
    let q = g.upload("q", &[1, 3, 8], &[0.0; 24]).unwrap();
    let k = g.upload("k", &[1, 5, 8], &[0.0; 40]).unwrap();
    let v = g.upload("v_short", &[1, 4, 8], &[0.0; 32]).unwrap();
    let msg = ops::attention(
        &mut rec,
        AttnView::dense(&q, false).unwrap(),
        AttnView::dense(&k, false).unwrap(),
        AttnView::dense(&v, false).unwrap(),
        1,
        2,
        4,
    )
    .unwrap_err()
    .to_string();
    assert!(msg.contains("v_short") && msg.contains("5 tokens"), "{msg}");
    eprintln!("ok: {msg}");
}

#[test]
fn zero_sized_and_wrong_length_data_are_refused() {
    let g = gpu();
    let err = g.upload("empty", &[0, 4], &[]).unwrap_err();
    assert!(matches!(err, GpuError::ZeroSized { .. }) && err.to_string().contains("empty"), "{err}");
    let err = g.upload("short", &[2, 4], &[1.0; 7]).unwrap_err();
    assert!(err.to_string().contains("short") && err.to_string().contains("needs 8"), "{err}");
    let err = g.alloc("nothing", &[]).unwrap_err();
    assert!(matches!(err, GpuError::ZeroSized { .. }), "{err}");
    let t = g.upload("t", &[2, 4], &[1.0; 8]).unwrap();
    assert!(t.reshape(&[3, 3]).unwrap_err().to_string().contains("8 elements"));
}

#[test]
fn exceeding_a_device_limit_is_an_error_naming_the_limit() {
    let g = gpu();
    let max_buffer = g.limits().max_buffer_size;
    let too_many = (max_buffer / 4 + 1024) as usize;
    let err = g.alloc("huge", &[too_many]).unwrap_err();
    assert!(err.to_string().contains("max_buffer_size") && err.to_string().contains("huge"), "{err}");

    // A tensor that fits a buffer but not one storage binding (128 MiB by default).
    let binding = g.limits().max_storage_buffer_binding_size as usize;
    let rows = binding / (4 * 64) + 16;
    let big = g.alloc("big_activations", &[rows, 64]).unwrap();
    let w = g.upload("w", &[8, 64], &[0.0; 512]).unwrap();
    let b = g.upload("b", &[8], &[0.0; 8]).unwrap();
    let mut rec = Recorder::new(g);
    let err = ops::linear(&mut rec, &big, &w, &b, Act::None, None).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, GpuError::Limit { .. })
            && msg.contains("max_storage_buffer_binding_size")
            && msg.contains("big_activations"),
        "{msg}"
    );
    eprintln!("ok: {msg}");
    drop(big);
    rec.submit().unwrap();
}

#[test]
fn large_elementwise_grids_are_split_over_two_dimensions() {
    // 65535 * 256 + 1000 elements need more than 65535 workgroups along x.
    let g = gpu();
    let n = 65535 * 256 + 1000;
    let a: Vec<f32> = (0..n).map(|i| (i % 1000) as f32).collect();
    let ta = g.upload("a", &[n], &a).unwrap();
    let tb = g.upload("b", &[n], &vec![0.5; n]).unwrap();
    let mut rec = Recorder::new(g);
    let out = ops::add(&mut rec, &ta, &tb).unwrap();
    rec.submit().unwrap();
    let got = out.read_blocking(g).unwrap();
    let bad = got.iter().zip(&a).filter(|(o, a)| **o != **a + 0.5).count();
    assert_eq!(bad, 0, "{bad} wrong elements with a 2D grid");
}
