//! Typed kernel launchers. Each checks shapes (errors name the tensor and the
//! expected shape) and device limits before recording a dispatch.

use super::context::Variant;
use super::error::{GpuError, Result};
use super::kernelgen;
use super::pipelines::KernelSpec;
use super::recorder::{split_groups, Recorder};
use super::shaders;
use super::tensor::{DType, Tensor};

/// Activation fused into the linear epilogue.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    None,
    /// Exact (erf) GELU, as `torch.nn.GELU()`.
    Gelu,
}

fn rows_and_last(op: &'static str, t: &Tensor) -> Result<(usize, usize)> {
    let s = t.shape();
    match s.last() {
        Some(&last) if s.len() >= 2 => Ok((t.numel() / last, last)),
        _ => Err(GpuError::Shape {
            op,
            tensor: t.name().into(),
            expected: "[..., rows, features]".into(),
            got: s.to_vec(),
        }),
    }
}

fn u(v: usize) -> u32 {
    v as u32
}

fn elementwise_groups(rec: &Recorder, n: usize) -> [u32; 3] {
    split_groups(u(n.div_ceil(256)), rec.gpu().limits().max_compute_workgroups_per_dimension)
}

fn check_u32_range(op: &'static str, t: &Tensor) -> Result<()> {
    if t.numel() > u32::MAX as usize / 2 {
        return Err(GpuError::Limit {
            op,
            what: format!("tensor `{}` elements", t.name()),
            limit: "32-bit indexing",
            requested: t.numel() as u64,
            max: u32::MAX as u64 / 2,
        });
    }
    Ok(())
}

// ---------------------------------------------------------------- specializations

/// Subgroup sizes the subgroup kernels are specialized for; an adapter with
/// another size runs the portable kernels. [`specializations`] lists every
/// variant these launchers can build, so validation covers exactly those.
pub const SUBGROUP_SIZES: [u32; 4] = [8, 16, 32, 64];

/// Largest attention head dim (multiples of 4): both attention kernels keep a
/// query row of `HD` floats per invocation (generated for the exact `HD`).
pub const MAX_HEAD_DIM: usize = 256;

/// Most row groups of 8 in one `linear_sg` tile (`RA`).
const LINEAR_ROW_GROUPS: u32 = 4;

/// Queries per lane of `attention_sg`: 2 share each key/value load, but their
/// registers grow with the head dim, so 1 past 64.
fn attention_queries_per_lane(head_dim: u32) -> u32 {
    if head_dim <= 64 {
        2
    } else {
        1
    }
}

/// The subgroup size to specialize for, when the fast kernels run at all.
fn fast_subgroup(rec: &Recorder) -> Option<u32> {
    let gpu = rec.gpu();
    gpu.subgroup_size().filter(|sg| gpu.variant() == Variant::Fast && SUBGROUP_SIZES.contains(sg))
}

fn linear_spec(f16_weights: bool) -> KernelSpec {
    KernelSpec::generated(kernelgen::LINEAR, shaders::LINEAR).with("WF16", f16_weights as u32)
}

fn linear_sg_spec(sg: u32, row_groups: u32, f16_weights: bool) -> KernelSpec {
    KernelSpec::generated(kernelgen::LINEAR_SG, shaders::LINEAR_SG)
        .with("SG", sg)
        .with("RA", row_groups)
        .with("WF16", f16_weights as u32)
        .subgroups()
}

fn attention_spec(head_dim: u32) -> KernelSpec {
    KernelSpec::generated(kernelgen::ATTENTION, shaders::ATTENTION).with("HD", head_dim)
}

fn attention_sg_spec(head_dim: u32, sg: u32) -> KernelSpec {
    KernelSpec::generated(kernelgen::ATTENTION_SG, shaders::ATTENTION_SG)
        .with("HD", head_dim)
        .with("SG", sg)
        .with("QPL", attention_queries_per_lane(head_dim))
        .subgroups()
}

/// Every specialized kernel (constants substituted) the launchers here can
/// dispatch, built by the same functions they call; kernels without
/// constants run as their files are.
pub fn specializations() -> Vec<KernelSpec> {
    let mut out = Vec::new();
    for f16 in [false, true] {
        out.push(linear_spec(f16));
        for sg in SUBGROUP_SIZES {
            out.extend((1..=LINEAR_ROW_GROUPS).map(|ra| linear_sg_spec(sg, ra, f16)));
        }
    }
    for hd in (4..=MAX_HEAD_DIM as u32).step_by(4) {
        out.push(attention_spec(hd));
        out.extend(SUBGROUP_SIZES.map(|sg| attention_sg_spec(hd, sg)));
    }
    out
}

// ---------------------------------------------------------------- launchers

/// `y = act(x W^T + b) (+ residual)`, x `[..., K]`, w `[N, K]`, b `[N]`, residual like y.
pub fn linear(
    rec: &mut Recorder,
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    act: Act,
    residual: Option<&Tensor>,
) -> Result<Tensor> {
    const OP: &str = "linear";
    let (m, k) = rows_and_last(OP, x)?;
    w.expect_shape(OP, &[None, Some(k)])?;
    let n = w.shape()[0];
    b.expect_shape(OP, &[Some(n)])?;
    let mut out_shape = x.shape().to_vec();
    let last = out_shape.len() - 1; // rows_and_last checked there are >= 2 dims
    out_shape[last] = n;
    if let Some(r) = residual {
        r.expect_dims(OP, &out_shape)?;
    }
    check_u32_range(OP, x)?;
    let y = rec.alloc(&format!("{}·{}", x.name(), w.name()), &out_shape)?;
    let flags = (act == Act::Gelu) as u32 | (residual.is_some() as u32) << 1;
    let params = [u(m), u(n), u(k), flags];
    let res = residual.unwrap_or(b);
    let f16 = match w.dtype() {
        DType::F32 => false,
        DType::F16 => true,
        other => return Err(GpuError::Unsupported { op: OP, detail: format!("weight `{}` is {other:?}", w.name()) }),
    };
    let sg = fast_subgroup(rec).filter(|_| k % 4 == 0);
    if let Some(sg) = sg {
        // Row groups of 8 per tile: 4 (32 rows) amortizes the X/W loads best;
        // fewer for short inputs so a single row does not compute 32.
        let ra = u(m.div_ceil(8)).clamp(1, LINEAR_ROW_GROUPS);
        let spec = linear_sg_spec(sg, ra, f16);
        let (tm, tn) = ((ra * 8) as usize, (4 * sg) as usize);
        rec.dispatch(OP, &spec, &params, &[x, w, b, res, &y], [u(n.div_ceil(tn)), u(m.div_ceil(tm)), 1])?;
    } else {
        let spec = linear_spec(f16);
        rec.dispatch(OP, &spec, &params, &[x, w, b, res, &y], [u(n.div_ceil(64)), u(m.div_ceil(64)), 1])?;
    }
    Ok(y)
}

/// LayerNorm over the last dimension.
pub fn layernorm(rec: &mut Recorder, x: &Tensor, w: &Tensor, b: &Tensor, eps: f32) -> Result<Tensor> {
    const OP: &str = "layernorm";
    let (rows, d) = rows_and_last(OP, x)?;
    w.expect_shape(OP, &[Some(d)])?;
    b.expect_shape(OP, &[Some(d)])?;
    let y = rec.alloc(&format!("ln({})", x.name()), x.shape())?;
    let spec = KernelSpec::new("layernorm.wgsl", shaders::LAYERNORM, "main");
    let groups = split_groups(u(rows), rec.gpu().limits().max_compute_workgroups_per_dimension);
    rec.dispatch(OP, &spec, &[u(rows), u(d), eps.to_bits(), 0], &[x, w, b, &y], groups)?;
    Ok(y)
}

/// Elementwise `a + b` (same shapes).
pub fn add(rec: &mut Recorder, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    const OP: &str = "add";
    b.expect_dims(OP, a.shape())?;
    let out = rec.alloc(&format!("{}+{}", a.name(), b.name()), a.shape())?;
    let spec = KernelSpec::new("elementwise.wgsl", shaders::ELEMENTWISE, "add");
    let groups = elementwise_groups(rec, a.numel());
    rec.dispatch(OP, &spec, &[u(a.numel())], &[a, b, &out], groups)?;
    Ok(out)
}

/// RoPE angles for a list of token positions: a `[P, head_dim/2, 2]` table of
/// (cos, sin), pair index = half * head_dim/4 + j (SPEC 5.2).
///
/// Angles and cos/sin are computed in f64 on the CPU and rounded once: GPU
/// sin/cos are only guaranteed to ~1e-3 and degrade at large angles.
pub fn rope_table(gpu: &super::Gpu, positions: &[[i32; 2]], head_dim: usize, base: f32) -> Result<Tensor> {
    if !head_dim.is_multiple_of(4) || head_dim == 0 {
        return Err(GpuError::Unsupported {
            op: "rope",
            detail: format!("head_dim {head_dim} must be a positive multiple of 4"),
        });
    }
    let half = head_dim / 2;
    let quarter = half / 2;
    let inv_freq: Vec<f64> = (0..quarter).map(|j| (base as f64).powf(-((2 * j) as f64) / half as f64)).collect();
    let mut data = Vec::with_capacity(positions.len() * half * 2);
    for pos in positions {
        for p in pos {
            for f in &inv_freq {
                let theta = *p as f64 * f;
                data.push(theta.cos() as f32);
                data.push(theta.sin() as f32);
            }
        }
    }
    gpu.upload("rope_table", &[positions.len(), half, 2], &data)
}

/// In-place 2D RoPE on columns `[col_off, col_off + heads*head_dim)` of every
/// row of `x` `[..., width]`; row r uses entry `r % P` of `table` (see [`rope_table`]).
pub fn rope_inplace(
    rec: &mut Recorder,
    x: &Tensor,
    col_off: usize,
    heads: usize,
    head_dim: usize,
    table: &Tensor,
) -> Result<()> {
    const OP: &str = "rope";
    let (rows, width) = rows_and_last(OP, x)?;
    table.expect_shape(OP, &[None, Some(head_dim / 2), Some(2)])?;
    if col_off + heads * head_dim > width {
        return Err(GpuError::Shape {
            op: OP,
            tensor: x.name().into(),
            expected: format!(
                "[..., >= {}] for {heads} heads x {head_dim} at column {col_off}",
                col_off + heads * head_dim
            ),
            got: x.shape().to_vec(),
        });
    }
    let period = table.shape()[0];
    if rows % period != 0 {
        return Err(GpuError::Shape {
            op: OP,
            tensor: table.name().into(),
            expected: format!("[P, {}, 2] with P dividing the {rows} rows of `{}`", head_dim / 2, x.name()),
            got: table.shape().to_vec(),
        });
    }
    let spec = KernelSpec::new("rope.wgsl", shaders::ROPE, "main");
    let n = rows * heads * head_dim / 2;
    let params = [u(rows), u(heads), u(head_dim), u(col_off), u(width), u(period), 0, 0];
    let groups = elementwise_groups(rec, n);
    rec.dispatch(OP, &spec, &params, &[table, x], groups)
}

/// A strided view of attention input rows: `(batch, token, head*hd)` lives at
/// float `offset + batch*batch_stride + token*row_stride + col`.
#[derive(Clone, Copy, Debug)]
pub struct AttnView<'a> {
    pub t: &'a Tensor,
    pub offset: usize,
    pub row_stride: usize,
    pub batch_stride: usize,
    pub tokens: usize,
}

impl<'a> AttnView<'a> {
    /// A `[B, T, D]` (or `[T, D]`) tensor; `share_batch` sets the batch stride to 0
    /// (one memory shared by all queries of a batch).
    pub fn dense(t: &'a Tensor, share_batch: bool) -> Result<Self> {
        let s = t.shape();
        let (tokens, width) = match s.len() {
            2 => (s[0], s[1]),
            3 => (s[1], s[2]),
            _ => {
                return Err(GpuError::Shape {
                    op: "attention",
                    tensor: t.name().into(),
                    expected: "[B, T, D] or [T, D]".into(),
                    got: s.to_vec(),
                })
            }
        };
        Ok(AttnView {
            t,
            offset: 0,
            row_stride: width,
            batch_stride: if share_batch { 0 } else { tokens * width },
            tokens,
        })
    }

    /// Column block `which` (0 = q, 1 = k, 2 = v) of a fused `[B, T, 3D]` qkv tensor.
    pub fn fused_qkv(t: &'a Tensor, which: usize) -> Result<Self> {
        let s = t.shape();
        if s.len() != 3 || !s[2].is_multiple_of(3) {
            return Err(GpuError::Shape {
                op: "attention",
                tensor: t.name().into(),
                expected: "[B, T, 3*D]".into(),
                got: s.to_vec(),
            });
        }
        let d = s[2] / 3;
        Ok(AttnView { t, offset: which * d, row_stride: s[2], batch_stride: s[1] * s[2], tokens: s[1] })
    }
}

/// Multi-head attention `softmax(q k^T / sqrt(hd)) v` for `batch` problems; the
/// output is dense `[batch, q.tokens, heads*head_dim]`.
pub fn attention(
    rec: &mut Recorder,
    q: AttnView,
    k: AttnView,
    v: AttnView,
    batch: usize,
    heads: usize,
    head_dim: usize,
) -> Result<Tensor> {
    const OP: &str = "attention";
    if !head_dim.is_multiple_of(4) || head_dim == 0 || head_dim > MAX_HEAD_DIM {
        return Err(GpuError::Unsupported {
            op: OP,
            detail: format!("head_dim {head_dim}: must be a multiple of 4 and at most {MAX_HEAD_DIM}"),
        });
    }
    if k.tokens != v.tokens {
        return Err(GpuError::Shape {
            op: OP,
            tensor: v.t.name().into(),
            expected: format!("{} tokens like the keys", k.tokens),
            got: v.t.shape().to_vec(),
        });
    }
    let dim = heads * head_dim;
    for (name, view) in [("q", &q), ("k", &k), ("v", &v)] {
        // The end of the last row, computed only once the counts are known to be positive.
        let empty = batch == 0 || view.tokens == 0;
        if empty
            || view.offset + (batch - 1) * view.batch_stride + (view.tokens - 1) * view.row_stride + dim
                > view.t.numel()
        {
            return Err(GpuError::Shape {
                op: OP,
                tensor: format!("{} ({name})", view.t.name()),
                expected: format!("{batch} x {} tokens x {dim} features in the view", view.tokens),
                got: view.t.shape().to_vec(),
            });
        }
        if view.offset % 4 != 0 || view.row_stride % 4 != 0 || view.batch_stride % 4 != 0 {
            return Err(GpuError::Unsupported {
                op: OP,
                detail: format!("{name} view offsets/strides must be multiples of 4"),
            });
        }
    }
    let out = rec.alloc(&format!("attn({})", q.t.name()), &[batch, q.tokens, dim])?;
    let params = [
        u(q.tokens),
        u(k.tokens),
        (1.0 / (head_dim as f32).sqrt()).to_bits(),
        0,
        u(q.offset / 4),
        u(q.row_stride / 4),
        u(q.batch_stride / 4),
        u(k.offset / 4),
        u(k.row_stride / 4),
        u(k.batch_stride / 4),
        u(v.offset / 4),
        u(v.row_stride / 4),
        u(v.batch_stride / 4),
        u(dim / 4),
        u(q.tokens * dim / 4),
        0,
    ];
    let tensors = [q.t, k.t, v.t, &out];
    match fast_subgroup(rec) {
        Some(sg) => {
            let spec = attention_sg_spec(u(head_dim), sg);
            let per_group = (attention_queries_per_lane(u(head_dim)) * sg) as usize;
            rec.dispatch(OP, &spec, &params, &tensors, [u(q.tokens.div_ceil(per_group)), u(heads), u(batch)])?;
        }
        None => {
            let spec = attention_spec(u(head_dim));
            rec.dispatch(OP, &spec, &params, &tensors, [u(q.tokens.div_ceil(64)), u(heads), u(batch)])?;
        }
    }
    Ok(out)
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
    rec.dispatch(OP, &spec, &[u(bsz), u(c), u(n), u(p), 0], &[img, &cols], groups)?;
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
    rec.dispatch(OP, &spec, &[u(bsz), u(channels), u(n), u(patch), last as u32], &[tokens, &out], groups)?;
    Ok(out)
}

/// Batch entries `[start, start+len)` of a `[B, ...]` tensor, as a new tensor.
pub fn slice_batch(rec: &mut Recorder, t: &Tensor, start: usize, len: usize) -> Result<Tensor> {
    let s = t.shape();
    if s.is_empty() || len == 0 || start + len > s[0] {
        return Err(GpuError::Shape {
            op: "slice_batch",
            tensor: t.name().into(),
            expected: format!("at least {} batch entries", start + len),
            got: s.to_vec(),
        });
    }
    let per = t.numel() / s[0];
    let mut shape = s.to_vec();
    shape[0] = len;
    let out = rec.alloc(&format!("{}[{start}..{}]", t.name(), start + len), &shape)?;
    rec.copy(t, start * per, &out, 0, len * per)?;
    Ok(out)
}

/// Concatenate `[B_i, ...]` tensors with equal trailing shapes along the batch axis.
pub fn concat_batch(rec: &mut Recorder, parts: &[Tensor], name: &str) -> Result<Tensor> {
    let first = parts.first().ok_or(GpuError::Unsupported { op: "concat_batch", detail: "no tensors".into() })?;
    if parts.len() == 1 {
        return Ok(first.clone());
    }
    let tail = &first.shape()[1..];
    let mut total = 0;
    for p in parts {
        if &p.shape()[1..] != tail {
            return Err(GpuError::Shape {
                op: "concat_batch",
                tensor: p.name().into(),
                expected: format!("[_, {tail:?}]"),
                got: p.shape().to_vec(),
            });
        }
        total += p.shape()[0];
    }
    let mut shape = first.shape().to_vec();
    shape[0] = total;
    let out = rec.alloc(name, &shape)?;
    let mut off = 0;
    for p in parts {
        rec.copy(p, 0, &out, off, p.numel())?;
        off += p.numel();
    }
    Ok(out)
}
