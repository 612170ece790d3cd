// GENERATED from shaders/templates/attention.wgsl.in by src/gpu/kernelgen.rs (HD=64); edit the template.
// Fused multi-head attention with online softmax (portable).
// out[b, i, h] = sum_j softmax_j(q_i . k_j * scale) v_j, per head h, without ever
// storing the Tq x Tk score matrix.
// Layout: see attention_io.wgsl. Reading q/k/v as strided views takes them
// straight out of a fused qkv buffer, and k/v with batch stride 0 share one
// memory across a batch.
// Tiling: a 64-invocation workgroup takes 64 queries of one (batch, head)
// (grid: ceil(Tq/64) x heads x batch); keys and values pass through shared memory
// KT (<= 1024/HD, a multiple of 4) at a time (2 x 1024 floats = 8 KiB). HD (head
// dim, multiple of 4, <= 256) is a generator parameter: the query vector and the
// accumulator are unrolled into HD/4 vec4 registers, and keys are taken 4 at a
// time (scores in registers, one softmax rescale per 4 keys), so no private
// array is indexed by a loop variable (CPU drivers such as SwiftShader keep
// those in per-lane memory). Out-of-range keys are zero-loaded and masked by
// `select`, without early returns (see linear.wgsl.in on SwiftShader).
// RoPE, when needed, is applied beforehand by rope.wgsl.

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
const KT: u32 = 1024u / HD / 4u * 4u;
const WG: u32 = 64u;

var<workgroup> ks: array<vec4<f32>, 256>;
var<workgroup> vs: array<vec4<f32>, 256>;
@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let b = wg.z;
    let h = wg.y;
    let qi = wg.x * WG + li;
    let valid = qi < p.tq;
    let qrow = min(qi, p.tq - 1u);
    let qbase = p.q_off + b * p.q_bs + qrow * p.q_rs + h * V4;
    let q0 = q[qbase + 0u] * p.scale;
    var acc0 = vec4<f32>(0.0);
    let q1 = q[qbase + 1u] * p.scale;
    var acc1 = vec4<f32>(0.0);
    let q2 = q[qbase + 2u] * p.scale;
    var acc2 = vec4<f32>(0.0);
    let q3 = q[qbase + 3u] * p.scale;
    var acc3 = vec4<f32>(0.0);
    let q4 = q[qbase + 4u] * p.scale;
    var acc4 = vec4<f32>(0.0);
    let q5 = q[qbase + 5u] * p.scale;
    var acc5 = vec4<f32>(0.0);
    let q6 = q[qbase + 6u] * p.scale;
    var acc6 = vec4<f32>(0.0);
    let q7 = q[qbase + 7u] * p.scale;
    var acc7 = vec4<f32>(0.0);
    let q8 = q[qbase + 8u] * p.scale;
    var acc8 = vec4<f32>(0.0);
    let q9 = q[qbase + 9u] * p.scale;
    var acc9 = vec4<f32>(0.0);
    let q10 = q[qbase + 10u] * p.scale;
    var acc10 = vec4<f32>(0.0);
    let q11 = q[qbase + 11u] * p.scale;
    var acc11 = vec4<f32>(0.0);
    let q12 = q[qbase + 12u] * p.scale;
    var acc12 = vec4<f32>(0.0);
    let q13 = q[qbase + 13u] * p.scale;
    var acc13 = vec4<f32>(0.0);
    let q14 = q[qbase + 14u] * p.scale;
    var acc14 = vec4<f32>(0.0);
    let q15 = q[qbase + 15u] * p.scale;
    var acc15 = vec4<f32>(0.0);
    var m = -3.0e38;
    var l = 0.0;
    let kb = p.k_off + b * p.k_bs + h * V4;
    let vb = p.v_off + b * p.v_bs + h * V4;
    for (var k0 = 0u; k0 < p.tk; k0 = k0 + KT) {
        for (var e = li; e < KT * V4; e = e + WG) {
            let key = k0 + e / V4;
            let d = e % V4;
            var kx = vec4<f32>(0.0);
            var vx = vec4<f32>(0.0);
            if (key < p.tk) {
                kx = k[kb + key * p.k_rs + d];
                vx = v[vb + key * p.v_rs + d];
            }
            ks[e] = kx;
            vs[e] = vx;
        }
        workgroupBarrier();
        let n = min(KT, p.tk - k0);
        for (var j = 0u; j < n; j = j + 4u) {
            let base = j * V4;
            var s0 = 0.0;
            s0 = s0 + dot(q0, ks[base + 0u]);
            s0 = s0 + dot(q1, ks[base + 1u]);
            s0 = s0 + dot(q2, ks[base + 2u]);
            s0 = s0 + dot(q3, ks[base + 3u]);
            s0 = s0 + dot(q4, ks[base + 4u]);
            s0 = s0 + dot(q5, ks[base + 5u]);
            s0 = s0 + dot(q6, ks[base + 6u]);
            s0 = s0 + dot(q7, ks[base + 7u]);
            s0 = s0 + dot(q8, ks[base + 8u]);
            s0 = s0 + dot(q9, ks[base + 9u]);
            s0 = s0 + dot(q10, ks[base + 10u]);
            s0 = s0 + dot(q11, ks[base + 11u]);
            s0 = s0 + dot(q12, ks[base + 12u]);
            s0 = s0 + dot(q13, ks[base + 13u]);
            s0 = s0 + dot(q14, ks[base + 14u]);
            s0 = s0 + dot(q15, ks[base + 15u]);
            s0 = select(-3.0e38, s0, j + 0u < n);
            var s1 = 0.0;
            s1 = s1 + dot(q0, ks[base + 16u]);
            s1 = s1 + dot(q1, ks[base + 17u]);
            s1 = s1 + dot(q2, ks[base + 18u]);
            s1 = s1 + dot(q3, ks[base + 19u]);
            s1 = s1 + dot(q4, ks[base + 20u]);
            s1 = s1 + dot(q5, ks[base + 21u]);
            s1 = s1 + dot(q6, ks[base + 22u]);
            s1 = s1 + dot(q7, ks[base + 23u]);
            s1 = s1 + dot(q8, ks[base + 24u]);
            s1 = s1 + dot(q9, ks[base + 25u]);
            s1 = s1 + dot(q10, ks[base + 26u]);
            s1 = s1 + dot(q11, ks[base + 27u]);
            s1 = s1 + dot(q12, ks[base + 28u]);
            s1 = s1 + dot(q13, ks[base + 29u]);
            s1 = s1 + dot(q14, ks[base + 30u]);
            s1 = s1 + dot(q15, ks[base + 31u]);
            s1 = select(-3.0e38, s1, j + 1u < n);
            var s2 = 0.0;
            s2 = s2 + dot(q0, ks[base + 32u]);
            s2 = s2 + dot(q1, ks[base + 33u]);
            s2 = s2 + dot(q2, ks[base + 34u]);
            s2 = s2 + dot(q3, ks[base + 35u]);
            s2 = s2 + dot(q4, ks[base + 36u]);
            s2 = s2 + dot(q5, ks[base + 37u]);
            s2 = s2 + dot(q6, ks[base + 38u]);
            s2 = s2 + dot(q7, ks[base + 39u]);
            s2 = s2 + dot(q8, ks[base + 40u]);
            s2 = s2 + dot(q9, ks[base + 41u]);
            s2 = s2 + dot(q10, ks[base + 42u]);
            s2 = s2 + dot(q11, ks[base + 43u]);
            s2 = s2 + dot(q12, ks[base + 44u]);
            s2 = s2 + dot(q13, ks[base + 45u]);
            s2 = s2 + dot(q14, ks[base + 46u]);
            s2 = s2 + dot(q15, ks[base + 47u]);
            s2 = select(-3.0e38, s2, j + 2u < n);
            var s3 = 0.0;
            s3 = s3 + dot(q0, ks[base + 48u]);
            s3 = s3 + dot(q1, ks[base + 49u]);
            s3 = s3 + dot(q2, ks[base + 50u]);
            s3 = s3 + dot(q3, ks[base + 51u]);
            s3 = s3 + dot(q4, ks[base + 52u]);
            s3 = s3 + dot(q5, ks[base + 53u]);
            s3 = s3 + dot(q6, ks[base + 54u]);
            s3 = s3 + dot(q7, ks[base + 55u]);
            s3 = s3 + dot(q8, ks[base + 56u]);
            s3 = s3 + dot(q9, ks[base + 57u]);
            s3 = s3 + dot(q10, ks[base + 58u]);
            s3 = s3 + dot(q11, ks[base + 59u]);
            s3 = s3 + dot(q12, ks[base + 60u]);
            s3 = s3 + dot(q13, ks[base + 61u]);
            s3 = s3 + dot(q14, ks[base + 62u]);
            s3 = s3 + dot(q15, ks[base + 63u]);
            s3 = select(-3.0e38, s3, j + 3u < n);
            let mt = max(m, max(max(s0, s1), max(s2, s3)));
            let corr = exp(m - mt);
            let p0 = exp(s0 - mt);
            let p1 = exp(s1 - mt);
            let p2 = exp(s2 - mt);
            let p3 = exp(s3 - mt);
            l = l * corr + (p0 + p1) + (p2 + p3);
            acc0 = acc0 * corr + p0 * vs[base + 0u] + p1 * vs[base + 16u] + p2 * vs[base + 32u] + p3 * vs[base + 48u];
            acc1 = acc1 * corr + p0 * vs[base + 1u] + p1 * vs[base + 17u] + p2 * vs[base + 33u] + p3 * vs[base + 49u];
            acc2 = acc2 * corr + p0 * vs[base + 2u] + p1 * vs[base + 18u] + p2 * vs[base + 34u] + p3 * vs[base + 50u];
            acc3 = acc3 * corr + p0 * vs[base + 3u] + p1 * vs[base + 19u] + p2 * vs[base + 35u] + p3 * vs[base + 51u];
            acc4 = acc4 * corr + p0 * vs[base + 4u] + p1 * vs[base + 20u] + p2 * vs[base + 36u] + p3 * vs[base + 52u];
            acc5 = acc5 * corr + p0 * vs[base + 5u] + p1 * vs[base + 21u] + p2 * vs[base + 37u] + p3 * vs[base + 53u];
            acc6 = acc6 * corr + p0 * vs[base + 6u] + p1 * vs[base + 22u] + p2 * vs[base + 38u] + p3 * vs[base + 54u];
            acc7 = acc7 * corr + p0 * vs[base + 7u] + p1 * vs[base + 23u] + p2 * vs[base + 39u] + p3 * vs[base + 55u];
            acc8 = acc8 * corr + p0 * vs[base + 8u] + p1 * vs[base + 24u] + p2 * vs[base + 40u] + p3 * vs[base + 56u];
            acc9 = acc9 * corr + p0 * vs[base + 9u] + p1 * vs[base + 25u] + p2 * vs[base + 41u] + p3 * vs[base + 57u];
            acc10 = acc10 * corr + p0 * vs[base + 10u] + p1 * vs[base + 26u] + p2 * vs[base + 42u] + p3 * vs[base + 58u];
            acc11 = acc11 * corr + p0 * vs[base + 11u] + p1 * vs[base + 27u] + p2 * vs[base + 43u] + p3 * vs[base + 59u];
            acc12 = acc12 * corr + p0 * vs[base + 12u] + p1 * vs[base + 28u] + p2 * vs[base + 44u] + p3 * vs[base + 60u];
            acc13 = acc13 * corr + p0 * vs[base + 13u] + p1 * vs[base + 29u] + p2 * vs[base + 45u] + p3 * vs[base + 61u];
            acc14 = acc14 * corr + p0 * vs[base + 14u] + p1 * vs[base + 30u] + p2 * vs[base + 46u] + p3 * vs[base + 62u];
            acc15 = acc15 * corr + p0 * vs[base + 15u] + p1 * vs[base + 31u] + p2 * vs[base + 47u] + p3 * vs[base + 63u];
            m = mt;
        }
        workgroupBarrier();
    }
    if (valid) {
        let ob = b * p.o_bs + qi * p.o_rs + h * V4;
        let inv = 1.0 / l;
        out[ob + 0u] = acc0 * inv;
        out[ob + 1u] = acc1 * inv;
        out[ob + 2u] = acc2 * inv;
        out[ob + 3u] = acc3 * inv;
        out[ob + 4u] = acc4 * inv;
        out[ob + 5u] = acc5 * inv;
        out[ob + 6u] = acc6 * inv;
        out[ob + 7u] = acc7 * inv;
        out[ob + 8u] = acc8 * inv;
        out[ob + 9u] = acc9 * inv;
        out[ob + 10u] = acc10 * inv;
        out[ob + 11u] = acc11 * inv;
        out[ob + 12u] = acc12 * inv;
        out[ob + 13u] = acc13 * inv;
        out[ob + 14u] = acc14 * inv;
        out[ob + 15u] = acc15 * inv;
    }
}
