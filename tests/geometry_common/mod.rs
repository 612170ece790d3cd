//! Shared helpers for the geometry integration tests (fixture loading, random poses).
#![allow(dead_code)]

use glam::{DMat3, DQuat, DVec3};
use mfos::geometry::Pose;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safetensors::SafeTensors;

pub fn fixture_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/geometry").join(name)
}

pub struct Fixture {
    bytes: Vec<u8>,
}

impl Fixture {
    pub fn load(name: &str) -> Fixture {
        let p = fixture_path(name);
        let bytes = std::fs::read(&p)
            .unwrap_or_else(|e| panic!("read {}: {e} (run weights_convert/cv_fixtures.py)", p.display()));
        Fixture { bytes }
    }
    fn st(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).expect("safetensors header")
    }
    pub fn shape(&self, name: &str) -> Vec<usize> {
        self.st().tensor(name).expect(name).shape().to_vec()
    }
    pub fn u8(&self, name: &str) -> Vec<u8> {
        self.st().tensor(name).expect(name).data().to_vec()
    }
    pub fn f64(&self, name: &str) -> Vec<f64> {
        let st = self.st();
        let t = st.tensor(name).expect(name);
        match t.dtype() {
            safetensors::Dtype::F64 => {
                t.data().chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
            }
            safetensors::Dtype::F32 => {
                t.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64).collect()
            }
            safetensors::Dtype::I64 => {
                t.data().chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64).collect()
            }
            d => panic!("{name}: unexpected dtype {d:?}"),
        }
    }
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn random_rotation(rng: &mut ChaCha8Rng) -> DMat3 {
    loop {
        let q = DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let w: f64 = rng.random_range(-1.0..1.0);
        let n = (q.length_squared() + w * w).sqrt();
        if n > 0.1 && n <= 1.0 {
            return DMat3::from_quat(DQuat::from_xyzw(q.x / n, q.y / n, q.z / n, w / n));
        }
    }
}

/// A random pose looking at an object ~`dist` metres ahead, roughly centred.
pub fn random_pose(rng: &mut ChaCha8Rng, dist: f64) -> Pose {
    let r = random_rotation(rng);
    let t = DVec3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), dist * rng.random_range(0.8..1.2));
    Pose::new(r, t)
}
