#!/usr/bin/env bash
# Where lavapipe spends a kernel's time, instruction by instruction (issue 23).
# This Mesa release build ignores GALLIVM_DEBUG=asm, so the JIT code is read
# out of the running process instead:
#   1. bench_kernels runs one case (fast or portable variant) for many reps;
#   2. once its timing loop runs, perf samples it (cpu-clock, every thread) and
#      gdb dumps every anonymous executable mapping (llvmpipe's JIT code);
#   3. scripts/lavapipe_profile.py maps the samples onto the dumped code,
#      disassembles the hottest function with objdump and counts what the
#      sampled instructions are (vector FMAs, scalar loads, lane inserts,
#      gathers, branches...).
# Usage: bash scripts/lavapipe_profile.sh CASE [--fast-only] [OUT_DIR]
#   CASE: a bench_kernels --only substring, e.g. matmul_bias_3136x768x768,
#   attention, or "peak" for the arithmetic ceiling alone.
# Needs: perf, gdb, objdump; a release build of examples/bench_kernels.
set -euo pipefail
cd "$(dirname "$0")/.."
CASE=${1:?usage: lavapipe_profile.sh CASE [--fast-only] [OUT_DIR]}
shift
FAST=""
if [ "${1:-}" = "--fast-only" ]; then FAST=--fast-only; shift; fi
OUT=${1:-out/lavapipe_profile/$CASE${FAST:+_fast}}
mkdir -p "$OUT"
BIN=target/release/examples/bench_kernels
cargo build -q --release --example bench_kernels
export LP_NUM_THREADS=${LP_NUM_THREADS:-2}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp/xdg-runtime-$(id -u)}
mkdir -p "$XDG_RUNTIME_DIR"

ONLY=$CASE CEILING_REPS=3
# The ceiling runs before any case: for "peak" it is the one profiled.
[ "$CASE" = peak ] && ONLY=no-such-case CEILING_REPS=400
"$BIN" --no-torch $FAST --only "$ONLY" --reps 400 --ceiling-reps $CEILING_REPS >"$OUT/bench.txt" 2>&1 &
PID=$!
trap 'kill $PID 2>/dev/null || true' EXIT
# Wait for the phase to profile: the ceiling runs first (about 10 s), then the case.
if [ "$CASE" = peak ]; then
    sleep 1
else
    until grep -q "arithmetic ceiling" "$OUT/bench.txt"; do
        kill -0 $PID 2>/dev/null || { cat "$OUT/bench.txt"; exit 1; }
        sleep 0.5
    done
    sleep 4 # warm-up rep: pipelines compiled, JIT code in place
fi
# Dump the JIT code (anonymous r-x mappings) while the kernel is running.
gdb -p $PID -batch -q -ex "python
import gdb, re
out = '$OUT'
n = 0
with open('/proc/$PID/maps') as f:
    for line in f:
        parts = line.split()
        lo, hi = (int(v, 16) for v in parts[0].split('-'))
        if 'x' in parts[1] and len(parts) < 6 and hi - lo < (64 << 20):
            data = gdb.selected_inferior().read_memory(lo, hi - lo)
            open('%s/jit_%x.bin' % (out, lo), 'wb').write(bytes(data))
            n += 1
print('dumped', n, 'anonymous executable mappings')
" >"$OUT/gdb.txt" 2>&1
perf record -q -F 2000 -p $PID -o "$OUT/perf.data" -- sleep 8 2>/dev/null
kill $PID 2>/dev/null || true
perf script -i "$OUT/perf.data" -F tid,ip,dso >"$OUT/samples.txt" 2>/dev/null
python3 scripts/lavapipe_profile.py "$OUT" | tee "$OUT/report.txt"
