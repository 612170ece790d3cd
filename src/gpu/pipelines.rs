//! Compiled compute pipelines, cached by kernel + specialization.
//!
//! A kernel is either a plain WGSL file (no constants) or generated from a
//! template with the spec's constants as its parameters (`kernelgen`; the
//! committed default output still parses and validates on its own:
//! tests/shaders_validate.rs).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::error::{GpuError, Result};
use super::kernelgen::{self, Template};
use super::params::{check_layout, ParamsLayout};

/// One kernel entry point with compile-time constants.
#[derive(Clone, Debug)]
pub struct KernelSpec {
    /// File name, for errors and the cache key.
    pub file: &'static str,
    pub source: &'static str,
    pub entry: &'static str,
    pub consts: Vec<(&'static str, u32)>,
    /// Uses subgroup builtins (needs `enable subgroups;` on browsers).
    pub subgroups: bool,
    /// Generated from this template (the constants are its parameters) instead of `source`.
    pub template: Option<Template>,
}

impl KernelSpec {
    pub fn new(file: &'static str, source: &'static str, entry: &'static str) -> Self {
        Self { file, source, entry, consts: Vec::new(), subgroups: false, template: None }
    }

    /// A kernel generated from `template` (entry point `main`); `source` is its committed default output.
    pub fn generated(template: Template, source: &'static str) -> Self {
        Self { template: Some(template), ..Self::new(template.name, source, "main") }
    }

    pub fn with(mut self, name: &'static str, value: u32) -> Self {
        self.consts.push((name, value));
        self
    }

    pub fn subgroups(mut self) -> Self {
        self.subgroups = true;
        self
    }

    pub fn key(&self) -> String {
        let mut k = format!("{}:{}", self.file, self.entry);
        for (n, v) in &self.consts {
            k.push_str(&format!(":{n}={v}"));
        }
        k
    }

    /// The source to compile: the template generated with the spec's
    /// constants, or the plain file (which takes none).
    pub fn specialized_source(&self) -> Result<String> {
        match &self.template {
            Some(t) => {
                let params: Vec<(&str, i64)> = self.consts.iter().map(|(n, v)| (*n, *v as i64)).collect();
                kernelgen::generate(t, &params)
            }
            None if self.consts.is_empty() => Ok(self.source.to_string()),
            None => Err(GpuError::Shader {
                kernel: self.key(),
                message: "constants given to a kernel that is not generated from a template".into(),
            }),
        }
    }
}

/// Parse and validate WGSL with naga, so a broken kernel is an error, not a panic.
pub fn validate_wgsl(name: &str, source: &str) -> Result<naga::Module> {
    Ok(validate_with_info(name, source)?.0)
}

fn validate_with_info(name: &str, source: &str) -> Result<(naga::Module, naga::valid::ModuleInfo)> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| GpuError::Shader { kernel: name.to_string(), message: e.emit_to_string(source) })?;
    let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
    let info = v
        .validate(&module)
        .map_err(|e| GpuError::Shader { kernel: name.to_string(), message: e.emit_to_string(source) })?;
    Ok((module, info))
}

/// The bind group layout of `entry`, from the bindings it uses: binding 0 is
/// the uniform Params with a dynamic offset (one arena buffer per submission
/// serves every dispatch), the others are storage buffers.
fn layout_entries(
    key: &str,
    module: &naga::Module,
    info: &naga::valid::ModuleInfo,
    entry: &str,
) -> Result<Vec<wgpu::BindGroupLayoutEntry>> {
    let index = module
        .entry_points
        .iter()
        .position(|e| e.name == entry)
        .ok_or_else(|| GpuError::Shader { kernel: key.to_string(), message: format!("no entry point `{entry}`") })?;
    let uses = info.get_entry_point(index);
    let mut entries = Vec::new();
    for (handle, var) in module.global_variables.iter() {
        let (Some(rb), false) = (&var.binding, uses[handle].is_empty()) else { continue };
        let ty = match var.space {
            naga::AddressSpace::Uniform => wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: None,
            },
            naga::AddressSpace::Storage { access } => wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: !access.contains(naga::StorageAccess::STORE) },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            _ => continue,
        };
        if rb.group != 0 {
            return Err(GpuError::Shader { kernel: key.to_string(), message: "kernels bind group 0 only".into() });
        }
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: rb.binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty,
            count: None,
        });
    }
    entries.sort_by_key(|e| e.binding);
    if entries.first().map(|e| e.binding) != Some(0)
        || !matches!(entries[0].ty, wgpu::BindingType::Buffer { ty: wgpu::BufferBindingType::Uniform, .. })
    {
        return Err(GpuError::Shader {
            kernel: key.to_string(),
            message: "binding 0 must be the uniform Params".into(),
        });
    }
    Ok(entries)
}

pub(crate) struct Compiled {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
    /// Bindings of the layout: the uniform plus this many - 1 tensors.
    pub bindings: usize,
}

#[derive(Default)]
pub(crate) struct PipelineCache {
    map: Mutex<HashMap<String, Arc<Compiled>>>,
}

impl PipelineCache {
    /// Keys ([`KernelSpec::key`]) of every pipeline compiled so far, sorted.
    pub fn keys(&self) -> Vec<String> {
        let mut keys: Vec<String> = self.map.lock().map(|m| m.keys().cloned().collect()).unwrap_or_default();
        keys.sort();
        keys
    }

    /// The compiled pipeline of `spec`; on first use its WGSL `Params` is
    /// checked against `params`, the Rust block the launcher uploads.
    pub fn get(
        &self,
        device: &wgpu::Device,
        is_browser: bool,
        spec: &KernelSpec,
        params: &ParamsLayout,
    ) -> Result<Arc<Compiled>> {
        let key = spec.key();
        if let Some(c) = self.map.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok(c);
        }
        let mut source = spec.specialized_source()?;
        let (naga_module, info) = validate_with_info(&key, &source)?;
        check_layout(&key, &naga_module, params)?;
        let entries = layout_entries(&key, &naga_module, &info, spec.entry)?;
        if spec.subgroups && is_browser {
            // Browsers require the WGSL extension directive; naga 30 does not
            // implement it, so it is added only for the browser backend.
            source = format!("enable subgroups;\n{source}");
        }
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(&key),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let layout =
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(&key), entries: &entries });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(&key),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(&key),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some(spec.entry),
            compilation_options: Default::default(),
            cache: None,
        });
        let bindings = entries.len();
        let compiled = Arc::new(Compiled { pipeline, layout, bindings });
        if let Ok(mut m) = self.map.lock() {
            m.insert(key, compiled.clone());
        }
        Ok(compiled)
    }
}
