#!/usr/bin/env bash
# The project's one test command (the README and .ci/run call it):
# goldens, Python tests, Rust tests on lavapipe, the wasm build, and the
# WebGPU run in headless Chromium.
set -euo pipefail
cd "$(dirname "$0")/.."
# Wall time per step, printed at the end (also when a step fails).
STEP="setup (scripts/setup.sh)" STEP_T0=$SECONDS TIMES=()
step() {
    TIMES+=("$(printf '%6ds  %s' $((SECONDS - STEP_T0)) "$STEP")")
    STEP=$1 STEP_T0=$SECONDS
    echo "== $1"
}
trap 'step "(end)" >/dev/null; printf "%s\n" "== test.sh step times (s), total $SECONDS s" "${TIMES[@]}"' EXIT
bash scripts/setup.sh

export MFOS_PYTHON=${MFOS_PYTHON:-${MFOS_VENV:-$HOME/.cache/mfos/venv}/bin/python}
# Everything a test can use is generated below, so nothing may be skipped:
# tests whose optional inputs are missing fail when CI is set.
export CI=${CI:-1}
# Two cores: bound lavapipe's rasterizer threads; the Vulkan loader wants a runtime dir.
export LP_NUM_THREADS=${LP_NUM_THREADS:-2}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/xdg-runtime-$(id -u)}
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"

step "style: rustfmt (rustfmt.toml) and clippy with warnings as errors (native, Python binding, wasm)"
cargo fmt --all --check
cargo clippy -q --release --all-targets -- -D warnings
PYO3_PYTHON="$MFOS_PYTHON" cargo clippy -q --release -p mfos-python -- -D warnings
cargo clippy -q --release -p mfos-web --target wasm32-unknown-unknown -- -D warnings

step "goldens (base-width and ViT-B kernel cases into tests/golden/generated/)"
"$MFOS_PYTHON" weights_convert/make_goldens.py --large --out-dir tests/golden

step "Python tests"
"$MFOS_PYTHON" -m pytest -q weights_convert/tests

mkdir -p out
step "Rust tests (release profile, shared with the examples so nothing compiles twice)"
# --show-output: every conformance test prints the max error it measured.
cargo test --release -- --test-threads=2 --show-output

# The kernel and tiny-network conformance tests again on two more drivers: the
# same goldens and tolerances. GL (Mesa llvmpipe through EGL surfaceless) runs
# the portable kernels, as GL and browsers do; Chromium's SwiftShader Vulkan
# driver, run natively, has 4-lane subgroups, so the subgroup linear at SG = 4.
other_driver() { # NAME ADAPTER_TAG ENV...
    local name=$1 tag=$2 log=out/tests_$1.log
    shift 2
    # One test thread: wgpu's GL backend gives up on its context lock after 6 s
    # (wgpu-hal gles/egl.rs), which a base-width case on another thread can hold that long.
    # CI unset: the one case a driver may lack is the f16 weight path (GL has
    # no SHADER_F16); the goldens must all be there (checked below).
    if ! env -u CI "$@" cargo test --release --test kernels --test model -- --test-threads=1 --show-output >"$log" 2>&1; then
        grep -E "FAILED|panicked|^error" -A 8 "$log" | head -60
        echo "test.sh: the $name run failed ($log)"
        exit 1
    fi
    grep -q "$tag" "$log" || { echo "test.sh: the $name run did not get its adapter ($tag)"; exit 1; }
    if grep -q "absent (run" "$log"; then grep "absent (run" "$log" | sort -u; echo "test.sh: goldens missing in the $name run"; exit 1; fi
    grep -E "^note: adapter without" "$log" | sort -u
    grep -E "^device|test result" "$log" | sort | uniq -c
    grep -E "^ok " "$log" | sed -E 's/.*worst ([0-9.]+) of tol.*/\1/' | sort -n | tail -1 |
        xargs -I{} echo "$name: $(grep -c "^ok " "$log") conformance cases (kernels and tiny network), worst {} of tol"
}
step "kernels and the tiny network on wgpu's GL backend (Mesa llvmpipe GL, EGL surfaceless)"
other_driver gl "(Gl, " WGPU_BACKEND=gl
step "kernels and the tiny network on SwiftShader Vulkan (Chromium's driver, natively; subgroups of 4)"
other_driver swiftshader "subgroup size 4" VK_ICD_FILENAMES=/usr/lib/chromium/vk_swiftshader_icd.json

step "Python package python/ (maturin into the venv, reusing the release build above) and its tests"
# PYO3_PYTHON: the interpreter pyo3's build script configures for (abi3 wheel).
export PYO3_PYTHON="$MFOS_PYTHON"
mkdir -p out
# maturin's build hook runs the `maturin` program: the venv's bin/ goes on PATH.
PATH="$(dirname "$MFOS_PYTHON"):$PATH" "$MFOS_PYTHON" -m pip install --no-build-isolation --force-reinstall \
    --no-deps -v ./python >out/python_build.log 2>&1 ||
    { tail -40 out/python_build.log; echo "test.sh: building the Python package failed"; exit 1; }
grep -E "Compiling|Finished|Built wheel" out/python_build.log || true
# The root Cargo.toml aligns the shared crates' features with python/'s graph
# so this build compiles only pyo3, numpy and the binding.
if grep -qE "Compiling (wgpu|wgpu-core|naga|mfos) v" out/python_build.log; then
    echo "test.sh: maturin recompiled wgpu or mfos: python/Cargo.toml and the root's feature-alignment block drifted (compare cargo tree -e features)"
    exit 1
fi
"$MFOS_PYTHON" -m pytest -q python/tests -s
"$MFOS_PYTHON" python/examples/estimate.py --out out/python_estimate.png

step "wasm32 build of the library and its JavaScript API crate web/ (release: the WebGPU test below reuses it)"
cargo build --release -p mfos-web --target wasm32-unknown-unknown

step "the Windows (DX12, Vulkan, GL) and macOS (Metal) builds compile"
# cargo check only: no linker or SDK needed. The targets' std comes from rustup.
for target in x86_64-pc-windows-msvc aarch64-apple-darwin; do
    cargo check -q --lib --target "$target"
done

step "WebGPU in headless Chromium"
# examples/webgpu_smoke.rs as wasm in Chromium's SwiftShader WebGPU: kernels vs a
# CPU reference and the tiny network vs the goldens (about 2 min cold, 10 s warm);
# then the web app (web/) against the native estimate (about 4 min).
bash scripts/webgpu_test.sh
