// Elementwise ops on flat f32 arrays.
// Layout: out[i] = a[i] + b[i] for i < n. One invocation per element, 256 per
// workgroup; the workgroup grid may be 2D (x + y * num_workgroups.x) when n/256
// exceeds the per-dimension limit.

struct Params { n: u32, _p0: u32, _p1: u32, _p2: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(256)
fn add(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
       @builtin(local_invocation_index) li: u32) {
    let i = (wg.x + wg.y * nwg.x) * 256u + li;
    if (i < p.n) {
        out[i] = a[i] + b[i];
    }
}
