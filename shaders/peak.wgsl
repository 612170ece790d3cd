// GENERATED from shaders/templates/peak.wgsl.in by src/gpu/kernelgen.rs (CHAINS=8); edit the template.
// Peak arithmetic throughput (bench_kernels' ceiling): every invocation runs
// CHAINS independent vec4 FMA chains for p.iters steps, so nothing waits on a
// previous result and no memory is touched inside the loop; the chains are
// summed into out[] at the end so the compiler cannot drop them.
// FLOPs = 2 * 4 * CHAINS * iters per invocation. Workgroup 64 (any GPU, and
// 8 SIMD vectors of 8 lanes on lavapipe's 256-bit AVX2).

struct Params { iters: u32, _p0: u32, _p1: u32, _p2: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<vec4<f32>>;

const CHAINS: u32 = 8u;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    let s = f32(i & 7u) * 1.0e-3;
    // Multiplier just below 1 and a small addend keep the values finite.
    let a = vec4<f32>(0.9999, 0.9998, 0.9997, 0.9996);
    let b = vec4<f32>(1.0e-4);
    var acc0 = vec4<f32>(s + 0.0);
    var acc1 = vec4<f32>(s + 1.0);
    var acc2 = vec4<f32>(s + 2.0);
    var acc3 = vec4<f32>(s + 3.0);
    var acc4 = vec4<f32>(s + 4.0);
    var acc5 = vec4<f32>(s + 5.0);
    var acc6 = vec4<f32>(s + 6.0);
    var acc7 = vec4<f32>(s + 7.0);
    for (var t = 0u; t < p.iters; t = t + 1u) {
        acc0 = fma(acc0, a, b);
        acc1 = fma(acc1, a, b);
        acc2 = fma(acc2, a, b);
        acc3 = fma(acc3, a, b);
        acc4 = fma(acc4, a, b);
        acc5 = fma(acc5, a, b);
        acc6 = fma(acc6, a, b);
        acc7 = fma(acc7, a, b);
    }
    var total = vec4<f32>(0.0);
    total = total + acc0;
    total = total + acc1;
    total = total + acc2;
    total = total + acc3;
    total = total + acc4;
    total = total + acc5;
    total = total + acc6;
    total = total + acc7;
    out[i] = total;
}
