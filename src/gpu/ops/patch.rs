//! Patch embedding (im2col + `linear`) and the head's unpatchify
//! (shaders/patch.wgsl; `mode` = the last channel's map for unpatchify).

use super::*;
use crate::gpu::params::kernel_params;

kernel_params! {
    /// shaders/patch.wgsl (both entry points).
    pub struct PatchParams { b: u32, c: u32, n: u32, p: u32, mode: u32, _p0: u32, _p1: u32, _p2: u32 }
}

/// Stride-p patch embedding: img `[B, C, N, N]`, w `[D, C, p, p]`, b `[D]` -> `[B, S, D]`.
pub fn patch_embed(rec: &mut Recorder, img: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor> {
    const OP: &str = "patch_embed";
    img.expect_shape(OP, &[None, None, None, None])?;
    let s = img.shape();
    let (bsz, c, n) = (s[0], s[1], s[2]);
    img.expect_shape(OP, &[Some(bsz), Some(c), Some(n), Some(n)])?;
    w.expect_shape(OP, &[None, Some(c), None, None])?;
    let p = w.shape()[2];
    w.expect_shape(OP, &[None, Some(c), Some(p), Some(p)])?;
    if p == 0 || n % p != 0 {
        return Err(GpuError::Shape {
            op: OP,
            tensor: img.name().into(),
            expected: format!("side divisible by the patch size {p}"),
            got: s.to_vec(),
        });
    }
    let g = n / p;
    let kdim = c * p * p;
    let cols = rec.alloc("im2col", &[bsz, g * g, kdim])?;
    let spec = KernelSpec::new("patch.wgsl", shaders::PATCH, "im2col");
    let groups = elementwise_groups(rec, cols.numel());
    let params = PatchParams { b: u(bsz), c: u(c), n: u(n), p: u(p), mode: 0, ..Default::default() };
    rec.dispatch(OP, &spec, &params, &[img, &cols], groups)?;
    let w2 = w.reshape(&[w.shape()[0], kdim])?;
    linear(rec, &cols, &w2, b, Act::None, None)
}

/// An elementwise map [`unpatchify`] applies to the last output channel only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LastChannel {
    Identity = 0,
    Exp = 1,
    OnePlusExp = 2,
}

/// tokens `[B, S, p*p*C]` -> image `[B, C, N, N]`: token `s` of a `g x g` grid
/// holds its `p x p` pixels row-major, channel fastest; `last` maps channel `C-1`.
pub fn unpatchify(
    rec: &mut Recorder,
    tokens: &Tensor,
    patch: usize,
    channels: usize,
    last: LastChannel,
) -> Result<Tensor> {
    const OP: &str = "unpatchify";
    tokens.expect_shape(OP, &[None, None, Some(patch * patch * channels)])?;
    let (bsz, s) = (tokens.shape()[0], tokens.shape()[1]);
    let g = (s as f64).sqrt().round() as usize;
    if g * g != s {
        return Err(GpuError::Shape {
            op: OP,
            tensor: tokens.name().into(),
            expected: "a square number of tokens".into(),
            got: tokens.shape().to_vec(),
        });
    }
    let n = g * patch;
    let out = rec.alloc("head_out", &[bsz, channels, n, n])?;
    let spec = KernelSpec::new("patch.wgsl", shaders::PATCH, "unpatchify");
    let groups = elementwise_groups(rec, out.numel());
    let params =
        PatchParams { b: u(bsz), c: u(channels), n: u(n), p: u(patch), mode: last as u32, ..Default::default() };
    rec.dispatch(OP, &spec, &params, &[tokens, &out], groups)?;
    Ok(out)
}
