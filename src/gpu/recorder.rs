//! Records a whole forward pass into few command encoders and submits.

use wgpu::util::DeviceExt;

use super::context::Gpu;
use super::error::{GpuError, Result};
use super::pipelines::KernelSpec;
use super::tensor::Tensor;

/// Dispatches per command encoder before it is submitted, to bound the size of
/// one command buffer while keeping submits few.
const DISPATCHES_PER_SUBMIT: usize = 256;

pub struct Recorder {
    gpu: Gpu,
    /// Identifies this recorder to the buffer pool (cross-recorder reuse rules).
    id: u64,
    encoder: Option<wgpu::CommandEncoder>,
    pending: usize,
    /// Dispatches and submits recorded so far (for benchmarks and tests).
    pub dispatches: usize,
    pub submits: usize,
}

impl Recorder {
    pub fn new(gpu: &Gpu) -> Self {
        let id = gpu.inner.pool.new_recorder_id();
        Recorder { gpu: gpu.clone(), id, encoder: None, pending: 0, dispatches: 0, submits: 0 }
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

    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Record one dispatch: binding 0 = `params` as a uniform, 1.. = `tensors`.
    pub(crate) fn dispatch(
        &mut self,
        op: &'static str,
        spec: &KernelSpec,
        params: &[u32],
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
        let inner = &self.gpu.inner;
        let compiled = inner.pipelines.get(&inner.device, inner.is_browser, spec)?;

        let mut words = params.to_vec();
        words.resize(params.len().div_ceil(4).max(1) * 4, 0);
        let uniform = inner.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(op),
            contents: bytemuck::cast_slice(&words),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }];
        for (i, t) in tensors.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: t.binding() });
        }
        let bind_group = inner.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(op),
            layout: &compiled.layout,
            entries: &entries,
        });

        for t in tensors {
            t.mark_used(self.id);
        }
        let encoder = self.encoder();
        {
            let mut pass =
                encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(op), timestamp_writes: None });
            pass.set_pipeline(&compiled.pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
        }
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
        let encoder = self.encoder();
        encoder.copy_buffer_to_buffer(src.buffer(), src_off as u64 * 4, dst.buffer(), dst_off as u64 * 4, n as u64 * 4);
        Ok(())
    }

    /// Submit what was recorded; reports validation errors wgpu captured.
    pub fn submit(&mut self) -> Result<()> {
        if let Some(enc) = self.encoder.take() {
            self.gpu.inner.queue.submit([enc.finish()]);
            self.gpu.inner.pool.recorder_submitted(self.id);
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
