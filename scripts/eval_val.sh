#!/usr/bin/env bash
# The validation comparison that chooses weights (demo/MODEL.md): validation
# data only, never the test sets or the four shared captures. For each
# weights file: the synthetic validation set (rich, 12 objects, 192 queries)
# with ground-truth boxes, with loose boxes (x0.7-1.5, shift 25 %) and 2
# `blend` re-crop rounds, and with ground-truth boxes moved by up to the
# training jitter (x0.9-1.1, shift 8 %); the photo-style validation set; and
# the validation capture (mold_gold_cape, 30 held-out frames). K = 16, the
# library's default options otherwise. Writes OUT/<tag>_<set>.json and prints
# one ADD(S)-0.1d / no-pose / median-rotation table (OUT/val.md).
# Usage: bash scripts/eval_val.sh OUT WEIGHTS... (a weights file's tag is its
#   file name without .safetensors; sets: $MFOS_VAL_SETS, default all five:
#   gt loose jit photo cape)
# Data: $MFOS_DATA (default ~/.cache/mfos/data): val, val_photo (README,
#   "Training") and real_val/mold_gold_cape/bop (scripts/real_captures.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:?output folder}
shift
[ $# -ge 1 ] || { echo "eval_val.sh: give at least one weights file" >&2; exit 2; }
D=${MFOS_DATA:-$HOME/.cache/mfos/data}
SETS=${MFOS_VAL_SETS:-gt loose jit photo cape}
export LP_NUM_THREADS=${LP_NUM_THREADS:-2}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/xdg-runtime-$(id -u)}
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
for w in "$@"; do [ -f "$w" ] || { echo "eval_val.sh: no weights file $w" >&2; exit 2; }; done
# One set's evaluate arguments (its data folder first) -> args.
set_args() {
    case $1 in
        gt) args=("$D/val") ;;
        loose) args=("$D/val" --jitter-box 0.7,1.5,0.25 --options '{"recrop_rounds": 2}') ;;
        jit) args=("$D/val" --jitter-box 0.9,1.1,0.08) ;;
        photo) args=("$D/val_photo") ;;
        # The network's own figure: keypoints (on by default for photos) would hide it.
        cape) args=("$D/real_val/mold_gold_cape/bop" --options '{"keypoints": {"enabled": false}}') ;;
        *) echo "eval_val.sh: unknown set $1 (gt loose jit photo cape)" >&2; exit 2 ;;
    esac
}
for s in $SETS; do
    set_args "$s"
    [ -d "${args[0]}" ] || { echo "eval_val.sh: set $s needs ${args[0]}" >&2; exit 2; }
done
cargo build -q --release --example evaluate
mkdir -p "$OUT"
tags=()
for w in "$@"; do
    tag=$(basename "$w" .safetensors)
    tags+=("$tag")
    for s in $SETS; do
        set_args "$s"
        echo "== $tag $s"
        ./target/release/examples/evaluate "${args[@]}" --weights "$w" --k 16 --json "$OUT/${tag}_$s.json" \
            | grep -E '^\| \*\*mean' || true
    done
done
python3 - "$OUT" $SETS -- "${tags[@]}" <<'EOF'
import json, sys
from pathlib import Path
out = Path(sys.argv[1]); i = sys.argv.index("--")
sets, tags = sys.argv[2:i], sys.argv[i + 1:]
rows = ["| weights | " + " | ".join(sets) + " |", "|---|" + "---:|" * len(sets)]
for tag in tags:
    cells = []
    for s in sets:
        m = json.loads((out / f"{tag}_{s}.json").read_text())["summary"]["mean"]
        cells.append(f"{m['add_01d']:.1f} % / {m['failures']} / {m['median_rotation_deg']:.2f} deg")
    rows.append(f"| {tag} | " + " | ".join(cells) + " |")
text = "ADD(S)-0.1d / no pose / median rotation, K = 16\n\n" + "\n".join(rows) + "\n"
(out / "val.md").write_text(text)
print(text)
EOF
