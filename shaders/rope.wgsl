// 2D rotary position embedding (SPEC 5.2), applied in place.
// Layout: x is row-major with `rs` floats per row; the rotated columns start at
// `off` and hold `heads` heads of `hd` floats (e.g. q and k of a fused qkv buffer
// as 2*H heads). Each head splits into a y-half [0, hd/2) and an x-half
// [hd/2, hd); in a half of size H, pair (j, j + H/2) turns by
// theta = pos * base^(-2j/H), pos = y (first half) or x (second half).
// table: [period, hd/2, 2] (cos, sin) per position and pair, built on the CPU
// in f64 (GPU sin/cos lose precision at the large angles of far positions);
// row r uses table row r % period. One invocation per rotated pair.

struct Params { rows: u32, heads: u32, hd: u32, off: u32, rs: u32, period: u32, _p0: u32, _p1: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> table: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read_write> x: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let idx = (wg.x + wg.y * nwg.x) * 256u + li;
    let pairs_per_head = p.hd / 2u;
    let total = p.rows * p.heads * pairs_per_head;
    if (idx >= total) {
        return;
    }
    let pair = idx % pairs_per_head;
    let rh = idx / pairs_per_head;
    let h = rh % p.heads;
    let row = rh / p.heads;
    let half_size = p.hd / 2u;
    let quarter = half_size / 2u;
    let half = pair / quarter;
    let j = pair % quarter;
    let cs = table[(row % p.period) * pairs_per_head + pair];
    let i0 = p.off + row * p.rs + h * p.hd + half * half_size + j;
    let a = x[i0];
    let b = x[i0 + quarter];
    x[i0] = a * cs.x - b * cs.y;
    x[i0 + quarter] = b * cs.x + a * cs.y;
}
