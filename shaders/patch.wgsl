// Patch embedding input (im2col) and unpatchify (tokens back to an image).
//
// im2col: img [B, C, N, N] -> cols [B*S, C*p*p], row = b*S + gy*G + gx (row-major
//   token grid), column = c*p*p + i*p + j, so that cols x W^T with the conv weight
//   [D, C, p, p] flattened to [D, C*p*p] is the stride-p convolution.
// unpatchify: tokens [B, S, p*p*C] -> out [B, C, N, N],
//   out[b, c, gy*p + r, gx*p + q] = tokens[b, gy*G + gx, (r*p + q)*C + c].
//   mode (ops::LastChannel) 0: identity; 1: exp() on the last channel; 2: 1 + exp() on it.
// One invocation per output element, 256 per workgroup, grid may be 2D.

struct Params { b: u32, c: u32, n: u32, p: u32, mode: u32, _p0: u32, _p1: u32, _p2: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(256)
fn im2col(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) li: u32) {
    let idx = (wg.x + wg.y * nwg.x) * 256u + li;
    let g = p.n / p.p;
    let s = g * g;
    let k = p.c * p.p * p.p;
    if (idx >= p.b * s * k) {
        return;
    }
    let col = idx % k;
    let row = idx / k;
    let b = row / s;
    let t = row % s;
    let gy = t / g;
    let gx = t % g;
    let c = col / (p.p * p.p);
    let i = (col / p.p) % p.p;
    let j = col % p.p;
    dst[idx] = src[((b * p.c + c) * p.n + gy * p.p + i) * p.n + gx * p.p + j];
}

@compute @workgroup_size(256)
fn unpatchify(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) li: u32) {
    let idx = (wg.x + wg.y * nwg.x) * 256u + li;
    let n2 = p.n * p.n;
    if (idx >= p.b * p.c * n2) {
        return;
    }
    let g = p.n / p.p;
    let xcol = idx % p.n;
    let yrow = (idx / p.n) % p.n;
    let ch = (idx / n2) % p.c;
    let b = idx / (n2 * p.c);
    let token = (yrow / p.p) * g + xcol / p.p;
    let r = yrow % p.p;
    let q = xcol % p.p;
    var v = src[(b * g * g + token) * (p.p * p.p * p.c) + (r * p.p + q) * p.c + ch];
    if (p.mode != 0u && ch == p.c - 1u) {
        v = exp(v);
        if (p.mode == 2u) {
            v = v + 1.0;
        }
    }
    dst[idx] = v;
}
