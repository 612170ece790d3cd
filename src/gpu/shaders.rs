//! The WGSL sources, embedded so the crate needs no files at run time (wasm).

pub const ELEMENTWISE: &str = include_str!("../../shaders/elementwise.wgsl");
pub const LAYERNORM: &str = include_str!("../../shaders/layernorm.wgsl");
pub const LINEAR: &str = include_str!("../../shaders/linear.wgsl");
pub const LINEAR_SG: &str = include_str!("../../shaders/linear_sg.wgsl");
pub const ATTENTION: &str = include_str!("../../shaders/attention.wgsl");
pub const ATTENTION_SG: &str = include_str!("../../shaders/attention_sg.wgsl");
pub const ROPE: &str = include_str!("../../shaders/rope.wgsl");
pub const PATCH: &str = include_str!("../../shaders/patch.wgsl");
/// Benchmark only: the adapter's arithmetic ceiling (examples/bench_kernels.rs).
pub const PEAK: &str = include_str!("../../shaders/peak.wgsl");

/// Every kernel file: (file name, source).
pub const ALL: &[(&str, &str)] = &[
    ("elementwise.wgsl", ELEMENTWISE),
    ("layernorm.wgsl", LAYERNORM),
    ("linear.wgsl", LINEAR),
    ("linear_sg.wgsl", LINEAR_SG),
    ("attention.wgsl", ATTENTION),
    ("attention_sg.wgsl", ATTENTION_SG),
    ("rope.wgsl", ROPE),
    ("patch.wgsl", PATCH),
    ("peak.wgsl", PEAK),
];
