#!/usr/bin/env bash
# End-to-end WebGPU tests in headless Chromium (Debian's Chromium, SwiftShader
# WebGPU, driven through playwright-core), on 127.0.0.1:
#  1. examples/webgpu_smoke.rs for wasm32: kernels and the tiny network against
#     the goldens (prints its JSON result; fails unless `ok` is true);
#  2. the web app web/ (scripts/web_build.sh): the demo pose against the native
#     `estimate` example, the box overlay on the canvas (screenshot in
#     out/web_app.png), the error texts for a malformed reference set, a
#     corrupt weights file and bad options, the options' round trip, and a
#     real photograph localized by SIFT keypoints in wasm against the native
#     pose (the shared ethiopian_head capture; scripts/webgpu/app_drive.mjs).
#
# Usage: bash scripts/webgpu_test.sh [--install-only]
# Env: WEBGPU_TEST_TIMEOUT (seconds a page step may take, default 300),
#      MFOS_NODE_DIR (playwright-core install, default ~/.cache/mfos/webgpu-node).
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi
TIMEOUT=${WEBGPU_TEST_TIMEOUT:-300}
NODE_DIR=${MFOS_NODE_DIR:-$HOME/.cache/mfos/webgpu-node}
PLAYWRIGHT_VERSION=1.64.1
export PATH="$HOME/.cargo/bin:$PATH"

# --- one-time installs (idempotent) -----------------------------------------
if ! command -v chromium >/dev/null; then
    echo "webgpu_test: installing chromium"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
    echo "webgpu_test: installing nodejs + npm"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq nodejs npm >/dev/null
fi
if [ ! -f "$NODE_DIR/node_modules/playwright-core/package.json" ] ||
    ! grep -q "\"version\": \"$PLAYWRIGHT_VERSION\"" "$NODE_DIR/node_modules/playwright-core/package.json"; then
    echo "webgpu_test: installing playwright-core $PLAYWRIGHT_VERSION into $NODE_DIR"
    mkdir -p "$NODE_DIR"
    npm install --prefix "$NODE_DIR" --no-audit --no-fund --silent "playwright-core@$PLAYWRIGHT_VERSION" >/dev/null
fi
if ! rustup target list --installed 2>/dev/null | grep -q wasm32-unknown-unknown; then
    rustup target add wasm32-unknown-unknown
fi
# wasm-bindgen at the Cargo.lock version, from the repository's pinned tool.
bash scripts/wasm_bindgen.sh --build-only
[ "${1:-}" = "--install-only" ] && exit 0

# --- build --------------------------------------------------------------------
echo "webgpu_test: building examples/webgpu_smoke.rs for wasm32 (release)"
cargo build -q --release --example webgpu_smoke --target wasm32-unknown-unknown
SITE=$(mktemp -d /tmp/mfos-webgpu.XXXXXX)
PROFILE=$(mktemp -d /tmp/mfos-chromium.XXXXXX)
SERVER_PID=""
cleanup() {
    if [ -n "$SERVER_PID" ]; then kill "$SERVER_PID" 2>/dev/null || true; fi
    rm -rf "$SITE" "$PROFILE"
}
trap cleanup EXIT
bash scripts/wasm_bindgen.sh --no-typescript --out-dir "$SITE" --out-name webgpu_smoke \
    "${CARGO_TARGET_DIR:-target}/wasm32-unknown-unknown/release/examples/webgpu_smoke.wasm"
cp scripts/webgpu/index.html "$SITE/"
cp tests/golden/tiny.safetensors tests/golden/tiny_io.safetensors "$SITE/"

# --- serve on loopback (a free port picked by the OS) ----------------------------
PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
python3 -m http.server "$PORT" --bind 127.0.0.1 --directory "$SITE" >"$SITE.http.log" 2>&1 &
SERVER_PID=$!
for _ in $(seq 50); do
    python3 -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$PORT/index.html')" 2>/dev/null && break
    sleep 0.1
done

# --- headless Chromium ------------------------------------------------------------
# WebGPU on SwiftShader (Vulkan on the CPU); the network flags keep Chromium off
# the (closed) network: without them it retries Google's hosts at every start.
# (playwright adds --headless.) --enable-unsafe-webgpu is the one that matters:
# without it requestAdapter() returns null ("No available adapters").
export CHROMIUM_FLAGS="--no-sandbox --enable-unsafe-webgpu --disable-gpu-sandbox --use-angle=swiftshader \
--disable-background-networking --disable-component-update --disable-sync --no-first-run --disable-quic \
${MFOS_CHROMIUM_FLAGS:-}"
export PLAYWRIGHT_CORE_DIR="$NODE_DIR/node_modules/playwright-core"
echo "webgpu_test: chromium $(chromium --version 2>/dev/null | awk '{print $2}'), page http://127.0.0.1:$PORT/ (bound ${TIMEOUT}s)"
start=$(date +%s)
set +e
timeout $((TIMEOUT + 60)) node scripts/webgpu/drive.mjs "http://127.0.0.1:$PORT/index.html" "$TIMEOUT" "$PROFILE"
rc=$?
set -e
echo "webgpu_test: browser part took $(($(date +%s) - start)) s, exit $rc"
rm -f "$SITE.http.log"
[ "$rc" = 0 ] || exit $rc

# --- the web app (web/) against the native estimate ------------------------------
# The JS API crate (web/) built into web/pkg, the repository root served (the app
# fetches ../demo/), the native `estimate` demo for the pose to compare with.
echo "webgpu_test: web app"
bash scripts/web_build.sh
mkdir -p out
cargo run -q --release --example estimate >out/estimate_demo.json 2>out/estimate_demo.log ||
    { cat out/estimate_demo.log; echo "webgpu_test: native estimate failed"; exit 1; }
# A real photograph for the page's keypoint check: the shared ethiopian_head
# capture imported at 512 px with every 4th frame held out, its first held-out
# frame estimated natively with the defaults (keypoints "auto": on for photos).
CAPTURE=../shared/data/captures/ethiopian_head
REAL_SPEC=""
if [ -d "$CAPTURE" ]; then
    rm -rf out/web_capture
    cargo run -q --release --example capture -- import "$CAPTURE" --out out/web_capture/refset.json \
        --max-side 512 --every 4 --bop out/web_capture/bop --no-figure >out/web_capture_import.log 2>&1 ||
        { cat out/web_capture_import.log; echo "webgpu_test: capture import failed"; exit 1; }
    # The query: the BOP test split's first frame, its K and box (bbox_obj).
    read -r QIMG QK QBOX < <(python3 - <<'PY2'
import json
d = "out/web_capture/bop/test/000001/"
cam, info = json.load(open(d + "scene_camera.json")), json.load(open(d + "scene_gt_info.json"))
i = min(cam, key=int)
k = cam[i]["cam_K"]
print(f"{d}rgb/{int(i):06d}.jpg", ",".join(map(str, [k[0], k[4], k[2], k[5]])), ",".join(map(str, info[i][0]["bbox_obj"])))
PY2
    )
    # No keypoint cache: the page extracts its keypoints, so the native time compared is an extraction too.
    cargo run -q --release --example estimate -- --weights demo/mfos_demo.safetensors --refs out/web_capture/refset.json \
        --image "$QIMG" --k "$QK" --box "$QBOX" --out out/web_capture/native.png --keypoint-cache off \
        >out/web_capture/native.json 2>out/web_capture/native.log ||
        { cat out/web_capture/native.log; echo "webgpu_test: native estimate of the capture failed"; exit 1; }
    # The spec the page reads, with the frame's ground-truth pose (BOP: mm) for its figure.
    python3 -c 'import json, sys; gt = json.load(open("out/web_capture/bop/test/000001/scene_gt.json"))
g = gt[min(gt, key=int)][0]
print(json.dumps({"refset": "out/web_capture/refset.json", "image": sys.argv[1],
    "K": [float(x) for x in sys.argv[2].split(",")], "box": [float(x) for x in sys.argv[3].split(",")],
    "gt": {"R": g["cam_R_m2c"], "t": [x / 1000 for x in g["cam_t_m2c"]]},
    "native": "out/web_capture/native.json", "nativeLog": "out/web_capture/native.log"}))' \
        "$QIMG" "$QK" "$QBOX" >out/web_capture/query.json
    REAL_SPEC=out/web_capture/query.json
elif [ -n "${CI:-}" ]; then
    echo "webgpu_test: $CAPTURE is missing (the real-photograph check needs the shared captures)"
    exit 1
else
    echo "webgpu_test: $CAPTURE absent: the page's real-photograph (keypoint) check is skipped"
fi
kill "$SERVER_PID" 2>/dev/null || true
python3 -m http.server "$PORT" --bind 127.0.0.1 --directory . >/dev/null 2>&1 &
SERVER_PID=$!
for _ in $(seq 50); do
    python3 -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$PORT/web/index.html')" 2>/dev/null && break
    sleep 0.1
done
rm -rf "$PROFILE" && mkdir -p "$PROFILE"
start=$(date +%s)
set +e
timeout $((3 * TIMEOUT)) node scripts/webgpu/app_drive.mjs "http://127.0.0.1:$PORT/web/index.html" "$TIMEOUT" \
    "$PROFILE" out/estimate_demo.json out/web_app.png $REAL_SPEC
rc=$?
set -e
echo "webgpu_test: web app part took $(($(date +%s) - start)) s, exit $rc"
exit $rc
