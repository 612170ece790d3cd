#!/usr/bin/env python3
"""Maps perf samples onto llvmpipe's dumped JIT code (scripts/lavapipe_profile.sh).

Prints where the samples fall (JIT code vs Mesa/LLVM/libc), then, for the JIT
function holding most samples, the instruction mix of its hot range weighted by
samples and counted statically, and the hottest instructions. Standard library
only, plus objdump.
"""
import collections
import glob
import os
import re
import subprocess
import sys

out = sys.argv[1]
regions = []  # (lo, hi, path)
for path in glob.glob(os.path.join(out, "jit_*.bin")):
    lo = int(re.search(r"jit_([0-9a-f]+)\.bin", path).group(1), 16)
    regions.append((lo, lo + os.path.getsize(path), path))
regions.sort()

jit = collections.Counter()  # ip -> samples
where = collections.Counter()  # dso -> samples
total = 0
for line in open(os.path.join(out, "samples.txt")):
    parts = line.split()
    if len(parts) < 3:
        continue
    ip, dso = int(parts[1], 16), parts[2].strip("()")
    total += 1
    if any(lo <= ip < hi for lo, hi, _ in regions):
        jit[ip] += 1
        where["JIT code (llvmpipe shaders)"] += 1
    else:
        where[os.path.basename(dso)] += 1
if total == 0:
    sys.exit("no samples")
print(f"{total} samples")
for dso, n in where.most_common(8):
    print(f"  {100.0 * n / total:5.1f} %  {dso}")
if not jit:
    sys.exit("no samples in the dumped JIT code")


def category(mn, ops):
    mem = "(" in ops or "PTR" in ops
    if mn.startswith(("vfmadd", "vfmsub", "vfnmadd", "vfnmsub")):
        return "FMA (vector)" if "ymm" in ops or "xmm" in ops and mn.endswith("ps") else "FMA (scalar)"
    if mn.startswith(("vgather", "vpgather")):
        return "gather"
    if mn in ("vinsertps", "vpinsrd", "vpinsrq", "vpinsrw", "vpinsrb") or (mn in ("vmovss", "vmovd") and mem and not ops.split(",")[-1].strip().startswith(("DWORD", "0x"))):
        return "lane insert / scalar load"
    if mn.startswith(("vextract", "vpextr")) or mn in ("vmovd", "vmovq") and not mem:
        return "lane extract"
    if mn.startswith(("vbroadcast", "vpbroadcast")):
        return "broadcast"
    if mn.startswith(("vmaskmov", "vpmaskmov", "vblendv", "vpblendv")):
        return "masked move / blend"
    if mn.startswith(("vperm", "vshuf", "vpshuf", "vunpck", "vpunpck", "vinsertf128", "vinserti128", "vpalignr")):
        return "shuffle"
    if mn.startswith(("vmul", "vadd", "vsub", "vmax", "vmin", "vdiv")) and mn.endswith("ps"):
        return "vector float arith"
    if mn.startswith(("vcmp", "vpcmp", "vpand", "vpor", "vpxor", "vand", "vor", "vxor", "vptest", "vtestps", "vmovmskps", "vpmovmskb")):
        return "vector compare / mask"
    if mn.startswith(("vpadd", "vpsub", "vpmul", "vpsll", "vpsrl", "vpsra", "vpmin", "vpmax")):
        return "vector integer (addresses)"
    if mn.startswith("vmov") or mn.startswith("mov"):
        return ("load/store " if mem else "register move ") + ("(vector)" if mn.startswith("v") else "(scalar)")
    if mn.startswith("j") or mn in ("call", "ret"):
        return "branch / call"
    if mn in ("cmp", "test", "add", "sub", "lea", "inc", "dec", "imul", "shl", "shr", "sar", "and", "or", "xor", "cmov", "setb") or mn.startswith(("cmov", "set")):
        return "scalar integer"
    return "other"


# The hottest region; disassemble it once.
by_region = collections.Counter()
for ip, n in jit.items():
    for lo, hi, path in regions:
        if lo <= ip < hi:
            by_region[(lo, hi, path)] += n
(lo, hi, path), nreg = by_region.most_common(1)[0]
dis = subprocess.run(
    ["objdump", "-D", "-b", "binary", "-m", "i386:x86-64", "-M", "intel", f"--adjust-vma={lo:#x}", path],
    capture_output=True, text=True, check=True).stdout
insns = []  # (addr, mnemonic, operands, text)
for line in dis.splitlines():
    # "addr:<TAB>bytes<TAB>mnemonic operands"; long encodings continue on a
    # line with no third field.
    fields = line.split("\t")
    m = re.match(r"\s*([0-9a-f]+):$", fields[0])
    if m and len(fields) >= 3 and fields[2].strip():
        text = fields[2].strip()
        mn, _, ops = text.partition(" ")
        insns.append((int(m.group(1), 16), mn, ops.strip(), text))
addrs = [a for a, *_ in insns]

# Hot range: the smallest address window holding 90 % of the region's samples.
ips = sorted(ip for ip in jit if lo <= ip < hi for _ in range(jit[ip]))
need = int(0.9 * len(ips))
best = (ips[-1] - ips[0], 0)
for i in range(len(ips) - need + 1):
    w = ips[i + need - 1] - ips[i]
    if w < best[0]:
        best = (w, i)
h_lo, h_hi = ips[best[1]], ips[best[1] + need - 1]
hot = [x for x in insns if h_lo <= x[0] <= h_hi]
print(f"\nhottest JIT mapping {lo:#x}: {100.0 * nreg / total:.1f} % of all samples; "
      f"90 % of them fall in {h_hi - h_lo} bytes, {len(hot)} instructions")

weighted, static = collections.Counter(), collections.Counter()
for a, mn, ops, _ in hot:
    c = category(mn, ops)
    static[c] += 1
    # cpu-clock samples skid onto the next instruction: count both owners.
    weighted[c] += jit.get(a, 0)
wsum = sum(weighted.values()) or 1
print(f"\n{'instruction kind':<32}{'static count':>13}{'% of static':>12}{'% of samples':>14}")
for c, n in static.most_common():
    print(f"{c:<32}{n:>13}{100.0 * n / len(hot):>11.1f} %{100.0 * weighted[c] / wsum:>12.1f} %")
fma = [x for x in hot if category(x[1], x[2]) == "FMA (vector)"]
ymm = sum(1 for x in fma if "ymm" in x[2])
# llvmpipe lowers ffma to fmul + fadd: count those as the arithmetic too.
muls = sum(1 for x in hot if x[1] in ("vmulps", "vmulss"))
adds = sum(1 for x in hot if x[1] in ("vaddps", "vaddss", "vsubps", "vsubss"))
useful = len(fma) + min(muls, adds)
print(f"\nin the hot range: {len(fma)} fused FMAs ({ymm} on 8-lane ymm), {muls} vmul and {adds} vadd/vsub; "
      f"instructions per multiply-add: {len(hot) / max(useful, 1):.1f} "
      f"(the arithmetic alone would be {2 if not fma else 1})")

# Basic blocks of the hot range (split after branches and at branch targets).
# A block that writes one 32-bit lane of a stack copy of a vector
# (mov DWORD PTR [rsp+reg*4+disp]) is one lane of llvmpipe's per-lane loop for
# a load whose address differs across lanes: bounds check, scalar load, then
# vector -> stack, one dword store, stack -> vector (a store-forwarding stall).
# A sample on a block's closing jump is charged to that block (skid).
targets = set()
for a, mn, ops, _ in hot:
    if mn.startswith("j"):
        m = re.match(r"0x([0-9a-f]+)", ops)
        if m:
            targets.add(int(m.group(1), 16))
blocks, cur = [], []
for x in hot:
    if cur and x[0] in targets:
        blocks.append(cur)
        cur = []
    cur.append(x)
    if x[1].startswith("j") or x[1] == "ret":
        blocks.append(cur)
        cur = []
if cur:
    blocks.append(cur)
lane_re = re.compile(r"DWORD PTR \[rsp\+r[a-z0-9]+\*4")
lane_blocks = [b for b in blocks if any(lane_re.search(o) and o.startswith("DWORD") for _, mn, o, _ in b if mn == "mov")]
lane_samples = sum(jit.get(a, 0) for b in lane_blocks for a, *_ in b)
print(f"\nper-lane load blocks (scalar load + lane insert through the stack): {len(lane_blocks)} of "
      f"{len(blocks)} blocks, {sum(len(b) for b in lane_blocks)} of {len(hot)} instructions, "
      f"{100.0 * lane_samples / wsum:.1f} % of the hot range's samples")
arith = sum(jit.get(a, 0) for a, mn, *_ in hot if mn in ("vmulps", "vaddps", "vsubps") or mn.startswith("vfmadd"))
print(f"samples on vector mul/add/FMA instructions themselves: {100.0 * arith / wsum:.1f} %")

print("\nhottest 25 instructions (samples, address, instruction):")
for ip, n in sorted(((ip, n) for ip, n in jit.items() if lo <= ip < hi), key=lambda t: -t[1])[:25]:
    text = next((t for a, _, _, t in insns if a == ip), "?")
    print(f"{n:6d}  {ip:#x}  {text}")

with open(os.path.join(out, "hot_range.s"), "w") as f:
    for a, mn, ops, t in hot:
        f.write(f"{jit.get(a, 0):6d}  {a:#x}  {t}\n")
print(f"\nannotated hot range: {os.path.join(out, 'hot_range.s')}")
