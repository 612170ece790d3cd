//! GPU runtime: device, tensors, pipeline cache, buffer pool, recorder, and the
//! typed kernel launchers. Knows nothing about MFOS.

mod context;
mod error;
pub mod kernelgen;
pub mod ops;
mod params;
mod pipelines;
mod pool;
mod recorder;
pub mod shaders;
mod tensor;

pub use context::{Gpu, Variant};
pub use error::{GpuError, Result};
pub use ops::Act;
pub use pipelines::{validate_wgsl, KernelSpec};
pub use recorder::Recorder;
pub use tensor::{DType, Tensor};
