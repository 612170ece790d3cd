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

/// Every kernel file: (file name, source, uses subgroups).
pub const ALL: &[(&str, &str, bool)] = &[
    ("elementwise.wgsl", ELEMENTWISE, false),
    ("layernorm.wgsl", LAYERNORM, false),
    ("linear.wgsl", LINEAR, false),
    ("linear_sg.wgsl", LINEAR_SG, true),
    ("attention.wgsl", ATTENTION, false),
    ("attention_sg.wgsl", ATTENTION_SG, true),
    ("rope.wgsl", ROPE, false),
    ("patch.wgsl", PATCH, false),
    ("peak.wgsl", PEAK, false),
];
