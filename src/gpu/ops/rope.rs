//! 2D RoPE (SPEC 5.2): the CPU-computed angle table and the in-place kernel
//! (shaders/rope.wgsl).

use super::*;
use crate::gpu::params::kernel_params;

kernel_params! {
    /// shaders/rope.wgsl: rows, heads, head dim, first column, row stride, table period.
    pub struct RopeParams { rows: u32, heads: u32, hd: u32, off: u32, rs: u32, period: u32, _p0: u32, _p1: u32 }
}

/// RoPE angles for a list of token positions: a `[P, head_dim/2, 2]` table of
/// (cos, sin), pair index = half * head_dim/4 + j (SPEC 5.2).
///
/// Angles and cos/sin are computed in f64 on the CPU and rounded once: GPU
/// sin/cos are only guaranteed to ~1e-3 and degrade at large angles.
pub fn rope_table(gpu: &Gpu, positions: &[[i32; 2]], head_dim: usize, base: f32) -> Result<Tensor> {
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
    let params = RopeParams {
        rows: u(rows),
        heads: u(heads),
        hd: u(head_dim),
        off: u(col_off),
        rs: u(width),
        period: u(period),
        ..Default::default()
    };
    let groups = elementwise_groups(rec, n);
    rec.dispatch(OP, &spec, &params, &[table, x], groups)
}
