#!/usr/bin/env bash
# The real-capture evaluation (the real-photograph issue, item 1): the four
# shared captures of ../shared/data/captures/ imported with the project's own
# capture import (every 4th frame a held-out query, starting at the 3rd; the
# rest references), K = 16 references by FPS, query box = the projected box
# clipped to the image; network, nearest-ref baseline and oracle on each, and
# the copy task (train = the 16 FPS references, queries = the same frames).
# Writes OUT/<capture>/{held_out,copy}/{network,baseline,oracle}.json and
# OUT/captures.md (per capture and mean; weights_convert/capture_table.py).
# Usage: bash scripts/eval_captures.sh [OUT] [WEIGHTS] [OPTIONS_JSON]
#   (default out/captures, demo/mfos_demo.safetensors, and EstimatorOptions for the network
#   runs with keypoints off, the network alone: '{"keypoints": {"enabled": false}}'; give '{}'
#   for the library's defaults, which localize these photos by keypoints)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/captures}
WEIGHTS=${2:-demo/mfos_demo.safetensors}
NO_OPTIONS='{"keypoints": {"enabled": false}}'
OPTIONS=${3:-$NO_OPTIONS}
DATA=${MFOS_CAPTURES:-../shared/data/captures}
PY=${MFOS_PYTHON:-$HOME/.cache/mfos/venv/bin/python}
export LP_NUM_THREADS=${LP_NUM_THREADS:-2}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/xdg-runtime-$(id -u)}
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
cargo build -q --release --example capture --example evaluate
mkdir -p "$OUT"
for name in ethiopian_head milk tensorf_mydata beer_can; do
    for task in held_out copy; do
        dir="$OUT/$name/$task"
        rm -rf "$dir"
        mode=(--every 4 --bop "$dir/bop")
        [ "$task" = copy ] && mode+=(--copy-task 16)
        echo "== $name ($task): import"
        ./target/release/examples/capture import "$DATA/$name" --out "$dir/refset.json" --max-side 512 \
            "${mode[@]}" | grep -E "^(box|  |mask|cover|frames|time)" || true
        for method in network baseline oracle; do
            case $method in
                network) m=(--weights "$WEIGHTS" --options "$OPTIONS") ;;
                baseline) m=(--baseline nearest-ref) ;;
                oracle) m=(--oracle) ;;
            esac
            ./target/release/examples/evaluate "$dir/bop" --k 16 "${m[@]}" --json "$dir/$method.json" >/dev/null 2>"$dir/$method.log" ||
                { cat "$dir/$method.log"; exit 1; }
        done
    done
done
"$PY" weights_convert/capture_table.py "$OUT" | tee "$OUT/captures.md"
