//! Every kernel file parses and validates with naga, and stays within WebGPU's
//! default limits: <= 256 invocations per workgroup, <= 16 KiB of workgroup
//! memory, <= 8 storage buffers per stage. Also checks every specialization
//! the launchers can build (`gpu::ops::specializations`).

use mfos::gpu::{kernelgen, ops, shaders, validate_wgsl, KernelSpec};

const MAX_INVOCATIONS: u32 = 256;
const MAX_WORKGROUP_BYTES: u32 = 16384;
const MAX_STORAGE_BUFFERS: usize = 8;

fn check_limits(name: &str, module: &naga::Module) {
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).expect("layout");
    let mut wg_bytes = 0;
    let mut storage = 0;
    for (_, var) in module.global_variables.iter() {
        match var.space {
            naga::AddressSpace::WorkGroup => wg_bytes += layouter[var.ty].size,
            naga::AddressSpace::Storage { .. } => storage += 1,
            _ => {}
        }
    }
    assert!(wg_bytes <= MAX_WORKGROUP_BYTES, "{name}: {wg_bytes} bytes of workgroup memory > {MAX_WORKGROUP_BYTES}");
    assert!(storage <= MAX_STORAGE_BUFFERS, "{name}: {storage} storage buffers > {MAX_STORAGE_BUFFERS}");
    for ep in &module.entry_points {
        let n: u32 = ep.workgroup_size.iter().product();
        assert!(n <= MAX_INVOCATIONS, "{name}::{}: {n} invocations per workgroup > {MAX_INVOCATIONS}", ep.name);
    }
    eprintln!("ok {name}: {wg_bytes} B workgroup memory, {storage} storage buffers");
}

#[test]
fn every_wgsl_file_validates_within_default_limits() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    on_disk.sort();
    let mut embedded: Vec<String> = shaders::ALL.iter().map(|(n, _)| n.to_string()).collect();
    embedded.sort();
    assert_eq!(on_disk, embedded, "shaders/ and gpu::shaders::ALL must list the same files");
    for (name, src) in shaders::ALL {
        let module = validate_wgsl(name, src).unwrap_or_else(|e| panic!("{e}"));
        check_limits(name, &module);
    }
}

#[test]
fn specializations_used_by_the_launchers_validate() {
    // Exactly the variants the launchers can build (tests/model.rs checks that
    // every kernel a real forward pass compiles is among them).
    let specs = ops::specializations();
    for spec in &specs {
        let m = validate_wgsl(&spec.key(), &spec.specialized_source().unwrap()).unwrap_or_else(|e| panic!("{e}"));
        check_limits(&spec.key(), &m);
    }
    eprintln!(
        "{} specializations validated (subgroup sizes {:?}, linear also {:?})",
        specs.len(),
        ops::SUBGROUP_SIZES,
        ops::LINEAR_SUBGROUP_SIZES
    );
    // 4-lane subgroups (SwiftShader's) run the subgroup linear only.
    let sg4: Vec<String> = specs.iter().map(|s| s.key()).filter(|k| k.contains(":SG=4:")).collect();
    assert!(!sg4.is_empty() && sg4.iter().all(|k| k.starts_with("linear_sg.wgsl")), "{sg4:?}");
}

#[test]
fn a_broken_kernel_is_an_error_not_a_panic() {
    let err = validate_wgsl("broken.wgsl", "fn main( { }").unwrap_err();
    assert!(err.to_string().contains("broken.wgsl"), "{err}");
    // A constant the template does not declare, and constants for a plain file, are errors naming the kernel.
    let unknown = KernelSpec::generated(kernelgen::LINEAR, shaders::LINEAR).with("NOPE", 1);
    assert!(unknown.specialized_source().unwrap_err().to_string().contains("NOPE"));
    let plain = KernelSpec::new("rope.wgsl", shaders::ROPE, "main").with("HD", 8);
    assert!(plain.specialized_source().unwrap_err().to_string().contains("rope.wgsl"));
}
