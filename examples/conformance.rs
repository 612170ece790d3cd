//! Run the GPU network on input tensors and write every intermediate tensor,
//! to compare a port against a PyTorch model (names as the reference's taps).
//!
//!     cargo run --release --example conformance -- \
//!         --weights tests/golden/tiny.safetensors \
//!         --inputs tests/golden/tiny_io.safetensors \
//!         --out out/taps.safetensors [--check tests/golden/tiny_io.safetensors]
//!
//! Inputs: `query_images [Nq,3,N,N]`, `ref_images [K,3,N,N]`,
//! `ref_pointmaps [K,3,N,N]` (normalized as SPEC 2). Outputs: `query_features`,
//! `ref_features`, `pose_tokens`, `ref_augmented`, `decoder_out`,
//! `coords [Nq,3,N,N]`, `conf [Nq,1,N,N]` (only `query_features` with an
//! encoder-only checkpoint). `--check` compares each tap with the same-named
//! tensor of another file with the library's rule (`mfos::conformance`:
//! `--atol` on the coordinates, rtol 1e-3 on the other taps) and prints each
//! tap's max abs / rel error.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use mfos::conformance::{check_taps, Tolerance};
use mfos::gpu::Gpu;
use mfos::model::{compute_taps, read_f32_tensors, Checkpoint, HostTensor, Mfos};

#[derive(Parser)]
struct Args {
    #[arg(long)]
    weights: PathBuf,
    #[arg(long)]
    inputs: PathBuf,
    #[arg(long, default_value = "out/taps.safetensors")]
    out: PathBuf,
    /// Compare the taps against this file's tensors of the same names
    /// (exit status 1 when one is out of tolerance).
    #[arg(long)]
    check: Option<PathBuf>,
    /// Coordinate tolerance of --check (features and confidence also get rtol 1e-3).
    #[arg(long, default_value_t = mfos::conformance::Tolerance::NETWORK_TINY_ATOL)]
    atol: f32,
}

fn read_tensors(path: &PathBuf) -> Result<Vec<(String, HostTensor)>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    read_f32_tensors(&bytes, &path.display().to_string()).map_err(|e| e.to_string())
}

fn run(args: Args) -> Result<(), String> {
    let gpu = pollster::block_on(Gpu::new()).map_err(|e| e.to_string())?;
    eprintln!("device: {}", gpu.describe());
    let ckpt = Checkpoint::from_file(&args.weights).map_err(|e| e.to_string())?;
    let model = Mfos::load(&gpu, &ckpt).map_err(|e| e.to_string())?;
    let inputs = read_tensors(&args.inputs)?;
    let taps = pollster::block_on(compute_taps(&model, &inputs)).map_err(|e| e.to_string())?;

    let views: Vec<(String, safetensors::tensor::TensorView)> = taps
        .iter()
        .map(|(n, t)| {
            safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                t.shape.clone(),
                bytemuck::cast_slice(&t.data),
            )
            .map(|v| (n.clone(), v))
            .map_err(|e| e.to_string())
        })
        .collect::<Result<_, _>>()?;
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let meta = HashMap::from([("mfos_config".to_string(), model.config().to_json())]);
    safetensors::serialize_to_file(views, Some(meta), &args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    println!("wrote {} taps to {}", taps.len(), args.out.display());
    for (n, t) in &taps {
        println!("  {n:<16} {:?}", t.shape);
    }

    if let Some(check) = args.check {
        // The library's rule and per-tap report (mfos::conformance), as tests/model.rs uses them.
        let want = read_tensors(&check)?;
        let common: Vec<(String, HostTensor)> =
            taps.iter().filter(|(n, _)| want.iter().any(|(w, _)| w == n)).cloned().collect();
        for (n, _) in taps.iter().filter(|(n, _)| !common.iter().any(|(c, _)| c == n)) {
            println!("{n:<16} not in {}", check.display());
        }
        println!("\nvs {} (coordinates atol {:.0e}):", check.display(), args.atol);
        let reports = check_taps(&common, &want, |n| Tolerance::tap(n, args.atol))?;
        for r in &reports {
            println!("{r}");
        }
        let failed: Vec<&str> = reports.iter().filter(|r| !r.ok()).map(|r| r.label.as_str()).collect();
        if !failed.is_empty() {
            return Err(format!("taps out of tolerance: {failed:?}"));
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
