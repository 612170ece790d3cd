//! GPU tensors: a storage buffer plus a row-major shape and a name for errors.

use std::sync::Arc;

use super::context::{Gpu, GpuInner};
use super::error::{GpuError, Result};
use super::pool::{size_class, USAGE};

type MapReceiver = futures_channel::oneshot::Receiver<std::result::Result<(), wgpu::BufferAsyncError>>;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    F32,
    I32,
    /// Half-precision storage (linear weights on adapters with `SHADER_F16`).
    F16,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F32 | DType::I32 => 4,
            DType::F16 => 2,
        }
    }
}

pub(crate) struct Storage {
    buffer: Option<wgpu::Buffer>,
    /// Recorders that recorded commands with this buffer (see pool.rs).
    users: std::sync::Mutex<Vec<u64>>,
    /// Bytes accounted for this buffer; `pooled` buffers go back to the pool on drop.
    bytes: u64,
    pooled: bool,
    gpu: Arc<GpuInner>,
}

impl Drop for Storage {
    fn drop(&mut self) {
        if let Some(b) = self.buffer.take() {
            if self.pooled {
                let users = self.users.lock().map(|mut u| std::mem::take(&mut *u)).unwrap_or_default();
                self.gpu.pool.give_back(self.bytes, b, users);
            } else {
                self.gpu.recorders.forget_buffer(&b);
                self.gpu.pool.sub_live(self.bytes);
            }
        }
    }
}

/// A tensor on the GPU. Cloning shares the buffer.
#[derive(Clone)]
pub struct Tensor {
    storage: Arc<Storage>,
    shape: Vec<usize>,
    dtype: DType,
    name: Arc<str>,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tensor({} {:?} {:?})", self.name, self.shape, self.dtype)
    }
}

fn numel_checked(op: &'static str, name: &str, shape: &[usize]) -> Result<usize> {
    if shape.is_empty() || shape.contains(&0) {
        return Err(GpuError::ZeroSized { op, tensor: name.to_string(), shape: shape.to_vec() });
    }
    Ok(shape.iter().product())
}

impl Gpu {
    fn check_buffer_size(&self, op: &'static str, name: &str, bytes: u64) -> Result<()> {
        let max = self.inner.limits.max_buffer_size;
        if bytes > max {
            return Err(GpuError::Limit {
                op,
                what: format!("tensor `{name}` ({bytes} bytes)"),
                limit: "max_buffer_size",
                requested: bytes,
                max,
            });
        }
        Ok(())
    }

    /// A new uninitialised f32 tensor from the pool.
    pub fn alloc(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.alloc_for(name, shape, None)
    }

    /// As [`Gpu::alloc`], also reusing buffers that `recorder` itself dropped.
    pub(crate) fn alloc_for(&self, name: &str, shape: &[usize], recorder: Option<u64>) -> Result<Tensor> {
        let dtype = DType::F32;
        let n = numel_checked("alloc", name, shape)?;
        let bytes = n as u64 * 4;
        self.check_buffer_size("alloc", name, bytes)?;
        let class = size_class(bytes);
        let buffer = self.inner.pool.take(&self.inner.device, class, recorder);
        let storage = Storage {
            buffer: Some(buffer),
            users: Default::default(),
            bytes: class,
            pooled: true,
            gpu: self.inner.clone(),
        };
        Ok(Tensor { storage: Arc::new(storage), shape: shape.to_vec(), dtype, name: name.into() })
    }

    fn upload_bytes(&self, name: &str, shape: &[usize], dtype: DType, data: &[u8]) -> Result<Tensor> {
        let n = numel_checked("upload", name, shape)?;
        if data.len() != n * dtype.size() {
            return Err(GpuError::DataLength {
                tensor: name.to_string(),
                shape: shape.to_vec(),
                expected: n,
                got: data.len() / dtype.size(),
            });
        }
        // Bindings are whole 4-byte words (an odd f16 count is padded).
        let bytes = (data.len() as u64).div_ceil(4) * 4;
        let padded: std::borrow::Cow<[u8]> = if data.len() as u64 == bytes {
            data.into()
        } else {
            let mut v = data.to_vec();
            v.resize(bytes as usize, 0);
            v.into()
        };
        self.check_buffer_size("upload", name, bytes)?;
        // Mapped at creation: the data is in place before any later command runs.
        let buffer = self.inner.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(name),
            size: bytes,
            usage: USAGE,
            mapped_at_creation: true,
        });
        buffer
            .slice(..)
            .get_mapped_range_mut()
            .map_err(|e| GpuError::Readback { tensor: name.to_string(), message: e.to_string() })?
            .copy_from_slice(&padded);
        buffer.unmap();
        self.inner.pool.add_live(bytes);
        let storage =
            Storage { buffer: Some(buffer), users: Default::default(), bytes, pooled: false, gpu: self.inner.clone() };
        Ok(Tensor { storage: Arc::new(storage), shape: shape.to_vec(), dtype, name: name.into() })
    }

    /// Upload f32 data (row-major) as a tensor.
    pub fn upload(&self, name: &str, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        self.upload_bytes(name, shape, DType::F32, bytemuck::cast_slice(data))
    }

    /// Upload f16 data (row-major), for kernels that read f16 storage; needs
    /// an adapter with `SHADER_F16` ([`Gpu::has_f16`]).
    pub fn upload_f16(&self, name: &str, shape: &[usize], data: &[half::f16]) -> Result<Tensor> {
        if !self.has_f16() {
            return Err(GpuError::Unsupported {
                op: "upload_f16",
                detail: format!("tensor `{name}`: the adapter has no SHADER_F16"),
            });
        }
        let bits: Vec<u16> = data.iter().map(|h| h.to_bits()).collect();
        self.upload_bytes(name, shape, DType::F16, bytemuck::cast_slice(&bits))
    }

    /// Upload i32 data (token positions).
    pub fn upload_i32(&self, name: &str, shape: &[usize], data: &[i32]) -> Result<Tensor> {
        self.upload_bytes(name, shape, DType::I32, bytemuck::cast_slice(data))
    }
}

impl Tensor {
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn dtype(&self) -> DType {
        self.dtype
    }

    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Bytes of the data (not of the possibly larger pooled buffer).
    pub fn bytes(&self) -> u64 {
        (self.numel() as u64 * self.dtype.size() as u64).div_ceil(4) * 4
    }

    pub(crate) fn buffer(&self) -> &wgpu::Buffer {
        // A live Storage always holds its buffer; it is only taken in Drop.
        self.storage.buffer.as_ref().expect("tensor storage present while alive")
    }

    /// Note that recorder `id` recorded commands with this tensor's buffer.
    pub(crate) fn mark_used(&self, id: u64) {
        if let Ok(mut u) = self.storage.users.lock() {
            if !u.contains(&id) {
                u.push(id);
            }
        }
    }

    /// A binding of exactly this tensor's bytes (pooled buffers may be larger).
    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: self.buffer(),
            offset: 0,
            size: wgpu::BufferSize::new(self.bytes()),
        })
    }

    /// Same data, new shape with the same number of elements.
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        if n != self.numel() || shape.contains(&0) {
            return Err(GpuError::Shape {
                op: "reshape",
                tensor: self.name.to_string(),
                expected: format!("{} elements", self.numel()),
                got: shape.to_vec(),
            });
        }
        Ok(Tensor { shape: shape.to_vec(), ..self.clone() })
    }

    /// Same tensor under another name (for error messages).
    pub fn renamed(&self, name: &str) -> Tensor {
        Tensor { name: name.into(), ..self.clone() }
    }

    /// Check the shape; `None` entries in `expected` match any size.
    pub fn expect_shape(&self, op: &'static str, expected: &[Option<usize>]) -> Result<()> {
        let ok = self.shape.len() == expected.len()
            && self.shape.iter().zip(expected).all(|(s, e)| e.is_none_or(|e| e == *s));
        if ok {
            return Ok(());
        }
        let exp: Vec<String> =
            expected.iter().map(|e| e.map(|v| v.to_string()).unwrap_or_else(|| "_".into())).collect();
        Err(GpuError::Shape {
            op,
            tensor: self.name.to_string(),
            expected: format!("[{}]", exp.join(", ")),
            got: self.shape.clone(),
        })
    }

    /// Check the shape is exactly `dims`.
    pub fn expect_dims(&self, op: &'static str, dims: &[usize]) -> Result<()> {
        let expected: Vec<Option<usize>> = dims.iter().map(|&d| Some(d)).collect();
        self.expect_shape(op, &expected)
    }

    /// Copy to the CPU. Works on wasm (awaits the map callback) and natively.
    pub async fn read(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let bytes = self.read_bytes(gpu).await?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }

    async fn read_bytes(&self, gpu: &Gpu) -> Result<Vec<u8>> {
        let (staging, rx) = self.start_read(gpu)?;
        #[cfg(not(target_arch = "wasm32"))]
        let res = self.wait_mapped(gpu, rx)?;
        // In the browser the callback fires from the event loop.
        #[cfg(target_arch = "wasm32")]
        let res = rx.await.map_err(|_| GpuError::Readback {
            tensor: self.name.to_string(),
            message: "map callback dropped".into(),
        })?;
        self.finish_read(gpu, staging, res)
    }

    /// Native: wait for the device, then for the map callback. With several
    /// threads polling one device, the callback may be run by another thread's
    /// poll just after ours returned, so keep polling for it (bounded).
    #[cfg(not(target_arch = "wasm32"))]
    fn wait_mapped(&self, gpu: &Gpu, mut rx: MapReceiver) -> Result<std::result::Result<(), wgpu::BufferAsyncError>> {
        let err = |message: String| GpuError::Readback { tensor: self.name.to_string(), message };
        gpu.inner.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| err(e.to_string()))?;
        let start = std::time::Instant::now();
        loop {
            match rx.try_recv() {
                Ok(Some(r)) => return Ok(r),
                Ok(None) if start.elapsed() < std::time::Duration::from_secs(60) => {
                    let _ = gpu.inner.device.poll(wgpu::PollType::Poll);
                    std::thread::yield_now();
                }
                Ok(None) => return Err(err("buffer not mapped 60 s after the device went idle".into())),
                Err(_) => return Err(err("map callback dropped".into())),
            }
        }
    }

    /// Blocking read for native code: polls the device until the copy is done.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn read_blocking(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let (staging, rx) = self.start_read(gpu)?;
        let res = self.wait_mapped(gpu, rx)?;
        let bytes = self.finish_read(gpu, staging, res)?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }

    fn start_read(&self, gpu: &Gpu) -> Result<(wgpu::Buffer, MapReceiver)> {
        if self.dtype == DType::F16 {
            return Err(GpuError::Readback {
                tensor: self.name.to_string(),
                message: "f16 tensors are not read back".into(),
            });
        }
        let size = self.bytes();
        let staging = gpu.inner.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("mfos-readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = gpu.inner.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(self.buffer(), 0, &staging, 0, size);
        gpu.inner.queue.submit([enc.finish()]);
        let (tx, rx) = futures_channel::oneshot::channel();
        staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        Ok((staging, rx))
    }

    fn finish_read(
        &self,
        gpu: &Gpu,
        staging: wgpu::Buffer,
        res: std::result::Result<(), wgpu::BufferAsyncError>,
    ) -> Result<Vec<u8>> {
        res.map_err(|e| GpuError::Readback { tensor: self.name.to_string(), message: e.to_string() })?;
        gpu.check_errors(&format!("read {}", self.name))?;
        let out = staging
            .slice(..)
            .get_mapped_range()
            .map_err(|e| GpuError::Readback { tensor: self.name.to_string(), message: e.to_string() })?
            .to_vec();
        staging.unmap();
        Ok(out)
    }
}
