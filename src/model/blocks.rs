//! The CroCo v2 building blocks (SPEC 5.2), one struct per PyTorch module.
//! Weight names are built from the struct path, as in the state_dict. Each
//! struct is generic over what holds a weight (`Tensor` by default); `forward`
//! exists for `Tensor` only, `load` for any [`WeightSource`].

use crate::gpu::ops::{self, AttnView};
use crate::gpu::{Act, Gpu, Recorder, Tensor};

use super::config::MfosConfig;
use super::error::{ModelError, Result};
use super::weights::Checkpoint;

/// Where a [`VarBuilder`] gets its weights: [`GpuUpload`] uploads them from a
/// checked checkpoint; with `T = ()` a source only records the names and
/// shapes the network asks for (`Checkpoint` checks files against that list).
pub trait WeightSource<T> {
    /// The weight `name` (full state_dict name), which the network needs with this `shape`.
    fn tensor(&self, name: &str, shape: &[usize]) -> Result<T>;

    /// A weight matrix that only `ops::linear` reads (linear and patch
    /// projections), which may therefore be stored as f16.
    fn matrix(&self, name: &str, shape: &[usize]) -> Result<T> {
        self.tensor(name, shape)
    }
}

/// Hands out weights under a name prefix (`vb.pp("enc_blocks").pp(0)`), each
/// asked for with the shape the module needs: the `load` functions below are
/// the one description of the network's tensors.
pub struct VarBuilder<'a, T = Tensor> {
    source: &'a dyn WeightSource<T>,
    prefix: String,
}

impl<'a, T> VarBuilder<'a, T> {
    pub fn new(source: &'a dyn WeightSource<T>) -> Self {
        VarBuilder { source, prefix: String::new() }
    }

    pub fn pp(&self, name: impl std::fmt::Display) -> VarBuilder<'a, T> {
        VarBuilder { source: self.source, prefix: self.full(&name.to_string()) }
    }

    pub fn get(&self, name: &str, shape: &[usize]) -> Result<T> {
        self.source.tensor(&self.full(name), shape)
    }

    /// A weight only `ops::linear` reads (see [`WeightSource::matrix`]).
    pub fn get_matrix(&self, name: &str, shape: &[usize]) -> Result<T> {
        self.source.matrix(&self.full(name), shape)
    }

    fn full(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }
}

/// Uploads the weights of a checked checkpoint to the GPU; with `f16_matrices`,
/// the matrices `ops::linear` reads go up as f16 (rounded to nearest).
pub struct GpuUpload<'a> {
    pub ckpt: &'a Checkpoint,
    pub gpu: &'a Gpu,
    pub f16_matrices: bool,
}

impl GpuUpload<'_> {
    fn host(&self, name: &str, shape: &[usize]) -> Result<&super::weights::HostTensor> {
        let host = self.ckpt.get(name)?;
        if host.shape != shape {
            return Err(ModelError::Tensors {
                path: self.ckpt.source.clone(),
                missing: vec![],
                unexpected: vec![],
                misshaped: vec![format!("{name} is {:?}, config needs {shape:?}", host.shape)],
            });
        }
        Ok(host)
    }
}

impl WeightSource<Tensor> for GpuUpload<'_> {
    fn tensor(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let host = self.host(name, shape)?;
        Ok(self.gpu.upload(name, &host.shape, &host.data)?)
    }

    fn matrix(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        if !self.f16_matrices {
            return self.tensor(name, shape);
        }
        let host = self.host(name, shape)?;
        let half: Vec<half::f16> = host.data.iter().map(|&v| half::f16::from_f32(v)).collect();
        Ok(self.gpu.upload_f16(name, &host.shape, &half)?)
    }
}

/// The sizes of one transformer block (encoder or decoder side of the config).
#[derive(Clone, Copy, Debug)]
pub struct BlockDims {
    pub dim: usize,
    pub mlp_hidden: usize,
    pub heads: usize,
    pub eps: f64,
}

impl BlockDims {
    /// Image encoder, pose encoder and its injection blocks.
    pub fn encoder(c: &MfosConfig) -> Self {
        BlockDims {
            dim: c.enc_embed_dim,
            mlp_hidden: c.mlp_hidden(c.enc_embed_dim),
            heads: c.enc_num_heads,
            eps: c.norm_eps,
        }
    }

    /// The decoder.
    pub fn decoder(c: &MfosConfig) -> Self {
        BlockDims {
            dim: c.dec_embed_dim,
            mlp_hidden: c.mlp_hidden(c.dec_embed_dim),
            heads: c.dec_num_heads,
            eps: c.norm_eps,
        }
    }
}

pub struct Linear<T = Tensor> {
    pub weight: T,
    pub bias: T,
}

impl<T> Linear<T> {
    /// `weight [dout, din]`, `bias [dout]`.
    pub fn load(vb: &VarBuilder<T>, din: usize, dout: usize) -> Result<Self> {
        Ok(Linear { weight: vb.get_matrix("weight", &[dout, din])?, bias: vb.get("bias", &[dout])? })
    }
}

impl Linear {
    pub fn forward(&self, rec: &mut Recorder, x: &Tensor, act: Act, residual: Option<&Tensor>) -> Result<Tensor> {
        Ok(ops::linear(rec, x, &self.weight, &self.bias, act, residual)?)
    }
}

pub struct LayerNorm<T = Tensor> {
    pub weight: T,
    pub bias: T,
    pub eps: f32,
}

impl<T> LayerNorm<T> {
    pub fn load(vb: &VarBuilder<T>, dim: usize, eps: f64) -> Result<Self> {
        Ok(LayerNorm { weight: vb.get("weight", &[dim])?, bias: vb.get("bias", &[dim])?, eps: eps as f32 })
    }
}

impl LayerNorm {
    pub fn forward(&self, rec: &mut Recorder, x: &Tensor) -> Result<Tensor> {
        Ok(ops::layernorm(rec, x, &self.weight, &self.bias, self.eps)?)
    }
}

pub struct PatchEmbed<T = Tensor> {
    pub proj: Linear<T>,
}

impl<T> PatchEmbed<T> {
    /// A `patch x patch` convolution with stride `patch`: `proj.weight [dim, 3, patch, patch]`.
    pub fn load(vb: &VarBuilder<T>, dim: usize, patch: usize) -> Result<Self> {
        let vb = vb.pp("proj");
        Ok(PatchEmbed {
            proj: Linear { weight: vb.get_matrix("weight", &[dim, 3, patch, patch])?, bias: vb.get("bias", &[dim])? },
        })
    }
}

impl PatchEmbed {
    /// `[B, 3, N, N]` -> `[B, S, D]`, tokens in row-major grid order.
    pub fn forward(&self, rec: &mut Recorder, img: &Tensor) -> Result<Tensor> {
        Ok(ops::patch_embed(rec, img, &self.proj.weight, &self.proj.bias)?)
    }
}

pub struct Mlp<T = Tensor> {
    pub fc1: Linear<T>,
    pub fc2: Linear<T>,
}

impl<T> Mlp<T> {
    pub fn load(vb: &VarBuilder<T>, dim: usize, hidden: usize) -> Result<Self> {
        Ok(Mlp { fc1: Linear::load(&vb.pp("fc1"), dim, hidden)?, fc2: Linear::load(&vb.pp("fc2"), hidden, dim)? })
    }
}

impl Mlp {
    /// `residual + fc2(gelu(fc1(x)))`, GELU and the residual fused into the matmuls.
    pub fn forward(&self, rec: &mut Recorder, x: &Tensor, residual: &Tensor) -> Result<Tensor> {
        let h = self.fc1.forward(rec, x, Act::Gelu, None)?;
        self.fc2.forward(rec, &h, Act::None, Some(residual))
    }
}

/// Self-attention with 2D RoPE on q and k.
pub struct Attention<T = Tensor> {
    pub qkv: Linear<T>,
    pub proj: Linear<T>,
    pub heads: usize,
}

impl<T> Attention<T> {
    pub fn load(vb: &VarBuilder<T>, dim: usize, heads: usize) -> Result<Self> {
        Ok(Attention {
            qkv: Linear::load(&vb.pp("qkv"), dim, 3 * dim)?,
            proj: Linear::load(&vb.pp("proj"), dim, dim)?,
            heads,
        })
    }
}

impl Attention {
    /// `residual + proj(attn(x))` for `x` `[B, S, D]`; `rope` is the table of the S grid positions.
    pub fn forward(&self, rec: &mut Recorder, x: &Tensor, rope: &Tensor, residual: &Tensor) -> Result<Tensor> {
        let (b, dim) = (x.shape()[0], x.shape()[2]);
        let hd = dim / self.heads;
        let qkv = self.qkv.forward(rec, x, Act::None, None)?;
        // q and k are adjacent column blocks: rotate both as 2*heads heads.
        ops::rope_inplace(rec, &qkv, 0, 2 * self.heads, hd, rope)?;
        let o = ops::attention(
            rec,
            AttnView::fused_qkv(&qkv, 0)?,
            AttnView::fused_qkv(&qkv, 1)?,
            AttnView::fused_qkv(&qkv, 2)?,
            b,
            self.heads,
            hd,
        )?;
        self.proj.forward(rec, &o, Act::None, Some(residual))
    }
}

/// Keys (already rotated) and values of a cross-attention memory.
pub struct MemoryKv {
    /// `[Bm, T, D]`
    pub k: Tensor,
    pub v: Tensor,
    /// One memory (`Bm = 1`) shared by every query of the batch.
    pub shared: bool,
}

impl MemoryKv {
    pub fn bytes(&self) -> u64 {
        self.k.bytes() + self.v.bytes()
    }
}

pub struct CrossAttention<T = Tensor> {
    pub projq: Linear<T>,
    pub projk: Linear<T>,
    pub projv: Linear<T>,
    pub proj: Linear<T>,
    pub heads: usize,
}

impl<T> CrossAttention<T> {
    pub fn load(vb: &VarBuilder<T>, dim: usize, heads: usize) -> Result<Self> {
        Ok(CrossAttention {
            projq: Linear::load(&vb.pp("projq"), dim, dim)?,
            projk: Linear::load(&vb.pp("projk"), dim, dim)?,
            projv: Linear::load(&vb.pp("projv"), dim, dim)?,
            proj: Linear::load(&vb.pp("proj"), dim, dim)?,
            heads,
        })
    }
}

impl CrossAttention {
    /// projk + RoPE(k) and projv of a (normalised) memory `[Bm, T, D]`.
    pub fn memory_kv(&self, rec: &mut Recorder, y: &Tensor, rope: &Tensor, shared: bool) -> Result<MemoryKv> {
        let hd = y.shape()[2] / self.heads;
        let k = self.projk.forward(rec, y, Act::None, None)?;
        ops::rope_inplace(rec, &k, 0, self.heads, hd, rope)?;
        let v = self.projv.forward(rec, y, Act::None, None)?;
        Ok(MemoryKv { k, v, shared })
    }

    /// `residual + proj(attn(projq(x), mem))`. A shared memory is attended by all
    /// queries packed on the sequence axis (`[1, B*S, D]`), never copied per query.
    pub fn forward(
        &self,
        rec: &mut Recorder,
        x: &Tensor,
        mem: &MemoryKv,
        rope: &Tensor,
        residual: &Tensor,
    ) -> Result<Tensor> {
        let (b, s, dim) = (x.shape()[0], x.shape()[1], x.shape()[2]);
        let hd = dim / self.heads;
        let q = self.projq.forward(rec, x, Act::None, None)?;
        ops::rope_inplace(rec, &q, 0, self.heads, hd, rope)?;
        let o = if mem.shared {
            let packed = q.reshape(&[1, b * s, dim])?;
            let o = ops::attention(
                rec,
                AttnView::dense(&packed, false)?,
                AttnView::dense(&mem.k, true)?,
                AttnView::dense(&mem.v, true)?,
                1,
                self.heads,
                hd,
            )?;
            o.reshape(&[b, s, dim])?
        } else {
            ops::attention(
                rec,
                AttnView::dense(&q, false)?,
                AttnView::dense(&mem.k, false)?,
                AttnView::dense(&mem.v, false)?,
                b,
                self.heads,
                hd,
            )?
        };
        self.proj.forward(rec, &o, Act::None, Some(residual))
    }
}

/// `x = x + attn(norm1(x)); x = x + mlp(norm2(x))`.
pub struct Block<T = Tensor> {
    pub norm1: LayerNorm<T>,
    pub attn: Attention<T>,
    pub norm2: LayerNorm<T>,
    pub mlp: Mlp<T>,
}

impl<T> Block<T> {
    pub fn load(vb: &VarBuilder<T>, d: BlockDims) -> Result<Self> {
        Ok(Block {
            norm1: LayerNorm::load(&vb.pp("norm1"), d.dim, d.eps)?,
            attn: Attention::load(&vb.pp("attn"), d.dim, d.heads)?,
            norm2: LayerNorm::load(&vb.pp("norm2"), d.dim, d.eps)?,
            mlp: Mlp::load(&vb.pp("mlp"), d.dim, d.mlp_hidden)?,
        })
    }
}

impl Block {
    pub fn forward(&self, rec: &mut Recorder, x: &Tensor, rope: &Tensor) -> Result<Tensor> {
        let h = self.norm1.forward(rec, x)?;
        let x = self.attn.forward(rec, &h, rope, x)?;
        let h = self.norm2.forward(rec, &x)?;
        self.mlp.forward(rec, &h, &x)
    }
}

/// SPEC 5.2 DecoderBlock; `y` (the memory) is not modified, so its
/// `norm_y -> projk/projv` can be computed once ([`DecoderBlock::memory_kv`]).
pub struct DecoderBlock<T = Tensor> {
    pub norm1: LayerNorm<T>,
    pub attn: Attention<T>,
    pub norm_y: LayerNorm<T>,
    pub norm2: LayerNorm<T>,
    pub cross_attn: CrossAttention<T>,
    pub norm3: LayerNorm<T>,
    pub mlp: Mlp<T>,
}

impl<T> DecoderBlock<T> {
    pub fn load(vb: &VarBuilder<T>, d: BlockDims) -> Result<Self> {
        Ok(DecoderBlock {
            norm1: LayerNorm::load(&vb.pp("norm1"), d.dim, d.eps)?,
            attn: Attention::load(&vb.pp("attn"), d.dim, d.heads)?,
            norm_y: LayerNorm::load(&vb.pp("norm_y"), d.dim, d.eps)?,
            norm2: LayerNorm::load(&vb.pp("norm2"), d.dim, d.eps)?,
            cross_attn: CrossAttention::load(&vb.pp("cross_attn"), d.dim, d.heads)?,
            norm3: LayerNorm::load(&vb.pp("norm3"), d.dim, d.eps)?,
            mlp: Mlp::load(&vb.pp("mlp"), d.dim, d.mlp_hidden)?,
        })
    }
}

impl DecoderBlock {
    pub fn memory_kv(&self, rec: &mut Recorder, y: &Tensor, rope: &Tensor, shared: bool) -> Result<MemoryKv> {
        let yn = self.norm_y.forward(rec, y)?;
        self.cross_attn.memory_kv(rec, &yn, rope, shared)
    }

    pub fn forward(&self, rec: &mut Recorder, x: &Tensor, mem: &MemoryKv, rope: &Tensor) -> Result<Tensor> {
        let h = self.norm1.forward(rec, x)?;
        let x = self.attn.forward(rec, &h, rope, x)?;
        let h = self.norm2.forward(rec, &x)?;
        let x = self.cross_attn.forward(rec, &h, mem, rope, &x)?;
        let h = self.norm3.forward(rec, &x)?;
        self.mlp.forward(rec, &h, &x)
    }
}
