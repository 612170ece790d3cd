// Linear layer (portable): Y[M,N] = act(X[M,K] . W[N,K]^T + b[N]) (+ R[M,N]).
// Layout: row-major f32. W is in PyTorch [out, in] order, so X rows and W rows
// are both K-contiguous.
// Tiling: a 16x16 workgroup computes a 64x64 tile of Y; invocation (tx, ty) owns
// the 4x4 block rows ty + 16i, cols tx + 16j (strided so that shared-memory reads
// of a warp hit consecutive words). K is walked TK = 16 at a time through shared
// memory: 2 tiles of [TK][64] floats = 8 KiB, within WebGPU's 16 KiB default.
// Any M, N, K (edges are zero-padded on load and masked on store).
// flags: bit 0 = exact-erf GELU, bit 1 = add residual R (after the activation).

struct Params { m: u32, n: u32, k: u32, flags: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> y: array<f32>;

const T: u32 = 64u;
const TK: u32 = 16u;
var<workgroup> xs: array<f32, 1024>; // [TK][T]
var<workgroup> ws: array<f32, 1024>; // [TK][T]

// erf by Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), odd extension.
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

@compute @workgroup_size(16, 16)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let row0 = wg.y * T;
    let col0 = wg.x * T;
    var acc: array<f32, 16>;
    for (var k0 = 0u; k0 < p.k; k0 = k0 + TK) {
        for (var i = 0u; i < 4u; i = i + 1u) {
            let e = li + i * 256u;
            let r = e / TK;
            let kk = e % TK;
            let gk = k0 + kk;
            var xv = 0.0;
            var wv = 0.0;
            if (row0 + r < p.m && gk < p.k) {
                xv = x[(row0 + r) * p.k + gk];
            }
            if (col0 + r < p.n && gk < p.k) {
                wv = w[(col0 + r) * p.k + gk];
            }
            xs[kk * T + r] = xv;
            ws[kk * T + r] = wv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk = kk + 1u) {
            var a: array<f32, 4>;
            var bb: array<f32, 4>;
            for (var i = 0u; i < 4u; i = i + 1u) {
                a[i] = xs[kk * T + lid.y + 16u * i];
                bb[i] = ws[kk * T + lid.x + 16u * i];
            }
            for (var i = 0u; i < 4u; i = i + 1u) {
                for (var j = 0u; j < 4u; j = j + 1u) {
                    acc[i * 4u + j] = fma(a[i], bb[j], acc[i * 4u + j]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < 4u; i = i + 1u) {
        let r = row0 + lid.y + 16u * i;
        for (var j = 0u; j < 4u; j = j + 1u) {
            let c = col0 + lid.x + 16u * j;
            if (r < p.m && c < p.n) {
                var v = acc[i * 4u + j] + bias[c];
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
}
