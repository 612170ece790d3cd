// Attention contract (shared by attention.wgsl and attention_sg.wgsl): q, k, v,
// out are strided row views of f32 buffers bound as vec4 arrays; every
// offset/stride is in vec4 units: element (b, t, h, d) of q is
// q[q_off + b*q_bs + t*q_rs + h*HD/4 + d/4].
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
