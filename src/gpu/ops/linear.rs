//! `linear`: `y = act(x W^T + b) (+ residual)`, portable (64 x 64 tiles) or
//! subgroup (row groups of 8 x 4 subgroup columns) kernels, f32 or f16 weights
//! (shaders/templates/linear*.in).

use super::*;
use crate::gpu::params::kernel_params;

kernel_params! {
    /// shaders/linear.wgsl, linear_sg.wgsl: `flags` bit 0 = GELU, bit 1 = residual.
    pub struct LinearParams { m: u32, n: u32, k: u32, flags: u32 }
}

/// Activation fused into the linear epilogue.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    None,
    /// Exact (erf) GELU, as `torch.nn.GELU()`.
    Gelu,
}

/// Most row groups of XG in one `linear_sg` tile (`RA`).
pub(super) const LINEAR_ROW_GROUPS: u32 = 4;

pub(super) fn linear_spec(f16_weights: bool) -> KernelSpec {
    KernelSpec::generated(kernelgen::LINEAR, shaders::LINEAR).with("WF16", f16_weights as u32)
}

/// Rows per X group of `linear_sg` (`XG`): X rows reach the subgroup by
/// broadcast from lanes `0..XG`.
pub(super) fn linear_row_group(sg: u32) -> u32 {
    sg.min(8)
}

pub(super) fn linear_sg_spec(sg: u32, row_groups: u32, f16_weights: bool) -> KernelSpec {
    KernelSpec::generated(kernelgen::LINEAR_SG, shaders::LINEAR_SG)
        .with("SG", sg)
        .with("XG", linear_row_group(sg))
        .with("RA", row_groups)
        .with("WF16", f16_weights as u32)
        .subgroups()
}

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
    let params = LinearParams { m: u(m), n: u(n), k: u(k), flags };
    let res = residual.unwrap_or(b);
    let f16 = match w.dtype() {
        DType::F32 => false,
        DType::F16 => true,
        other => return Err(GpuError::Unsupported { op: OP, detail: format!("weight `{}` is {other:?}", w.name()) }),
    };
    let sg = fast_subgroup(rec, &LINEAR_SUBGROUP_SIZES).filter(|_| k % 4 == 0);
    if let Some(sg) = sg {
        // Row groups of XG (8) per tile: 4 (32 rows) amortizes the X/W loads
        // best; fewer for short inputs so a single row does not compute 32.
        let xg = linear_row_group(sg);
        let ra = u(m.div_ceil(xg as usize)).clamp(1, LINEAR_ROW_GROUPS);
        let spec = linear_sg_spec(sg, ra, f16);
        let (tm, tn) = ((ra * xg) as usize, (4 * sg) as usize);
        rec.dispatch(OP, &spec, &params, &[x, w, b, res, &y], [u(n.div_ceil(tn)), u(m.div_ceil(tm)), 1])?;
    } else {
        let spec = linear_spec(f16);
        rec.dispatch(OP, &spec, &params, &[x, w, b, res, &y], [u(n.div_ceil(64)), u(m.div_ceil(64)), 1])?;
    }
    Ok(y)
}
