//! A size-class buffer pool: temporaries of a forward pass reuse the buffers of
//! earlier, dropped temporaries instead of allocating new ones.
//!
//! Reuse inside one command encoder is safe: wgpu orders dispatches that touch
//! the same buffer. Uploads never come from the pool (see `Gpu::upload`), since
//! `queue.write_buffer` would run before commands already recorded.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

pub(crate) const USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

#[derive(Default)]
pub(crate) struct BufferPool {
    free: Mutex<HashMap<u64, Vec<wgpu::Buffer>>>,
    live: AtomicU64,
    peak: AtomicU64,
}

/// Round up to a size class: 1/8 steps between powers of two (<= 12.5% waste).
pub(crate) fn size_class(bytes: u64) -> u64 {
    let b = bytes.max(256);
    let pow = 63 - b.leading_zeros() as u64; // floor(log2)
    let step = (1u64 << pow) / 8;
    let step = step.max(256);
    b.div_ceil(step) * step
}

impl BufferPool {
    pub fn take(&self, device: &wgpu::Device, class: u64) -> wgpu::Buffer {
        let reused = self.free.lock().ok().and_then(|mut f| f.get_mut(&class).and_then(|v| v.pop()));
        self.add_live(class);
        reused.unwrap_or_else(|| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("mfos-pooled"),
                size: class,
                usage: USAGE,
                mapped_at_creation: false,
            })
        })
    }

    pub fn give_back(&self, class: u64, buffer: wgpu::Buffer) {
        self.sub_live(class);
        if let Ok(mut f) = self.free.lock() {
            f.entry(class).or_default().push(buffer);
        }
    }

    pub fn add_live(&self, bytes: u64) {
        let now = self.live.fetch_add(bytes, Ordering::Relaxed) + bytes;
        self.peak.fetch_max(now, Ordering::Relaxed);
    }

    pub fn sub_live(&self, bytes: u64) {
        self.live.fetch_sub(bytes, Ordering::Relaxed);
    }

    pub fn usage(&self) -> (u64, u64) {
        (self.live.load(Ordering::Relaxed), self.peak.load(Ordering::Relaxed))
    }

    pub fn reset_peak(&self) {
        self.peak.store(self.live.load(Ordering::Relaxed), Ordering::Relaxed);
    }

    /// Release cached free buffers (e.g. after building a large reference set).
    pub fn trim(&self) {
        if let Ok(mut f) = self.free.lock() {
            f.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::size_class;

    #[test]
    fn size_classes_cover_the_request_with_small_waste() {
        for bytes in [1u64, 255, 256, 257, 1000, 4096, 4097, 38_535_168, 123_456_789] {
            let c = size_class(bytes);
            assert!(c >= bytes, "{bytes} -> {c}");
            assert!(c as f64 <= (bytes.max(256) as f64) * 1.125 + 256.0, "{bytes} -> {c}");
            assert_eq!(c % 4, 0);
        }
    }
}
