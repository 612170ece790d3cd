//! How long the driver takes to compile one compute shader: a tool for finding
//! kernels that stall a shader compiler (issue 23: SwiftShader in Chromium).
//!
//!     cargo run --release --example shader_probe -- FILE.wgsl[.in] [--param TK=16 ...] [--limit 120]
//!
//! A template (`*.wgsl.in`, shaders/templates syntax, `//#include`s from
//! shaders/common) is expanded first with `--param`s; a plain WGSL file is used
//! as it is. Prints the time of `create_shader_module` and of
//! `create_compute_pipeline` (where Vulkan drivers compile: SwiftShader's
//! SPIR-V -> Reactor -> Subzero/LLVM JIT runs inside it), and a line every 10 s
//! while it is still compiling. Exit code 3 when the pipeline takes longer than
//! `--limit` seconds. Run it on Chromium's own SwiftShader with
//! `VK_ICD_FILENAMES=/usr/lib/chromium/vk_swiftshader_icd.json`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use mfos::gpu::kernelgen::{self, Template};
use mfos::gpu::Gpu;

#[derive(Parser)]
struct Args {
    /// WGSL file, or a template (`.in`).
    file: std::path::PathBuf,
    /// Template parameters NAME=VALUE (every `${...}` name the template uses).
    #[arg(long = "param", value_parser = parse_param)]
    params: Vec<(String, i64)>,
    /// Entry point.
    #[arg(long, default_value = "main")]
    entry: String,
    /// Give up (exit code 3) after this many seconds of pipeline creation.
    #[arg(long, default_value_t = 120)]
    limit: u64,
    /// Write the expanded WGSL here.
    #[arg(long)]
    emit: Option<std::path::PathBuf>,
}

fn parse_param(s: &str) -> Result<(String, i64), String> {
    let (k, v) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected NAME=VALUE"))?;
    let v = v.parse().map_err(|e| format!("`{s}`: {e}"))?;
    Ok((k.to_string(), v))
}

fn main() {
    let args = Args::parse();
    let text = std::fs::read_to_string(&args.file).unwrap_or_else(|e| {
        eprintln!("error: {}: {e}", args.file.display());
        std::process::exit(2)
    });
    let wgsl = if args.file.extension().is_some_and(|e| e == "in") {
        // The template's parameters are the ones given (no defaults to fall back on).
        let defaults: Vec<(&'static str, i64)> =
            args.params.iter().map(|(k, v)| (&*Box::leak(k.clone().into_boxed_str()), *v)).collect();
        let t = Template {
            name: "probe.wgsl",
            text: Box::leak(text.into_boxed_str()),
            defaults: Box::leak(defaults.into()),
        };
        kernelgen::generate(&t, &[]).unwrap_or_else(|e| {
            eprintln!("error: {e}");
            std::process::exit(2)
        })
    } else {
        text
    };
    if let Some(p) = &args.emit {
        std::fs::write(p, &wgsl).expect("write --emit");
    }
    let gpu = pollster::block_on(Gpu::new()).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(1)
    });
    println!("device: {}", gpu.describe());
    println!("{}: {} lines of WGSL", args.file.display(), wgsl.lines().count());
    let device = gpu.device();
    let t0 = Instant::now();
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("probe"),
        source: wgpu::ShaderSource::Wgsl(wgsl.into()),
    });
    println!("create_shader_module: {:.3} s", t0.elapsed().as_secs_f64());

    let done = Arc::new(AtomicBool::new(false));
    let watch = {
        let done = done.clone();
        let limit = args.limit;
        std::thread::spawn(move || {
            let start = Instant::now();
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                let s = start.elapsed().as_secs();
                if s >= limit {
                    println!("create_compute_pipeline: still compiling after {limit} s: giving up");
                    std::process::exit(3);
                }
                if s > 0 && s.is_multiple_of(10) && start.elapsed().subsec_millis() < 100 {
                    println!("  ... still compiling ({s} s)");
                }
            }
        })
    };
    let t1 = Instant::now();
    let _pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("probe"),
        layout: None,
        module: &module,
        entry_point: Some(&args.entry),
        compilation_options: Default::default(),
        cache: None,
    });
    device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
    done.store(true, Ordering::Relaxed);
    watch.join().ok();
    println!("create_compute_pipeline: {:.3} s", t1.elapsed().as_secs_f64());
}
