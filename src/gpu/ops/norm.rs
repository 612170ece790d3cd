//! `layernorm` over the last dimension (shaders/layernorm.wgsl: one workgroup per row).

use super::*;
use crate::gpu::params::kernel_params;

kernel_params! {
    /// shaders/layernorm.wgsl.
    pub struct LayerNormParams { rows: u32, d: u32, eps: f32, _pad: u32 }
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
    let params = LayerNormParams { rows: u(rows), d: u(d), eps, _pad: 0 };
    rec.dispatch(OP, &spec, &params, &[x, w, b, &y], groups)?;
    Ok(y)
}
