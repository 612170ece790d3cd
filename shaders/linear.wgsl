// GENERATED from shaders/templates/linear.wgsl.in by src/gpu/kernelgen.rs (WF16=0); edit the template.
// Linear layer (portable): Y[M,N] = act(X[M,K] . W[N,K]^T + b[N]) (+ R[M,N]).
// Layout: row-major. W is in PyTorch [out, in] order, so X rows and W rows are
// both K-contiguous; W is f32, or f16 when WF16 (needs SHADER_F16; accumulation
// stays f32).
// Tiling: a 16x16 workgroup computes a 64x64 tile of Y; invocation (tx, ty) owns
// the 4x4 block rows ty + 16i, cols tx + 16j (strided so that shared-memory reads
// of a warp hit consecutive words). K is walked TK = 16 at a time through shared
// memory: 2 tiles of [TK][64] floats = 8 KiB, within WebGPU's 16 KiB default.
// Everything inside the K loop (tile loads, the TK steps, the 4x4 block) and the
// epilogue is unrolled by the generator with constant indices, so the
// accumulators stay in registers (CPU drivers such as lavapipe otherwise mask
// every update and keep loop-indexed arrays in per-lane scratch memory).
// Any M, N, K (edges are zero-padded on load and masked on store).

// Linear layer contract (shared by linear.wgsl and linear_sg.wgsl): binding 1 = X,
// 2 = W (declared by each kernel: element type and vec width differ), 3 = bias,
// 4 = residual, 5 = Y. flags: bit 0 = exact-erf GELU, bit 1 = add the residual
// (after the activation).
struct Params { m: u32, n: u32, k: u32, flags: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> y: array<f32>;

// erf by Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), odd extension.
fn erf_approx(v: f32) -> f32 {
    let a = abs(v);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let r = 1.0 - poly * exp(-a * a);
    return select(-r, r, v >= 0.0);
}

// Exact (erf) GELU, as torch.nn.GELU().
fn gelu(v: f32) -> f32 {
    return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752));
}

// Epilogue of one output element: bias, activation, residual, masked store.
fn finish(row: u32, c: u32, v0: f32) {
    if (row < p.m && c < p.n) {
        var v = v0 + bias[c];
        if ((p.flags & 1u) != 0u) {
            v = gelu(v);
        }
        if ((p.flags & 2u) != 0u) {
            v = v + res[row * p.n + c];
        }
        y[row * p.n + c] = v;
    }
}

@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;

fn wload(i: u32) -> f32 {
    return w[i];
}

const T: u32 = 64u;
const TK: u32 = 16u;
var<workgroup> xs: array<f32, 1024>; // [TK][T]
var<workgroup> ws: array<f32, 1024>; // [TK][T]

@compute @workgroup_size(16, 16)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let row0 = wg.y * T;
    let col0 = wg.x * T;
    // Tile-load coordinates of this invocation: element li + 256 i, i < 4.
    let r = li / TK;
    let kk = li % TK;
    var acc0: vec4<f32>;
    var acc1: vec4<f32>;
    var acc2: vec4<f32>;
    var acc3: vec4<f32>;
    for (var k0 = 0u; k0 < p.k; k0 = k0 + TK) {
        let gk = k0 + kk;
        let r0 = r + 0u;
        var xv0 = 0.0;
        var wv0 = 0.0;
        if (row0 + r0 < p.m && gk < p.k) {
            xv0 = x[(row0 + r0) * p.k + gk];
        }
        if (col0 + r0 < p.n && gk < p.k) {
            wv0 = wload((col0 + r0) * p.k + gk);
        }
        xs[kk * T + r0] = xv0;
        ws[kk * T + r0] = wv0;
        let r1 = r + 16u;
        var xv1 = 0.0;
        var wv1 = 0.0;
        if (row0 + r1 < p.m && gk < p.k) {
            xv1 = x[(row0 + r1) * p.k + gk];
        }
        if (col0 + r1 < p.n && gk < p.k) {
            wv1 = wload((col0 + r1) * p.k + gk);
        }
        xs[kk * T + r1] = xv1;
        ws[kk * T + r1] = wv1;
        let r2 = r + 32u;
        var xv2 = 0.0;
        var wv2 = 0.0;
        if (row0 + r2 < p.m && gk < p.k) {
            xv2 = x[(row0 + r2) * p.k + gk];
        }
        if (col0 + r2 < p.n && gk < p.k) {
            wv2 = wload((col0 + r2) * p.k + gk);
        }
        xs[kk * T + r2] = xv2;
        ws[kk * T + r2] = wv2;
        let r3 = r + 48u;
        var xv3 = 0.0;
        var wv3 = 0.0;
        if (row0 + r3 < p.m && gk < p.k) {
            xv3 = x[(row0 + r3) * p.k + gk];
        }
        if (col0 + r3 < p.n && gk < p.k) {
            wv3 = wload((col0 + r3) * p.k + gk);
        }
        xs[kk * T + r3] = xv3;
        ws[kk * T + r3] = wv3;
        workgroupBarrier();
        let a0 = vec4<f32>(xs[0u + lid.y], xs[16u + lid.y], xs[32u + lid.y], xs[48u + lid.y]);
        let b0 = vec4<f32>(ws[0u + lid.x], ws[16u + lid.x], ws[32u + lid.x], ws[48u + lid.x]);
        acc0 = fma(vec4<f32>(a0.x), b0, acc0);
        acc1 = fma(vec4<f32>(a0.y), b0, acc1);
        acc2 = fma(vec4<f32>(a0.z), b0, acc2);
        acc3 = fma(vec4<f32>(a0.w), b0, acc3);
        let a1 = vec4<f32>(xs[64u + lid.y], xs[80u + lid.y], xs[96u + lid.y], xs[112u + lid.y]);
        let b1 = vec4<f32>(ws[64u + lid.x], ws[80u + lid.x], ws[96u + lid.x], ws[112u + lid.x]);
        acc0 = fma(vec4<f32>(a1.x), b1, acc0);
        acc1 = fma(vec4<f32>(a1.y), b1, acc1);
        acc2 = fma(vec4<f32>(a1.z), b1, acc2);
        acc3 = fma(vec4<f32>(a1.w), b1, acc3);
        let a2 = vec4<f32>(xs[128u + lid.y], xs[144u + lid.y], xs[160u + lid.y], xs[176u + lid.y]);
        let b2 = vec4<f32>(ws[128u + lid.x], ws[144u + lid.x], ws[160u + lid.x], ws[176u + lid.x]);
        acc0 = fma(vec4<f32>(a2.x), b2, acc0);
        acc1 = fma(vec4<f32>(a2.y), b2, acc1);
        acc2 = fma(vec4<f32>(a2.z), b2, acc2);
        acc3 = fma(vec4<f32>(a2.w), b2, acc3);
        let a3 = vec4<f32>(xs[192u + lid.y], xs[208u + lid.y], xs[224u + lid.y], xs[240u + lid.y]);
        let b3 = vec4<f32>(ws[192u + lid.x], ws[208u + lid.x], ws[224u + lid.x], ws[240u + lid.x]);
        acc0 = fma(vec4<f32>(a3.x), b3, acc0);
        acc1 = fma(vec4<f32>(a3.y), b3, acc1);
        acc2 = fma(vec4<f32>(a3.z), b3, acc2);
        acc3 = fma(vec4<f32>(a3.w), b3, acc3);
        let a4 = vec4<f32>(xs[256u + lid.y], xs[272u + lid.y], xs[288u + lid.y], xs[304u + lid.y]);
        let b4 = vec4<f32>(ws[256u + lid.x], ws[272u + lid.x], ws[288u + lid.x], ws[304u + lid.x]);
        acc0 = fma(vec4<f32>(a4.x), b4, acc0);
        acc1 = fma(vec4<f32>(a4.y), b4, acc1);
        acc2 = fma(vec4<f32>(a4.z), b4, acc2);
        acc3 = fma(vec4<f32>(a4.w), b4, acc3);
        let a5 = vec4<f32>(xs[320u + lid.y], xs[336u + lid.y], xs[352u + lid.y], xs[368u + lid.y]);
        let b5 = vec4<f32>(ws[320u + lid.x], ws[336u + lid.x], ws[352u + lid.x], ws[368u + lid.x]);
        acc0 = fma(vec4<f32>(a5.x), b5, acc0);
        acc1 = fma(vec4<f32>(a5.y), b5, acc1);
        acc2 = fma(vec4<f32>(a5.z), b5, acc2);
        acc3 = fma(vec4<f32>(a5.w), b5, acc3);
        let a6 = vec4<f32>(xs[384u + lid.y], xs[400u + lid.y], xs[416u + lid.y], xs[432u + lid.y]);
        let b6 = vec4<f32>(ws[384u + lid.x], ws[400u + lid.x], ws[416u + lid.x], ws[432u + lid.x]);
        acc0 = fma(vec4<f32>(a6.x), b6, acc0);
        acc1 = fma(vec4<f32>(a6.y), b6, acc1);
        acc2 = fma(vec4<f32>(a6.z), b6, acc2);
        acc3 = fma(vec4<f32>(a6.w), b6, acc3);
        let a7 = vec4<f32>(xs[448u + lid.y], xs[464u + lid.y], xs[480u + lid.y], xs[496u + lid.y]);
        let b7 = vec4<f32>(ws[448u + lid.x], ws[464u + lid.x], ws[480u + lid.x], ws[496u + lid.x]);
        acc0 = fma(vec4<f32>(a7.x), b7, acc0);
        acc1 = fma(vec4<f32>(a7.y), b7, acc1);
        acc2 = fma(vec4<f32>(a7.z), b7, acc2);
        acc3 = fma(vec4<f32>(a7.w), b7, acc3);
        let a8 = vec4<f32>(xs[512u + lid.y], xs[528u + lid.y], xs[544u + lid.y], xs[560u + lid.y]);
        let b8 = vec4<f32>(ws[512u + lid.x], ws[528u + lid.x], ws[544u + lid.x], ws[560u + lid.x]);
        acc0 = fma(vec4<f32>(a8.x), b8, acc0);
        acc1 = fma(vec4<f32>(a8.y), b8, acc1);
        acc2 = fma(vec4<f32>(a8.z), b8, acc2);
        acc3 = fma(vec4<f32>(a8.w), b8, acc3);
        let a9 = vec4<f32>(xs[576u + lid.y], xs[592u + lid.y], xs[608u + lid.y], xs[624u + lid.y]);
        let b9 = vec4<f32>(ws[576u + lid.x], ws[592u + lid.x], ws[608u + lid.x], ws[624u + lid.x]);
        acc0 = fma(vec4<f32>(a9.x), b9, acc0);
        acc1 = fma(vec4<f32>(a9.y), b9, acc1);
        acc2 = fma(vec4<f32>(a9.z), b9, acc2);
        acc3 = fma(vec4<f32>(a9.w), b9, acc3);
        let a10 = vec4<f32>(xs[640u + lid.y], xs[656u + lid.y], xs[672u + lid.y], xs[688u + lid.y]);
        let b10 = vec4<f32>(ws[640u + lid.x], ws[656u + lid.x], ws[672u + lid.x], ws[688u + lid.x]);
        acc0 = fma(vec4<f32>(a10.x), b10, acc0);
        acc1 = fma(vec4<f32>(a10.y), b10, acc1);
        acc2 = fma(vec4<f32>(a10.z), b10, acc2);
        acc3 = fma(vec4<f32>(a10.w), b10, acc3);
        let a11 = vec4<f32>(xs[704u + lid.y], xs[720u + lid.y], xs[736u + lid.y], xs[752u + lid.y]);
        let b11 = vec4<f32>(ws[704u + lid.x], ws[720u + lid.x], ws[736u + lid.x], ws[752u + lid.x]);
        acc0 = fma(vec4<f32>(a11.x), b11, acc0);
        acc1 = fma(vec4<f32>(a11.y), b11, acc1);
        acc2 = fma(vec4<f32>(a11.z), b11, acc2);
        acc3 = fma(vec4<f32>(a11.w), b11, acc3);
        let a12 = vec4<f32>(xs[768u + lid.y], xs[784u + lid.y], xs[800u + lid.y], xs[816u + lid.y]);
        let b12 = vec4<f32>(ws[768u + lid.x], ws[784u + lid.x], ws[800u + lid.x], ws[816u + lid.x]);
        acc0 = fma(vec4<f32>(a12.x), b12, acc0);
        acc1 = fma(vec4<f32>(a12.y), b12, acc1);
        acc2 = fma(vec4<f32>(a12.z), b12, acc2);
        acc3 = fma(vec4<f32>(a12.w), b12, acc3);
        let a13 = vec4<f32>(xs[832u + lid.y], xs[848u + lid.y], xs[864u + lid.y], xs[880u + lid.y]);
        let b13 = vec4<f32>(ws[832u + lid.x], ws[848u + lid.x], ws[864u + lid.x], ws[880u + lid.x]);
        acc0 = fma(vec4<f32>(a13.x), b13, acc0);
        acc1 = fma(vec4<f32>(a13.y), b13, acc1);
        acc2 = fma(vec4<f32>(a13.z), b13, acc2);
        acc3 = fma(vec4<f32>(a13.w), b13, acc3);
        let a14 = vec4<f32>(xs[896u + lid.y], xs[912u + lid.y], xs[928u + lid.y], xs[944u + lid.y]);
        let b14 = vec4<f32>(ws[896u + lid.x], ws[912u + lid.x], ws[928u + lid.x], ws[944u + lid.x]);
        acc0 = fma(vec4<f32>(a14.x), b14, acc0);
        acc1 = fma(vec4<f32>(a14.y), b14, acc1);
        acc2 = fma(vec4<f32>(a14.z), b14, acc2);
        acc3 = fma(vec4<f32>(a14.w), b14, acc3);
        let a15 = vec4<f32>(xs[960u + lid.y], xs[976u + lid.y], xs[992u + lid.y], xs[1008u + lid.y]);
        let b15 = vec4<f32>(ws[960u + lid.x], ws[976u + lid.x], ws[992u + lid.x], ws[1008u + lid.x]);
        acc0 = fma(vec4<f32>(a15.x), b15, acc0);
        acc1 = fma(vec4<f32>(a15.y), b15, acc1);
        acc2 = fma(vec4<f32>(a15.z), b15, acc2);
        acc3 = fma(vec4<f32>(a15.w), b15, acc3);
        workgroupBarrier();
    }
    finish(row0 + lid.y + 0u, col0 + lid.x + 0u, acc0.x);
    finish(row0 + lid.y + 0u, col0 + lid.x + 16u, acc0.y);
    finish(row0 + lid.y + 0u, col0 + lid.x + 32u, acc0.z);
    finish(row0 + lid.y + 0u, col0 + lid.x + 48u, acc0.w);
    finish(row0 + lid.y + 16u, col0 + lid.x + 0u, acc1.x);
    finish(row0 + lid.y + 16u, col0 + lid.x + 16u, acc1.y);
    finish(row0 + lid.y + 16u, col0 + lid.x + 32u, acc1.z);
    finish(row0 + lid.y + 16u, col0 + lid.x + 48u, acc1.w);
    finish(row0 + lid.y + 32u, col0 + lid.x + 0u, acc2.x);
    finish(row0 + lid.y + 32u, col0 + lid.x + 16u, acc2.y);
    finish(row0 + lid.y + 32u, col0 + lid.x + 32u, acc2.z);
    finish(row0 + lid.y + 32u, col0 + lid.x + 48u, acc2.w);
    finish(row0 + lid.y + 48u, col0 + lid.x + 0u, acc3.x);
    finish(row0 + lid.y + 48u, col0 + lid.x + 16u, acc3.y);
    finish(row0 + lid.y + 48u, col0 + lid.x + 32u, acc3.z);
    finish(row0 + lid.y + 48u, col0 + lid.x + 48u, acc3.w);
}
