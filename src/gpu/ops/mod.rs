//! Typed kernel launchers, one file per kernel family, each beside the
//! kernel specs it dispatches and its `Params` block (checked against the
//! WGSL struct at pipeline creation, `gpu::params`). Each launcher checks
//! shapes (errors name the tensor and the expected shape) and device limits
//! before recording a dispatch.

mod attention;
mod elementwise;
mod linear;
mod norm;
mod patch;
mod rope;

pub use attention::{attention, AttentionParams, AttnView, MAX_HEAD_DIM};
pub use elementwise::{add, concat_batch, slice_batch, ElementwiseParams};
pub use linear::{linear, Act, LinearParams};
pub use norm::{layernorm, LayerNormParams};
pub use patch::{patch_embed, unpatchify, LastChannel, PatchParams};
pub use rope::{rope_inplace, rope_table, RopeParams};

use super::context::{Gpu, Variant};
use super::error::{GpuError, Result};
use super::kernelgen;
use super::pipelines::KernelSpec;
use super::recorder::{split_groups, Recorder};
use super::shaders;
use super::tensor::{DType, Tensor};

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

/// The subgroup linear also runs on 4-lane subgroups (SwiftShader's).
pub const LINEAR_SUBGROUP_SIZES: [u32; 5] = [4, 8, 16, 32, 64];

/// The subgroup size to specialize for, when the fast kernels run at all.
fn fast_subgroup(rec: &Recorder, sizes: &[u32]) -> Option<u32> {
    let gpu = rec.gpu();
    gpu.subgroup_size().filter(|sg| gpu.variant() == Variant::Fast && sizes.contains(sg))
}

/// Every specialized kernel (constants substituted) the launchers here can
/// dispatch, built by the same functions they call; kernels without
/// constants run as their files are.
pub fn specializations() -> Vec<KernelSpec> {
    let mut out = Vec::new();
    for f16 in [false, true] {
        out.push(linear::linear_spec(f16));
        for sg in LINEAR_SUBGROUP_SIZES {
            out.extend((1..=linear::LINEAR_ROW_GROUPS).map(|ra| linear::linear_sg_spec(sg, ra, f16)));
        }
    }
    for hd in (4..=MAX_HEAD_DIM as u32).step_by(4) {
        out.push(attention::attention_spec(hd));
        out.extend(SUBGROUP_SIZES.map(|sg| attention::attention_sg_spec(hd, sg)));
    }
    out
}
