//! Shared helpers for the GPU tests: one device per test binary, safetensors
//! golden loading, and error statistics printed next to the tolerance.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use mfos::gpu::{Gpu, Variant};

pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| {
        let g = pollster::block_on(Gpu::new()).unwrap_or_else(|e| panic!("{e}"));
        eprintln!("device: {}", g.describe());
        g
    })
}

/// The variants to test on this adapter: portable always, fast when subgroups exist.
pub fn variants() -> Vec<(Variant, Gpu)> {
    let base = gpu();
    let mut v = vec![(Variant::Portable, base.with_variant(Variant::Portable).expect("portable always exists"))];
    match base.with_variant(Variant::Fast) {
        Some(g) => v.push((Variant::Fast, g)),
        None => eprintln!("note: adapter has no fixed-size subgroups; fast kernels not testable here"),
    }
    v
}

pub fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

#[derive(Clone, Debug)]
pub enum Data {
    F32(Vec<f32>),
    I32(Vec<i32>),
}

#[derive(Clone, Debug)]
pub struct Arr {
    pub shape: Vec<usize>,
    pub data: Data,
}

impl Arr {
    pub fn f32(&self) -> &[f32] {
        match &self.data {
            Data::F32(v) => v,
            Data::I32(_) => panic!("expected f32 tensor"),
        }
    }
    pub fn i32(&self) -> &[i32] {
        match &self.data {
            Data::I32(v) => v,
            Data::F32(_) => panic!("expected i32 tensor"),
        }
    }
}

pub struct Golden {
    pub tensors: HashMap<String, Arr>,
    pub metadata: HashMap<String, String>,
}

impl Golden {
    pub fn get(&self, name: &str) -> &Arr {
        self.tensors.get(name).unwrap_or_else(|| panic!("golden tensor `{name}` missing"))
    }
}

pub fn load_golden(path: &Path) -> Option<Golden> {
    let bytes = std::fs::read(path).ok()?;
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).expect("golden header");
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("golden file");
    let mut tensors = HashMap::new();
    for (name, view) in st.tensors() {
        let data = match view.dtype() {
            safetensors::Dtype::F32 => Data::F32(bytemuck::pod_collect_to_vec(view.data())),
            safetensors::Dtype::I32 => Data::I32(bytemuck::pod_collect_to_vec(view.data())),
            other => panic!("golden `{name}`: unexpected dtype {other:?}"),
        };
        tensors.insert(name, Arr { shape: view.shape().to_vec(), data });
    }
    Some(Golden { tensors, metadata: meta.metadata().clone().unwrap_or_default() })
}

/// Max absolute / relative error and whether `|a-b| <= atol + rtol*|b|` holds everywhere.
pub use mfos::conformance::{ErrStats, Report, Tolerance};

/// [`ErrStats::of`] under `atol + rtol |want|` (the library's rule, SPEC-free shorthand for the tests).
pub fn compare(got: &[f32], want: &[f32], atol: f32, rtol: f32) -> ErrStats {
    ErrStats::of(got, want, Tolerance::new(atol, rtol))
}

/// Print one result line (the library's [`Report`] format); returns whether it passed.
pub fn report(label: &str, s: &ErrStats, atol: f32, rtol: f32) -> bool {
    let r = Report { label: label.to_string(), stats: *s, tol: Tolerance::new(atol, rtol) };
    eprintln!("{r}");
    r.ok()
}

/// Render a small synthetic BOP dataset into a fresh temp folder for a test.
pub fn synth_dataset(name: &str, cfg: &mfos::data::synth::SynthConfig) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mfos_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    mfos::data::synth::generate(&dir, cfg, |_, _| {}).unwrap_or_else(|e| panic!("synth: {e}"));
    dir
}

/// The small-scene defaults shared by the end-to-end tests (64 px, binary PLY).
pub fn small_synth(seed: u64, objects: u32, views: u32, refs: u32) -> mfos::data::synth::SynthConfig {
    mfos::data::synth::SynthConfig {
        seed,
        objects,
        views,
        refs,
        width: 64,
        height: 64,
        focal: 72.0,
        fill: (0.4, 0.7),
        ply_format: mfos::data::PlyFormat::BinaryLittleEndian,
        style: mfos::data::synth::SynthStyle::Classic,
        npy: Default::default(),
        sequence: false,
        hdri: 0.0,
        scatter: false,
    }
}

/// An optional input of a test (a generated golden, the Python venv) is
/// absent: under CI (`scripts/test.sh` sets `CI=1` and generates everything)
/// that is a failure; elsewhere the test notes it and skips that part.
pub fn absent(msg: &str) {
    assert!(std::env::var_os("CI").is_none(), "{msg} (CI is set: nothing may be skipped)");
    eprintln!("note: {msg}; skipped");
}

/// The shipped demo weights (`demo/mfos_demo.safetensors`) on the test GPU.
pub fn demo_estimator(opts: mfos::estimator::EstimatorOptions) -> mfos::estimator::Estimator {
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("demo/mfos_demo.safetensors");
    let ckpt = mfos::model::Checkpoint::from_file(&weights).unwrap_or_else(|e| panic!("{}: {e}", weights.display()));
    mfos::estimator::Estimator::new(mfos::model::Mfos::load(gpu(), &ckpt).unwrap(), opts).unwrap()
}

/// Object `obj`'s references from the `split` views of a BOP dataset (cuboid proxy), encoded by `est`.
pub fn bop_references(
    est: &mfos::estimator::Estimator,
    ds: &mfos::data::BopDataset,
    split: &str,
    obj: u32,
) -> mfos::estimator::EncodedReferences {
    use mfos::estimator::Context;
    let views = mfos::estimator::eval::object_views(ds, split, obj).unwrap();
    let proxy = ds.model_info(obj).unwrap().proxy_box();
    let candidates = mfos::estimator::eval::candidates(&views);
    est.build_references_with(&candidates, proxy, mfos::geometry::ProxyKind::Cuboid, |i| {
        mfos::data::load_rgb(&views[i].rgb_path).context(|| format!("reference {i}"))
    })
    .unwrap()
}
