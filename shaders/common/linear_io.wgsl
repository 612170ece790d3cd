// Linear layer contract (shared by linear.wgsl and linear_sg.wgsl): binding 1 = X,
// 2 = W (declared by each kernel: element type and vec width differ), 3 = bias,
// 4 = residual, 5 = Y. flags: bit 0 = exact-erf GELU, bit 1 = add the residual
// (after the activation).
struct Params { m: u32, n: u32, k: u32, flags: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> y: array<f32>;

//#include gelu.wgsl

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
