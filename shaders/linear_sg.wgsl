// Linear layer (fast, subgroups): Y[M,N] = act(X[M,K] . W[N,K]^T + b[N]) (+ R[M,N]).
// Layout: row-major f32, W in PyTorch [out, in] order; X and W bound as vec4
// arrays, so K % 4 == 0 is required (the launcher falls back to linear.wgsl).
// Tiling: one workgroup = one subgroup of SG lanes (SG is specialized to the
// adapter's fixed subgroup size) computing a BR x BC = 8 x 4 block of Y with
// register blocking. The lanes split K: lane l reads vec4 number l, l+SG, ... of
// each X and W row, so one subgroup load is SG consecutive vec4s, and each lane
// keeps 32 partial dot products that subgroupAdd sums at the end. No shared
// memory and no barriers. flags as in linear.wgsl.

struct Params { m: u32, n: u32, k: u32, flags: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> y: array<f32>;

const SG: u32 = 8u;
const BR: u32 = 8u;
const BC: u32 = 4u;

fn erf_approx(v: f32) -> f32 {
    let a = abs(v);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let r = 1.0 - poly * exp(-a * a);
    return select(-r, r, v >= 0.0);
}

fn gelu(v: f32) -> f32 {
    return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752));
}

@compute @workgroup_size(SG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    let row0 = wg.y * BR;
    let col0 = wg.x * BC;
    let k4 = p.k / 4u;
    // Rows/cols past the edge read a valid row (clamped) and are not stored.
    var xr: array<u32, 8>;
    for (var i = 0u; i < BR; i = i + 1u) {
        xr[i] = min(row0 + i, p.m - 1u) * k4;
    }
    var wr: array<u32, 4>;
    for (var j = 0u; j < BC; j = j + 1u) {
        wr[j] = min(col0 + j, p.n - 1u) * k4;
    }
    var acc: array<f32, 32>;
    for (var kv = lane; kv < k4; kv = kv + SG) {
        var xv: array<vec4<f32>, 8>;
        for (var i = 0u; i < BR; i = i + 1u) {
            xv[i] = x[xr[i] + kv];
        }
        for (var j = 0u; j < BC; j = j + 1u) {
            let wv = w[wr[j] + kv];
            for (var i = 0u; i < BR; i = i + 1u) {
                acc[i * BC + j] = acc[i * BC + j] + dot(xv[i], wv);
            }
        }
    }
    for (var e = 0u; e < BR * BC; e = e + 1u) {
        let total = subgroupAdd(acc[e]);
        let r = row0 + e / BC;
        let c = col0 + e % BC;
        if (e % SG == lane && r < p.m && c < p.n) {
            var v = total + bias[c];
            if ((p.flags & 1u) != 0u) {
                v = gelu(v);
            }
            if ((p.flags & 2u) != 0u) {
                v = v + res[r * p.n + c];
            }
            y[r * p.n + c] = v;
        }
    }
}
