//! Compiled compute pipelines, cached by kernel + specialization.
//!
//! Specialization is either textual (a kernel file declares `const NAME: u32 =
//! v;` lines, and a spec replaces their values, so every file still parses and
//! validates on its own: tests/shaders_validate.rs) or, for the unrolled
//! kernels, generation from a template with the spec's constants as its
//! parameters (`kernelgen`).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::error::{GpuError, Result};
use super::kernelgen::{self, Template};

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

    /// The source with the spec's constants substituted.
    pub fn specialized_source(&self) -> Result<String> {
        if let Some(t) = &self.template {
            let params: Vec<(&str, i64)> = self.consts.iter().map(|(n, v)| (*n, *v as i64)).collect();
            return kernelgen::generate(t, &params);
        }
        let mut lines: Vec<String> = self.source.lines().map(str::to_string).collect();
        for (name, value) in &self.consts {
            let prefix = format!("const {name}: u32 =");
            let line = lines.iter_mut().find(|l| l.trim_start().starts_with(&prefix)).ok_or_else(|| {
                GpuError::Shader { kernel: self.key(), message: format!("no `{prefix} ...;` line to specialize") }
            })?;
            *line = format!("{prefix} {value}u;");
        }
        Ok(lines.join("\n"))
    }
}

/// Parse and validate WGSL with naga, so a broken kernel is an error, not a panic.
pub fn validate_wgsl(name: &str, source: &str) -> Result<naga::Module> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| GpuError::Shader { kernel: name.to_string(), message: e.emit_to_string(source) })?;
    let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
    v.validate(&module)
        .map_err(|e| GpuError::Shader { kernel: name.to_string(), message: e.emit_to_string(source) })?;
    Ok(module)
}

pub(crate) struct Compiled {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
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

    pub fn get(&self, device: &wgpu::Device, is_browser: bool, spec: &KernelSpec) -> Result<Arc<Compiled>> {
        let key = spec.key();
        if let Some(c) = self.map.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok(c);
        }
        let mut source = spec.specialized_source()?;
        validate_wgsl(&key, &source)?;
        if spec.subgroups && is_browser {
            // Browsers require the WGSL extension directive; naga 30 does not
            // implement it, so it is added only for the browser backend.
            source = format!("enable subgroups;\n{source}");
        }
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(&key),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(&key),
            layout: None,
            module: &module,
            entry_point: Some(spec.entry),
            compilation_options: Default::default(),
            cache: None,
        });
        let layout = pipeline.get_bind_group_layout(0);
        let compiled = Arc::new(Compiled { pipeline, layout });
        if let Ok(mut m) = self.map.lock() {
            m.insert(key, compiled.clone());
        }
        Ok(compiled)
    }
}
