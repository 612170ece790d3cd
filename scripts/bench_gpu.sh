#!/usr/bin/env bash
# The GPU benchmark in one command: bench_model (base config, K = 16 and 64, one
# and 8 packed queries) on the machine's Vulkan driver, against PyTorch CUDA
# fp32 and bf16 autocast on the same shapes in the same run, as JSON.
#
#   scripts/bench_gpu.sh --prepare            # here: build the bundle (release binary + Vulkan loader)
#   scripts/bench_gpu.sh OUT_DIR              # on the GPU machine (the device tool, carry .gpu_bundle)
#   scripts/bench_gpu.sh --dry-run OUT_DIR    # here: the same steps end to end on lavapipe + torch CPU
#
# The GPU machine reaches no package registry and has PyTorch with CUDA but
# maybe no Vulkan loader, so the bundle (.gpu_bundle/, ignored by git, ~10 MB)
# carries the release bench_model binary and the libvulkan1 Debian package
# (unpacked into the bundle there, not into /). Device tool call:
#   run(command="bash scripts/bench_gpu.sh $OUT", carry=[".gpu_bundle"], timeout_s=560)
# Bounded to 9 minutes (timeout 530 s on bench_model). Writes
# OUT_DIR/bench_model.json (every figure), OUT_DIR/bench_model.txt (the table),
# OUT_DIR/env.txt (driver, GPU, versions) and prints the goals.
set -euo pipefail
cd "$(dirname "$0")/.."
BUNDLE=.gpu_bundle
mode=run
case "${1:-}" in
    --prepare) mode=prepare; shift ;;
    --dry-run) mode=dry; shift ;;
esac
OUT="${1:-}"
if [ "$mode" != prepare ] && [ -z "$OUT" ]; then
    echo "usage: $0 [--prepare | --dry-run] OUT_DIR" >&2
    exit 2
fi

prepare() {
    echo "== building the bundle in $BUNDLE"
    mkdir -p "$BUNDLE/debs"
    cargo build --release --example bench_model
    cp target/release/examples/bench_model "$BUNDLE/bench_model"
    strip "$BUNDLE/bench_model" 2>/dev/null || true
    git rev-parse HEAD >"$BUNDLE/commit" 2>/dev/null || echo unknown >"$BUNDLE/commit"
    if [ -z "$(ls "$BUNDLE"/debs/libvulkan1_*.deb 2>/dev/null)" ]; then
        # The loader package for amd64 (the GPU machine is x86-64 whatever this one is).
        local o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64-lists'
        mkdir -p /tmp/amd64-lists/partial
        # shellcheck disable=SC2086
        if ! { apt-get $o update -qq && (cd "$BUNDLE/debs" && apt-get $o download libvulkan1); } >/dev/null 2>&1; then
            echo "apt could not download libvulkan1: carrying this machine's loader instead"
            mkdir -p "$BUNDLE/lib"
            cp -L /usr/lib/x86_64-linux-gnu/libvulkan.so.1 "$BUNDLE/lib/"
        fi
    fi
    grep -qx "/$BUNDLE/" .git/info/exclude 2>/dev/null || echo "/$BUNDLE/" >>.git/info/exclude
    du -sh "$BUNDLE"
}

if [ "$mode" = prepare ] || { [ "$mode" = dry ] && command -v cargo >/dev/null; }; then
    prepare
fi
[ "$mode" = prepare ] && exit 0
[ -x "$BUNDLE/bench_model" ] || { echo "no $BUNDLE/bench_model: run $0 --prepare first (where cargo is)" >&2; exit 1; }

mkdir -p "$OUT"
PY="${MFOS_PYTHON:-python3}"
# The Vulkan loader: the system's, else the carried package unpacked into the bundle.
if ! ldconfig -p 2>/dev/null | grep -q 'libvulkan.so.1 '; then
    for f in "$BUNDLE"/debs/*.deb; do
        [ -e "$f" ] && dpkg -x "$f" "$BUNDLE/root"
    done
    export LD_LIBRARY_PATH="$PWD/$BUNDLE/root/usr/lib/x86_64-linux-gnu:$PWD/$BUNDLE/lib:${LD_LIBRARY_PATH:-}"
    echo "using the carried Vulkan loader"
fi

if [ "$mode" = dry ]; then
    # Lavapipe and PyTorch CPU, tiny config: the same steps and outputs, minutes not hours.
    export LP_NUM_THREADS="${LP_NUM_THREADS:-2}"
    args=(--config tiny --k 16 64 --packed 8 --reps 3 --torch-device cpu --torch-amp none bf16)
else
    # NVIDIA's Vulkan driver: its ICD file where the container toolkit put it.
    for icd in /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json \
        /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json; do
        if [ -e "$icd" ]; then
            export VK_DRIVER_FILES="$icd" VK_ICD_FILENAMES="$icd"
            break
        fi
    done
    args=(--config base --k 16 64 --packed 8 --reps 5 --torch-device cuda --torch-amp none bf16)
fi

{
    echo "mode: $mode"
    echo "bundle commit: $(cat "$BUNDLE/commit" 2>/dev/null || echo unknown)"
    echo "VK_DRIVER_FILES: ${VK_DRIVER_FILES:-(system default)}"
    nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>/dev/null || echo "nvidia-smi: none"
    "$PY" -c 'import torch; print("torch", torch.__version__, "cuda", torch.version.cuda, torch.cuda.is_available())' 2>&1 || true
} | tee "$OUT/env.txt"

echo "== bench_model ${args[*]}"
set -o pipefail
MFOS_PYTHON="$PY" timeout 530 "$BUNDLE/bench_model" "${args[@]}" --json "$OUT/bench_model.json" \
    2>&1 | tee "$OUT/bench_model.txt"

# The goals, from the JSON.
"$PY" - "$OUT/bench_model.json" "$mode" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))
gpu = sys.argv[2] == "run"
print(f"\ndevice: {r['device']}")
for row in r["per_k"]:
    k, ours = row["k"], row["total_cached_ms"]
    torch = {t["amp"]: next(e for e in t["result"]["per_k"] if e["k"] == k) for t in r["torch"]}
    fp32 = torch.get("none", {}).get("per_query", {}).get("total_cached_ms")
    bf16 = torch.get("bf16", {}).get("per_query", {}).get("total_cached_ms")
    packed = row["packed"]["per_query_ms"] if row["packed"] else None
    line = f"K = {k}: ours {ours:.2f} ms per query"
    if fp32:
        line += f", torch fp32 {fp32:.2f} ms ({ours / fp32:.2f}x)"
    if bf16:
        line += f", torch bf16 {bf16:.2f} ms ({ours / bf16:.2f}x)"
    if packed:
        line += f"; packed 8: {packed:.2f} ms per query"
    print(line)
    if gpu:
        limit = {16: 5.0, 64: 12.0}.get(k)
        if limit:
            print(f"  goal <= {limit} ms: {'met' if ours <= limit else 'NOT met'}")
        if fp32:
            print(f"  goal <= 1.5x torch CUDA fp32: {'met' if ours <= 1.5 * fp32 else 'NOT met'}")
print(f"(dry run on {r['device'].split(' (')[0]}: the figures are not the GPU's)" if not gpu else "")
EOF
echo "wrote $OUT/bench_model.json $OUT/bench_model.txt $OUT/env.txt"
