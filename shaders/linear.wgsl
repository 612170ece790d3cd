// GENERATED from shaders/templates/linear.wgsl.in by src/gpu/kernelgen.rs (WF16=0, TK=8); edit the template.
// Linear layer (portable): Y[M,N] = act(X[M,K] . W[N,K]^T + b[N]) (+ R[M,N]).
// Layout: row-major. W is in PyTorch [out, in] order, so X rows and W rows are
// both K-contiguous; W is f32, or f16 when WF16 (needs SHADER_F16; accumulation
// stays f32).
// Tiling: an 8x8 workgroup computes a 64x64 tile of Y; invocation (tx, ty) owns
// the register block of rows 8ty..8ty+7 x cols 8tx..8tx+7 (16 vec4
// accumulators). K is walked TK (8) at a time through shared memory: X and W
// tiles stored k-major as vec4 of 4 consecutive rows, [TK][64/4] vec4 each
// (2 x TK/4 KiB). Each k step reads 2 vec4 of X and 2 vec4 of W from shared
// memory for 64 FMAs (a 16x16 design reading 8 scalars for 16 FMAs is
// load-bound on CPU drivers, where every lane-varying shared load is a gather).
// Tile loads: TK/4 vec4 per invocation, consecutive lanes reading consecutive k
// of one row. Everything inside the K loop and the epilogue is unrolled by the
// generator with constant indices, so the accumulators stay in registers.
// Any M, N, K: edge loads are clamped into the matrix and zeroed by `select`,
// never by an early `return` under a lane-varying condition: SwiftShader (the
// browser's WebGPU without a GPU) compiles such returns inside a loop in time
// exponential in their number (scripts/swiftshader_repro.sh: 20 calls 0.7 s,
// 26 calls 24 s; this kernel's 8x8 version with them never finished). Its
// compile time also climbs steeply with the unrolled body (TK = 8: ~1 s,
// 12: ~8 s, 16: > 60 s), hence TK = 8.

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
const TK: u32 = 8u;
var<workgroup> xs: array<vec4<f32>, 128>; // [TK][T/4]: rows 4j..4j+3 of column k
var<workgroup> ws: array<vec4<f32>, 128>; // [TK][T/4]

// X[row, k], zero outside the matrix.
fn xat(row: u32, k: u32) -> f32 {
    let v = x[min(row, p.m - 1u) * p.k + min(k, p.k - 1u)];
    return select(0.0, v, row < p.m && k < p.k);
}

// W[col, k], zero outside the matrix.
fn wat(col: u32, k: u32) -> f32 {
    let v = wload(min(col, p.n - 1u) * p.k + min(k, p.k - 1u));
    return select(0.0, v, col < p.n && k < p.k);
}

@compute @workgroup_size(8, 8)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let row0 = wg.y * T;
    let col0 = wg.x * T;
    var acc0a: vec4<f32>;
    var acc0b: vec4<f32>;
    var acc1a: vec4<f32>;
    var acc1b: vec4<f32>;
    var acc2a: vec4<f32>;
    var acc2b: vec4<f32>;
    var acc3a: vec4<f32>;
    var acc3b: vec4<f32>;
    var acc4a: vec4<f32>;
    var acc4b: vec4<f32>;
    var acc5a: vec4<f32>;
    var acc5b: vec4<f32>;
    var acc6a: vec4<f32>;
    var acc6b: vec4<f32>;
    var acc7a: vec4<f32>;
    var acc7b: vec4<f32>;
    for (var k0 = 0u; k0 < p.k; k0 = k0 + TK) {
        // Tile loads: vec4 slot e = li + 64 i holds rows 4(e/TK).. of column e%TK.
        {
            let e = li + 0u;
            let gk = k0 + e % TK;
            let r = (e / TK) * 4u;
            xs[e % TK * 16u + e / TK] = vec4<f32>(xat(row0 + r, gk), xat(row0 + r + 1u, gk), xat(row0 + r + 2u, gk), xat(row0 + r + 3u, gk));
            ws[e % TK * 16u + e / TK] = vec4<f32>(wat(col0 + r, gk), wat(col0 + r + 1u, gk), wat(col0 + r + 2u, gk), wat(col0 + r + 3u, gk));
        }
        {
            let e = li + 64u;
            let gk = k0 + e % TK;
            let r = (e / TK) * 4u;
            xs[e % TK * 16u + e / TK] = vec4<f32>(xat(row0 + r, gk), xat(row0 + r + 1u, gk), xat(row0 + r + 2u, gk), xat(row0 + r + 3u, gk));
            ws[e % TK * 16u + e / TK] = vec4<f32>(wat(col0 + r, gk), wat(col0 + r + 1u, gk), wat(col0 + r + 2u, gk), wat(col0 + r + 3u, gk));
        }
        workgroupBarrier();
        {
            let xa = xs[0u + lid.y * 2u];
            let xb = xs[0u + lid.y * 2u + 1u];
            let wa = ws[0u + lid.x * 2u];
            let wb = ws[0u + lid.x * 2u + 1u];
            acc0a = fma(vec4<f32>(xa[0]), wa, acc0a);
            acc0b = fma(vec4<f32>(xa[0]), wb, acc0b);
            acc1a = fma(vec4<f32>(xa[1]), wa, acc1a);
            acc1b = fma(vec4<f32>(xa[1]), wb, acc1b);
            acc2a = fma(vec4<f32>(xa[2]), wa, acc2a);
            acc2b = fma(vec4<f32>(xa[2]), wb, acc2b);
            acc3a = fma(vec4<f32>(xa[3]), wa, acc3a);
            acc3b = fma(vec4<f32>(xa[3]), wb, acc3b);
            acc4a = fma(vec4<f32>(xb[0]), wa, acc4a);
            acc4b = fma(vec4<f32>(xb[0]), wb, acc4b);
            acc5a = fma(vec4<f32>(xb[1]), wa, acc5a);
            acc5b = fma(vec4<f32>(xb[1]), wb, acc5b);
            acc6a = fma(vec4<f32>(xb[2]), wa, acc6a);
            acc6b = fma(vec4<f32>(xb[2]), wb, acc6b);
            acc7a = fma(vec4<f32>(xb[3]), wa, acc7a);
            acc7b = fma(vec4<f32>(xb[3]), wb, acc7b);
        }
        {
            let xa = xs[16u + lid.y * 2u];
            let xb = xs[16u + lid.y * 2u + 1u];
            let wa = ws[16u + lid.x * 2u];
            let wb = ws[16u + lid.x * 2u + 1u];
            acc0a = fma(vec4<f32>(xa[0]), wa, acc0a);
            acc0b = fma(vec4<f32>(xa[0]), wb, acc0b);
            acc1a = fma(vec4<f32>(xa[1]), wa, acc1a);
            acc1b = fma(vec4<f32>(xa[1]), wb, acc1b);
            acc2a = fma(vec4<f32>(xa[2]), wa, acc2a);
            acc2b = fma(vec4<f32>(xa[2]), wb, acc2b);
            acc3a = fma(vec4<f32>(xa[3]), wa, acc3a);
            acc3b = fma(vec4<f32>(xa[3]), wb, acc3b);
            acc4a = fma(vec4<f32>(xb[0]), wa, acc4a);
            acc4b = fma(vec4<f32>(xb[0]), wb, acc4b);
            acc5a = fma(vec4<f32>(xb[1]), wa, acc5a);
            acc5b = fma(vec4<f32>(xb[1]), wb, acc5b);
            acc6a = fma(vec4<f32>(xb[2]), wa, acc6a);
            acc6b = fma(vec4<f32>(xb[2]), wb, acc6b);
            acc7a = fma(vec4<f32>(xb[3]), wa, acc7a);
            acc7b = fma(vec4<f32>(xb[3]), wb, acc7b);
        }
        {
            let xa = xs[32u + lid.y * 2u];
            let xb = xs[32u + lid.y * 2u + 1u];
            let wa = ws[32u + lid.x * 2u];
            let wb = ws[32u + lid.x * 2u + 1u];
            acc0a = fma(vec4<f32>(xa[0]), wa, acc0a);
            acc0b = fma(vec4<f32>(xa[0]), wb, acc0b);
            acc1a = fma(vec4<f32>(xa[1]), wa, acc1a);
            acc1b = fma(vec4<f32>(xa[1]), wb, acc1b);
            acc2a = fma(vec4<f32>(xa[2]), wa, acc2a);
            acc2b = fma(vec4<f32>(xa[2]), wb, acc2b);
            acc3a = fma(vec4<f32>(xa[3]), wa, acc3a);
            acc3b = fma(vec4<f32>(xa[3]), wb, acc3b);
            acc4a = fma(vec4<f32>(xb[0]), wa, acc4a);
            acc4b = fma(vec4<f32>(xb[0]), wb, acc4b);
            acc5a = fma(vec4<f32>(xb[1]), wa, acc5a);
            acc5b = fma(vec4<f32>(xb[1]), wb, acc5b);
            acc6a = fma(vec4<f32>(xb[2]), wa, acc6a);
            acc6b = fma(vec4<f32>(xb[2]), wb, acc6b);
            acc7a = fma(vec4<f32>(xb[3]), wa, acc7a);
            acc7b = fma(vec4<f32>(xb[3]), wb, acc7b);
        }
        {
            let xa = xs[48u + lid.y * 2u];
            let xb = xs[48u + lid.y * 2u + 1u];
            let wa = ws[48u + lid.x * 2u];
            let wb = ws[48u + lid.x * 2u + 1u];
            acc0a = fma(vec4<f32>(xa[0]), wa, acc0a);
            acc0b = fma(vec4<f32>(xa[0]), wb, acc0b);
            acc1a = fma(vec4<f32>(xa[1]), wa, acc1a);
            acc1b = fma(vec4<f32>(xa[1]), wb, acc1b);
            acc2a = fma(vec4<f32>(xa[2]), wa, acc2a);
            acc2b = fma(vec4<f32>(xa[2]), wb, acc2b);
            acc3a = fma(vec4<f32>(xa[3]), wa, acc3a);
            acc3b = fma(vec4<f32>(xa[3]), wb, acc3b);
            acc4a = fma(vec4<f32>(xb[0]), wa, acc4a);
            acc4b = fma(vec4<f32>(xb[0]), wb, acc4b);
            acc5a = fma(vec4<f32>(xb[1]), wa, acc5a);
            acc5b = fma(vec4<f32>(xb[1]), wb, acc5b);
            acc6a = fma(vec4<f32>(xb[2]), wa, acc6a);
            acc6b = fma(vec4<f32>(xb[2]), wb, acc6b);
            acc7a = fma(vec4<f32>(xb[3]), wa, acc7a);
            acc7b = fma(vec4<f32>(xb[3]), wb, acc7b);
        }
        {
            let xa = xs[64u + lid.y * 2u];
            let xb = xs[64u + lid.y * 2u + 1u];
            let wa = ws[64u + lid.x * 2u];
            let wb = ws[64u + lid.x * 2u + 1u];
            acc0a = fma(vec4<f32>(xa[0]), wa, acc0a);
            acc0b = fma(vec4<f32>(xa[0]), wb, acc0b);
            acc1a = fma(vec4<f32>(xa[1]), wa, acc1a);
            acc1b = fma(vec4<f32>(xa[1]), wb, acc1b);
            acc2a = fma(vec4<f32>(xa[2]), wa, acc2a);
            acc2b = fma(vec4<f32>(xa[2]), wb, acc2b);
            acc3a = fma(vec4<f32>(xa[3]), wa, acc3a);
            acc3b = fma(vec4<f32>(xa[3]), wb, acc3b);
            acc4a = fma(vec4<f32>(xb[0]), wa, acc4a);
            acc4b = fma(vec4<f32>(xb[0]), wb, acc4b);
            acc5a = fma(vec4<f32>(xb[1]), wa, acc5a);
            acc5b = fma(vec4<f32>(xb[1]), wb, acc5b);
            acc6a = fma(vec4<f32>(xb[2]), wa, acc6a);
            acc6b = fma(vec4<f32>(xb[2]), wb, acc6b);
            acc7a = fma(vec4<f32>(xb[3]), wa, acc7a);
            acc7b = fma(vec4<f32>(xb[3]), wb, acc7b);
        }
        {
            let xa = xs[80u + lid.y * 2u];
            let xb = xs[80u + lid.y * 2u + 1u];
            let wa = ws[80u + lid.x * 2u];
            let wb = ws[80u + lid.x * 2u + 1u];
            acc0a = fma(vec4<f32>(xa[0]), wa, acc0a);
            acc0b = fma(vec4<f32>(xa[0]), wb, acc0b);
            acc1a = fma(vec4<f32>(xa[1]), wa, acc1a);
            acc1b = fma(vec4<f32>(xa[1]), wb, acc1b);
            acc2a = fma(vec4<f32>(xa[2]), wa, acc2a);
            acc2b = fma(vec4<f32>(xa[2]), wb, acc2b);
            acc3a = fma(vec4<f32>(xa[3]), wa, acc3a);
            acc3b = fma(vec4<f32>(xa[3]), wb, acc3b);
            acc4a = fma(vec4<f32>(xb[0]), wa, acc4a);
            acc4b = fma(vec4<f32>(xb[0]), wb, acc4b);
            acc5a = fma(vec4<f32>(xb[1]), wa, acc5a);
            acc5b = fma(vec4<f32>(xb[1]), wb, acc5b);
            acc6a = fma(vec4<f32>(xb[2]), wa, acc6a);
            acc6b = fma(vec4<f32>(xb[2]), wb, acc6b);
            acc7a = fma(vec4<f32>(xb[3]), wa, acc7a);
            acc7b = fma(vec4<f32>(xb[3]), wb, acc7b);
        }
        {
            let xa = xs[96u + lid.y * 2u];
            let xb = xs[96u + lid.y * 2u + 1u];
            let wa = ws[96u + lid.x * 2u];
            let wb = ws[96u + lid.x * 2u + 1u];
            acc0a = fma(vec4<f32>(xa[0]), wa, acc0a);
            acc0b = fma(vec4<f32>(xa[0]), wb, acc0b);
            acc1a = fma(vec4<f32>(xa[1]), wa, acc1a);
            acc1b = fma(vec4<f32>(xa[1]), wb, acc1b);
            acc2a = fma(vec4<f32>(xa[2]), wa, acc2a);
            acc2b = fma(vec4<f32>(xa[2]), wb, acc2b);
            acc3a = fma(vec4<f32>(xa[3]), wa, acc3a);
            acc3b = fma(vec4<f32>(xa[3]), wb, acc3b);
            acc4a = fma(vec4<f32>(xb[0]), wa, acc4a);
            acc4b = fma(vec4<f32>(xb[0]), wb, acc4b);
            acc5a = fma(vec4<f32>(xb[1]), wa, acc5a);
            acc5b = fma(vec4<f32>(xb[1]), wb, acc5b);
            acc6a = fma(vec4<f32>(xb[2]), wa, acc6a);
            acc6b = fma(vec4<f32>(xb[2]), wb, acc6b);
            acc7a = fma(vec4<f32>(xb[3]), wa, acc7a);
            acc7b = fma(vec4<f32>(xb[3]), wb, acc7b);
        }
        {
            let xa = xs[112u + lid.y * 2u];
            let xb = xs[112u + lid.y * 2u + 1u];
            let wa = ws[112u + lid.x * 2u];
            let wb = ws[112u + lid.x * 2u + 1u];
            acc0a = fma(vec4<f32>(xa[0]), wa, acc0a);
            acc0b = fma(vec4<f32>(xa[0]), wb, acc0b);
            acc1a = fma(vec4<f32>(xa[1]), wa, acc1a);
            acc1b = fma(vec4<f32>(xa[1]), wb, acc1b);
            acc2a = fma(vec4<f32>(xa[2]), wa, acc2a);
            acc2b = fma(vec4<f32>(xa[2]), wb, acc2b);
            acc3a = fma(vec4<f32>(xa[3]), wa, acc3a);
            acc3b = fma(vec4<f32>(xa[3]), wb, acc3b);
            acc4a = fma(vec4<f32>(xb[0]), wa, acc4a);
            acc4b = fma(vec4<f32>(xb[0]), wb, acc4b);
            acc5a = fma(vec4<f32>(xb[1]), wa, acc5a);
            acc5b = fma(vec4<f32>(xb[1]), wb, acc5b);
            acc6a = fma(vec4<f32>(xb[2]), wa, acc6a);
            acc6b = fma(vec4<f32>(xb[2]), wb, acc6b);
            acc7a = fma(vec4<f32>(xb[3]), wa, acc7a);
            acc7b = fma(vec4<f32>(xb[3]), wb, acc7b);
        }
        workgroupBarrier();
    }
    let c0 = col0 + lid.x * 8u;
    {
        let row = row0 + lid.y * 8u + 0u;
        finish(row, c0 + 0u, acc0a[0]);
        finish(row, c0 + 1u, acc0a[1]);
        finish(row, c0 + 2u, acc0a[2]);
        finish(row, c0 + 3u, acc0a[3]);
        finish(row, c0 + 4u, acc0b[0]);
        finish(row, c0 + 5u, acc0b[1]);
        finish(row, c0 + 6u, acc0b[2]);
        finish(row, c0 + 7u, acc0b[3]);
    }
    {
        let row = row0 + lid.y * 8u + 1u;
        finish(row, c0 + 0u, acc1a[0]);
        finish(row, c0 + 1u, acc1a[1]);
        finish(row, c0 + 2u, acc1a[2]);
        finish(row, c0 + 3u, acc1a[3]);
        finish(row, c0 + 4u, acc1b[0]);
        finish(row, c0 + 5u, acc1b[1]);
        finish(row, c0 + 6u, acc1b[2]);
        finish(row, c0 + 7u, acc1b[3]);
    }
    {
        let row = row0 + lid.y * 8u + 2u;
        finish(row, c0 + 0u, acc2a[0]);
        finish(row, c0 + 1u, acc2a[1]);
        finish(row, c0 + 2u, acc2a[2]);
        finish(row, c0 + 3u, acc2a[3]);
        finish(row, c0 + 4u, acc2b[0]);
        finish(row, c0 + 5u, acc2b[1]);
        finish(row, c0 + 6u, acc2b[2]);
        finish(row, c0 + 7u, acc2b[3]);
    }
    {
        let row = row0 + lid.y * 8u + 3u;
        finish(row, c0 + 0u, acc3a[0]);
        finish(row, c0 + 1u, acc3a[1]);
        finish(row, c0 + 2u, acc3a[2]);
        finish(row, c0 + 3u, acc3a[3]);
        finish(row, c0 + 4u, acc3b[0]);
        finish(row, c0 + 5u, acc3b[1]);
        finish(row, c0 + 6u, acc3b[2]);
        finish(row, c0 + 7u, acc3b[3]);
    }
    {
        let row = row0 + lid.y * 8u + 4u;
        finish(row, c0 + 0u, acc4a[0]);
        finish(row, c0 + 1u, acc4a[1]);
        finish(row, c0 + 2u, acc4a[2]);
        finish(row, c0 + 3u, acc4a[3]);
        finish(row, c0 + 4u, acc4b[0]);
        finish(row, c0 + 5u, acc4b[1]);
        finish(row, c0 + 6u, acc4b[2]);
        finish(row, c0 + 7u, acc4b[3]);
    }
    {
        let row = row0 + lid.y * 8u + 5u;
        finish(row, c0 + 0u, acc5a[0]);
        finish(row, c0 + 1u, acc5a[1]);
        finish(row, c0 + 2u, acc5a[2]);
        finish(row, c0 + 3u, acc5a[3]);
        finish(row, c0 + 4u, acc5b[0]);
        finish(row, c0 + 5u, acc5b[1]);
        finish(row, c0 + 6u, acc5b[2]);
        finish(row, c0 + 7u, acc5b[3]);
    }
    {
        let row = row0 + lid.y * 8u + 6u;
        finish(row, c0 + 0u, acc6a[0]);
        finish(row, c0 + 1u, acc6a[1]);
        finish(row, c0 + 2u, acc6a[2]);
        finish(row, c0 + 3u, acc6a[3]);
        finish(row, c0 + 4u, acc6b[0]);
        finish(row, c0 + 5u, acc6b[1]);
        finish(row, c0 + 6u, acc6b[2]);
        finish(row, c0 + 7u, acc6b[3]);
    }
    {
        let row = row0 + lid.y * 8u + 7u;
        finish(row, c0 + 0u, acc7a[0]);
        finish(row, c0 + 1u, acc7a[1]);
        finish(row, c0 + 2u, acc7a[2]);
        finish(row, c0 + 3u, acc7a[3]);
        finish(row, c0 + 4u, acc7b[0]);
        finish(row, c0 + 5u, acc7b[1]);
        finish(row, c0 + 6u, acc7b[2]);
        finish(row, c0 + 7u, acc7b[3]);
    }
}
