// Fused multi-head attention with online softmax (fast, subgroups).
// Same contract and strided vec4 layout as attention.wgsl (see its header).
// Tiling: one workgroup = one subgroup of SG lanes (specialized to the adapter's
// fixed subgroup size); lane l owns query wg.x*SG + l of one (batch, head).
// Keys are taken SG at a time: lane l loads key k0+l and value k0+l into
// registers, and every lane reads them from the others with subgroupShuffle, so
// there is no shared memory and no barrier. HD as in attention.wgsl.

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

@compute @workgroup_size(SG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    let b = wg.z;
    let h = wg.y;
    let qi = wg.x * SG + lane;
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
    for (var k0 = 0u; k0 < p.tk; k0 = k0 + SG) {
        let n = min(SG, p.tk - k0);
        let mykey = k0 + min(lane, n - 1u);
        var kr: array<vec4<f32>, V4>;
        var vr: array<vec4<f32>, V4>;
        for (var d = 0u; d < V4; d = d + 1u) {
            kr[d] = k[kb + mykey * p.k_rs + d];
            vr[d] = v[vb + mykey * p.v_rs + d];
        }
        var s: array<f32, SG>;
        var mt = m;
        for (var j = 0u; j < SG; j = j + 1u) {
            var dsum = 0.0;
            for (var d = 0u; d < V4; d = d + 1u) {
                dsum = dsum + dot(qv[d], subgroupShuffle(kr[d], j));
            }
            s[j] = dsum;
            if (j < n) {
                mt = max(mt, dsum);
            }
        }
        let corr = exp(m - mt);
        l = l * corr;
        for (var d = 0u; d < V4; d = d + 1u) {
            acc[d] = acc[d] * corr;
        }
        for (var j = 0u; j < SG; j = j + 1u) {
            let pj = select(0.0, exp(s[j] - mt), j < n);
            l = l + pj;
            for (var d = 0u; d < V4; d = d + 1u) {
                acc[d] = acc[d] + pj * subgroupShuffle(vr[d], j);
            }
        }
        m = mt;
    }
    if (valid) {
        let ob = b * p.o_bs + qi * p.o_rs + h * V4;
        let inv = 1.0 / l;
        for (var d = 0u; d < V4; d = d + 1u) {
            out[ob + d] = acc[d] * inv;
        }
    }
}
