#!/usr/bin/env bash
# The pretraining ablation (the real-photograph issue, item 3; the paper's
# "without CroCo" row, small): two runs of the demo model from scratch with the
# same wall-clock budget, on the same data, validated on the same unseen objects.
#   A (pretrained): cross-view completion for a share of the budget
#       (weights_convert/pretrain.py: view pairs of the training objects +
#       homography-warped real photos), then the MFOS training for the rest,
#       starting from A's encoder and decoder;
#   B (no pretraining): the MFOS training for the whole budget.
# Both MFOS runs use train.py's default curriculum and learning rate, scheduled
# by time, so the only difference is how the first minutes are spent. A and B
# run at the same time, one thread each (a 2-core machine), so both see the
# same machine load for the same wall-clock budget.
# Writes RUN/{xvc,a,b}/ (logs, curves, weights) and RUN/ablation.json.
# Usage: bash scripts/ablation_pretrain.sh TRAIN_DATA VAL_DATA [RUN] [MINUTES] [PRE_SHARE]
#   TRAIN_DATA, VAL_DATA: synth BOP folders (see weights_convert/train.py's header)
#   defaults: RUN ~/.cache/mfos/train/ablation, MINUTES 12 per arm, PRE_SHARE 0.5
set -euo pipefail
cd "$(dirname "$0")/.."
TRAIN=${1:?training data folder}
VAL=${2:?validation folder}
RUN=${3:-$HOME/.cache/mfos/train/ablation}
MIN=${4:-12}
SHARE=${5:-0.5}
PY=${MFOS_PYTHON:-$HOME/.cache/mfos/venv/bin/python}
PHOTOS=${MFOS_SHARED_DATA:-../shared/data}
IMG=${MFOS_ABLATION_IMG:-64}
PRE=$("$PY" -c "print(round($MIN * $SHARE, 2))")
FT=$("$PY" -c "print(round($MIN * (1 - $SHARE), 2))")
mkdir -p "$RUN"
rm -rf "$RUN/xvc" "$RUN/a" "$RUN/b"
common=(--data "$TRAIN" --val "$VAL" --model demo --img-size "$IMG" --steps 100000 --schedule-by-time
        --warmup 150 --val-every 100000 --no-progress --seed 0 --threads 1)
echo "== B: MFOS training from scratch, $MIN min (in the background)"
OMP_NUM_THREADS=1 "$PY" weights_convert/train.py "${common[@]}" --run "$RUN/b" --max-minutes "$MIN" >"$RUN/b.log" 2>&1 &
b_pid=$!
echo "== A: cross-view completion, $PRE min"
OMP_NUM_THREADS=1 "$PY" weights_convert/pretrain.py --data "$TRAIN" --photos "$PHOTOS" --run "$RUN/xvc" --model demo \
    --img-size "$IMG" --max-minutes "$PRE" --schedule-by-time --steps 100000 --val-every 200 --threads 1 | tail -3
echo "== A: MFOS training from it, $FT min"
OMP_NUM_THREADS=1 "$PY" weights_convert/train.py "${common[@]}" --run "$RUN/a" --init "$RUN/xvc/last.pt" \
    --max-minutes "$FT" >"$RUN/a.log" 2>&1
wait "$b_pid"
for f in "$RUN/a.log" "$RUN/b.log"; do tail -n 2 "$f"; done
"$PY" - "$RUN" <<'EOF'
import json, sys
from pathlib import Path
run = Path(sys.argv[1])
def last_val(d):
    rows = [json.loads(x) for x in (run / d / "log.jsonl").read_text().splitlines() if x.strip()]
    v = [r for r in rows if "val_rot_med" in r][-1]
    return {k: v[k] for k in ("val_coord_err", "val_rot_med", "val_trans_med", "val_acc10", "base_rot_med")} | {"mfos_steps": v["step"]}
xvc = [json.loads(x) for x in (run / "xvc" / "log.jsonl").read_text().splitlines() if x.strip()]
xv = [r for r in xvc if "val_loss" in r]
out = {"a_pretrained": last_val("a") | {"xvc_steps": xv[-1]["step"], "xvc_val_loss": [xv[0]["val_loss"], xv[-1]["val_loss"]]},
       "b_scratch": last_val("b")}
(run / "ablation.json").write_text(json.dumps(out, indent=1))
print(json.dumps(out, indent=1))
EOF
