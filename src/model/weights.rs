//! Checkpoint loading: one `.safetensors` file whose `__metadata__` holds the
//! config (SPEC 5.4). Every expected tensor name and shape is checked before
//! anything touches the GPU, and all problems are reported at once.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};

use rand::{Rng, SeedableRng};

use super::blocks::{VarBuilder, WeightSource};
use super::config::MfosConfig;
use super::error::{ModelError, Result};
use super::Modules;

/// The `mfos_format_version` this loader understands.
pub const FORMAT_VERSION: &str = "1";

/// What a checkpoint holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Contents {
    /// The whole MFOS network.
    Full,
    /// A CroCo v2 initialisation: image encoder and decoder, no pose encoder or head.
    CrocoInit,
}

/// A tensor on the host, converted to f32.
#[derive(Clone, Debug)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// The f32 tensors of any safetensors file (golden inputs and outputs, tap
/// dumps), in the file's order; tensors of other dtypes (the goldens' i32
/// positions) are left out. `what` names the file in errors.
pub fn read_f32_tensors(bytes: &[u8], what: &str) -> Result<Vec<(String, HostTensor)>> {
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| ModelError::Format { path: what.to_string(), message: e.to_string() })?;
    let mut out = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() == safetensors::Dtype::F32 {
            let data = bytemuck::pod_collect_to_vec(view.data());
            out.push((name, HostTensor { shape: view.shape().to_vec(), data }));
        }
    }
    Ok(out)
}

/// A checked checkpoint in host memory.
pub struct Checkpoint {
    pub config: MfosConfig,
    pub contents: Contents,
    pub tensors: HashMap<String, HostTensor>,
    /// Where it came from (for errors).
    pub source: String,
    /// Every matrix (tensor of 2 or more dims) is stored as f16 in the file, so
    /// f16 weight storage on the GPU loses nothing ([`crate::model::WeightPrecision::Auto`]).
    pub f16_matrices: bool,
}

/// A [`WeightSource`] that hands out nothing and records every (name, shape)
/// the network's `load` code asks for, in load order.
#[derive(Default)]
struct Collector {
    wanted: RefCell<Vec<(String, Vec<usize>)>>,
}

impl WeightSource<()> for Collector {
    fn tensor(&self, name: &str, shape: &[usize]) -> Result<()> {
        self.wanted.borrow_mut().push((name.to_string(), shape.to_vec()));
        Ok(())
    }
}

/// Every tensor (name, shape) a checkpoint with this config and contents must
/// hold, in state_dict order: the modules' own `load` code run without a GPU.
pub fn expected_tensors(c: &MfosConfig, contents: Contents) -> Result<Vec<(String, Vec<usize>)>> {
    let collector = Collector::default();
    Modules::<()>::load(&VarBuilder::new(&collector), c, contents)?;
    Ok(collector.wanted.into_inner())
}

fn to_f32(path: &str, name: &str, view: &safetensors::tensor::TensorView<'_>) -> Result<Vec<f32>> {
    let bytes = view.data();
    Ok(match view.dtype() {
        safetensors::Dtype::F32 => bytemuck::pod_collect_to_vec(bytes),
        safetensors::Dtype::F16 => {
            bytes.chunks_exact(2).map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()).collect()
        }
        safetensors::Dtype::BF16 => {
            bytes.chunks_exact(2).map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32()).collect()
        }
        other => return Err(ModelError::Dtype { path: path.into(), tensor: name.into(), dtype: format!("{other:?}") }),
    })
}

impl std::fmt::Debug for Checkpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Checkpoint({}, {:?}, {} tensors)", self.source, self.contents, self.tensors.len())
    }
}

impl Checkpoint {
    pub fn from_file(path: &std::path::Path) -> Result<Checkpoint> {
        let label = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io { path: label.clone(), source })?;
        Self::from_bytes(&bytes, &label)
    }

    /// Parse and check a safetensors checkpoint held in memory.
    pub fn from_bytes(bytes: &[u8], source: &str) -> Result<Checkpoint> {
        let path = source.to_string();
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| ModelError::Format { path: path.clone(), message: e.to_string() })?;
        let meta = header.metadata().clone().unwrap_or_default();
        let config_json = meta.get("mfos_config").ok_or_else(|| ModelError::Metadata {
            path: path.clone(),
            message: "no `mfos_config` entry in __metadata__ (convert the checkpoint with weights_convert/convert.py)"
                .into(),
        })?;
        let version = meta.get("mfos_format_version").map(String::as_str).unwrap_or("(absent)");
        if version != FORMAT_VERSION {
            return Err(ModelError::Metadata {
                path,
                message: format!("mfos_format_version {version}, this build reads version {FORMAT_VERSION}"),
            });
        }
        let config = MfosConfig::from_json(config_json)
            .map_err(|e| ModelError::Metadata { path: path.clone(), message: e.to_string() })?;
        let contents = match meta.get("mfos_contents").map(String::as_str) {
            None | Some("full") => Contents::Full,
            Some("croco_init") => Contents::CrocoInit,
            Some(other) => {
                return Err(ModelError::Metadata { path, message: format!("unknown mfos_contents {other:?}") });
            }
        };
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| ModelError::Format { path: path.clone(), message: e.to_string() })?;

        // Names and shapes first, all of them, before converting any data.
        let expected: BTreeMap<String, Vec<usize>> = expected_tensors(&config, contents)?.into_iter().collect();
        let present: BTreeMap<String, Vec<usize>> =
            st.tensors().into_iter().map(|(n, v)| (n, v.shape().to_vec())).collect();
        let missing: Vec<String> = expected.keys().filter(|k| !present.contains_key(*k)).cloned().collect();
        let unexpected: Vec<String> = present.keys().filter(|k| !expected.contains_key(*k)).cloned().collect();
        let misshaped: Vec<String> = expected
            .iter()
            .filter_map(|(k, want)| {
                let got = present.get(k)?;
                (got != want).then(|| format!("{k} is {got:?}, config needs {want:?}"))
            })
            .collect();
        if !missing.is_empty() || !unexpected.is_empty() || !misshaped.is_empty() {
            return Err(ModelError::Tensors { path, missing, unexpected, misshaped });
        }
        let mut tensors = HashMap::new();
        let mut f16_matrices = true;
        for (name, view) in st.tensors() {
            let data = to_f32(&path, &name, &view)?;
            f16_matrices &= view.shape().len() < 2 || view.dtype() == safetensors::Dtype::F16;
            tensors.insert(name, HostTensor { shape: view.shape().to_vec(), data });
        }
        Ok(Checkpoint { config, contents, tensors, source: path, f16_matrices })
    }

    /// Random weights with sensible scales, for benchmarks and tests.
    pub fn random(config: &MfosConfig, seed: u64) -> Result<Checkpoint> {
        config.validate()?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut tensors = HashMap::new();
        for (name, shape) in expected_tensors(config, Contents::Full)? {
            let n: usize = shape.iter().product();
            let is_norm = shape.len() == 1 && (name.contains("norm"));
            let data: Vec<f32> = if is_norm && name.ends_with("weight") {
                (0..n).map(|_| 1.0 + rng.random_range(-0.1..0.1)).collect()
            } else if shape.len() == 1 {
                (0..n).map(|_| rng.random_range(-0.05..0.05)).collect()
            } else {
                let fan_in: usize = shape[1..].iter().product();
                let a = (3.0 / fan_in as f32).sqrt();
                (0..n).map(|_| rng.random_range(-a..a)).collect()
            };
            tensors.insert(name, HostTensor { shape, data });
        }
        Ok(Checkpoint {
            config: config.clone(),
            contents: Contents::Full,
            tensors,
            source: format!("random(seed {seed})"),
            f16_matrices: false,
        })
    }

    pub fn get(&self, name: &str) -> Result<&HostTensor> {
        self.tensors.get(name).ok_or_else(|| ModelError::Tensors {
            path: self.source.clone(),
            missing: vec![name.to_string()],
            unexpected: vec![],
            misshaped: vec![],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn croco_init_is_the_full_list_without_pose_encoder_and_heads() {
        let c = MfosConfig::tiny();
        let full = expected_tensors(&c, Contents::Full).unwrap();
        let croco = expected_tensors(&c, Contents::CrocoInit).unwrap();
        let mfos_only = |n: &str| n.starts_with("pose_") || n.starts_with("head.") || n.starts_with("objectness.");
        let kept: Vec<_> = full.iter().filter(|(n, _)| !mfos_only(n)).cloned().collect();
        assert_eq!(croco, kept);
        assert!(full.len() > croco.len());
        // Names are unique: two modules asking for one name would silently share it.
        let names: std::collections::BTreeSet<_> = full.iter().map(|(n, _)| n).collect();
        assert_eq!(names.len(), full.len());
        // The objectness head is in the list exactly when the config says so.
        let head = |c: &MfosConfig| {
            expected_tensors(c, Contents::Full)
                .unwrap()
                .into_iter()
                .filter(|(n, _)| n.starts_with("objectness."))
                .count()
        };
        assert_eq!(head(&c), 2);
        assert_eq!(head(&MfosConfig { objectness: false, ..c.clone() }), 0);
        let json = MfosConfig { objectness: false, ..c }.to_json();
        assert!(!json.contains("objectness"), "older readers see the same JSON: {json}");
    }
}
