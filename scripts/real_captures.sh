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
#   ultraman_figure Caesar-xxx/NERF                   @ 83a215123e375ab72eb3d2e5c0243e116bdfe74c
#   coke_can        akristoffersen/Scene2Mesh         @ bb684d598e92d051d3b771bd2114a0c6ff7f5115
#   wooden_bird     Michael-Yi-Rong/NeRF-Pytorch      @ fb41dff28cbc4eef1683e3dff3cd2e46bcde800e
#   gum_pack        akristoffersen/Scene2Mesh         @ bb684d598e92d051d3b771bd2114a0c6ff7f5115  (real_scene_data/gum)
#   potted_plant    lvllvl/NeRF                       @ 3b6aec04f821cc5686fc40174aebfed7d182fcb9
#   codenames_tray  RugvedMavidipalli/hardtopointout  @ df039474d3f92f6e53c54b776168fa8196a373a7
#   fake_plant_hs   DragonPG2000/nerfstudio           @ 3ff0342cde2a58304215cc35af98d00a97043f30
#   mold_gold_cape  vork/moldGoldCape                 @ c7ef1f0f2a7c2ec5ea7fa3fb43a01ed56fc5216b  (validation only)
#   blowtorch       vork/blowtorch_photogrammetry     @ 8d2ec815831081449f18159a306c7a2d43a4f7ec
#   fruit           tusharparimi/fruit-NeRF           @ 236cb0105d687745f7a13f454679346a64ac47d6
#   sticker_bottle  samddrell/Real-to-Sim-Object-Scanning-Pipeline @ 7c6d5b07f0e1088096e59f6dadd17dd65bf6f135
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

stage ultraman_figure; link ultraman_figure/custom_data/images ultraman_figure/images
cp "$SRC/ultraman_figure/custom_data/transforms.json" "$STAGE/ultraman_figure/"
# The coke can's transforms name its frames ./train/...: the same file pointing at images/.
stage coke_can; link coke_can/real_scene_data/coke/train coke_can/images
sed 's|"./train/|"./images/|' "$SRC/coke_can/real_scene_data/coke/transforms_train.json" > "$STAGE/coke_can/transforms.json"
stage wooden_bird; link wooden_bird/images wooden_bird/images; link wooden_bird/sparse/0 wooden_bird/sparse/0

# gum_pack: transforms name frames ./train/...: the same file pointing at images/
stage gum_pack; link gum_pack/real_scene_data/gum/train gum_pack/images
sed 's|"./train/|"./images/|' "$SRC/gum_pack/real_scene_data/gum/transforms_train.json" > "$STAGE/gum_pack/transforms.json"
# codenames_tray: root transforms.json names ./data/myimages/N.jpg
stage codenames_tray; link codenames_tray/data/myimages codenames_tray/images
sed 's|"./data/myimages/|"./images/|' "$SRC/codenames_tray/transforms.json" > "$STAGE/codenames_tray/transforms.json"
# fake_plant_hs: c2w rotations are scaled by 0.2103: make them rotations
stage fake_plant_hs; link fake_plant_hs/images fake_plant_hs/images
"$PY" - "$SRC/fake_plant_hs/transforms.json" "$STAGE/fake_plant_hs/transforms.json" <<'EOF'
import json, math, sys
d = json.load(open(sys.argv[1]))
for f in d["frames"]:
    m = f["transform_matrix"]
    for c in range(3):
        s = math.sqrt(sum(m[r][c] ** 2 for r in range(3)))
        for r in range(3):
            m[r][c] /= s
    f.pop("hyperspectral_file_path", None)
json.dump(d, open(sys.argv[2], "w"), indent=1)
EOF
# potted_plant: images.bin is not in the repo; transforms.json holds OpenCV-axes c2w
# ([R^T | -R^T t], equal to sparse/0/frames.txt): invert to a COLMAP text model.
stage potted_plant; link potted_plant/data/raw potted_plant/images; mkdir -p "$STAGE/potted_plant/sparse/0"
cp "$SRC/potted_plant/data/colmap_output/sparse/0/cameras.txt" "$STAGE/potted_plant/sparse/0/"
: > "$STAGE/potted_plant/sparse/0/points3D.txt"
"$PY" - "$SRC/potted_plant/data/colmap_output/transforms.json" "$STAGE/potted_plant/sparse/0/images.txt" <<'EOF'
import json, math, os, sys
d = json.load(open(sys.argv[1]))
def quat(R):
    t = R[0][0] + R[1][1] + R[2][2]
    if t > 0:
        s = math.sqrt(t + 1) * 2
        return [0.25 * s, (R[2][1] - R[1][2]) / s, (R[0][2] - R[2][0]) / s, (R[1][0] - R[0][1]) / s]
    i = max(range(3), key=lambda k: R[k][k]); j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1 + R[i][i] - R[j][j] - R[k][k]) * 2
    q = [0.0] * 4
    q[0] = (R[k][j] - R[j][k]) / s; q[1 + i] = 0.25 * s
    q[1 + j] = (R[j][i] + R[i][j]) / s; q[1 + k] = (R[k][i] + R[i][k]) / s
    return q
with open(sys.argv[2], "w") as o:
    for n, f in enumerate(d["frames"], 1):
        m = f["transform_matrix"]
        R = [[m[j][i] for j in range(3)] for i in range(3)]          # world -> camera
        t = [-sum(R[i][k] * m[k][3] for k in range(3)) for i in range(3)]
        q = quat(R); q = [-a for a in q] if q[0] < 0 else q
        o.write("%d %r %r %r %r %r %r %r 1 %s\n\n" % (n, *q, *t, os.path.basename(f["file_path"])))
EOF

# --- second batch (captures_import2) ---
# blowtorch: poses_bounds.npy has a row per image of masks/ (sorted names), the snapshot
# only 67 of the 122 images: keep the rows whose image is there.
stage blowtorch; link blowtorch/images blowtorch/images; link blowtorch/masks blowtorch/masks
"$PY" - "$SRC/blowtorch" "$STAGE/blowtorch/poses_bounds.npy" <<'EOF'
import sys
from pathlib import Path
import numpy as np
src = Path(sys.argv[1])
pb = np.load(src / "poses_bounds.npy")
names = sorted(p.name for p in (src / "masks").iterdir())
assert len(names) == len(pb), (len(names), len(pb))
keep = [i for i, n in enumerate(names) if (src / "images" / n).exists()]
np.save(sys.argv[2], pb[keep])
print(f"blowtorch: {len(keep)} of {len(pb)} poses with images")
EOF
# fruit: transforms.json names ./newfruit_small/...: the same file pointing at images/
stage fruit; link fruit/newfruit_small fruit/images
sed 's|"./newfruit_small/|"./images/|' "$SRC/fruit/transforms.json" > "$STAGE/fruit/transforms.json"
# sticker_bottle: transforms.json names ./images/X.jpg, the images lie in images/, images/train/ and images/val/
stage sticker_bottle; mkdir -p "$STAGE/sticker_bottle/images"
for f in "$SRC"/sticker_bottle/data/bottle01/images/{,train/,val/}*.jpg; do ln -s "$f" "$STAGE/sticker_bottle/images/"; done
cp "$SRC/sticker_bottle/data/bottle01/transforms.json" "$STAGE/sticker_bottle/"

# Boxes fitted by eye where the automatic one is wrong (centre, size, rotation
# in degrees; checked on refset_box.png): the ultraman's cut off the head, the
# coke can's and the gum pack's were tilted, the potted plant's loose, the fake
# plant's covered the turntable and its marker cubes.
declare -A BOX=(
    [ultraman_figure]=-0.041786,0.093207,0.2,0.62,1.3,3.0,0,0,116
    [coke_can]=1.0176,0.2475,1.387,0.6,0.6,0.98,-11.66,31.82,0
    [gum_pack]=0.0639,0.2533,-0.2914,1.7,1.6,2.8,-10.89,7.06,0
    [potted_plant]=-0.0206,0.5858,1.1496,1.55,1.3,2.1,-151.802109,-2.360018,-167.092828
    [fake_plant_hs]=0.01,0.03,0.07,0.8,0.8,0.95,0,0,0
    # second batch: fitted to a colour / mask vote hull and checked on refset_box.png (the
    # blowtorch's auto hull carved its handle off, the fruit's and the bottle's covered the table)
    [blowtorch]=0.0919,1.6393,1.9765,1.4087,0.5844,1.1052,-128.9918,-18.9644,-175.8169
    [fruit]=-0.0688,-0.0359,0.9268,2.4860,1.7053,1.2180,0,0,150
    [sticker_bottle]=-0.0125,0.006,0.0,0.62,0.62,1.95,0,0,136.5
)
for name in computer_mouse office_chair cat_plush juice_box fox figurine_dark ultraman_figure coke_can wooden_bird \
    gum_pack potted_plant codenames_tray fake_plant_hs mold_gold_cape blowtorch fruit sticker_bottle; do
    echo "== $name"
    rm -rf "${OUT:?}/$name"
    box=(); [ -n "${BOX[$name]:-}" ] && box=(--box "${BOX[$name]}")
    ./target/release/examples/capture import "$STAGE/$name" --out "$OUT/$name/refset.json" --max-side 512 \
        --every 2 --bop "$OUT/$name/bop" "${box[@]}" | grep -E "^(capture|frames|box|mask|cover|time)"
done
echo "== mold_gold_cape (validation split)"
rm -rf "${VAL:?}/mold_gold_cape"
./target/release/examples/capture import "$STAGE/mold_gold_cape" --out "$VAL/mold_gold_cape/refset.json" \
    --max-side 512 --every 4 --offset 2 --bop "$VAL/mold_gold_cape/bop" --no-figure | grep -E "^(frames|box|time)"
echo "check the boxes by eye: $OUT/*/refset_box.png"
