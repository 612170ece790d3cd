//! Errors of the model layer: checkpoint problems name the file and tensors,
//! input problems name the input and the expected shape.

use thiserror::Error;

use crate::gpu::GpuError;

#[derive(Debug, Error)]
pub enum ModelError {
    #[error("reading checkpoint {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },

    #[error("checkpoint {path}: not a valid safetensors file: {message}")]
    Format { path: String, message: String },

    #[error("checkpoint {path}: metadata: {message}")]
    Metadata { path: String, message: String },

    #[error("invalid model config: {0}")]
    Config(String),

    #[error(
        "checkpoint {path} does not match its config:{}{}{}",
        list("missing", missing),
        list("unexpected", unexpected),
        list("mis-shaped", misshaped)
    )]
    Tensors { path: String, missing: Vec<String>, unexpected: Vec<String>, misshaped: Vec<String> },

    #[error("checkpoint {path}: tensor `{tensor}` has dtype {dtype}; supported: F32, F16, BF16")]
    Dtype { path: String, tensor: String, dtype: String },

    #[error("{what}: {message}")]
    Input { what: String, message: String },

    #[error("{0} is not available: the checkpoint holds only the image encoder and decoder initialisation (CroCo); use a full MFOS checkpoint")]
    NotInCheckpoint(&'static str),

    #[error("reference set of {refs} views needs {needed_mib:.1} MiB of GPU memory for its decoder cache, over the budget of {budget_mib:.1} MiB ({why})")]
    Memory { refs: usize, needed_mib: f64, budget_mib: f64, why: String },

    #[error(transparent)]
    Gpu(#[from] GpuError),
}

fn list(label: &str, names: &[String]) -> String {
    if names.is_empty() {
        String::new()
    } else {
        format!("\n  {label} ({}): {}", names.len(), names.join(", "))
    }
}

pub type Result<T, E = ModelError> = std::result::Result<T, E>;
