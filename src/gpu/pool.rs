//! A size-class buffer pool: temporaries of a forward pass reuse the buffers of
//! earlier, dropped temporaries instead of allocating new ones.
//!
//! Reuse must respect command order. Inside one recorder it is safe: wgpu orders
//! dispatches of one encoder that touch the same buffer. Across recorders it is
//! not (two threads may record at once and submit in either order), so a
//! dropped buffer that an unsubmitted recorder still uses is *deferred*: only
//! that recorder may take it back, and it becomes free for everyone when every
//! recorder that used it has submitted. Uploads never come from the pool (see
//! `Gpu::upload`), since `queue.write_buffer` would run before commands already
//! recorded.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

pub(crate) const USAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_SRC).union(wgpu::BufferUsages::COPY_DST);

/// A dropped buffer still referenced by commands of unsubmitted recorders.
struct Deferred {
    class: u64,
    buffer: wgpu::Buffer,
    users: Vec<u64>,
}

#[derive(Default)]
struct State {
    free: HashMap<u64, Vec<wgpu::Buffer>>,
    deferred: Vec<Deferred>,
    /// Recorders with recorded but unsubmitted work.
    active: HashSet<u64>,
}

#[derive(Default)]
pub(crate) struct BufferPool {
    state: Mutex<State>,
    live: AtomicU64,
    peak: AtomicU64,
    next_recorder: AtomicU64,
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
    /// A buffer of `class` bytes; `recorder` may take back its own deferred buffers.
    pub fn take(&self, device: &wgpu::Device, class: u64, recorder: Option<u64>) -> wgpu::Buffer {
        let reused = self.state.lock().ok().and_then(|mut s| {
            if let Some(id) = recorder {
                if let Some(i) = s.deferred.iter().position(|d| d.class == class && d.users == [id]) {
                    return Some(s.deferred.swap_remove(i).buffer);
                }
            }
            s.free.get_mut(&class).and_then(|v| v.pop())
        });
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

    /// Return a dropped buffer; `users` are the recorders that recorded commands with it.
    pub fn give_back(&self, class: u64, buffer: wgpu::Buffer, mut users: Vec<u64>) {
        self.sub_live(class);
        if let Ok(mut s) = self.state.lock() {
            users.retain(|u| s.active.contains(u));
            if users.is_empty() {
                s.free.entry(class).or_default().push(buffer);
            } else {
                s.deferred.push(Deferred { class, buffer, users });
            }
        }
    }

    pub fn new_recorder_id(&self) -> u64 {
        self.next_recorder.fetch_add(1, Ordering::Relaxed) + 1
    }

    pub fn recorder_started(&self, id: u64) {
        if let Ok(mut s) = self.state.lock() {
            s.active.insert(id);
        }
    }

    /// After a submit: buffers no unsubmitted recorder uses become free.
    pub fn recorder_submitted(&self, id: u64) {
        if let Ok(mut s) = self.state.lock() {
            s.active.remove(&id);
            let State { free, deferred, active } = &mut *s;
            let mut i = 0;
            while i < deferred.len() {
                deferred[i].users.retain(|u| active.contains(u));
                if deferred[i].users.is_empty() {
                    let d = deferred.swap_remove(i);
                    free.entry(d.class).or_default().push(d.buffer);
                } else {
                    i += 1;
                }
            }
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
        if let Ok(mut s) = self.state.lock() {
            s.free.clear();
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
