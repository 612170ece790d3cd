//! Records a whole forward pass into few command encoders and submits.
//!
//! Per-dispatch cost is kept low: the dispatches of one submission share one
//! compute pass (ended only for buffer copies) and one uniform arena (each
//! dispatch's Params in its own 256-byte slot, bound with a dynamic offset and
//! written with one `write_buffer` at submit), and bind groups are cached on
//! the device by (pipeline, arena, buffers), so persistent buffers (weights,
//! reference caches) and recurring pool buffers reuse them across queries.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::context::Gpu;
use super::error::{GpuError, Result};
use super::params::{KernelParams, ParamsLayout};
use super::pipelines::KernelSpec;
use super::tensor::Tensor;

/// Dispatches per command encoder before it is submitted, to bound the size of
/// one command buffer while keeping submits few; also the uniform arena's slots.
const DISPATCHES_PER_SUBMIT: usize = 256;

/// Bytes bound per dispatch: the largest Params struct (attention: 16 words).
const PARAMS_BYTES: u64 = 64;

/// Cached bind groups at most; the cache is emptied when full (and by
/// [`Gpu::trim_pool`]: cached bind groups keep their buffers alive).
const BIND_GROUP_CACHE: usize = 4096;

/// (pipeline layout, arena, tensor buffers and bound sizes).
type BindKey = (usize, wgpu::Buffer, Vec<(wgpu::Buffer, u64)>);

/// Device-wide state the recorders share: spare uniform arenas and bind groups.
#[derive(Default)]
pub(crate) struct RecorderShared {
    arenas: Mutex<Vec<wgpu::Buffer>>,
    bind_groups: Mutex<HashMap<BindKey, wgpu::BindGroup>>,
    /// Bind groups created / found in the cache (benchmarks).
    pub created: std::sync::atomic::AtomicUsize,
    pub reused: std::sync::atomic::AtomicUsize,
}

impl RecorderShared {
    pub fn clear_bind_groups(&self) {
        if let Ok(mut m) = self.bind_groups.lock() {
            m.clear();
        }
    }

    /// Drop the cached bind groups that bind `buffer` (a dropped upload), so
    /// the cache does not keep its memory alive.
    pub fn forget_buffer(&self, buffer: &wgpu::Buffer) {
        if let Ok(mut m) = self.bind_groups.lock() {
            m.retain(|k, _| !k.2.iter().any(|(b, _)| b == buffer));
        }
    }

    /// (bind groups created, bind groups found in the cache) so far.
    pub fn bind_group_counts(&self) -> (usize, usize) {
        use std::sync::atomic::Ordering::Relaxed;
        (self.created.load(Relaxed), self.reused.load(Relaxed))
    }
}

/// Params of the dispatches recorded since the last submit, and the buffer they go to.
struct Arena {
    buffer: wgpu::Buffer,
    bytes: Vec<u8>,
    slot: u64,
}

pub struct Recorder {
    gpu: Gpu,
    /// Identifies this recorder to the buffer pool (cross-recorder reuse rules).
    id: u64,
    encoder: Option<wgpu::CommandEncoder>,
    pass: Option<wgpu::ComputePass<'static>>,
    arena: Option<Arena>,
    pending: usize,
    /// Dispatches and submits recorded so far (for benchmarks and tests).
    pub dispatches: usize,
    pub submits: usize,
}

impl Recorder {
    pub fn new(gpu: &Gpu) -> Self {
        let id = gpu.inner.pool.new_recorder_id();
        Recorder { gpu: gpu.clone(), id, encoder: None, pass: None, arena: None, pending: 0, dispatches: 0, submits: 0 }
    }

    /// A new uninitialised tensor; may reuse buffers this recorder's own dropped temporaries held.
    pub fn alloc(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.gpu.alloc_for(name, shape, Some(self.id))
    }

    /// The encoder, registering this recorder as holding unsubmitted work.
    fn encoder(&mut self) -> &mut wgpu::CommandEncoder {
        let inner = &self.gpu.inner;
        if self.encoder.is_none() {
            inner.pool.recorder_started(self.id);
        }
        self.encoder.get_or_insert_with(|| {
            inner.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("mfos") })
        })
    }

    fn end_pass(&mut self) {
        self.pass = None;
    }

    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// The arena slot for the next dispatch's params (its dynamic offset).
    fn push_params(&mut self, params: &[u8]) -> Result<(wgpu::Buffer, u32)> {
        let inner = &self.gpu.inner;
        let slot = (inner.limits.min_uniform_buffer_offset_alignment as u64).max(PARAMS_BYTES);
        if params.len() > PARAMS_BYTES as usize {
            return Err(GpuError::Unsupported {
                op: "dispatch",
                detail: format!("{} parameter bytes (at most {PARAMS_BYTES})", params.len()),
            });
        }
        let arena = self.arena.get_or_insert_with(|| {
            let spare = inner.recorders.arenas.lock().ok().and_then(|mut a| a.pop());
            let buffer = spare.unwrap_or_else(|| {
                inner.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("mfos-params"),
                    size: slot * DISPATCHES_PER_SUBMIT as u64,
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            });
            Arena { buffer, bytes: Vec::with_capacity(slot as usize * 16), slot }
        });
        let offset = arena.bytes.len();
        arena.bytes.extend_from_slice(params);
        arena.bytes.resize(offset + arena.slot as usize, 0);
        Ok((arena.buffer.clone(), offset as u32))
    }

    /// The bind group of (pipeline, arena, tensors), from the device's cache when it was made before.
    fn bind_group(
        &self,
        op: &'static str,
        compiled: &Arc<super::pipelines::Compiled>,
        arena: &wgpu::Buffer,
        tensors: &[&Tensor],
    ) -> Result<wgpu::BindGroup> {
        use std::sync::atomic::Ordering::Relaxed;
        let shared = &self.gpu.inner.recorders;
        let key: BindKey = (
            Arc::as_ptr(compiled) as usize,
            arena.clone(),
            tensors.iter().map(|t| (t.buffer().clone(), t.bytes())).collect(),
        );
        if let Some(bg) = shared.bind_groups.lock().ok().and_then(|m| m.get(&key).cloned()) {
            shared.reused.fetch_add(1, Relaxed);
            return Ok(bg);
        }
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: arena,
                offset: 0,
                size: wgpu::BufferSize::new(PARAMS_BYTES),
            }),
        }];
        for (i, t) in tensors.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: t.binding() });
        }
        let bg = self.gpu.inner.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(op),
            layout: &compiled.layout,
            entries: &entries,
        });
        shared.created.fetch_add(1, Relaxed);
        if let Ok(mut m) = shared.bind_groups.lock() {
            if m.len() >= BIND_GROUP_CACHE {
                m.clear();
            }
            m.insert(key, bg.clone());
        }
        Ok(bg)
    }

    /// Record one dispatch: binding 0 = `params` as a uniform, 1.. = `tensors`.
    pub(crate) fn dispatch<P: KernelParams>(
        &mut self,
        op: &'static str,
        spec: &KernelSpec,
        params: &P,
        tensors: &[&Tensor],
        groups: [u32; 3],
    ) -> Result<()> {
        let limits = self.gpu.limits();
        let max_binding = limits.max_storage_buffer_binding_size;
        for t in tensors {
            if t.bytes() > max_binding {
                return Err(GpuError::Limit {
                    op,
                    what: format!("binding tensor `{}` {:?} ({} bytes)", t.name(), t.shape(), t.bytes()),
                    limit: "max_storage_buffer_binding_size",
                    requested: t.bytes(),
                    max: max_binding,
                });
            }
        }
        let max_groups = limits.max_compute_workgroups_per_dimension;
        for (axis, g) in groups.iter().enumerate() {
            if *g > max_groups {
                return Err(GpuError::Limit {
                    op,
                    what: format!("{g} workgroups along axis {axis}"),
                    limit: "max_compute_workgroups_per_dimension",
                    requested: *g as u64,
                    max: max_groups as u64,
                });
            }
        }
        if groups.contains(&0) {
            return Ok(());
        }
        let compiled = {
            let inner = &self.gpu.inner;
            inner.pipelines.get(&inner.device, inner.is_browser, spec, &ParamsLayout::of::<P>())?
        };
        if compiled.bindings != tensors.len() + 1 {
            return Err(GpuError::Shader {
                kernel: spec.key(),
                message: format!("uses {} bindings, {op} binds {}", compiled.bindings, tensors.len() + 1),
            });
        }
        let (arena, offset) = self.push_params(bytemuck::bytes_of(params))?;
        let bind_group = self.bind_group(op, &compiled, &arena, tensors)?;

        for t in tensors {
            t.mark_used(self.id);
        }
        if self.pass.is_none() {
            let pass = self
                .encoder()
                .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("mfos"), timestamp_writes: None })
                .forget_lifetime();
            self.pass = Some(pass);
        }
        let pass = self.pass.as_mut().expect("pass opened above");
        pass.set_pipeline(&compiled.pipeline);
        pass.set_bind_group(0, &bind_group, &[offset]);
        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
        self.pending += 1;
        self.dispatches += 1;
        if self.pending >= DISPATCHES_PER_SUBMIT {
            self.submit()?;
        }
        Ok(())
    }

    /// Copy `n` f32 elements between tensors (slicing and concatenating batches).
    pub fn copy(&mut self, src: &Tensor, src_off: usize, dst: &Tensor, dst_off: usize, n: usize) -> Result<()> {
        if src_off + n > src.numel() || dst_off + n > dst.numel() {
            return Err(GpuError::Shape {
                op: "copy",
                tensor: format!("{} -> {}", src.name(), dst.name()),
                expected: format!(
                    "{n} elements from {src_off} into {dst_off} (sizes {} and {})",
                    src.numel(),
                    dst.numel()
                ),
                got: src.shape().to_vec(),
            });
        }
        src.mark_used(self.id);
        dst.mark_used(self.id);
        self.end_pass();
        let encoder = self.encoder();
        encoder.copy_buffer_to_buffer(src.buffer(), src_off as u64 * 4, dst.buffer(), dst_off as u64 * 4, n as u64 * 4);
        Ok(())
    }

    /// Submit what was recorded; reports validation errors wgpu captured.
    pub fn submit(&mut self) -> Result<()> {
        self.end_pass();
        if let Some(enc) = self.encoder.take() {
            let inner = &self.gpu.inner;
            if let Some(arena) = &mut self.arena {
                // Queue-ordered: runs after earlier submissions (which read
                // this buffer's previous contents) and before this one.
                if !arena.bytes.is_empty() {
                    inner.queue.write_buffer(&arena.buffer, 0, &arena.bytes);
                    arena.bytes.clear();
                }
            }
            inner.queue.submit([enc.finish()]);
            inner.pool.recorder_submitted(self.id);
            self.submits += 1;
        }
        self.pending = 0;
        self.gpu.check_errors("submit")
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Work recorded but not submitted would be lost silently; submit it.
        let _ = self.submit();
        // The arena goes back for the next recorder; its next write is queue-ordered after this work.
        if let Some(arena) = self.arena.take() {
            if let Ok(mut a) = self.gpu.inner.recorders.arenas.lock() {
                a.push(arena.buffer);
            }
        }
    }
}

/// Split a 1D workgroup count over x and y when it exceeds the per-axis limit.
/// Kernels rebuild the linear id as `wg.x + wg.y * num_workgroups.x`.
pub(crate) fn split_groups(n: u32, max: u32) -> [u32; 3] {
    if n <= max {
        [n, 1, 1]
    } else {
        let y = n.div_ceil(max);
        [n.div_ceil(y), y, 1]
    }
}
