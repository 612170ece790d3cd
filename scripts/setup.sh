#!/usr/bin/env bash
# Installs what the tests need on a fresh Debian/Ubuntu machine, idempotently:
#   - Mesa lavapipe (software Vulkan) so wgpu finds an adapter without a GPU,
#   - the wasm32 Rust target (the library must build for WebGPU) and, for the
#     tests, the Windows and macOS targets (test.sh checks those builds),
#   - for the tests only: Chromium, wasm-bindgen (tools/wasm-bindgen: the
#     Cargo.lock version, from its own committed lock file) and playwright-core,
#     for scripts/webgpu_test.sh,
#   - a Python venv with torch, numpy, safetensors, OpenCV, pytest, maturin, kept outside
#     the clone (torch is ~5 GB) in $MFOS_VENV (default ~/.cache/mfos/venv).
# Usage: bash scripts/setup.sh [--no-python]
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi

# lavapipe (Vulkan) and llvmpipe through EGL (wgpu's GL backend, test.sh's GL step).
if ! dpkg -s mesa-vulkan-drivers libegl-mesa0 libgl1-mesa-dri >/dev/null 2>&1; then
    echo "setup: installing mesa-vulkan-drivers (lavapipe) and Mesa EGL/GL (llvmpipe GL)"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq mesa-vulkan-drivers libvulkan1 \
        libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
fi

if command -v rustup >/dev/null; then
    # wasm32: the WebGPU build; Windows and macOS: test.sh checks that they compile.
    for target in wasm32-unknown-unknown x86_64-pc-windows-msvc aarch64-apple-darwin; do
        if ! rustup target list --installed | grep -q "^$target\$"; then
            [ "$target" != wasm32-unknown-unknown ] && [ "${1:-}" = "--no-python" ] && continue
            echo "setup: adding the $target target"
            rustup target add "$target"
        fi
    done
fi

[ "${1:-}" = "--no-python" ] && exit 0

bash scripts/webgpu_test.sh --install-only

VENV=${MFOS_VENV:-$HOME/.cache/mfos/venv}
if ! "$VENV/bin/python" -c "import torch, numpy, safetensors, cv2, pytest, tqdm, matplotlib, maturin" >/dev/null 2>&1; then
    if [ -x "$VENV/bin/python" ]; then
        echo "setup: completing the Python venv in $VENV"
    else
        echo "setup: creating the Python venv in $VENV (torch is large: this takes a while once)"
        python3 -m venv "$VENV"
        "$VENV/bin/pip" install -q --upgrade pip
    fi
    # constraints.txt pins every transitive package too (pip freeze of the tested venv).
    "$VENV/bin/pip" install -q -r weights_convert/requirements.txt -c weights_convert/constraints.txt
fi
echo "setup: ok (venv $VENV)"
