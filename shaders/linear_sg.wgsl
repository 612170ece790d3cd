// GENERATED from shaders/templates/linear_sg.wgsl.in by src/gpu/kernelgen.rs (SG=8, XG=8, RA=4, WF16=0); edit the template.
// Linear layer (fast, subgroups): Y[M,N] = act(X[M,K] . W[N,K]^T + b[N]) (+ R[M,N]).
// Layout: row-major, W in PyTorch [out, in] order; X and W bound as vec4
// arrays, so K % 4 == 0 is required (the launcher falls back to linear.wgsl).
// W is f32, or f16 when WF16 (needs SHADER_F16; accumulation stays f32).
// Tiling: one workgroup = one subgroup of SG >= 4 lanes (SG is specialized to
// the adapter's fixed subgroup size) computing a TM x TN = (XG*RA) x (4*SG)
// tile of Y (XG = min(SG, 8) rows per X group) as a register-blocked outer
// product. Lane l owns the 4 output columns col0 + l + SG*j (j < 4), one vec4
// accumulator per tile row. Per vec4 step of K,
// lane l loads one vec4 of W per owned column and, for each group of XG rows, one
// vec4 of X (row row0 + XG*g + l%XG); each X vec4 reaches all lanes through
// subgroupBroadcast from constant lanes 0..XG-1. So every X and W element of the
// tile is read from memory once: on CPU drivers (lavapipe) each per-lane storage
// load is a scalar loop, which makes loads, not FMAs, the cost. Everything but
// the K loop is unrolled by the generator (constant indices only, so
// accumulators stay in registers/stack slots and need no per-lane masking).
// No shared memory, no barriers.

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

@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> w: array<vec4<f32>>;

fn wload(i: u32) -> vec4<f32> {
    return w[i];
}

const SG: u32 = 8u;
// Row groups of XG per tile.
const RA: u32 = 4u;
const TM: u32 = 8u * RA;
const TN: u32 = 4u * SG;

// acc + sum_c xb[c] * wc, where wc holds K component c of the lane's 4 columns.
fn upd(a: vec4<f32>, xb: vec4<f32>, w0: vec4<f32>, w1: vec4<f32>, w2: vec4<f32>, w3: vec4<f32>) -> vec4<f32> {
    return fma(vec4<f32>(xb.w), w3, fma(vec4<f32>(xb.z), w2, fma(vec4<f32>(xb.y), w1, fma(vec4<f32>(xb.x), w0, a))));
}

fn store_row(row: u32, col: u32, a: vec4<f32>) {
    finish(row, col, a.x);
    finish(row, col + SG, a.y);
    finish(row, col + 2u * SG, a.z);
    finish(row, col + 3u * SG, a.w);
}

@compute @workgroup_size(SG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    let row0 = wg.y * TM;
    let col0 = wg.x * TN;
    let k4 = p.k / 4u;
    let lx = lane % 8u;
    // Rows/cols past the edge read a valid row (clamped) and are not stored.
    let xr0 = min(row0 + 0u + lx, p.m - 1u) * k4;
    let xr1 = min(row0 + 8u + lx, p.m - 1u) * k4;
    let xr2 = min(row0 + 16u + lx, p.m - 1u) * k4;
    let xr3 = min(row0 + 24u + lx, p.m - 1u) * k4;
    let wr0 = min(col0 + 0u * SG + lane, p.n - 1u) * k4;
    let wr1 = min(col0 + 1u * SG + lane, p.n - 1u) * k4;
    let wr2 = min(col0 + 2u * SG + lane, p.n - 1u) * k4;
    let wr3 = min(col0 + 3u * SG + lane, p.n - 1u) * k4;
    var acc: array<vec4<f32>, 32>;
    for (var kv = 0u; kv < k4; kv = kv + 1u) {
        let wa = wload(wr0 + kv);
        let wb = wload(wr1 + kv);
        let wc = wload(wr2 + kv);
        let wd = wload(wr3 + kv);
        let w0 = vec4<f32>(wa.x, wb.x, wc.x, wd.x);
        let w1 = vec4<f32>(wa.y, wb.y, wc.y, wd.y);
        let w2 = vec4<f32>(wa.z, wb.z, wc.z, wd.z);
        let w3 = vec4<f32>(wa.w, wb.w, wc.w, wd.w);
        let x0 = x[xr0 + kv];
        acc[0] = upd(acc[0], subgroupBroadcast(x0, 0u), w0, w1, w2, w3);
        acc[1] = upd(acc[1], subgroupBroadcast(x0, 1u), w0, w1, w2, w3);
        acc[2] = upd(acc[2], subgroupBroadcast(x0, 2u), w0, w1, w2, w3);
        acc[3] = upd(acc[3], subgroupBroadcast(x0, 3u), w0, w1, w2, w3);
        acc[4] = upd(acc[4], subgroupBroadcast(x0, 4u), w0, w1, w2, w3);
        acc[5] = upd(acc[5], subgroupBroadcast(x0, 5u), w0, w1, w2, w3);
        acc[6] = upd(acc[6], subgroupBroadcast(x0, 6u), w0, w1, w2, w3);
        acc[7] = upd(acc[7], subgroupBroadcast(x0, 7u), w0, w1, w2, w3);
        let x1 = x[xr1 + kv];
        acc[8] = upd(acc[8], subgroupBroadcast(x1, 0u), w0, w1, w2, w3);
        acc[9] = upd(acc[9], subgroupBroadcast(x1, 1u), w0, w1, w2, w3);
        acc[10] = upd(acc[10], subgroupBroadcast(x1, 2u), w0, w1, w2, w3);
        acc[11] = upd(acc[11], subgroupBroadcast(x1, 3u), w0, w1, w2, w3);
        acc[12] = upd(acc[12], subgroupBroadcast(x1, 4u), w0, w1, w2, w3);
        acc[13] = upd(acc[13], subgroupBroadcast(x1, 5u), w0, w1, w2, w3);
        acc[14] = upd(acc[14], subgroupBroadcast(x1, 6u), w0, w1, w2, w3);
        acc[15] = upd(acc[15], subgroupBroadcast(x1, 7u), w0, w1, w2, w3);
        let x2 = x[xr2 + kv];
        acc[16] = upd(acc[16], subgroupBroadcast(x2, 0u), w0, w1, w2, w3);
        acc[17] = upd(acc[17], subgroupBroadcast(x2, 1u), w0, w1, w2, w3);
        acc[18] = upd(acc[18], subgroupBroadcast(x2, 2u), w0, w1, w2, w3);
        acc[19] = upd(acc[19], subgroupBroadcast(x2, 3u), w0, w1, w2, w3);
        acc[20] = upd(acc[20], subgroupBroadcast(x2, 4u), w0, w1, w2, w3);
        acc[21] = upd(acc[21], subgroupBroadcast(x2, 5u), w0, w1, w2, w3);
        acc[22] = upd(acc[22], subgroupBroadcast(x2, 6u), w0, w1, w2, w3);
        acc[23] = upd(acc[23], subgroupBroadcast(x2, 7u), w0, w1, w2, w3);
        let x3 = x[xr3 + kv];
        acc[24] = upd(acc[24], subgroupBroadcast(x3, 0u), w0, w1, w2, w3);
        acc[25] = upd(acc[25], subgroupBroadcast(x3, 1u), w0, w1, w2, w3);
        acc[26] = upd(acc[26], subgroupBroadcast(x3, 2u), w0, w1, w2, w3);
        acc[27] = upd(acc[27], subgroupBroadcast(x3, 3u), w0, w1, w2, w3);
        acc[28] = upd(acc[28], subgroupBroadcast(x3, 4u), w0, w1, w2, w3);
        acc[29] = upd(acc[29], subgroupBroadcast(x3, 5u), w0, w1, w2, w3);
        acc[30] = upd(acc[30], subgroupBroadcast(x3, 6u), w0, w1, w2, w3);
        acc[31] = upd(acc[31], subgroupBroadcast(x3, 7u), w0, w1, w2, w3);
    }
    let col = col0 + lane;
    store_row(row0 + 0u, col, acc[0]);
    store_row(row0 + 1u, col, acc[1]);
    store_row(row0 + 2u, col, acc[2]);
    store_row(row0 + 3u, col, acc[3]);
    store_row(row0 + 4u, col, acc[4]);
    store_row(row0 + 5u, col, acc[5]);
    store_row(row0 + 6u, col, acc[6]);
    store_row(row0 + 7u, col, acc[7]);
    store_row(row0 + 8u, col, acc[8]);
    store_row(row0 + 9u, col, acc[9]);
    store_row(row0 + 10u, col, acc[10]);
    store_row(row0 + 11u, col, acc[11]);
    store_row(row0 + 12u, col, acc[12]);
    store_row(row0 + 13u, col, acc[13]);
    store_row(row0 + 14u, col, acc[14]);
    store_row(row0 + 15u, col, acc[15]);
    store_row(row0 + 16u, col, acc[16]);
    store_row(row0 + 17u, col, acc[17]);
    store_row(row0 + 18u, col, acc[18]);
    store_row(row0 + 19u, col, acc[19]);
    store_row(row0 + 20u, col, acc[20]);
    store_row(row0 + 21u, col, acc[21]);
    store_row(row0 + 22u, col, acc[22]);
    store_row(row0 + 23u, col, acc[23]);
    store_row(row0 + 24u, col, acc[24]);
    store_row(row0 + 25u, col, acc[25]);
    store_row(row0 + 26u, col, acc[26]);
    store_row(row0 + 27u, col, acc[27]);
    store_row(row0 + 28u, col, acc[28]);
    store_row(row0 + 29u, col, acc[29]);
    store_row(row0 + 30u, col, acc[30]);
    store_row(row0 + 31u, col, acc[31]);
}
