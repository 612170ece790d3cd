// Fused multi-head attention with online softmax (fast, subgroups).
// Same contract and strided vec4 layout as attention.wgsl (see its header).
// Tiling: one workgroup = one subgroup of SG >= 8 lanes (specialized to the
// adapter's fixed subgroup size) takes 2*SG queries of one (batch, head): lane l
// owns queries wg.x*2*SG + l and + SG, with their q and output accumulators in
// registers (HD/4 vec4 each), so every key/value load serves 2 queries per lane.
// Keys are taken 8 at a time: lane l loads key and value k0 + l%8, and every lane
// reads key/value j from lane j with a constant-lane subgroupBroadcast. So each
// key/value element is loaded once per 2*SG queries, with no shared memory and no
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
    let qa = wg.x * 2u * SG + lane;
    let qb = qa + SG;
    let qbase_a = p.q_off + b * p.q_bs + min(qa, p.tq - 1u) * p.q_rs + h * V4;
    let qbase_b = p.q_off + b * p.q_bs + min(qb, p.tq - 1u) * p.q_rs + h * V4;
    let qa0 = ldq(qbase_a, 0u);
    let qa1 = ldq(qbase_a, 1u);
    let qa2 = ldq(qbase_a, 2u);
    let qa3 = ldq(qbase_a, 3u);
    let qa4 = ldq(qbase_a, 4u);
    let qa5 = ldq(qbase_a, 5u);
    let qa6 = ldq(qbase_a, 6u);
    let qa7 = ldq(qbase_a, 7u);
    let qa8 = ldq(qbase_a, 8u);
    let qa9 = ldq(qbase_a, 9u);
    let qa10 = ldq(qbase_a, 10u);
    let qa11 = ldq(qbase_a, 11u);
    let qa12 = ldq(qbase_a, 12u);
    let qa13 = ldq(qbase_a, 13u);
    let qa14 = ldq(qbase_a, 14u);
    let qa15 = ldq(qbase_a, 15u);
    let qb0 = ldq(qbase_b, 0u);
    let qb1 = ldq(qbase_b, 1u);
    let qb2 = ldq(qbase_b, 2u);
    let qb3 = ldq(qbase_b, 3u);
    let qb4 = ldq(qbase_b, 4u);
    let qb5 = ldq(qbase_b, 5u);
    let qb6 = ldq(qbase_b, 6u);
    let qb7 = ldq(qbase_b, 7u);
    let qb8 = ldq(qbase_b, 8u);
    let qb9 = ldq(qbase_b, 9u);
    let qb10 = ldq(qbase_b, 10u);
    let qb11 = ldq(qbase_b, 11u);
    let qb12 = ldq(qbase_b, 12u);
    let qb13 = ldq(qbase_b, 13u);
    let qb14 = ldq(qbase_b, 14u);
    let qb15 = ldq(qbase_b, 15u);
    var acc_a: array<vec4<f32>, 16>;
    var acc_b: array<vec4<f32>, 16>;
    var ma = -3.0e38;
    var mb = -3.0e38;
    var la = 0.0;
    var lb = 0.0;
    let kb = p.k_off + b * p.k_bs + h * V4;
    let vb = p.v_off + b * p.v_bs + h * V4;
    let l8 = lane & 7u;
    for (var k0 = 0u; k0 < p.tk; k0 = k0 + 8u) {
        let n = min(8u, p.tk - k0);
        let key = k0 + min(l8, n - 1u);
        let kr = kb + key * p.k_rs;
        let vr = vb + key * p.v_rs;
        var sa0 = 0.0;
        var sb0 = 0.0;
        var sa1 = 0.0;
        var sb1 = 0.0;
        var sa2 = 0.0;
        var sb2 = 0.0;
        var sa3 = 0.0;
        var sb3 = 0.0;
        var sa4 = 0.0;
        var sb4 = 0.0;
        var sa5 = 0.0;
        var sb5 = 0.0;
        var sa6 = 0.0;
        var sb6 = 0.0;
        var sa7 = 0.0;
        var sb7 = 0.0;
        let k0 = ldk(kr, 0u);
        let kk0_0 = subgroupBroadcast(k0, 0u);
        sa0 = fma4(qa0, kk0_0, sa0);
        sb0 = fma4(qb0, kk0_0, sb0);
        let kk0_1 = subgroupBroadcast(k0, 1u);
        sa1 = fma4(qa0, kk0_1, sa1);
        sb1 = fma4(qb0, kk0_1, sb1);
        let kk0_2 = subgroupBroadcast(k0, 2u);
        sa2 = fma4(qa0, kk0_2, sa2);
        sb2 = fma4(qb0, kk0_2, sb2);
        let kk0_3 = subgroupBroadcast(k0, 3u);
        sa3 = fma4(qa0, kk0_3, sa3);
        sb3 = fma4(qb0, kk0_3, sb3);
        let kk0_4 = subgroupBroadcast(k0, 4u);
        sa4 = fma4(qa0, kk0_4, sa4);
        sb4 = fma4(qb0, kk0_4, sb4);
        let kk0_5 = subgroupBroadcast(k0, 5u);
        sa5 = fma4(qa0, kk0_5, sa5);
        sb5 = fma4(qb0, kk0_5, sb5);
        let kk0_6 = subgroupBroadcast(k0, 6u);
        sa6 = fma4(qa0, kk0_6, sa6);
        sb6 = fma4(qb0, kk0_6, sb6);
        let kk0_7 = subgroupBroadcast(k0, 7u);
        sa7 = fma4(qa0, kk0_7, sa7);
        sb7 = fma4(qb0, kk0_7, sb7);
        let k1 = ldk(kr, 1u);
        let kk1_0 = subgroupBroadcast(k1, 0u);
        sa0 = fma4(qa1, kk1_0, sa0);
        sb0 = fma4(qb1, kk1_0, sb0);
        let kk1_1 = subgroupBroadcast(k1, 1u);
        sa1 = fma4(qa1, kk1_1, sa1);
        sb1 = fma4(qb1, kk1_1, sb1);
        let kk1_2 = subgroupBroadcast(k1, 2u);
        sa2 = fma4(qa1, kk1_2, sa2);
        sb2 = fma4(qb1, kk1_2, sb2);
        let kk1_3 = subgroupBroadcast(k1, 3u);
        sa3 = fma4(qa1, kk1_3, sa3);
        sb3 = fma4(qb1, kk1_3, sb3);
        let kk1_4 = subgroupBroadcast(k1, 4u);
        sa4 = fma4(qa1, kk1_4, sa4);
        sb4 = fma4(qb1, kk1_4, sb4);
        let kk1_5 = subgroupBroadcast(k1, 5u);
        sa5 = fma4(qa1, kk1_5, sa5);
        sb5 = fma4(qb1, kk1_5, sb5);
        let kk1_6 = subgroupBroadcast(k1, 6u);
        sa6 = fma4(qa1, kk1_6, sa6);
        sb6 = fma4(qb1, kk1_6, sb6);
        let kk1_7 = subgroupBroadcast(k1, 7u);
        sa7 = fma4(qa1, kk1_7, sa7);
        sb7 = fma4(qb1, kk1_7, sb7);
        let k2 = ldk(kr, 2u);
        let kk2_0 = subgroupBroadcast(k2, 0u);
        sa0 = fma4(qa2, kk2_0, sa0);
        sb0 = fma4(qb2, kk2_0, sb0);
        let kk2_1 = subgroupBroadcast(k2, 1u);
        sa1 = fma4(qa2, kk2_1, sa1);
        sb1 = fma4(qb2, kk2_1, sb1);
        let kk2_2 = subgroupBroadcast(k2, 2u);
        sa2 = fma4(qa2, kk2_2, sa2);
        sb2 = fma4(qb2, kk2_2, sb2);
        let kk2_3 = subgroupBroadcast(k2, 3u);
        sa3 = fma4(qa2, kk2_3, sa3);
        sb3 = fma4(qb2, kk2_3, sb3);
        let kk2_4 = subgroupBroadcast(k2, 4u);
        sa4 = fma4(qa2, kk2_4, sa4);
        sb4 = fma4(qb2, kk2_4, sb4);
        let kk2_5 = subgroupBroadcast(k2, 5u);
        sa5 = fma4(qa2, kk2_5, sa5);
        sb5 = fma4(qb2, kk2_5, sb5);
        let kk2_6 = subgroupBroadcast(k2, 6u);
        sa6 = fma4(qa2, kk2_6, sa6);
        sb6 = fma4(qb2, kk2_6, sb6);
        let kk2_7 = subgroupBroadcast(k2, 7u);
        sa7 = fma4(qa2, kk2_7, sa7);
        sb7 = fma4(qb2, kk2_7, sb7);
        let k3 = ldk(kr, 3u);
        let kk3_0 = subgroupBroadcast(k3, 0u);
        sa0 = fma4(qa3, kk3_0, sa0);
        sb0 = fma4(qb3, kk3_0, sb0);
        let kk3_1 = subgroupBroadcast(k3, 1u);
        sa1 = fma4(qa3, kk3_1, sa1);
        sb1 = fma4(qb3, kk3_1, sb1);
        let kk3_2 = subgroupBroadcast(k3, 2u);
        sa2 = fma4(qa3, kk3_2, sa2);
        sb2 = fma4(qb3, kk3_2, sb2);
        let kk3_3 = subgroupBroadcast(k3, 3u);
        sa3 = fma4(qa3, kk3_3, sa3);
        sb3 = fma4(qb3, kk3_3, sb3);
        let kk3_4 = subgroupBroadcast(k3, 4u);
        sa4 = fma4(qa3, kk3_4, sa4);
        sb4 = fma4(qb3, kk3_4, sb4);
        let kk3_5 = subgroupBroadcast(k3, 5u);
        sa5 = fma4(qa3, kk3_5, sa5);
        sb5 = fma4(qb3, kk3_5, sb5);
        let kk3_6 = subgroupBroadcast(k3, 6u);
        sa6 = fma4(qa3, kk3_6, sa6);
        sb6 = fma4(qb3, kk3_6, sb6);
        let kk3_7 = subgroupBroadcast(k3, 7u);
        sa7 = fma4(qa3, kk3_7, sa7);
        sb7 = fma4(qb3, kk3_7, sb7);
        let k4 = ldk(kr, 4u);
        let kk4_0 = subgroupBroadcast(k4, 0u);
        sa0 = fma4(qa4, kk4_0, sa0);
        sb0 = fma4(qb4, kk4_0, sb0);
        let kk4_1 = subgroupBroadcast(k4, 1u);
        sa1 = fma4(qa4, kk4_1, sa1);
        sb1 = fma4(qb4, kk4_1, sb1);
        let kk4_2 = subgroupBroadcast(k4, 2u);
        sa2 = fma4(qa4, kk4_2, sa2);
        sb2 = fma4(qb4, kk4_2, sb2);
        let kk4_3 = subgroupBroadcast(k4, 3u);
        sa3 = fma4(qa4, kk4_3, sa3);
        sb3 = fma4(qb4, kk4_3, sb3);
        let kk4_4 = subgroupBroadcast(k4, 4u);
        sa4 = fma4(qa4, kk4_4, sa4);
        sb4 = fma4(qb4, kk4_4, sb4);
        let kk4_5 = subgroupBroadcast(k4, 5u);
        sa5 = fma4(qa4, kk4_5, sa5);
        sb5 = fma4(qb4, kk4_5, sb5);
        let kk4_6 = subgroupBroadcast(k4, 6u);
        sa6 = fma4(qa4, kk4_6, sa6);
        sb6 = fma4(qb4, kk4_6, sb6);
        let kk4_7 = subgroupBroadcast(k4, 7u);
        sa7 = fma4(qa4, kk4_7, sa7);
        sb7 = fma4(qb4, kk4_7, sb7);
        let k5 = ldk(kr, 5u);
        let kk5_0 = subgroupBroadcast(k5, 0u);
        sa0 = fma4(qa5, kk5_0, sa0);
        sb0 = fma4(qb5, kk5_0, sb0);
        let kk5_1 = subgroupBroadcast(k5, 1u);
        sa1 = fma4(qa5, kk5_1, sa1);
        sb1 = fma4(qb5, kk5_1, sb1);
        let kk5_2 = subgroupBroadcast(k5, 2u);
        sa2 = fma4(qa5, kk5_2, sa2);
        sb2 = fma4(qb5, kk5_2, sb2);
        let kk5_3 = subgroupBroadcast(k5, 3u);
        sa3 = fma4(qa5, kk5_3, sa3);
        sb3 = fma4(qb5, kk5_3, sb3);
        let kk5_4 = subgroupBroadcast(k5, 4u);
        sa4 = fma4(qa5, kk5_4, sa4);
        sb4 = fma4(qb5, kk5_4, sb4);
        let kk5_5 = subgroupBroadcast(k5, 5u);
        sa5 = fma4(qa5, kk5_5, sa5);
        sb5 = fma4(qb5, kk5_5, sb5);
        let kk5_6 = subgroupBroadcast(k5, 6u);
        sa6 = fma4(qa5, kk5_6, sa6);
        sb6 = fma4(qb5, kk5_6, sb6);
        let kk5_7 = subgroupBroadcast(k5, 7u);
        sa7 = fma4(qa5, kk5_7, sa7);
        sb7 = fma4(qb5, kk5_7, sb7);
        let k6 = ldk(kr, 6u);
        let kk6_0 = subgroupBroadcast(k6, 0u);
        sa0 = fma4(qa6, kk6_0, sa0);
        sb0 = fma4(qb6, kk6_0, sb0);
        let kk6_1 = subgroupBroadcast(k6, 1u);
        sa1 = fma4(qa6, kk6_1, sa1);
        sb1 = fma4(qb6, kk6_1, sb1);
        let kk6_2 = subgroupBroadcast(k6, 2u);
        sa2 = fma4(qa6, kk6_2, sa2);
        sb2 = fma4(qb6, kk6_2, sb2);
        let kk6_3 = subgroupBroadcast(k6, 3u);
        sa3 = fma4(qa6, kk6_3, sa3);
        sb3 = fma4(qb6, kk6_3, sb3);
        let kk6_4 = subgroupBroadcast(k6, 4u);
        sa4 = fma4(qa6, kk6_4, sa4);
        sb4 = fma4(qb6, kk6_4, sb4);
        let kk6_5 = subgroupBroadcast(k6, 5u);
        sa5 = fma4(qa6, kk6_5, sa5);
        sb5 = fma4(qb6, kk6_5, sb5);
        let kk6_6 = subgroupBroadcast(k6, 6u);
        sa6 = fma4(qa6, kk6_6, sa6);
        sb6 = fma4(qb6, kk6_6, sb6);
        let kk6_7 = subgroupBroadcast(k6, 7u);
        sa7 = fma4(qa6, kk6_7, sa7);
        sb7 = fma4(qb6, kk6_7, sb7);
        let k7 = ldk(kr, 7u);
        let kk7_0 = subgroupBroadcast(k7, 0u);
        sa0 = fma4(qa7, kk7_0, sa0);
        sb0 = fma4(qb7, kk7_0, sb0);
        let kk7_1 = subgroupBroadcast(k7, 1u);
        sa1 = fma4(qa7, kk7_1, sa1);
        sb1 = fma4(qb7, kk7_1, sb1);
        let kk7_2 = subgroupBroadcast(k7, 2u);
        sa2 = fma4(qa7, kk7_2, sa2);
        sb2 = fma4(qb7, kk7_2, sb2);
        let kk7_3 = subgroupBroadcast(k7, 3u);
        sa3 = fma4(qa7, kk7_3, sa3);
        sb3 = fma4(qb7, kk7_3, sb3);
        let kk7_4 = subgroupBroadcast(k7, 4u);
        sa4 = fma4(qa7, kk7_4, sa4);
        sb4 = fma4(qb7, kk7_4, sb4);
        let kk7_5 = subgroupBroadcast(k7, 5u);
        sa5 = fma4(qa7, kk7_5, sa5);
        sb5 = fma4(qb7, kk7_5, sb5);
        let kk7_6 = subgroupBroadcast(k7, 6u);
        sa6 = fma4(qa7, kk7_6, sa6);
        sb6 = fma4(qb7, kk7_6, sb6);
        let kk7_7 = subgroupBroadcast(k7, 7u);
        sa7 = fma4(qa7, kk7_7, sa7);
        sb7 = fma4(qb7, kk7_7, sb7);
        let k8 = ldk(kr, 8u);
        let kk8_0 = subgroupBroadcast(k8, 0u);
        sa0 = fma4(qa8, kk8_0, sa0);
        sb0 = fma4(qb8, kk8_0, sb0);
        let kk8_1 = subgroupBroadcast(k8, 1u);
        sa1 = fma4(qa8, kk8_1, sa1);
        sb1 = fma4(qb8, kk8_1, sb1);
        let kk8_2 = subgroupBroadcast(k8, 2u);
        sa2 = fma4(qa8, kk8_2, sa2);
        sb2 = fma4(qb8, kk8_2, sb2);
        let kk8_3 = subgroupBroadcast(k8, 3u);
        sa3 = fma4(qa8, kk8_3, sa3);
        sb3 = fma4(qb8, kk8_3, sb3);
        let kk8_4 = subgroupBroadcast(k8, 4u);
        sa4 = fma4(qa8, kk8_4, sa4);
        sb4 = fma4(qb8, kk8_4, sb4);
        let kk8_5 = subgroupBroadcast(k8, 5u);
        sa5 = fma4(qa8, kk8_5, sa5);
        sb5 = fma4(qb8, kk8_5, sb5);
        let kk8_6 = subgroupBroadcast(k8, 6u);
        sa6 = fma4(qa8, kk8_6, sa6);
        sb6 = fma4(qb8, kk8_6, sb6);
        let kk8_7 = subgroupBroadcast(k8, 7u);
        sa7 = fma4(qa8, kk8_7, sa7);
        sb7 = fma4(qb8, kk8_7, sb7);
        let k9 = ldk(kr, 9u);
        let kk9_0 = subgroupBroadcast(k9, 0u);
        sa0 = fma4(qa9, kk9_0, sa0);
        sb0 = fma4(qb9, kk9_0, sb0);
        let kk9_1 = subgroupBroadcast(k9, 1u);
        sa1 = fma4(qa9, kk9_1, sa1);
        sb1 = fma4(qb9, kk9_1, sb1);
        let kk9_2 = subgroupBroadcast(k9, 2u);
        sa2 = fma4(qa9, kk9_2, sa2);
        sb2 = fma4(qb9, kk9_2, sb2);
        let kk9_3 = subgroupBroadcast(k9, 3u);
        sa3 = fma4(qa9, kk9_3, sa3);
        sb3 = fma4(qb9, kk9_3, sb3);
        let kk9_4 = subgroupBroadcast(k9, 4u);
        sa4 = fma4(qa9, kk9_4, sa4);
        sb4 = fma4(qb9, kk9_4, sb4);
        let kk9_5 = subgroupBroadcast(k9, 5u);
        sa5 = fma4(qa9, kk9_5, sa5);
        sb5 = fma4(qb9, kk9_5, sb5);
        let kk9_6 = subgroupBroadcast(k9, 6u);
        sa6 = fma4(qa9, kk9_6, sa6);
        sb6 = fma4(qb9, kk9_6, sb6);
        let kk9_7 = subgroupBroadcast(k9, 7u);
        sa7 = fma4(qa9, kk9_7, sa7);
        sb7 = fma4(qb9, kk9_7, sb7);
        let k10 = ldk(kr, 10u);
        let kk10_0 = subgroupBroadcast(k10, 0u);
        sa0 = fma4(qa10, kk10_0, sa0);
        sb0 = fma4(qb10, kk10_0, sb0);
        let kk10_1 = subgroupBroadcast(k10, 1u);
        sa1 = fma4(qa10, kk10_1, sa1);
        sb1 = fma4(qb10, kk10_1, sb1);
        let kk10_2 = subgroupBroadcast(k10, 2u);
        sa2 = fma4(qa10, kk10_2, sa2);
        sb2 = fma4(qb10, kk10_2, sb2);
        let kk10_3 = subgroupBroadcast(k10, 3u);
        sa3 = fma4(qa10, kk10_3, sa3);
        sb3 = fma4(qb10, kk10_3, sb3);
        let kk10_4 = subgroupBroadcast(k10, 4u);
        sa4 = fma4(qa10, kk10_4, sa4);
        sb4 = fma4(qb10, kk10_4, sb4);
        let kk10_5 = subgroupBroadcast(k10, 5u);
        sa5 = fma4(qa10, kk10_5, sa5);
        sb5 = fma4(qb10, kk10_5, sb5);
        let kk10_6 = subgroupBroadcast(k10, 6u);
        sa6 = fma4(qa10, kk10_6, sa6);
        sb6 = fma4(qb10, kk10_6, sb6);
        let kk10_7 = subgroupBroadcast(k10, 7u);
        sa7 = fma4(qa10, kk10_7, sa7);
        sb7 = fma4(qb10, kk10_7, sb7);
        let k11 = ldk(kr, 11u);
        let kk11_0 = subgroupBroadcast(k11, 0u);
        sa0 = fma4(qa11, kk11_0, sa0);
        sb0 = fma4(qb11, kk11_0, sb0);
        let kk11_1 = subgroupBroadcast(k11, 1u);
        sa1 = fma4(qa11, kk11_1, sa1);
        sb1 = fma4(qb11, kk11_1, sb1);
        let kk11_2 = subgroupBroadcast(k11, 2u);
        sa2 = fma4(qa11, kk11_2, sa2);
        sb2 = fma4(qb11, kk11_2, sb2);
        let kk11_3 = subgroupBroadcast(k11, 3u);
        sa3 = fma4(qa11, kk11_3, sa3);
        sb3 = fma4(qb11, kk11_3, sb3);
        let kk11_4 = subgroupBroadcast(k11, 4u);
        sa4 = fma4(qa11, kk11_4, sa4);
        sb4 = fma4(qb11, kk11_4, sb4);
        let kk11_5 = subgroupBroadcast(k11, 5u);
        sa5 = fma4(qa11, kk11_5, sa5);
        sb5 = fma4(qb11, kk11_5, sb5);
        let kk11_6 = subgroupBroadcast(k11, 6u);
        sa6 = fma4(qa11, kk11_6, sa6);
        sb6 = fma4(qb11, kk11_6, sb6);
        let kk11_7 = subgroupBroadcast(k11, 7u);
        sa7 = fma4(qa11, kk11_7, sa7);
        sb7 = fma4(qb11, kk11_7, sb7);
        let k12 = ldk(kr, 12u);
        let kk12_0 = subgroupBroadcast(k12, 0u);
        sa0 = fma4(qa12, kk12_0, sa0);
        sb0 = fma4(qb12, kk12_0, sb0);
        let kk12_1 = subgroupBroadcast(k12, 1u);
        sa1 = fma4(qa12, kk12_1, sa1);
        sb1 = fma4(qb12, kk12_1, sb1);
        let kk12_2 = subgroupBroadcast(k12, 2u);
        sa2 = fma4(qa12, kk12_2, sa2);
        sb2 = fma4(qb12, kk12_2, sb2);
        let kk12_3 = subgroupBroadcast(k12, 3u);
        sa3 = fma4(qa12, kk12_3, sa3);
        sb3 = fma4(qb12, kk12_3, sb3);
        let kk12_4 = subgroupBroadcast(k12, 4u);
        sa4 = fma4(qa12, kk12_4, sa4);
        sb4 = fma4(qb12, kk12_4, sb4);
        let kk12_5 = subgroupBroadcast(k12, 5u);
        sa5 = fma4(qa12, kk12_5, sa5);
        sb5 = fma4(qb12, kk12_5, sb5);
        let kk12_6 = subgroupBroadcast(k12, 6u);
        sa6 = fma4(qa12, kk12_6, sa6);
        sb6 = fma4(qb12, kk12_6, sb6);
        let kk12_7 = subgroupBroadcast(k12, 7u);
        sa7 = fma4(qa12, kk12_7, sa7);
        sb7 = fma4(qb12, kk12_7, sb7);
        let k13 = ldk(kr, 13u);
        let kk13_0 = subgroupBroadcast(k13, 0u);
        sa0 = fma4(qa13, kk13_0, sa0);
        sb0 = fma4(qb13, kk13_0, sb0);
        let kk13_1 = subgroupBroadcast(k13, 1u);
        sa1 = fma4(qa13, kk13_1, sa1);
        sb1 = fma4(qb13, kk13_1, sb1);
        let kk13_2 = subgroupBroadcast(k13, 2u);
        sa2 = fma4(qa13, kk13_2, sa2);
        sb2 = fma4(qb13, kk13_2, sb2);
        let kk13_3 = subgroupBroadcast(k13, 3u);
        sa3 = fma4(qa13, kk13_3, sa3);
        sb3 = fma4(qb13, kk13_3, sb3);
        let kk13_4 = subgroupBroadcast(k13, 4u);
        sa4 = fma4(qa13, kk13_4, sa4);
        sb4 = fma4(qb13, kk13_4, sb4);
        let kk13_5 = subgroupBroadcast(k13, 5u);
        sa5 = fma4(qa13, kk13_5, sa5);
        sb5 = fma4(qb13, kk13_5, sb5);
        let kk13_6 = subgroupBroadcast(k13, 6u);
        sa6 = fma4(qa13, kk13_6, sa6);
        sb6 = fma4(qb13, kk13_6, sb6);
        let kk13_7 = subgroupBroadcast(k13, 7u);
        sa7 = fma4(qa13, kk13_7, sa7);
        sb7 = fma4(qb13, kk13_7, sb7);
        let k14 = ldk(kr, 14u);
        let kk14_0 = subgroupBroadcast(k14, 0u);
        sa0 = fma4(qa14, kk14_0, sa0);
        sb0 = fma4(qb14, kk14_0, sb0);
        let kk14_1 = subgroupBroadcast(k14, 1u);
        sa1 = fma4(qa14, kk14_1, sa1);
        sb1 = fma4(qb14, kk14_1, sb1);
        let kk14_2 = subgroupBroadcast(k14, 2u);
        sa2 = fma4(qa14, kk14_2, sa2);
        sb2 = fma4(qb14, kk14_2, sb2);
        let kk14_3 = subgroupBroadcast(k14, 3u);
        sa3 = fma4(qa14, kk14_3, sa3);
        sb3 = fma4(qb14, kk14_3, sb3);
        let kk14_4 = subgroupBroadcast(k14, 4u);
        sa4 = fma4(qa14, kk14_4, sa4);
        sb4 = fma4(qb14, kk14_4, sb4);
        let kk14_5 = subgroupBroadcast(k14, 5u);
        sa5 = fma4(qa14, kk14_5, sa5);
        sb5 = fma4(qb14, kk14_5, sb5);
        let kk14_6 = subgroupBroadcast(k14, 6u);
        sa6 = fma4(qa14, kk14_6, sa6);
        sb6 = fma4(qb14, kk14_6, sb6);
        let kk14_7 = subgroupBroadcast(k14, 7u);
        sa7 = fma4(qa14, kk14_7, sa7);
        sb7 = fma4(qb14, kk14_7, sb7);
        let k15 = ldk(kr, 15u);
        let kk15_0 = subgroupBroadcast(k15, 0u);
        sa0 = fma4(qa15, kk15_0, sa0);
        sb0 = fma4(qb15, kk15_0, sb0);
        let kk15_1 = subgroupBroadcast(k15, 1u);
        sa1 = fma4(qa15, kk15_1, sa1);
        sb1 = fma4(qb15, kk15_1, sb1);
        let kk15_2 = subgroupBroadcast(k15, 2u);
        sa2 = fma4(qa15, kk15_2, sa2);
        sb2 = fma4(qb15, kk15_2, sb2);
        let kk15_3 = subgroupBroadcast(k15, 3u);
        sa3 = fma4(qa15, kk15_3, sa3);
        sb3 = fma4(qb15, kk15_3, sb3);
        let kk15_4 = subgroupBroadcast(k15, 4u);
        sa4 = fma4(qa15, kk15_4, sa4);
        sb4 = fma4(qb15, kk15_4, sb4);
        let kk15_5 = subgroupBroadcast(k15, 5u);
        sa5 = fma4(qa15, kk15_5, sa5);
        sb5 = fma4(qb15, kk15_5, sb5);
        let kk15_6 = subgroupBroadcast(k15, 6u);
        sa6 = fma4(qa15, kk15_6, sa6);
        sb6 = fma4(qb15, kk15_6, sb6);
        let kk15_7 = subgroupBroadcast(k15, 7u);
        sa7 = fma4(qa15, kk15_7, sa7);
        sb7 = fma4(qb15, kk15_7, sb7);
        sa1 = select(-3.0e38, sa1, 1u < n);
        sa2 = select(-3.0e38, sa2, 2u < n);
        sa3 = select(-3.0e38, sa3, 3u < n);
        sa4 = select(-3.0e38, sa4, 4u < n);
        sa5 = select(-3.0e38, sa5, 5u < n);
        sa6 = select(-3.0e38, sa6, 6u < n);
        sa7 = select(-3.0e38, sa7, 7u < n);
        let mta = max(max(max(ma, sa0), max(sa1, sa2)), max(max(sa3, sa4), max(max(sa5, sa6), sa7)));
        let corra = exp(ma - mta);
        let pa0 = exp(sa0 - mta);
        let pa1 = exp(sa1 - mta);
        let pa2 = exp(sa2 - mta);
        let pa3 = exp(sa3 - mta);
        let pa4 = exp(sa4 - mta);
        let pa5 = exp(sa5 - mta);
        let pa6 = exp(sa6 - mta);
        let pa7 = exp(sa7 - mta);
        la = fma(la, corra, ((pa0 + pa1) + (pa2 + pa3)) + ((pa4 + pa5) + (pa6 + pa7)));
        ma = mta;
        sb1 = select(-3.0e38, sb1, 1u < n);
        sb2 = select(-3.0e38, sb2, 2u < n);
        sb3 = select(-3.0e38, sb3, 3u < n);
        sb4 = select(-3.0e38, sb4, 4u < n);
        sb5 = select(-3.0e38, sb5, 5u < n);
        sb6 = select(-3.0e38, sb6, 6u < n);
        sb7 = select(-3.0e38, sb7, 7u < n);
        let mtb = max(max(max(mb, sb0), max(sb1, sb2)), max(max(sb3, sb4), max(max(sb5, sb6), sb7)));
        let corrb = exp(mb - mtb);
        let pb0 = exp(sb0 - mtb);
        let pb1 = exp(sb1 - mtb);
        let pb2 = exp(sb2 - mtb);
        let pb3 = exp(sb3 - mtb);
        let pb4 = exp(sb4 - mtb);
        let pb5 = exp(sb5 - mtb);
        let pb6 = exp(sb6 - mtb);
        let pb7 = exp(sb7 - mtb);
        lb = fma(lb, corrb, ((pb0 + pb1) + (pb2 + pb3)) + ((pb4 + pb5) + (pb6 + pb7)));
        mb = mtb;
        if (0u < V4) {
            let v0 = ldv(vr, 0u);
            let vv0 = subgroupBroadcast(v0, 0u);
            let vv1 = subgroupBroadcast(v0, 1u);
            let vv2 = subgroupBroadcast(v0, 2u);
            let vv3 = subgroupBroadcast(v0, 3u);
            let vv4 = subgroupBroadcast(v0, 4u);
            let vv5 = subgroupBroadcast(v0, 5u);
            let vv6 = subgroupBroadcast(v0, 6u);
            let vv7 = subgroupBroadcast(v0, 7u);
            acc_a[0] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[0] * corra))))))));
            acc_b[0] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[0] * corrb))))))));
        }
        if (1u < V4) {
            let v1 = ldv(vr, 1u);
            let vv0 = subgroupBroadcast(v1, 0u);
            let vv1 = subgroupBroadcast(v1, 1u);
            let vv2 = subgroupBroadcast(v1, 2u);
            let vv3 = subgroupBroadcast(v1, 3u);
            let vv4 = subgroupBroadcast(v1, 4u);
            let vv5 = subgroupBroadcast(v1, 5u);
            let vv6 = subgroupBroadcast(v1, 6u);
            let vv7 = subgroupBroadcast(v1, 7u);
            acc_a[1] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[1] * corra))))))));
            acc_b[1] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[1] * corrb))))))));
        }
        if (2u < V4) {
            let v2 = ldv(vr, 2u);
            let vv0 = subgroupBroadcast(v2, 0u);
            let vv1 = subgroupBroadcast(v2, 1u);
            let vv2 = subgroupBroadcast(v2, 2u);
            let vv3 = subgroupBroadcast(v2, 3u);
            let vv4 = subgroupBroadcast(v2, 4u);
            let vv5 = subgroupBroadcast(v2, 5u);
            let vv6 = subgroupBroadcast(v2, 6u);
            let vv7 = subgroupBroadcast(v2, 7u);
            acc_a[2] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[2] * corra))))))));
            acc_b[2] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[2] * corrb))))))));
        }
        if (3u < V4) {
            let v3 = ldv(vr, 3u);
            let vv0 = subgroupBroadcast(v3, 0u);
            let vv1 = subgroupBroadcast(v3, 1u);
            let vv2 = subgroupBroadcast(v3, 2u);
            let vv3 = subgroupBroadcast(v3, 3u);
            let vv4 = subgroupBroadcast(v3, 4u);
            let vv5 = subgroupBroadcast(v3, 5u);
            let vv6 = subgroupBroadcast(v3, 6u);
            let vv7 = subgroupBroadcast(v3, 7u);
            acc_a[3] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[3] * corra))))))));
            acc_b[3] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[3] * corrb))))))));
        }
        if (4u < V4) {
            let v4 = ldv(vr, 4u);
            let vv0 = subgroupBroadcast(v4, 0u);
            let vv1 = subgroupBroadcast(v4, 1u);
            let vv2 = subgroupBroadcast(v4, 2u);
            let vv3 = subgroupBroadcast(v4, 3u);
            let vv4 = subgroupBroadcast(v4, 4u);
            let vv5 = subgroupBroadcast(v4, 5u);
            let vv6 = subgroupBroadcast(v4, 6u);
            let vv7 = subgroupBroadcast(v4, 7u);
            acc_a[4] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[4] * corra))))))));
            acc_b[4] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[4] * corrb))))))));
        }
        if (5u < V4) {
            let v5 = ldv(vr, 5u);
            let vv0 = subgroupBroadcast(v5, 0u);
            let vv1 = subgroupBroadcast(v5, 1u);
            let vv2 = subgroupBroadcast(v5, 2u);
            let vv3 = subgroupBroadcast(v5, 3u);
            let vv4 = subgroupBroadcast(v5, 4u);
            let vv5 = subgroupBroadcast(v5, 5u);
            let vv6 = subgroupBroadcast(v5, 6u);
            let vv7 = subgroupBroadcast(v5, 7u);
            acc_a[5] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[5] * corra))))))));
            acc_b[5] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[5] * corrb))))))));
        }
        if (6u < V4) {
            let v6 = ldv(vr, 6u);
            let vv0 = subgroupBroadcast(v6, 0u);
            let vv1 = subgroupBroadcast(v6, 1u);
            let vv2 = subgroupBroadcast(v6, 2u);
            let vv3 = subgroupBroadcast(v6, 3u);
            let vv4 = subgroupBroadcast(v6, 4u);
            let vv5 = subgroupBroadcast(v6, 5u);
            let vv6 = subgroupBroadcast(v6, 6u);
            let vv7 = subgroupBroadcast(v6, 7u);
            acc_a[6] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[6] * corra))))))));
            acc_b[6] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[6] * corrb))))))));
        }
        if (7u < V4) {
            let v7 = ldv(vr, 7u);
            let vv0 = subgroupBroadcast(v7, 0u);
            let vv1 = subgroupBroadcast(v7, 1u);
            let vv2 = subgroupBroadcast(v7, 2u);
            let vv3 = subgroupBroadcast(v7, 3u);
            let vv4 = subgroupBroadcast(v7, 4u);
            let vv5 = subgroupBroadcast(v7, 5u);
            let vv6 = subgroupBroadcast(v7, 6u);
            let vv7 = subgroupBroadcast(v7, 7u);
            acc_a[7] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[7] * corra))))))));
            acc_b[7] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[7] * corrb))))))));
        }
        if (8u < V4) {
            let v8 = ldv(vr, 8u);
            let vv0 = subgroupBroadcast(v8, 0u);
            let vv1 = subgroupBroadcast(v8, 1u);
            let vv2 = subgroupBroadcast(v8, 2u);
            let vv3 = subgroupBroadcast(v8, 3u);
            let vv4 = subgroupBroadcast(v8, 4u);
            let vv5 = subgroupBroadcast(v8, 5u);
            let vv6 = subgroupBroadcast(v8, 6u);
            let vv7 = subgroupBroadcast(v8, 7u);
            acc_a[8] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[8] * corra))))))));
            acc_b[8] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[8] * corrb))))))));
        }
        if (9u < V4) {
            let v9 = ldv(vr, 9u);
            let vv0 = subgroupBroadcast(v9, 0u);
            let vv1 = subgroupBroadcast(v9, 1u);
            let vv2 = subgroupBroadcast(v9, 2u);
            let vv3 = subgroupBroadcast(v9, 3u);
            let vv4 = subgroupBroadcast(v9, 4u);
            let vv5 = subgroupBroadcast(v9, 5u);
            let vv6 = subgroupBroadcast(v9, 6u);
            let vv7 = subgroupBroadcast(v9, 7u);
            acc_a[9] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[9] * corra))))))));
            acc_b[9] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[9] * corrb))))))));
        }
        if (10u < V4) {
            let v10 = ldv(vr, 10u);
            let vv0 = subgroupBroadcast(v10, 0u);
            let vv1 = subgroupBroadcast(v10, 1u);
            let vv2 = subgroupBroadcast(v10, 2u);
            let vv3 = subgroupBroadcast(v10, 3u);
            let vv4 = subgroupBroadcast(v10, 4u);
            let vv5 = subgroupBroadcast(v10, 5u);
            let vv6 = subgroupBroadcast(v10, 6u);
            let vv7 = subgroupBroadcast(v10, 7u);
            acc_a[10] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[10] * corra))))))));
            acc_b[10] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[10] * corrb))))))));
        }
        if (11u < V4) {
            let v11 = ldv(vr, 11u);
            let vv0 = subgroupBroadcast(v11, 0u);
            let vv1 = subgroupBroadcast(v11, 1u);
            let vv2 = subgroupBroadcast(v11, 2u);
            let vv3 = subgroupBroadcast(v11, 3u);
            let vv4 = subgroupBroadcast(v11, 4u);
            let vv5 = subgroupBroadcast(v11, 5u);
            let vv6 = subgroupBroadcast(v11, 6u);
            let vv7 = subgroupBroadcast(v11, 7u);
            acc_a[11] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[11] * corra))))))));
            acc_b[11] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[11] * corrb))))))));
        }
        if (12u < V4) {
            let v12 = ldv(vr, 12u);
            let vv0 = subgroupBroadcast(v12, 0u);
            let vv1 = subgroupBroadcast(v12, 1u);
            let vv2 = subgroupBroadcast(v12, 2u);
            let vv3 = subgroupBroadcast(v12, 3u);
            let vv4 = subgroupBroadcast(v12, 4u);
            let vv5 = subgroupBroadcast(v12, 5u);
            let vv6 = subgroupBroadcast(v12, 6u);
            let vv7 = subgroupBroadcast(v12, 7u);
            acc_a[12] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[12] * corra))))))));
            acc_b[12] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[12] * corrb))))))));
        }
        if (13u < V4) {
            let v13 = ldv(vr, 13u);
            let vv0 = subgroupBroadcast(v13, 0u);
            let vv1 = subgroupBroadcast(v13, 1u);
            let vv2 = subgroupBroadcast(v13, 2u);
            let vv3 = subgroupBroadcast(v13, 3u);
            let vv4 = subgroupBroadcast(v13, 4u);
            let vv5 = subgroupBroadcast(v13, 5u);
            let vv6 = subgroupBroadcast(v13, 6u);
            let vv7 = subgroupBroadcast(v13, 7u);
            acc_a[13] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[13] * corra))))))));
            acc_b[13] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[13] * corrb))))))));
        }
        if (14u < V4) {
            let v14 = ldv(vr, 14u);
            let vv0 = subgroupBroadcast(v14, 0u);
            let vv1 = subgroupBroadcast(v14, 1u);
            let vv2 = subgroupBroadcast(v14, 2u);
            let vv3 = subgroupBroadcast(v14, 3u);
            let vv4 = subgroupBroadcast(v14, 4u);
            let vv5 = subgroupBroadcast(v14, 5u);
            let vv6 = subgroupBroadcast(v14, 6u);
            let vv7 = subgroupBroadcast(v14, 7u);
            acc_a[14] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[14] * corra))))))));
            acc_b[14] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[14] * corrb))))))));
        }
        if (15u < V4) {
            let v15 = ldv(vr, 15u);
            let vv0 = subgroupBroadcast(v15, 0u);
            let vv1 = subgroupBroadcast(v15, 1u);
            let vv2 = subgroupBroadcast(v15, 2u);
            let vv3 = subgroupBroadcast(v15, 3u);
            let vv4 = subgroupBroadcast(v15, 4u);
            let vv5 = subgroupBroadcast(v15, 5u);
            let vv6 = subgroupBroadcast(v15, 6u);
            let vv7 = subgroupBroadcast(v15, 7u);
            acc_a[15] = fma(vec4<f32>(pa7), vv7, fma(vec4<f32>(pa6), vv6, fma(vec4<f32>(pa5), vv5, fma(vec4<f32>(pa4), vv4, fma(vec4<f32>(pa3), vv3, fma(vec4<f32>(pa2), vv2, fma(vec4<f32>(pa1), vv1, fma(vec4<f32>(pa0), vv0, acc_a[15] * corra))))))));
            acc_b[15] = fma(vec4<f32>(pb7), vv7, fma(vec4<f32>(pb6), vv6, fma(vec4<f32>(pb5), vv5, fma(vec4<f32>(pb4), vv4, fma(vec4<f32>(pb3), vv3, fma(vec4<f32>(pb2), vv2, fma(vec4<f32>(pb1), vv1, fma(vec4<f32>(pb0), vv0, acc_b[15] * corrb))))))));
        }
    }
    if (qa < p.tq) {
        let ob = b * p.o_bs + qa * p.o_rs + h * V4;
        let inv = 1.0 / la;
        if (0u < V4) {
            out[ob + 0u] = acc_a[0] * inv;
        }
        if (1u < V4) {
            out[ob + 1u] = acc_a[1] * inv;
        }
        if (2u < V4) {
            out[ob + 2u] = acc_a[2] * inv;
        }
        if (3u < V4) {
            out[ob + 3u] = acc_a[3] * inv;
        }
        if (4u < V4) {
            out[ob + 4u] = acc_a[4] * inv;
        }
        if (5u < V4) {
            out[ob + 5u] = acc_a[5] * inv;
        }
        if (6u < V4) {
            out[ob + 6u] = acc_a[6] * inv;
        }
        if (7u < V4) {
            out[ob + 7u] = acc_a[7] * inv;
        }
        if (8u < V4) {
            out[ob + 8u] = acc_a[8] * inv;
        }
        if (9u < V4) {
            out[ob + 9u] = acc_a[9] * inv;
        }
        if (10u < V4) {
            out[ob + 10u] = acc_a[10] * inv;
        }
        if (11u < V4) {
            out[ob + 11u] = acc_a[11] * inv;
        }
        if (12u < V4) {
            out[ob + 12u] = acc_a[12] * inv;
        }
        if (13u < V4) {
            out[ob + 13u] = acc_a[13] * inv;
        }
        if (14u < V4) {
            out[ob + 14u] = acc_a[14] * inv;
        }
        if (15u < V4) {
            out[ob + 15u] = acc_a[15] * inv;
        }
    }
    if (qb < p.tq) {
        let ob = b * p.o_bs + qb * p.o_rs + h * V4;
        let inv = 1.0 / lb;
        if (0u < V4) {
            out[ob + 0u] = acc_b[0] * inv;
        }
        if (1u < V4) {
            out[ob + 1u] = acc_b[1] * inv;
        }
        if (2u < V4) {
            out[ob + 2u] = acc_b[2] * inv;
        }
        if (3u < V4) {
            out[ob + 3u] = acc_b[3] * inv;
        }
        if (4u < V4) {
            out[ob + 4u] = acc_b[4] * inv;
        }
        if (5u < V4) {
            out[ob + 5u] = acc_b[5] * inv;
        }
        if (6u < V4) {
            out[ob + 6u] = acc_b[6] * inv;
        }
        if (7u < V4) {
            out[ob + 7u] = acc_b[7] * inv;
        }
        if (8u < V4) {
            out[ob + 8u] = acc_b[8] * inv;
        }
        if (9u < V4) {
            out[ob + 9u] = acc_b[9] * inv;
        }
        if (10u < V4) {
            out[ob + 10u] = acc_b[10] * inv;
        }
        if (11u < V4) {
            out[ob + 11u] = acc_b[11] * inv;
        }
        if (12u < V4) {
            out[ob + 12u] = acc_b[12] * inv;
        }
        if (13u < V4) {
            out[ob + 13u] = acc_b[13] * inv;
        }
        if (14u < V4) {
            out[ob + 14u] = acc_b[14] * inv;
        }
        if (15u < V4) {
            out[ob + 15u] = acc_b[15] * inv;
        }
    }
}
