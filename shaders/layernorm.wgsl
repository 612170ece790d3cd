// LayerNorm over the last dimension: y = (x - mean) / sqrt(var + eps) * w + b.
// Layout: x, y row-major [rows, d]; w, b [d]. One 64-invocation workgroup per row
// (grid may be 2D: row = wg.x + wg.y * num_workgroups.x). Two passes (mean, then
// centred variance) through a shared-memory tree reduction. Sums are taken of
// x - x[0] (exact for nearby values), so rows with a large mean and a small
// spread (e.g. mean 300, std 0.5) keep their precision.

struct Params { rows: u32, d: u32, eps: f32, _pad: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

const WG: u32 = 64u;
var<workgroup> red: array<f32, 64>;

fn reduce_sum(li: u32, v: f32) -> f32 {
    red[li] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if (li < s) {
            red[li] = red[li] + red[li + s];
        }
        workgroupBarrier();
    }
    let total = red[0];
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let row = wg.x + wg.y * nwg.x;
    if (row >= p.rows) {
        return;
    }
    let base = row * p.d;
    let shift = x[base];
    var s = 0.0;
    for (var i = li; i < p.d; i = i + WG) {
        s = s + (x[base + i] - shift);
    }
    // mean = shift + dm; centred values are (x - shift) - dm.
    let dm = reduce_sum(li, s) / f32(p.d);
    var s2 = 0.0;
    for (var i = li; i < p.d; i = i + WG) {
        let c = (x[base + i] - shift) - dm;
        s2 = s2 + c * c;
    }
    let var_ = reduce_sum(li, s2) / f32(p.d);
    let inv = inverseSqrt(var_ + p.eps);
    for (var i = li; i < p.d; i = i + WG) {
        y[base + i] = ((x[base + i] - shift) - dm) * inv * w[i] + b[i];
    }
}
