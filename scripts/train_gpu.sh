#!/usr/bin/env bash
# One bounded GPU training run that needs nothing from the network (the device
# machines have PyTorch + CUDA but no package registry, maybe no OpenCV).
#
#   bash scripts/train_gpu.sh OUT [MINUTES] [INIT]
#
# OUT      output folder: data/, run/ (last.pt, best.pt, best_f16.safetensors,
#          log.jsonl, curve.png if matplotlib is there) and train.log
# MINUTES  training wall time (default 8; data generation adds ~30 s)
# INIT     optional train.py state to fine-tune (e.g. a copy of the CPU run's
#          best.pt); without it the run starts from scratch with the full curriculum
#
# Needs the synth binary built here and carried along:
#   cargo build --release --example synth      # -> target/release/examples/synth
# and from the device tool: carry ["target/release/examples/synth", INIT].
# Data: 16 shards x 60 objects x 48 views rendered in parallel as rgb.npy
# (no image decoder needed), validation = the CPU run's val set (seed 200).
# Rehearse on a CPU machine: DEVICE=cpu SHARDS=2 OBJECTS=4 WORKERS=1 BATCH=2 bash scripts/train_gpu.sh /tmp/g 0.3
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:?usage: train_gpu.sh OUT [MINUTES] [INIT]}
MINUTES=${2:-8}
INIT=${3:-}
SYNTH=${SYNTH:-target/release/examples/synth}
PY=${PYTHON:-python3}
SHARDS=${SHARDS:-16}
[ -x "$SYNTH" ] || { echo "train_gpu: $SYNTH missing (cargo build --release --example synth, then carry it)"; exit 2; }
mkdir -p "$OUT/data"
echo "== data: $SHARDS shards in parallel ($(nproc) cores)"
t0=$(date +%s)
for i in $(seq 0 $((SHARDS - 1))); do
    "$SYNTH" --style rich --npy --out "$OUT/data/train_$i" --seed $((1000 + i)) --objects "${OBJECTS:-60}" --views 48 \
        --refs 48 --size 128 --min-fill 0.45 --max-fill 0.85 --quiet &
done
"$SYNTH" --style rich --npy --out "$OUT/data/val" --seed 200 --objects 12 --views 80 --refs 64 --size 128 \
    --min-fill 0.45 --max-fill 0.85 --quiet &
wait
echo "data in $(( $(date +%s) - t0 )) s"
"$PY" -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else '')"

EXTRA=()
if [ -n "$INIT" ]; then
    # Fine-tuning a model that already knows the copy task: skip the K = 2-4 stages.
    EXTRA=(--init "$INIT" --lr 3e-4 --warmup 100 --stages '[[0, 8, 4, 0.05, 0.4], [0.3, 12, 4, 0, 0.3], [0.6, 16, 4, 0, 0.1]]')
else
    EXTRA=(--lr 1e-3 --warmup 300)
fi
echo "== training for $MINUTES min"
"$PY" weights_convert/train.py --data "$OUT"/data/train_* --val "$OUT/data/val" --run "$OUT/run" \
    --model "${MODEL:-demo}" --device "${DEVICE:-cuda}" --batch "${BATCH:-16}" --workers "${WORKERS:-12}" --threads 4 \
    --steps 1000000 --max-minutes "$MINUTES" --schedule-by-time --val-every "${VAL_EVERY:-1000}" \
    --save-every 500 --log-every 100 --no-progress "${EXTRA[@]}" 2>&1 | tee "$OUT/train.log"
ls -la "$OUT/run"
