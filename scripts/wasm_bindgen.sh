#!/usr/bin/env bash
# The wasm-bindgen step (--target web) with the version pinned in the
# repository: builds tools/wasm-bindgen from its committed Cargo.lock (once;
# later calls are a no-op build) and runs it with the given arguments.
# Usage: bash scripts/wasm_bindgen.sh [--no-typescript] --out-dir DIR --out-name NAME INPUT.wasm
#        bash scripts/wasm_bindgen.sh --build-only
set -euo pipefail
cd "$(dirname "$0")/.."
version_in() { awk -v n="$1" '$0 == "name = \"" n "\"" { getline; gsub(/[^0-9.]/, ""); print; exit }' "$2"; }
want=$(version_in wasm-bindgen Cargo.lock)
have=$(version_in wasm-bindgen-cli-support tools/wasm-bindgen/Cargo.lock)
if [ "$want" != "$have" ]; then
    echo "wasm_bindgen: Cargo.lock has wasm-bindgen $want, tools/wasm-bindgen pins $have:" \
        "set \"=$want\" in tools/wasm-bindgen/Cargo.toml and run cargo update there" >&2
    exit 1
fi
TOOLS="${CARGO_TARGET_DIR:-target}/tools"
cargo build -q --release --locked --manifest-path tools/wasm-bindgen/Cargo.toml --target-dir "$TOOLS"
[ "${1:-}" = "--build-only" ] && exit 0
exec "$TOOLS/release/mfos-wasm-bindgen" "$@"
