#!/usr/bin/env bash
# Real captures from public repositories as MFOS training views (the
# real-photograph issue, item 2a): each through the project's own capture
# import (undistort, 512 px, the box from COLMAP points, triangulation or
# masks) into a BOP folder that train.py reads (`--data DIR/bop*25` weights a
# capture 25 times). None of them is one of the four shared evaluation
# captures. demo/MODEL.md lists repository, commit and licence of each (most
# have no licence: all rights reserved; fox / office_chair are NVIDIA
# non-commercial): use them for research training only, never redistribute.
#
# SRC holds clones at the commits below (paths inside SRC mirror each repo):
#   computer_mouse  Myhan1023/mouse-3d-reconstruction @ 7b95efcf8568f983cdafcc0cbf6127bd73c5dbe4
#   office_chair    Muhammad-Bin-Tariq/MESH360        @ c84a12f1c9e12dcdde0ebc37a23f3cbf1b037b3b
#   cat_plush       J-Aurora052/cattoy                @ 17c026d226c2e373a22e3f1fc624055307400ea3
#   juice_box       Scodive/Data                      @ 4495a8acc3893532bf724c6b2b9945cb5beb9ae1
#   fox             NVlabs/instant-ngp                @ abe236ee00cf90cfca6e36e65c00435d5b21f50a
#   figurine_dark   5697526/NeRF-TensoRF              @ a0b42d4b70c0a595748106c58cd2d8d0915b2bed
#   mold_gold_cape  vork/moldGoldCape                 @ c7ef1f0f2a7c2ec5ea7fa3fb43a01ed56fc5216b  (validation only)
# Usage: bash scripts/real_captures.sh SRC [OUT] [VAL]
#   OUT: training views (default ~/.cache/mfos/data/real_train); VAL: the validation capture
#   as the evaluation imports captures, every 4th frame from the 3rd a query (default
#   ~/.cache/mfos/data/real_val; model selection and tau_min in demo/MODEL.md use it)
set -euo pipefail
cd "$(dirname "$0")/.."
SRC=$(realpath "${1:?folder of the clones}")
OUT=${2:-$HOME/.cache/mfos/data/real_train}
VAL=${3:-$HOME/.cache/mfos/data/real_val}
STAGE="$OUT/.stage"
PY=${MFOS_PYTHON:-$HOME/.cache/mfos/venv/bin/python}
cargo build -q --release --example capture
rm -rf "$STAGE" && mkdir -p "$STAGE"

# Each capture's images and poses in a layout the import detects.
stage() { mkdir -p "$STAGE/$1"; }
link() { mkdir -p "$(dirname "$STAGE/$2")"; ln -s "$SRC/$1" "$STAGE/$2"; }
stage computer_mouse; link computer_mouse/images computer_mouse/images; link computer_mouse/sparse/0 computer_mouse/sparse/0
stage office_chair; link office_chair/main/data/videos/images office_chair/images; link office_chair/colmap_sparse/0 office_chair/sparse/0
stage cat_plush; link cat_plush/data/images cat_plush/images; link cat_plush/data/sparse cat_plush/sparse/0
stage juice_box; link juice_box/images juice_box/images; cp "$SRC/juice_box/poses_bounds.npy" "$STAGE/juice_box/"
stage figurine_dark; link figurine_dark/TensoRF/data/images figurine_dark/images
cp "$SRC/figurine_dark/TensoRF/data/transforms.json" "$STAGE/figurine_dark/"
stage mold_gold_cape; link mold_gold_cape/images mold_gold_cape/images; link mold_gold_cape/masks mold_gold_cape/masks
cp "$SRC/mold_gold_cape/poses_bounds.npy" "$STAGE/mold_gold_cape/"
# The fox's transforms.json lists 17 frames whose images the repository does not have: keep the others.
stage fox; link fox/data/nerf/fox/images fox/images
"$PY" - "$SRC/fox/data/nerf/fox" "$STAGE/fox/transforms.json" <<'EOF'
import json, sys
from pathlib import Path
src = Path(sys.argv[1])
d = json.loads((src / "transforms.json").read_text())
d["frames"] = [f for f in d["frames"] if (src / f["file_path"]).exists()]
Path(sys.argv[2]).write_text(json.dumps(d, indent=1))
print(f"fox: {len(d['frames'])} frames with images")
EOF

for name in computer_mouse office_chair cat_plush juice_box fox figurine_dark mold_gold_cape; do
    echo "== $name"
    rm -rf "${OUT:?}/$name"
    ./target/release/examples/capture import "$STAGE/$name" --out "$OUT/$name/refset.json" --max-side 512 \
        --every 2 --bop "$OUT/$name/bop" | grep -E "^(capture|frames|box|mask|cover|time)"
done
echo "== mold_gold_cape (validation split)"
rm -rf "${VAL:?}/mold_gold_cape"
./target/release/examples/capture import "$STAGE/mold_gold_cape" --out "$VAL/mold_gold_cape/refset.json" \
    --max-side 512 --every 4 --offset 2 --bop "$VAL/mold_gold_cape/bop" --no-figure | grep -E "^(frames|box|time)"
echo "check the boxes by eye: $OUT/*/refset_box.png"
