// GENERATED from shaders/templates/attention_sg.wgsl.in by src/gpu/kernelgen.rs (HD=64, SG=8, QPL=2); edit the template.
// Fused multi-head attention with online softmax (fast, subgroups).
// Same contract and strided vec4 layout as attention.wgsl (attention_io.wgsl).
// Tiling: one workgroup = one subgroup of SG >= 8 lanes (specialized to the
// adapter's fixed subgroup size) takes QPL*SG queries of one (batch, head):
// lane l owns queries wg.x*QPL*SG + l + SG*i (i < QPL), with their q and output
// accumulators in registers (HD/4 vec4 each), so every key/value load serves QPL
// queries per lane (the launcher takes QPL = 2 up to HD = 64, 1 beyond, to bound
// registers). Keys are taken 8 at a time: lane l loads key and value k0 + l%8,
// and every lane reads key/value j from lane j with a constant-lane
// subgroupBroadcast. So each key/value element is loaded once per QPL*SG
// queries, with no shared memory and no barrier. The generator unrolls the head
// dimension (HD/4 vec4 slots, HD any multiple of 4 up to 256), the 8 keys of a
// block and the QPL queries; only the key-block loop is a loop: on CPU drivers
// (lavapipe) un-unrolled loops and per-lane loads dominate.

// Attention contract (shared by attention.wgsl and attention_sg.wgsl): q, k, v,
// out are strided row views of f32 buffers bound as vec4 arrays; every
// offset/stride is in vec4 units: element (b, t, h, d) of q is
// q[q_off + b*q_bs + t*q_rs + h*HD/4 + d/4].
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
const QPL: u32 = 2u;

fn fma4(a: vec4<f32>, b: vec4<f32>, c: f32) -> f32 {
    return fma(a.w, b.w, fma(a.z, b.z, fma(a.y, b.y, fma(a.x, b.x, c))));
}

@compute @workgroup_size(SG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    let b = wg.z;
    let h = wg.y;
    let qh = p.q_off + b * p.q_bs + h * V4;
    let qi0 = wg.x * QPL * SG + 0u * SG + lane;
    let qr0 = qh + min(qi0, p.tq - 1u) * p.q_rs;
    let q0_0 = q[qr0 + 0u] * p.scale;
    let q0_1 = q[qr0 + 1u] * p.scale;
    let q0_2 = q[qr0 + 2u] * p.scale;
    let q0_3 = q[qr0 + 3u] * p.scale;
    let q0_4 = q[qr0 + 4u] * p.scale;
    let q0_5 = q[qr0 + 5u] * p.scale;
    let q0_6 = q[qr0 + 6u] * p.scale;
    let q0_7 = q[qr0 + 7u] * p.scale;
    let q0_8 = q[qr0 + 8u] * p.scale;
    let q0_9 = q[qr0 + 9u] * p.scale;
    let q0_10 = q[qr0 + 10u] * p.scale;
    let q0_11 = q[qr0 + 11u] * p.scale;
    let q0_12 = q[qr0 + 12u] * p.scale;
    let q0_13 = q[qr0 + 13u] * p.scale;
    let q0_14 = q[qr0 + 14u] * p.scale;
    let q0_15 = q[qr0 + 15u] * p.scale;
    var acc0: array<vec4<f32>, V4>;
    var m0 = -3.0e38;
    var l0 = 0.0;
    let qi1 = wg.x * QPL * SG + 1u * SG + lane;
    let qr1 = qh + min(qi1, p.tq - 1u) * p.q_rs;
    let q1_0 = q[qr1 + 0u] * p.scale;
    let q1_1 = q[qr1 + 1u] * p.scale;
    let q1_2 = q[qr1 + 2u] * p.scale;
    let q1_3 = q[qr1 + 3u] * p.scale;
    let q1_4 = q[qr1 + 4u] * p.scale;
    let q1_5 = q[qr1 + 5u] * p.scale;
    let q1_6 = q[qr1 + 6u] * p.scale;
    let q1_7 = q[qr1 + 7u] * p.scale;
    let q1_8 = q[qr1 + 8u] * p.scale;
    let q1_9 = q[qr1 + 9u] * p.scale;
    let q1_10 = q[qr1 + 10u] * p.scale;
    let q1_11 = q[qr1 + 11u] * p.scale;
    let q1_12 = q[qr1 + 12u] * p.scale;
    let q1_13 = q[qr1 + 13u] * p.scale;
    let q1_14 = q[qr1 + 14u] * p.scale;
    let q1_15 = q[qr1 + 15u] * p.scale;
    var acc1: array<vec4<f32>, V4>;
    var m1 = -3.0e38;
    var l1 = 0.0;
    let kb = p.k_off + b * p.k_bs + h * V4;
    let vb = p.v_off + b * p.v_bs + h * V4;
    let l8 = lane & 7u;
    for (var k0 = 0u; k0 < p.tk; k0 = k0 + 8u) {
        let n = min(8u, p.tk - k0);
        let key = k0 + min(l8, n - 1u);
        let kr = kb + key * p.k_rs;
        let vr = vb + key * p.v_rs;
        // Scores s<i>_<j> of query i against key k0 + j.
        var s0_0 = 0.0;
        var s0_1 = 0.0;
        var s0_2 = 0.0;
        var s0_3 = 0.0;
        var s0_4 = 0.0;
        var s0_5 = 0.0;
        var s0_6 = 0.0;
        var s0_7 = 0.0;
        var s1_0 = 0.0;
        var s1_1 = 0.0;
        var s1_2 = 0.0;
        var s1_3 = 0.0;
        var s1_4 = 0.0;
        var s1_5 = 0.0;
        var s1_6 = 0.0;
        var s1_7 = 0.0;
        {
            let kd = k[kr + 0u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_0, kk0, s0_0);
            s1_0 = fma4(q1_0, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_0, kk1, s0_1);
            s1_1 = fma4(q1_0, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_0, kk2, s0_2);
            s1_2 = fma4(q1_0, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_0, kk3, s0_3);
            s1_3 = fma4(q1_0, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_0, kk4, s0_4);
            s1_4 = fma4(q1_0, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_0, kk5, s0_5);
            s1_5 = fma4(q1_0, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_0, kk6, s0_6);
            s1_6 = fma4(q1_0, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_0, kk7, s0_7);
            s1_7 = fma4(q1_0, kk7, s1_7);
        }
        {
            let kd = k[kr + 1u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_1, kk0, s0_0);
            s1_0 = fma4(q1_1, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_1, kk1, s0_1);
            s1_1 = fma4(q1_1, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_1, kk2, s0_2);
            s1_2 = fma4(q1_1, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_1, kk3, s0_3);
            s1_3 = fma4(q1_1, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_1, kk4, s0_4);
            s1_4 = fma4(q1_1, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_1, kk5, s0_5);
            s1_5 = fma4(q1_1, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_1, kk6, s0_6);
            s1_6 = fma4(q1_1, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_1, kk7, s0_7);
            s1_7 = fma4(q1_1, kk7, s1_7);
        }
        {
            let kd = k[kr + 2u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_2, kk0, s0_0);
            s1_0 = fma4(q1_2, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_2, kk1, s0_1);
            s1_1 = fma4(q1_2, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_2, kk2, s0_2);
            s1_2 = fma4(q1_2, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_2, kk3, s0_3);
            s1_3 = fma4(q1_2, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_2, kk4, s0_4);
            s1_4 = fma4(q1_2, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_2, kk5, s0_5);
            s1_5 = fma4(q1_2, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_2, kk6, s0_6);
            s1_6 = fma4(q1_2, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_2, kk7, s0_7);
            s1_7 = fma4(q1_2, kk7, s1_7);
        }
        {
            let kd = k[kr + 3u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_3, kk0, s0_0);
            s1_0 = fma4(q1_3, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_3, kk1, s0_1);
            s1_1 = fma4(q1_3, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_3, kk2, s0_2);
            s1_2 = fma4(q1_3, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_3, kk3, s0_3);
            s1_3 = fma4(q1_3, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_3, kk4, s0_4);
            s1_4 = fma4(q1_3, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_3, kk5, s0_5);
            s1_5 = fma4(q1_3, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_3, kk6, s0_6);
            s1_6 = fma4(q1_3, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_3, kk7, s0_7);
            s1_7 = fma4(q1_3, kk7, s1_7);
        }
        {
            let kd = k[kr + 4u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_4, kk0, s0_0);
            s1_0 = fma4(q1_4, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_4, kk1, s0_1);
            s1_1 = fma4(q1_4, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_4, kk2, s0_2);
            s1_2 = fma4(q1_4, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_4, kk3, s0_3);
            s1_3 = fma4(q1_4, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_4, kk4, s0_4);
            s1_4 = fma4(q1_4, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_4, kk5, s0_5);
            s1_5 = fma4(q1_4, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_4, kk6, s0_6);
            s1_6 = fma4(q1_4, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_4, kk7, s0_7);
            s1_7 = fma4(q1_4, kk7, s1_7);
        }
        {
            let kd = k[kr + 5u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_5, kk0, s0_0);
            s1_0 = fma4(q1_5, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_5, kk1, s0_1);
            s1_1 = fma4(q1_5, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_5, kk2, s0_2);
            s1_2 = fma4(q1_5, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_5, kk3, s0_3);
            s1_3 = fma4(q1_5, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_5, kk4, s0_4);
            s1_4 = fma4(q1_5, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_5, kk5, s0_5);
            s1_5 = fma4(q1_5, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_5, kk6, s0_6);
            s1_6 = fma4(q1_5, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_5, kk7, s0_7);
            s1_7 = fma4(q1_5, kk7, s1_7);
        }
        {
            let kd = k[kr + 6u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_6, kk0, s0_0);
            s1_0 = fma4(q1_6, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_6, kk1, s0_1);
            s1_1 = fma4(q1_6, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_6, kk2, s0_2);
            s1_2 = fma4(q1_6, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_6, kk3, s0_3);
            s1_3 = fma4(q1_6, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_6, kk4, s0_4);
            s1_4 = fma4(q1_6, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_6, kk5, s0_5);
            s1_5 = fma4(q1_6, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_6, kk6, s0_6);
            s1_6 = fma4(q1_6, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_6, kk7, s0_7);
            s1_7 = fma4(q1_6, kk7, s1_7);
        }
        {
            let kd = k[kr + 7u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_7, kk0, s0_0);
            s1_0 = fma4(q1_7, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_7, kk1, s0_1);
            s1_1 = fma4(q1_7, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_7, kk2, s0_2);
            s1_2 = fma4(q1_7, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_7, kk3, s0_3);
            s1_3 = fma4(q1_7, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_7, kk4, s0_4);
            s1_4 = fma4(q1_7, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_7, kk5, s0_5);
            s1_5 = fma4(q1_7, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_7, kk6, s0_6);
            s1_6 = fma4(q1_7, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_7, kk7, s0_7);
            s1_7 = fma4(q1_7, kk7, s1_7);
        }
        {
            let kd = k[kr + 8u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_8, kk0, s0_0);
            s1_0 = fma4(q1_8, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_8, kk1, s0_1);
            s1_1 = fma4(q1_8, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_8, kk2, s0_2);
            s1_2 = fma4(q1_8, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_8, kk3, s0_3);
            s1_3 = fma4(q1_8, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_8, kk4, s0_4);
            s1_4 = fma4(q1_8, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_8, kk5, s0_5);
            s1_5 = fma4(q1_8, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_8, kk6, s0_6);
            s1_6 = fma4(q1_8, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_8, kk7, s0_7);
            s1_7 = fma4(q1_8, kk7, s1_7);
        }
        {
            let kd = k[kr + 9u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_9, kk0, s0_0);
            s1_0 = fma4(q1_9, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_9, kk1, s0_1);
            s1_1 = fma4(q1_9, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_9, kk2, s0_2);
            s1_2 = fma4(q1_9, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_9, kk3, s0_3);
            s1_3 = fma4(q1_9, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_9, kk4, s0_4);
            s1_4 = fma4(q1_9, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_9, kk5, s0_5);
            s1_5 = fma4(q1_9, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_9, kk6, s0_6);
            s1_6 = fma4(q1_9, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_9, kk7, s0_7);
            s1_7 = fma4(q1_9, kk7, s1_7);
        }
        {
            let kd = k[kr + 10u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_10, kk0, s0_0);
            s1_0 = fma4(q1_10, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_10, kk1, s0_1);
            s1_1 = fma4(q1_10, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_10, kk2, s0_2);
            s1_2 = fma4(q1_10, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_10, kk3, s0_3);
            s1_3 = fma4(q1_10, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_10, kk4, s0_4);
            s1_4 = fma4(q1_10, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_10, kk5, s0_5);
            s1_5 = fma4(q1_10, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_10, kk6, s0_6);
            s1_6 = fma4(q1_10, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_10, kk7, s0_7);
            s1_7 = fma4(q1_10, kk7, s1_7);
        }
        {
            let kd = k[kr + 11u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_11, kk0, s0_0);
            s1_0 = fma4(q1_11, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_11, kk1, s0_1);
            s1_1 = fma4(q1_11, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_11, kk2, s0_2);
            s1_2 = fma4(q1_11, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_11, kk3, s0_3);
            s1_3 = fma4(q1_11, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_11, kk4, s0_4);
            s1_4 = fma4(q1_11, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_11, kk5, s0_5);
            s1_5 = fma4(q1_11, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_11, kk6, s0_6);
            s1_6 = fma4(q1_11, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_11, kk7, s0_7);
            s1_7 = fma4(q1_11, kk7, s1_7);
        }
        {
            let kd = k[kr + 12u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_12, kk0, s0_0);
            s1_0 = fma4(q1_12, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_12, kk1, s0_1);
            s1_1 = fma4(q1_12, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_12, kk2, s0_2);
            s1_2 = fma4(q1_12, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_12, kk3, s0_3);
            s1_3 = fma4(q1_12, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_12, kk4, s0_4);
            s1_4 = fma4(q1_12, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_12, kk5, s0_5);
            s1_5 = fma4(q1_12, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_12, kk6, s0_6);
            s1_6 = fma4(q1_12, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_12, kk7, s0_7);
            s1_7 = fma4(q1_12, kk7, s1_7);
        }
        {
            let kd = k[kr + 13u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_13, kk0, s0_0);
            s1_0 = fma4(q1_13, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_13, kk1, s0_1);
            s1_1 = fma4(q1_13, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_13, kk2, s0_2);
            s1_2 = fma4(q1_13, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_13, kk3, s0_3);
            s1_3 = fma4(q1_13, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_13, kk4, s0_4);
            s1_4 = fma4(q1_13, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_13, kk5, s0_5);
            s1_5 = fma4(q1_13, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_13, kk6, s0_6);
            s1_6 = fma4(q1_13, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_13, kk7, s0_7);
            s1_7 = fma4(q1_13, kk7, s1_7);
        }
        {
            let kd = k[kr + 14u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_14, kk0, s0_0);
            s1_0 = fma4(q1_14, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_14, kk1, s0_1);
            s1_1 = fma4(q1_14, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_14, kk2, s0_2);
            s1_2 = fma4(q1_14, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_14, kk3, s0_3);
            s1_3 = fma4(q1_14, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_14, kk4, s0_4);
            s1_4 = fma4(q1_14, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_14, kk5, s0_5);
            s1_5 = fma4(q1_14, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_14, kk6, s0_6);
            s1_6 = fma4(q1_14, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_14, kk7, s0_7);
            s1_7 = fma4(q1_14, kk7, s1_7);
        }
        {
            let kd = k[kr + 15u];
            let kk0 = subgroupBroadcast(kd, 0u);
            s0_0 = fma4(q0_15, kk0, s0_0);
            s1_0 = fma4(q1_15, kk0, s1_0);
            let kk1 = subgroupBroadcast(kd, 1u);
            s0_1 = fma4(q0_15, kk1, s0_1);
            s1_1 = fma4(q1_15, kk1, s1_1);
            let kk2 = subgroupBroadcast(kd, 2u);
            s0_2 = fma4(q0_15, kk2, s0_2);
            s1_2 = fma4(q1_15, kk2, s1_2);
            let kk3 = subgroupBroadcast(kd, 3u);
            s0_3 = fma4(q0_15, kk3, s0_3);
            s1_3 = fma4(q1_15, kk3, s1_3);
            let kk4 = subgroupBroadcast(kd, 4u);
            s0_4 = fma4(q0_15, kk4, s0_4);
            s1_4 = fma4(q1_15, kk4, s1_4);
            let kk5 = subgroupBroadcast(kd, 5u);
            s0_5 = fma4(q0_15, kk5, s0_5);
            s1_5 = fma4(q1_15, kk5, s1_5);
            let kk6 = subgroupBroadcast(kd, 6u);
            s0_6 = fma4(q0_15, kk6, s0_6);
            s1_6 = fma4(q1_15, kk6, s1_6);
            let kk7 = subgroupBroadcast(kd, 7u);
            s0_7 = fma4(q0_15, kk7, s0_7);
            s1_7 = fma4(q1_15, kk7, s1_7);
        }
        // Online softmax: keys past the end score -inf (key 0 always exists).
        s0_1 = select(-3.0e38, s0_1, 1u < n);
        s0_2 = select(-3.0e38, s0_2, 2u < n);
        s0_3 = select(-3.0e38, s0_3, 3u < n);
        s0_4 = select(-3.0e38, s0_4, 4u < n);
        s0_5 = select(-3.0e38, s0_5, 5u < n);
        s0_6 = select(-3.0e38, s0_6, 6u < n);
        s0_7 = select(-3.0e38, s0_7, 7u < n);
        let mt0 = max(max(max(m0, s0_0), max(s0_1, s0_2)), max(max(s0_3, s0_4), max(max(s0_5, s0_6), s0_7)));
        let corr0 = exp(m0 - mt0);
        let p0_0 = exp(s0_0 - mt0);
        let p0_1 = exp(s0_1 - mt0);
        let p0_2 = exp(s0_2 - mt0);
        let p0_3 = exp(s0_3 - mt0);
        let p0_4 = exp(s0_4 - mt0);
        let p0_5 = exp(s0_5 - mt0);
        let p0_6 = exp(s0_6 - mt0);
        let p0_7 = exp(s0_7 - mt0);
        l0 = fma(l0, corr0, ((p0_0 + p0_1) + (p0_2 + p0_3)) + ((p0_4 + p0_5) + (p0_6 + p0_7)));
        m0 = mt0;
        s1_1 = select(-3.0e38, s1_1, 1u < n);
        s1_2 = select(-3.0e38, s1_2, 2u < n);
        s1_3 = select(-3.0e38, s1_3, 3u < n);
        s1_4 = select(-3.0e38, s1_4, 4u < n);
        s1_5 = select(-3.0e38, s1_5, 5u < n);
        s1_6 = select(-3.0e38, s1_6, 6u < n);
        s1_7 = select(-3.0e38, s1_7, 7u < n);
        let mt1 = max(max(max(m1, s1_0), max(s1_1, s1_2)), max(max(s1_3, s1_4), max(max(s1_5, s1_6), s1_7)));
        let corr1 = exp(m1 - mt1);
        let p1_0 = exp(s1_0 - mt1);
        let p1_1 = exp(s1_1 - mt1);
        let p1_2 = exp(s1_2 - mt1);
        let p1_3 = exp(s1_3 - mt1);
        let p1_4 = exp(s1_4 - mt1);
        let p1_5 = exp(s1_5 - mt1);
        let p1_6 = exp(s1_6 - mt1);
        let p1_7 = exp(s1_7 - mt1);
        l1 = fma(l1, corr1, ((p1_0 + p1_1) + (p1_2 + p1_3)) + ((p1_4 + p1_5) + (p1_6 + p1_7)));
        m1 = mt1;
        {
            let vd = v[vr + 0u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[0] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[0] * corr0))))))));
            acc1[0] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[0] * corr1))))))));
        }
        {
            let vd = v[vr + 1u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[1] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[1] * corr0))))))));
            acc1[1] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[1] * corr1))))))));
        }
        {
            let vd = v[vr + 2u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[2] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[2] * corr0))))))));
            acc1[2] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[2] * corr1))))))));
        }
        {
            let vd = v[vr + 3u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[3] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[3] * corr0))))))));
            acc1[3] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[3] * corr1))))))));
        }
        {
            let vd = v[vr + 4u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[4] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[4] * corr0))))))));
            acc1[4] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[4] * corr1))))))));
        }
        {
            let vd = v[vr + 5u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[5] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[5] * corr0))))))));
            acc1[5] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[5] * corr1))))))));
        }
        {
            let vd = v[vr + 6u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[6] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[6] * corr0))))))));
            acc1[6] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[6] * corr1))))))));
        }
        {
            let vd = v[vr + 7u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[7] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[7] * corr0))))))));
            acc1[7] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[7] * corr1))))))));
        }
        {
            let vd = v[vr + 8u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[8] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[8] * corr0))))))));
            acc1[8] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[8] * corr1))))))));
        }
        {
            let vd = v[vr + 9u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[9] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[9] * corr0))))))));
            acc1[9] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[9] * corr1))))))));
        }
        {
            let vd = v[vr + 10u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[10] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[10] * corr0))))))));
            acc1[10] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[10] * corr1))))))));
        }
        {
            let vd = v[vr + 11u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[11] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[11] * corr0))))))));
            acc1[11] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[11] * corr1))))))));
        }
        {
            let vd = v[vr + 12u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[12] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[12] * corr0))))))));
            acc1[12] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[12] * corr1))))))));
        }
        {
            let vd = v[vr + 13u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[13] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[13] * corr0))))))));
            acc1[13] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[13] * corr1))))))));
        }
        {
            let vd = v[vr + 14u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[14] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[14] * corr0))))))));
            acc1[14] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[14] * corr1))))))));
        }
        {
            let vd = v[vr + 15u];
            let vv0 = subgroupBroadcast(vd, 0u);
            let vv1 = subgroupBroadcast(vd, 1u);
            let vv2 = subgroupBroadcast(vd, 2u);
            let vv3 = subgroupBroadcast(vd, 3u);
            let vv4 = subgroupBroadcast(vd, 4u);
            let vv5 = subgroupBroadcast(vd, 5u);
            let vv6 = subgroupBroadcast(vd, 6u);
            let vv7 = subgroupBroadcast(vd, 7u);
            acc0[15] = fma(vec4<f32>(p0_7), vv7, fma(vec4<f32>(p0_6), vv6, fma(vec4<f32>(p0_5), vv5, fma(vec4<f32>(p0_4), vv4, fma(vec4<f32>(p0_3), vv3, fma(vec4<f32>(p0_2), vv2, fma(vec4<f32>(p0_1), vv1, fma(vec4<f32>(p0_0), vv0, acc0[15] * corr0))))))));
            acc1[15] = fma(vec4<f32>(p1_7), vv7, fma(vec4<f32>(p1_6), vv6, fma(vec4<f32>(p1_5), vv5, fma(vec4<f32>(p1_4), vv4, fma(vec4<f32>(p1_3), vv3, fma(vec4<f32>(p1_2), vv2, fma(vec4<f32>(p1_1), vv1, fma(vec4<f32>(p1_0), vv0, acc1[15] * corr1))))))));
        }
    }
    if (qi0 < p.tq) {
        let ob = b * p.o_bs + qi0 * p.o_rs + h * V4;
        let inv = 1.0 / l0;
        out[ob + 0u] = acc0[0] * inv;
        out[ob + 1u] = acc0[1] * inv;
        out[ob + 2u] = acc0[2] * inv;
        out[ob + 3u] = acc0[3] * inv;
        out[ob + 4u] = acc0[4] * inv;
        out[ob + 5u] = acc0[5] * inv;
        out[ob + 6u] = acc0[6] * inv;
        out[ob + 7u] = acc0[7] * inv;
        out[ob + 8u] = acc0[8] * inv;
        out[ob + 9u] = acc0[9] * inv;
        out[ob + 10u] = acc0[10] * inv;
        out[ob + 11u] = acc0[11] * inv;
        out[ob + 12u] = acc0[12] * inv;
        out[ob + 13u] = acc0[13] * inv;
        out[ob + 14u] = acc0[14] * inv;
        out[ob + 15u] = acc0[15] * inv;
    }
    if (qi1 < p.tq) {
        let ob = b * p.o_bs + qi1 * p.o_rs + h * V4;
        let inv = 1.0 / l1;
        out[ob + 0u] = acc1[0] * inv;
        out[ob + 1u] = acc1[1] * inv;
        out[ob + 2u] = acc1[2] * inv;
        out[ob + 3u] = acc1[3] * inv;
        out[ob + 4u] = acc1[4] * inv;
        out[ob + 5u] = acc1[5] * inv;
        out[ob + 6u] = acc1[6] * inv;
        out[ob + 7u] = acc1[7] * inv;
        out[ob + 8u] = acc1[8] * inv;
        out[ob + 9u] = acc1[9] * inv;
        out[ob + 10u] = acc1[10] * inv;
        out[ob + 11u] = acc1[11] * inv;
        out[ob + 12u] = acc1[12] * inv;
        out[ob + 13u] = acc1[13] * inv;
        out[ob + 14u] = acc1[14] * inv;
        out[ob + 15u] = acc1[15] * inv;
    }
}
