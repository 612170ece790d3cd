//! `wasm-bindgen --target web` for the mfos web build: JS glue (and
//! TypeScript declarations) for a wasm module, with the wasm-bindgen library
//! version pinned by this crate's lock file (see Cargo.toml).
//!
//! ```text
//! mfos-wasm-bindgen --out-dir web/pkg --out-name mfos_web target/wasm32-unknown-unknown/release/mfos_web.wasm
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

#[derive(Parser)]
#[command(version, about = "wasm-bindgen --target web, pinned for mfos")]
struct Args {
    /// The wasm module built by cargo for wasm32-unknown-unknown.
    input: PathBuf,
    /// Folder of the generated files.
    #[arg(long)]
    out_dir: PathBuf,
    /// Stem of the generated files (default: the input's).
    #[arg(long)]
    out_name: Option<String>,
    /// Do not write the .d.ts declarations.
    #[arg(long)]
    no_typescript: bool,
}

fn main() -> ExitCode {
    let a = Args::parse();
    let mut b = wasm_bindgen_cli_support::Bindgen::new();
    // As the wasm-bindgen CLI's defaults: `init()` without arguments fetches
    // `<name>_bg.wasm` next to the JS (the library's own default omits that path).
    b.input_path(&a.input).typescript(!a.no_typescript).omit_default_module_path(false);
    if let Some(name) = &a.out_name {
        b.out_name(name);
    }
    let run = b.web(true).and_then(|b| b.generate(&a.out_dir));
    match run {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mfos-wasm-bindgen: {}: {e:#}", a.input.display());
            ExitCode::FAILURE
        }
    }
}
