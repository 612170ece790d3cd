//! mfos: model-free, one-shot 6D object pose estimation on wgpu.
//!
//! Layers (arrows point one way): `estimator` -> (`model`, `geometry`, `data`);
//! `model` -> `gpu`; `geometry` and `data` never import `gpu` or `model`.
// On wasm32 wgpu's handles are neither Send nor Sync (one JS thread); the
// Arcs that share them are still the right shape for native.
#![cfg_attr(target_arch = "wasm32", allow(clippy::arc_with_non_send_sync))]

pub mod capture;
pub mod conformance;
pub mod data;
pub mod estimator;
pub mod geometry;
pub mod gpu;
pub mod model;
mod stats;
pub mod viz;

/// `len` numbers uniform in `[lo, hi)` from a ChaCha8 stream seeded with
/// `seed`: the one source of reproducible random data for tests, benchmarks
/// and the WebGPU smoke test (same numbers on every platform, wasm included).
pub fn seeded_uniform(len: usize, lo: f32, hi: f32, seed: u64) -> Vec<f32> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..len).map(|_| rng.random_range(lo..hi)).collect()
}

/// An error and its sources as one line, skipping a source whose text the
/// message already contains (the layers' errors often embed their source).
/// What the command-line tools print and what the JavaScript API rejects with.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let m = c.to_string();
        if !s.contains(&m) {
            s.push_str(&format!(": {m}"));
        }
        cur = c.source();
    }
    s
}
