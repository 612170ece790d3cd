//! Elementwise `add` (shaders/elementwise.wgsl) and the batch-axis copies
//! `slice_batch` / `concat_batch` (buffer copies, no kernel).

use super::*;
use crate::gpu::params::kernel_params;

kernel_params! {
    /// shaders/elementwise.wgsl.
    pub struct ElementwiseParams { n: u32, _p0: u32, _p1: u32, _p2: u32 }
}

/// Elementwise `a + b` (same shapes).
pub fn add(rec: &mut Recorder, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    const OP: &str = "add";
    b.expect_dims(OP, a.shape())?;
    let out = rec.alloc(&format!("{}+{}", a.name(), b.name()), a.shape())?;
    let spec = KernelSpec::new("elementwise.wgsl", shaders::ELEMENTWISE, "add");
    let groups = elementwise_groups(rec, a.numel());
    let params = ElementwiseParams { n: u(a.numel()), ..Default::default() };
    rec.dispatch(OP, &spec, &params, &[a, b, &out], groups)?;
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
