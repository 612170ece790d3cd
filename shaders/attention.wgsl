// GENERATED from shaders/templates/attention.wgsl.in by src/gpu/kernelgen.rs (HD=64); edit the template.
// Fused multi-head attention with online softmax (portable).
// out[b, i, h] = sum_j softmax_j(q_i . k_j * scale) v_j, per head h, without ever
// storing the Tq x Tk score matrix.
// Layout: see attention_io.wgsl. Reading q/k/v as strided views takes them
// straight out of a fused qkv buffer, and k/v with batch stride 0 share one
// memory across a batch.
// Tiling: a 64-invocation workgroup takes 64 queries of one (batch, head)
// (grid: ceil(Tq/64) x heads x batch); keys and values pass through shared memory
// KT = 1024/HD at a time (2 x 1024 floats = 8 KiB). HD (head dim, multiple of 4,
// <= 256) is a generator parameter so per-query vectors stay in registers.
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
const KT: u32 = 1024u / HD;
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
    var qv: array<vec4<f32>, V4>;
    var acc: array<vec4<f32>, V4>;
    for (var d = 0u; d < V4; d = d + 1u) {
        qv[d] = q[qbase + d] * p.scale;
    }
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
        var s: array<f32, KT>;
        var mt = m;
        for (var j = 0u; j < KT; j = j + 1u) {
            if (j < n) {
                var dsum = 0.0;
                for (var d = 0u; d < V4; d = d + 1u) {
                    dsum = dsum + dot(qv[d], ks[j * V4 + d]);
                }
                s[j] = dsum;
                mt = max(mt, dsum);
            }
        }
        let corr = exp(m - mt);
        l = l * corr;
        for (var d = 0u; d < V4; d = d + 1u) {
            acc[d] = acc[d] * corr;
        }
        for (var j = 0u; j < KT; j = j + 1u) {
            if (j < n) {
                let pj = exp(s[j] - mt);
                l = l + pj;
                for (var d = 0u; d < V4; d = d + 1u) {
                    acc[d] = acc[d] + pj * vs[j * V4 + d];
                }
            }
        }
        m = mt;
        workgroupBarrier();
    }
    if (valid) {
        let ob = b * p.o_bs + qi * p.o_rs + h * V4;
        let inv = 1.0 / l;
        for (var d = 0u; d < V4; d = d + 1u) {
            out[ob + d] = acc[d] * inv;
        }
    }
}
