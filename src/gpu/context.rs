//! Adapter and device creation, feature detection, error capture.
//!
//! Honours `WGPU_BACKEND` (vulkan, gl, metal, dx12, webgpu), `WGPU_ADAPTER_NAME`
//! (substring, case-insensitive) and `WGPU_POWER_PREF`; otherwise prefers a real
//! GPU over a CPU adapter such as lavapipe, and Vulkan/Metal/DX12 over GL for
//! the same kind of device. Compiled-in backends: Vulkan, Metal (Apple), DX12
//! (Windows), GL/GLES natively; the browser's WebGPU on wasm32. `MFOS_KERNELS=portable|fast` forces a
//! kernel variant (default: fast when the adapter has usable subgroups).

use std::sync::{Arc, Mutex};

use super::error::{GpuError, Result};
use super::pipelines::PipelineCache;
use super::pool::BufferPool;
use super::recorder::RecorderShared;

/// Which implementation of the matmul and attention kernels to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variant {
    /// WebGPU default limits, no subgroups: runs everywhere.
    Portable,
    /// Subgroup operations, register blocking and vec4 loads.
    Fast,
}

pub(crate) struct GpuInner {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// Subgroup size when the fast kernels can run (fixed-size subgroups only).
    pub subgroup_size: Option<u32>,
    pub is_browser: bool,
    pub pipelines: PipelineCache,
    pub pool: BufferPool,
    pub recorders: RecorderShared,
    /// First uncaptured validation error, reported by [`Gpu::check_errors`].
    pub error: Arc<Mutex<Option<String>>>,
}

/// A handle on a device: cheap to clone; every op takes one.
#[derive(Clone)]
pub struct Gpu {
    pub(crate) inner: Arc<GpuInner>,
    variant: Variant,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Gpu({} / {:?}, {:?})", self.inner.info.name, self.inner.info.backend, self.variant)
    }
}

#[cfg(not(target_arch = "wasm32"))]
fn device_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// Among adapters of one device type, the native compute APIs before GL
/// (the same GPU often shows up through Vulkan and GL; GL has no subgroups).
#[cfg(not(target_arch = "wasm32"))]
fn backend_rank(b: wgpu::Backend) -> u32 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        wgpu::Backend::Gl => 1,
        _ => 2,
    }
}

impl Gpu {
    /// Create a device on the best adapter (see module docs for the environment variables).
    pub async fn new() -> Result<Gpu> {
        let desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        let instance = wgpu::Instance::new(desc);
        let adapter = Self::pick_adapter(&instance).await?;
        Self::from_adapter(adapter).await
    }

    async fn pick_adapter(instance: &wgpu::Instance) -> Result<wgpu::Adapter> {
        #[cfg(not(target_arch = "wasm32"))]
        {
            let mut adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
            if let Ok(wanted) = std::env::var("WGPU_ADAPTER_NAME") {
                let w = wanted.to_lowercase();
                let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
                return adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&w))
                    .ok_or(GpuError::AdapterNotFound { wanted, available: format!("{names:?}") });
            }
            adapters.sort_by_key(|a| {
                let i = a.get_info();
                (device_rank(i.device_type), backend_rank(i.backend))
            });
            if let Some(a) = adapters.into_iter().next() {
                return Ok(a);
            }
        }
        let opts = wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::from_env().unwrap_or(wgpu::PowerPreference::HighPerformance),
            ..Default::default()
        };
        instance.request_adapter(&opts).await.map_err(|e| GpuError::NoAdapter { detail: format!(" ({e})") })
    }

    async fn from_adapter(adapter: wgpu::Adapter) -> Result<Gpu> {
        let info = adapter.get_info();
        let offered = adapter.features();
        let mut required = wgpu::Features::empty();
        // Only ask for what the adapter has: asking for more fails device creation.
        for f in [wgpu::Features::SUBGROUP, wgpu::Features::SHADER_F16] {
            if offered.contains(f) {
                required |= f;
            }
        }
        // WebGPU defaults: kernels are written for them, so any conformant device runs them.
        let limits = wgpu::Limits::default();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("mfos"),
                required_features: required,
                required_limits: limits.clone(),
                ..Default::default()
            })
            .await
            .map_err(|source| GpuError::RequestDevice { adapter: info.name.clone(), source })?;

        let error = Arc::new(Mutex::new(None::<String>));
        let sink = error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut slot) = sink.lock() {
                slot.get_or_insert_with(|| e.to_string());
            }
        }));

        // The fast kernels size their workgroups to one subgroup, so they need a
        // fixed, known subgroup size.
        let subgroup_size = (required.contains(wgpu::Features::SUBGROUP)
            && info.subgroup_min_size == info.subgroup_max_size
            && (4..=64).contains(&info.subgroup_min_size))
        .then_some(info.subgroup_min_size);
        let is_browser = info.backend == wgpu::Backend::BrowserWebGpu;

        let variant = match std::env::var("MFOS_KERNELS").ok().as_deref() {
            Some("portable") => Variant::Portable,
            _ if subgroup_size.is_some() => Variant::Fast,
            _ => Variant::Portable,
        };
        let inner = GpuInner {
            device,
            queue,
            info,
            limits,
            subgroup_size,
            is_browser,
            pipelines: PipelineCache::default(),
            pool: BufferPool::default(),
            recorders: RecorderShared::default(),
            error,
        };
        Ok(Gpu { inner: Arc::new(inner), variant })
    }

    /// The same device with another kernel variant. `Fast` falls back to
    /// `Portable` (returns `None`) when the adapter has no usable subgroups.
    pub fn with_variant(&self, variant: Variant) -> Option<Gpu> {
        if variant == Variant::Fast && self.inner.subgroup_size.is_none() {
            return None;
        }
        Some(Gpu { inner: self.inner.clone(), variant })
    }

    pub fn variant(&self) -> Variant {
        self.variant
    }

    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.inner.info
    }

    /// The device has `SHADER_F16` (f16 storage and arithmetic in kernels).
    pub fn has_f16(&self) -> bool {
        self.inner.device.features().contains(wgpu::Features::SHADER_F16)
    }

    pub fn subgroup_size(&self) -> Option<u32> {
        self.inner.subgroup_size
    }

    /// Keys of the kernels (file, entry, constants) compiled on this device so far.
    pub fn compiled_kernels(&self) -> Vec<String> {
        self.inner.pipelines.keys()
    }

    pub fn limits(&self) -> &wgpu::Limits {
        &self.inner.limits
    }

    pub fn device(&self) -> &wgpu::Device {
        &self.inner.device
    }

    pub fn queue(&self) -> &wgpu::Queue {
        &self.inner.queue
    }

    /// Block until all work submitted so far has finished (native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn wait_idle(&self) -> Result<()> {
        self.inner
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Wait { message: e.to_string() })?;
        Ok(())
    }

    /// Resolves when all work submitted so far has finished: for timing a
    /// stage whose results stay on the GPU (a reference set's encoding).
    /// Natively this polls the device; in the browser it awaits the queue.
    pub async fn idle(&self) -> Result<()> {
        let (tx, rx) = futures_channel::oneshot::channel::<()>();
        self.inner.queue.on_submitted_work_done(move || {
            let _ = tx.send(());
        });
        #[cfg(not(target_arch = "wasm32"))]
        self.wait_idle()?;
        rx.await.map_err(|_| GpuError::Wait { message: "queue callback dropped".into() })
    }

    /// Bytes of GPU buffers currently alive and the peak since creation (or the last reset).
    pub fn memory_usage(&self) -> (u64, u64) {
        self.inner.pool.usage()
    }

    /// Free the pool's cached buffers (e.g. after building a large reference set).
    pub fn trim_pool(&self) {
        // Cached bind groups hold pooled buffers: drop them first.
        self.inner.recorders.clear_bind_groups();
        self.inner.pool.trim();
    }

    /// Bind groups created and bind groups reused from the cache so far (benchmarks).
    pub fn bind_group_counts(&self) -> (usize, usize) {
        self.inner.recorders.bind_group_counts()
    }

    pub fn reset_peak_memory(&self) {
        self.inner.pool.reset_peak();
    }

    /// A one-line description for logs: adapter, backend, variant.
    pub fn describe(&self) -> String {
        let i = &self.inner.info;
        format!(
            "{} ({:?}, {:?}, driver {} {}), kernels: {:?}{}{}",
            i.name,
            i.backend,
            i.device_type,
            i.driver,
            i.driver_info,
            self.variant,
            self.inner.subgroup_size.map(|s| format!(", subgroup size {s}")).unwrap_or_default(),
            if self.has_f16() { ", shader-f16" } else { "" }
        )
    }

    /// Turn the first validation error wgpu reported since the last call into an error.
    pub fn check_errors(&self, op: &str) -> Result<()> {
        let taken = self.inner.error.lock().ok().and_then(|mut e| e.take());
        match taken {
            Some(message) => Err(GpuError::Validation { op: op.to_string(), message }),
            None => Ok(()),
        }
    }
}
