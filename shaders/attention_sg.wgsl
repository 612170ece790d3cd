// Fused multi-head attention with online softmax (fast, subgroups).
// Same contract and strided vec4 layout as attention.wgsl (see its header).
// Tiling: one workgroup = one subgroup of SG >= 8 lanes (specialized to the
// adapter's fixed subgroup size); lane l owns query wg.x*SG + l of one
// (batch, head), with q and the output accumulator in registers (HD/4 vec4 each).
// Keys are taken 8 at a time: lane l loads key and value k0 + l%8, and every lane
// reads key/value j from lane j with a constant-lane subgroupBroadcast. So each
// key/value element is loaded once per SG queries, with no shared memory and no
// barrier. The head dimension is unrolled by hand over 16 vec4 slots (slots
// d >= HD/4 are constant-folded away) and only the key-block loop is a loop:
// on CPU drivers (lavapipe) un-unrolled loops and per-lane loads dominate.
// HD as in attention.wgsl.

struct Params {
    tq: u32, tk: u32, scale: f32, _pad: u32,
    q_off: u32, q_rs: u32, q_bs: u32, k_off: u32,
    k_rs: u32, k_bs: u32, v_off: u32, v_rs: u32,
    v_bs: u32, o_rs: u32, o_bs: u32, _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> v: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> out: array<vec4<f32>>;

const HD: u32 = 64u;
const V4: u32 = HD / 4u;
const SG: u32 = 8u;

// Vec4 slot d of a key / value row (zero past the head dim; d is a constant).
fn ldk(base: u32, d: u32) -> vec4<f32> {
    if (d < V4) {
        return k[base + d];
    }
    return vec4<f32>(0.0);
}

fn ldv(base: u32, d: u32) -> vec4<f32> {
    if (d < V4) {
        return v[base + d];
    }
    return vec4<f32>(0.0);
}

fn ldq(base: u32, d: u32) -> vec4<f32> {
    if (d < V4) {
        return q[base + d] * p.scale;
    }
    return vec4<f32>(0.0);
}

fn fma4(a: vec4<f32>, b: vec4<f32>, c: f32) -> f32 {
    return fma(a.w, b.w, fma(a.z, b.z, fma(a.y, b.y, fma(a.x, b.x, c))));
}

@compute @workgroup_size(SG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    let b = wg.z;
    let h = wg.y;
    let qi = wg.x * SG + lane;
    let valid = qi < p.tq;
    let qrow = min(qi, p.tq - 1u);
    let qbase = p.q_off + b * p.q_bs + qrow * p.q_rs + h * V4;
    let q0 = ldq(qbase, 0u);
    let q1 = ldq(qbase, 1u);
    let q2 = ldq(qbase, 2u);
    let q3 = ldq(qbase, 3u);
    let q4 = ldq(qbase, 4u);
    let q5 = ldq(qbase, 5u);
    let q6 = ldq(qbase, 6u);
    let q7 = ldq(qbase, 7u);
    let q8 = ldq(qbase, 8u);
    let q9 = ldq(qbase, 9u);
    let q10 = ldq(qbase, 10u);
    let q11 = ldq(qbase, 11u);
    let q12 = ldq(qbase, 12u);
    let q13 = ldq(qbase, 13u);
    let q14 = ldq(qbase, 14u);
    let q15 = ldq(qbase, 15u);
    var acc: array<vec4<f32>, 16>;
    var m = -3.0e38;
    var l = 0.0;
    let kb = p.k_off + b * p.k_bs + h * V4;
    let vb = p.v_off + b * p.v_bs + h * V4;
    let l8 = lane & 7u;
    for (var k0 = 0u; k0 < p.tk; k0 = k0 + 8u) {
        let n = min(8u, p.tk - k0);
        let key = k0 + min(l8, n - 1u);
        let kr = kb + key * p.k_rs;
        let vr = vb + key * p.v_rs;
        var s0 = 0.0;
        var s1 = 0.0;
        var s2 = 0.0;
        var s3 = 0.0;
        var s4 = 0.0;
        var s5 = 0.0;
        var s6 = 0.0;
        var s7 = 0.0;
        let k0 = ldk(kr, 0u);
        s0 = fma4(q0, subgroupBroadcast(k0, 0u), s0);
        s1 = fma4(q0, subgroupBroadcast(k0, 1u), s1);
        s2 = fma4(q0, subgroupBroadcast(k0, 2u), s2);
        s3 = fma4(q0, subgroupBroadcast(k0, 3u), s3);
        s4 = fma4(q0, subgroupBroadcast(k0, 4u), s4);
        s5 = fma4(q0, subgroupBroadcast(k0, 5u), s5);
        s6 = fma4(q0, subgroupBroadcast(k0, 6u), s6);
        s7 = fma4(q0, subgroupBroadcast(k0, 7u), s7);
        let k1 = ldk(kr, 1u);
        s0 = fma4(q1, subgroupBroadcast(k1, 0u), s0);
        s1 = fma4(q1, subgroupBroadcast(k1, 1u), s1);
        s2 = fma4(q1, subgroupBroadcast(k1, 2u), s2);
        s3 = fma4(q1, subgroupBroadcast(k1, 3u), s3);
        s4 = fma4(q1, subgroupBroadcast(k1, 4u), s4);
        s5 = fma4(q1, subgroupBroadcast(k1, 5u), s5);
        s6 = fma4(q1, subgroupBroadcast(k1, 6u), s6);
        s7 = fma4(q1, subgroupBroadcast(k1, 7u), s7);
        let k2 = ldk(kr, 2u);
        s0 = fma4(q2, subgroupBroadcast(k2, 0u), s0);
        s1 = fma4(q2, subgroupBroadcast(k2, 1u), s1);
        s2 = fma4(q2, subgroupBroadcast(k2, 2u), s2);
        s3 = fma4(q2, subgroupBroadcast(k2, 3u), s3);
        s4 = fma4(q2, subgroupBroadcast(k2, 4u), s4);
        s5 = fma4(q2, subgroupBroadcast(k2, 5u), s5);
        s6 = fma4(q2, subgroupBroadcast(k2, 6u), s6);
        s7 = fma4(q2, subgroupBroadcast(k2, 7u), s7);
        let k3 = ldk(kr, 3u);
        s0 = fma4(q3, subgroupBroadcast(k3, 0u), s0);
        s1 = fma4(q3, subgroupBroadcast(k3, 1u), s1);
        s2 = fma4(q3, subgroupBroadcast(k3, 2u), s2);
        s3 = fma4(q3, subgroupBroadcast(k3, 3u), s3);
        s4 = fma4(q3, subgroupBroadcast(k3, 4u), s4);
        s5 = fma4(q3, subgroupBroadcast(k3, 5u), s5);
        s6 = fma4(q3, subgroupBroadcast(k3, 6u), s6);
        s7 = fma4(q3, subgroupBroadcast(k3, 7u), s7);
        let k4 = ldk(kr, 4u);
        s0 = fma4(q4, subgroupBroadcast(k4, 0u), s0);
        s1 = fma4(q4, subgroupBroadcast(k4, 1u), s1);
        s2 = fma4(q4, subgroupBroadcast(k4, 2u), s2);
        s3 = fma4(q4, subgroupBroadcast(k4, 3u), s3);
        s4 = fma4(q4, subgroupBroadcast(k4, 4u), s4);
        s5 = fma4(q4, subgroupBroadcast(k4, 5u), s5);
        s6 = fma4(q4, subgroupBroadcast(k4, 6u), s6);
        s7 = fma4(q4, subgroupBroadcast(k4, 7u), s7);
        let k5 = ldk(kr, 5u);
        s0 = fma4(q5, subgroupBroadcast(k5, 0u), s0);
        s1 = fma4(q5, subgroupBroadcast(k5, 1u), s1);
        s2 = fma4(q5, subgroupBroadcast(k5, 2u), s2);
        s3 = fma4(q5, subgroupBroadcast(k5, 3u), s3);
        s4 = fma4(q5, subgroupBroadcast(k5, 4u), s4);
        s5 = fma4(q5, subgroupBroadcast(k5, 5u), s5);
        s6 = fma4(q5, subgroupBroadcast(k5, 6u), s6);
        s7 = fma4(q5, subgroupBroadcast(k5, 7u), s7);
        let k6 = ldk(kr, 6u);
        s0 = fma4(q6, subgroupBroadcast(k6, 0u), s0);
        s1 = fma4(q6, subgroupBroadcast(k6, 1u), s1);
        s2 = fma4(q6, subgroupBroadcast(k6, 2u), s2);
        s3 = fma4(q6, subgroupBroadcast(k6, 3u), s3);
        s4 = fma4(q6, subgroupBroadcast(k6, 4u), s4);
        s5 = fma4(q6, subgroupBroadcast(k6, 5u), s5);
        s6 = fma4(q6, subgroupBroadcast(k6, 6u), s6);
        s7 = fma4(q6, subgroupBroadcast(k6, 7u), s7);
        let k7 = ldk(kr, 7u);
        s0 = fma4(q7, subgroupBroadcast(k7, 0u), s0);
        s1 = fma4(q7, subgroupBroadcast(k7, 1u), s1);
        s2 = fma4(q7, subgroupBroadcast(k7, 2u), s2);
        s3 = fma4(q7, subgroupBroadcast(k7, 3u), s3);
        s4 = fma4(q7, subgroupBroadcast(k7, 4u), s4);
        s5 = fma4(q7, subgroupBroadcast(k7, 5u), s5);
        s6 = fma4(q7, subgroupBroadcast(k7, 6u), s6);
        s7 = fma4(q7, subgroupBroadcast(k7, 7u), s7);
        let k8 = ldk(kr, 8u);
        s0 = fma4(q8, subgroupBroadcast(k8, 0u), s0);
        s1 = fma4(q8, subgroupBroadcast(k8, 1u), s1);
        s2 = fma4(q8, subgroupBroadcast(k8, 2u), s2);
        s3 = fma4(q8, subgroupBroadcast(k8, 3u), s3);
        s4 = fma4(q8, subgroupBroadcast(k8, 4u), s4);
        s5 = fma4(q8, subgroupBroadcast(k8, 5u), s5);
        s6 = fma4(q8, subgroupBroadcast(k8, 6u), s6);
        s7 = fma4(q8, subgroupBroadcast(k8, 7u), s7);
        let k9 = ldk(kr, 9u);
        s0 = fma4(q9, subgroupBroadcast(k9, 0u), s0);
        s1 = fma4(q9, subgroupBroadcast(k9, 1u), s1);
        s2 = fma4(q9, subgroupBroadcast(k9, 2u), s2);
        s3 = fma4(q9, subgroupBroadcast(k9, 3u), s3);
        s4 = fma4(q9, subgroupBroadcast(k9, 4u), s4);
        s5 = fma4(q9, subgroupBroadcast(k9, 5u), s5);
        s6 = fma4(q9, subgroupBroadcast(k9, 6u), s6);
        s7 = fma4(q9, subgroupBroadcast(k9, 7u), s7);
        let k10 = ldk(kr, 10u);
        s0 = fma4(q10, subgroupBroadcast(k10, 0u), s0);
        s1 = fma4(q10, subgroupBroadcast(k10, 1u), s1);
        s2 = fma4(q10, subgroupBroadcast(k10, 2u), s2);
        s3 = fma4(q10, subgroupBroadcast(k10, 3u), s3);
        s4 = fma4(q10, subgroupBroadcast(k10, 4u), s4);
        s5 = fma4(q10, subgroupBroadcast(k10, 5u), s5);
        s6 = fma4(q10, subgroupBroadcast(k10, 6u), s6);
        s7 = fma4(q10, subgroupBroadcast(k10, 7u), s7);
        let k11 = ldk(kr, 11u);
        s0 = fma4(q11, subgroupBroadcast(k11, 0u), s0);
        s1 = fma4(q11, subgroupBroadcast(k11, 1u), s1);
        s2 = fma4(q11, subgroupBroadcast(k11, 2u), s2);
        s3 = fma4(q11, subgroupBroadcast(k11, 3u), s3);
        s4 = fma4(q11, subgroupBroadcast(k11, 4u), s4);
        s5 = fma4(q11, subgroupBroadcast(k11, 5u), s5);
        s6 = fma4(q11, subgroupBroadcast(k11, 6u), s6);
        s7 = fma4(q11, subgroupBroadcast(k11, 7u), s7);
        let k12 = ldk(kr, 12u);
        s0 = fma4(q12, subgroupBroadcast(k12, 0u), s0);
        s1 = fma4(q12, subgroupBroadcast(k12, 1u), s1);
        s2 = fma4(q12, subgroupBroadcast(k12, 2u), s2);
        s3 = fma4(q12, subgroupBroadcast(k12, 3u), s3);
        s4 = fma4(q12, subgroupBroadcast(k12, 4u), s4);
        s5 = fma4(q12, subgroupBroadcast(k12, 5u), s5);
        s6 = fma4(q12, subgroupBroadcast(k12, 6u), s6);
        s7 = fma4(q12, subgroupBroadcast(k12, 7u), s7);
        let k13 = ldk(kr, 13u);
        s0 = fma4(q13, subgroupBroadcast(k13, 0u), s0);
        s1 = fma4(q13, subgroupBroadcast(k13, 1u), s1);
        s2 = fma4(q13, subgroupBroadcast(k13, 2u), s2);
        s3 = fma4(q13, subgroupBroadcast(k13, 3u), s3);
        s4 = fma4(q13, subgroupBroadcast(k13, 4u), s4);
        s5 = fma4(q13, subgroupBroadcast(k13, 5u), s5);
        s6 = fma4(q13, subgroupBroadcast(k13, 6u), s6);
        s7 = fma4(q13, subgroupBroadcast(k13, 7u), s7);
        let k14 = ldk(kr, 14u);
        s0 = fma4(q14, subgroupBroadcast(k14, 0u), s0);
        s1 = fma4(q14, subgroupBroadcast(k14, 1u), s1);
        s2 = fma4(q14, subgroupBroadcast(k14, 2u), s2);
        s3 = fma4(q14, subgroupBroadcast(k14, 3u), s3);
        s4 = fma4(q14, subgroupBroadcast(k14, 4u), s4);
        s5 = fma4(q14, subgroupBroadcast(k14, 5u), s5);
        s6 = fma4(q14, subgroupBroadcast(k14, 6u), s6);
        s7 = fma4(q14, subgroupBroadcast(k14, 7u), s7);
        let k15 = ldk(kr, 15u);
        s0 = fma4(q15, subgroupBroadcast(k15, 0u), s0);
        s1 = fma4(q15, subgroupBroadcast(k15, 1u), s1);
        s2 = fma4(q15, subgroupBroadcast(k15, 2u), s2);
        s3 = fma4(q15, subgroupBroadcast(k15, 3u), s3);
        s4 = fma4(q15, subgroupBroadcast(k15, 4u), s4);
        s5 = fma4(q15, subgroupBroadcast(k15, 5u), s5);
        s6 = fma4(q15, subgroupBroadcast(k15, 6u), s6);
        s7 = fma4(q15, subgroupBroadcast(k15, 7u), s7);
        s1 = select(-3.0e38, s1, 1u < n);
        s2 = select(-3.0e38, s2, 2u < n);
        s3 = select(-3.0e38, s3, 3u < n);
        s4 = select(-3.0e38, s4, 4u < n);
        s5 = select(-3.0e38, s5, 5u < n);
        s6 = select(-3.0e38, s6, 6u < n);
        s7 = select(-3.0e38, s7, 7u < n);
        let mt = max(max(max(m, s0), max(s1, s2)), max(max(s3, s4), max(max(s5, s6), s7)));
        let corr = exp(m - mt);
        let p0 = exp(s0 - mt);
        let p1 = exp(s1 - mt);
        let p2 = exp(s2 - mt);
        let p3 = exp(s3 - mt);
        let p4 = exp(s4 - mt);
        let p5 = exp(s5 - mt);
        let p6 = exp(s6 - mt);
        let p7 = exp(s7 - mt);
        l = fma(l, corr, ((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7)));
        m = mt;
        if (0u < V4) {
            let v0 = ldv(vr, 0u);
            acc[0] = fma(vec4<f32>(p7), subgroupBroadcast(v0, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v0, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v0, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v0, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v0, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v0, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v0, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v0, 0u), acc[0] * corr))))))));
        }
        if (1u < V4) {
            let v1 = ldv(vr, 1u);
            acc[1] = fma(vec4<f32>(p7), subgroupBroadcast(v1, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v1, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v1, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v1, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v1, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v1, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v1, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v1, 0u), acc[1] * corr))))))));
        }
        if (2u < V4) {
            let v2 = ldv(vr, 2u);
            acc[2] = fma(vec4<f32>(p7), subgroupBroadcast(v2, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v2, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v2, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v2, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v2, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v2, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v2, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v2, 0u), acc[2] * corr))))))));
        }
        if (3u < V4) {
            let v3 = ldv(vr, 3u);
            acc[3] = fma(vec4<f32>(p7), subgroupBroadcast(v3, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v3, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v3, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v3, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v3, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v3, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v3, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v3, 0u), acc[3] * corr))))))));
        }
        if (4u < V4) {
            let v4 = ldv(vr, 4u);
            acc[4] = fma(vec4<f32>(p7), subgroupBroadcast(v4, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v4, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v4, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v4, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v4, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v4, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v4, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v4, 0u), acc[4] * corr))))))));
        }
        if (5u < V4) {
            let v5 = ldv(vr, 5u);
            acc[5] = fma(vec4<f32>(p7), subgroupBroadcast(v5, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v5, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v5, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v5, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v5, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v5, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v5, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v5, 0u), acc[5] * corr))))))));
        }
        if (6u < V4) {
            let v6 = ldv(vr, 6u);
            acc[6] = fma(vec4<f32>(p7), subgroupBroadcast(v6, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v6, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v6, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v6, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v6, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v6, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v6, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v6, 0u), acc[6] * corr))))))));
        }
        if (7u < V4) {
            let v7 = ldv(vr, 7u);
            acc[7] = fma(vec4<f32>(p7), subgroupBroadcast(v7, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v7, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v7, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v7, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v7, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v7, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v7, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v7, 0u), acc[7] * corr))))))));
        }
        if (8u < V4) {
            let v8 = ldv(vr, 8u);
            acc[8] = fma(vec4<f32>(p7), subgroupBroadcast(v8, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v8, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v8, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v8, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v8, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v8, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v8, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v8, 0u), acc[8] * corr))))))));
        }
        if (9u < V4) {
            let v9 = ldv(vr, 9u);
            acc[9] = fma(vec4<f32>(p7), subgroupBroadcast(v9, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v9, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v9, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v9, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v9, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v9, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v9, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v9, 0u), acc[9] * corr))))))));
        }
        if (10u < V4) {
            let v10 = ldv(vr, 10u);
            acc[10] = fma(vec4<f32>(p7), subgroupBroadcast(v10, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v10, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v10, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v10, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v10, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v10, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v10, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v10, 0u), acc[10] * corr))))))));
        }
        if (11u < V4) {
            let v11 = ldv(vr, 11u);
            acc[11] = fma(vec4<f32>(p7), subgroupBroadcast(v11, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v11, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v11, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v11, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v11, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v11, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v11, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v11, 0u), acc[11] * corr))))))));
        }
        if (12u < V4) {
            let v12 = ldv(vr, 12u);
            acc[12] = fma(vec4<f32>(p7), subgroupBroadcast(v12, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v12, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v12, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v12, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v12, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v12, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v12, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v12, 0u), acc[12] * corr))))))));
        }
        if (13u < V4) {
            let v13 = ldv(vr, 13u);
            acc[13] = fma(vec4<f32>(p7), subgroupBroadcast(v13, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v13, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v13, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v13, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v13, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v13, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v13, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v13, 0u), acc[13] * corr))))))));
        }
        if (14u < V4) {
            let v14 = ldv(vr, 14u);
            acc[14] = fma(vec4<f32>(p7), subgroupBroadcast(v14, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v14, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v14, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v14, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v14, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v14, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v14, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v14, 0u), acc[14] * corr))))))));
        }
        if (15u < V4) {
            let v15 = ldv(vr, 15u);
            acc[15] = fma(vec4<f32>(p7), subgroupBroadcast(v15, 7u), fma(vec4<f32>(p6), subgroupBroadcast(v15, 6u), fma(vec4<f32>(p5), subgroupBroadcast(v15, 5u), fma(vec4<f32>(p4), subgroupBroadcast(v15, 4u), fma(vec4<f32>(p3), subgroupBroadcast(v15, 3u), fma(vec4<f32>(p2), subgroupBroadcast(v15, 2u), fma(vec4<f32>(p1), subgroupBroadcast(v15, 1u), fma(vec4<f32>(p0), subgroupBroadcast(v15, 0u), acc[15] * corr))))))));
        }
    }
    if (valid) {
        let ob = b * p.o_bs + qi * p.o_rs + h * V4;
        let inv = 1.0 / l;
        if (0u < V4) {
            out[ob + 0u] = acc[0] * inv;
        }
        if (1u < V4) {
            out[ob + 1u] = acc[1] * inv;
        }
        if (2u < V4) {
            out[ob + 2u] = acc[2] * inv;
        }
        if (3u < V4) {
            out[ob + 3u] = acc[3] * inv;
        }
        if (4u < V4) {
            out[ob + 4u] = acc[4] * inv;
        }
        if (5u < V4) {
            out[ob + 5u] = acc[5] * inv;
        }
        if (6u < V4) {
            out[ob + 6u] = acc[6] * inv;
        }
        if (7u < V4) {
            out[ob + 7u] = acc[7] * inv;
        }
        if (8u < V4) {
            out[ob + 8u] = acc[8] * inv;
        }
        if (9u < V4) {
            out[ob + 9u] = acc[9] * inv;
        }
        if (10u < V4) {
            out[ob + 10u] = acc[10] * inv;
        }
        if (11u < V4) {
            out[ob + 11u] = acc[11] * inv;
        }
        if (12u < V4) {
            out[ob + 12u] = acc[12] * inv;
        }
        if (13u < V4) {
            out[ob + 13u] = acc[13] * inv;
        }
        if (14u < V4) {
            out[ob + 14u] = acc[14] * inv;
        }
        if (15u < V4) {
            out[ob + 15u] = acc[15] * inv;
        }
    }
}
