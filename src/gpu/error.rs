//! Errors of the GPU layer. Every variant names the op and tensor involved.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum GpuError {
    #[error(
        "no GPU adapter found{detail}. On headless Linux install the software Vulkan driver \
         (`apt-get install mesa-vulkan-drivers`), or pick a backend with WGPU_BACKEND=vulkan|gl|metal|dx12"
    )]
    NoAdapter { detail: String },

    #[error("WGPU_ADAPTER_NAME={wanted:?} matches none of the adapters found: {available}")]
    AdapterNotFound { wanted: String, available: String },

    #[error("could not create a device on adapter {adapter:?}: {source}")]
    RequestDevice {
        adapter: String,
        #[source]
        source: wgpu::RequestDeviceError,
    },

    #[error("{op}: tensor `{tensor}` has shape {got:?}, expected {expected}")]
    Shape { op: &'static str, tensor: String, expected: String, got: Vec<usize> },

    #[error("{op}: tensor `{tensor}` has a zero-sized dimension (shape {shape:?})")]
    ZeroSized { op: &'static str, tensor: String, shape: Vec<usize> },

    #[error("{op}: {what} needs {requested} but the device limit `{limit}` is {max}")]
    Limit { op: &'static str, what: String, limit: &'static str, requested: u64, max: u64 },

    #[error("{op}: unsupported parameter: {detail}")]
    Unsupported { op: &'static str, detail: String },

    #[error("shader `{kernel}` failed to compile: {message}")]
    Shader { kernel: String, message: String },

    #[error("GPU validation error in {op}: {message}")]
    Validation { op: String, message: String },

    #[error("reading back `{tensor}` failed: {message}")]
    Readback { tensor: String, message: String },

    #[error("waiting for the GPU to finish failed: {message}")]
    Wait { message: String },

    #[error("data for `{tensor}` has {got} elements, shape {shape:?} needs {expected}")]
    DataLength { tensor: String, shape: Vec<usize>, expected: usize, got: usize },
}

pub type Result<T, E = GpuError> = std::result::Result<T, E>;
