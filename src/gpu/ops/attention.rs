//! `attention`: `softmax(q k^T / sqrt(hd)) v` over strided views, portable or
//! subgroup kernels generated for the exact head dim (shaders/templates/attention*.in).

use super::*;
use crate::gpu::params::kernel_params;

kernel_params! {
    /// shaders/attention.wgsl, attention_sg.wgsl: token counts, scale, and per
    /// view the offset, row stride and batch stride in vec4 units.
    pub struct AttentionParams {
        tq: u32, tk: u32, scale: f32, _pad: u32,
        q_off: u32, q_rs: u32, q_bs: u32, k_off: u32,
        k_rs: u32, k_bs: u32, v_off: u32, v_rs: u32,
        v_bs: u32, o_rs: u32, o_bs: u32, _pad2: u32,
    }
}

/// Largest attention head dim (multiples of 4): both attention kernels keep a
/// query row of `HD` floats per invocation (generated for the exact `HD`).
pub const MAX_HEAD_DIM: usize = 256;

/// Queries per lane of `attention_sg`: 2 share each key/value load, but their
/// registers grow with the head dim, so 1 past 64.
fn attention_queries_per_lane(head_dim: u32) -> u32 {
    if head_dim <= 64 {
        2
    } else {
        1
    }
}

pub(super) fn attention_spec(head_dim: u32) -> KernelSpec {
    KernelSpec::generated(kernelgen::ATTENTION, shaders::ATTENTION).with("HD", head_dim)
}

pub(super) fn attention_sg_spec(head_dim: u32, sg: u32) -> KernelSpec {
    KernelSpec::generated(kernelgen::ATTENTION_SG, shaders::ATTENTION_SG)
        .with("HD", head_dim)
        .with("SG", sg)
        .with("QPL", attention_queries_per_lane(head_dim))
        .subgroups()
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
    let params = AttentionParams {
        tq: u(q.tokens),
        tk: u(k.tokens),
        scale: 1.0 / (head_dim as f32).sqrt(),
        q_off: u(q.offset / 4),
        q_rs: u(q.row_stride / 4),
        q_bs: u(q.batch_stride / 4),
        k_off: u(k.offset / 4),
        k_rs: u(k.row_stride / 4),
        k_bs: u(k.batch_stride / 4),
        v_off: u(v.offset / 4),
        v_rs: u(v.row_stride / 4),
        v_bs: u(v.batch_stride / 4),
        o_rs: u(dim / 4),
        o_bs: u(q.tokens * dim / 4),
        ..Default::default()
    };
    let tensors = [q.t, k.t, v.t, &out];
    match fast_subgroup(rec, &SUBGROUP_SIZES) {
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
