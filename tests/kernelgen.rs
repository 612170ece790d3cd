//! The generated kernels: every committed `shaders/<name>` that a template
//! produces equals the generator's output at the template's defaults (so none
//! is edited by hand), and the generator's variants for head dims beyond the
//! old hand-unrolled limit validate. `MFOS_BLESS=1` rewrites the committed files.

use mfos::gpu::kernelgen::{self, TEMPLATES};
use mfos::gpu::{ops, validate_wgsl};

#[test]
fn committed_kernels_equal_the_generator_output() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let bless = std::env::var("MFOS_BLESS").is_ok_and(|v| v == "1");
    let mut stale = Vec::new();
    for t in TEMPLATES {
        let generated = kernelgen::generate(t, &[]).unwrap_or_else(|e| panic!("{e}"));
        let path = dir.join(t.name);
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        if committed != generated {
            if bless {
                std::fs::write(&path, &generated).unwrap();
                eprintln!("rewrote {}", path.display());
            } else {
                stale.push(t.name);
            }
        }
        let lines = generated.lines().count();
        let template_lines = t.text.lines().count();
        eprintln!("ok {}: {template_lines} template lines -> {lines} lines", t.name);
    }
    assert!(
        stale.is_empty(),
        "{stale:?} differ from their templates (shaders/templates/*.in); edit the template and run \
         `MFOS_BLESS=1 cargo test --test kernelgen` to regenerate"
    );
}

#[test]
fn attention_generates_for_every_head_dim_up_to_256() {
    // Every specialization the launchers can dispatch is checked by
    // tests/shaders_validate.rs; here the counts that show the unrolling
    // follows the head dim (HD/4 vec4 slots of q per query of a lane).
    for hd in [32i64, 64, 80, 128, 256] {
        let qpl = if hd <= 64 { 2 } else { 1 };
        let src = kernelgen::generate(&kernelgen::ATTENTION_SG, &[("HD", hd), ("SG", 16), ("QPL", qpl)]).unwrap();
        validate_wgsl(&format!("attention_sg HD={hd}"), &src).unwrap_or_else(|e| panic!("{e}"));
        let slots = src.matches("] * p.scale;").count() as i64;
        assert_eq!(slots, qpl * hd / 4, "HD={hd}: q slots");
        eprintln!("ok attention_sg HD={hd}: {} lines, {slots} q slots", src.lines().count());
    }
    assert_eq!(ops::MAX_HEAD_DIM, 256);
}

#[test]
fn a_template_error_names_the_template_line() {
    let t = kernelgen::Template { name: "x.wgsl", text: "a\n//#for i in 0..\nb\n//#end", defaults: &[] };
    let e = kernelgen::generate(&t, &[]).unwrap_err().to_string();
    assert!(e.contains("x.wgsl.in:2"), "{e}");
}
