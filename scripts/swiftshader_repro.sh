#!/usr/bin/env bash
# Why the register-blocked portable linear hung Chromium's SwiftShader WebGPU
# (issue 23): SwiftShader's shader compiler takes time exponential in the number
# of early-return calls under a lane-varying condition inside a loop. Times
# create_compute_pipeline (examples/shader_probe.rs) on Chromium's own
# SwiftShader Vulkan driver for scripts/swiftshader/early_return_loop.wgsl.in:
# FORM 0 (early returns) at N = 16..26 calls, then FORMs 1 and 2 (assignment
# under `if`, clamped load + `select`) at N = 64.
#
# Usage: bash scripts/swiftshader_repro.sh [LIMIT_S (default 60)]
set -euo pipefail
cd "$(dirname "$0")/.."
LIMIT=${1:-60}
ICD=${SWIFTSHADER_ICD:-/usr/lib/chromium/vk_swiftshader_icd.json}
if [ ! -f "$ICD" ]; then
    echo "swiftshader_repro: no SwiftShader ICD at $ICD (install chromium, or set SWIFTSHADER_ICD)" >&2
    exit 2
fi
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/xdg-runtime-$(id -u)}
mkdir -p "$XDG_RUNTIME_DIR"
cargo build -q --release --example shader_probe
PROBE=target/release/examples/shader_probe
SRC=scripts/swiftshader/early_return_loop.wgsl.in
probe() { # FORM N
    local line
    line=$(VK_ICD_FILENAMES=$ICD $PROBE $SRC --param FORM="$1" --param N="$2" --limit "$LIMIT" 2>&1 |
        grep -E "^create_compute_pipeline|^error" | tail -1) || true
    printf "FORM %s  N = %-3s %s\n" "$1" "$2" "${line:-no result}"
}
out=$(VK_ICD_FILENAMES=$ICD $PROBE $SRC --param FORM=2 --param N=1 --limit "$LIMIT")
echo "${out%%$'\n'*}"
for n in 16 18 20 22 24 26; do probe 0 $n; done
probe 1 64
probe 2 64
