#!/usr/bin/env bash
# Builds the browser package: the mfos-web crate (web/) for wasm32 (release),
# then wasm-bindgen --target web into web/pkg/ (mfos_web.js, mfos_web.d.ts,
# mfos_web_bg.wasm). Serve the repository root and open /web/:
#   bash scripts/web_build.sh && python3 -m http.server 8000   # http://localhost:8000/web/
# Needs the wasm32 target (bash scripts/setup.sh adds it); wasm-bindgen is
# the repository's pinned tool (scripts/wasm_bindgen.sh builds it once).
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$HOME/.cargo/bin:$PATH"
echo "web_build: cargo build --release -p mfos-web --target wasm32-unknown-unknown"
cargo build -q --release -p mfos-web --target wasm32-unknown-unknown
bash scripts/wasm_bindgen.sh --out-dir web/pkg --out-name mfos_web \
    "${CARGO_TARGET_DIR:-target}/wasm32-unknown-unknown/release/mfos_web.wasm"
echo "web_build: web/pkg/ ($(du -sh web/pkg/mfos_web_bg.wasm | cut -f1) wasm)"
