//! The CroCo v2 building blocks (SPEC 5.2), one struct per PyTorch module.
//! Weight names are built from the struct path, as in the state_dict.

use crate::gpu::ops::{self, AttnView};
use crate::gpu::{Act, Gpu, Recorder, Tensor};

use super::error::Result;
use super::weights::Checkpoint;

/// Hands out weights under a name prefix (`vb.pp("enc_blocks").pp(0)`).
pub struct VarBuilder<'a> {
    ckpt: &'a Checkpoint,
    gpu: &'a Gpu,
    prefix: String,
}

impl<'a> VarBuilder<'a> {
    pub fn new(ckpt: &'a Checkpoint, gpu: &'a Gpu) -> Self {
        VarBuilder { ckpt, gpu, prefix: String::new() }
    }

    pub fn pp(&self, name: impl std::fmt::Display) -> VarBuilder<'a> {
        let prefix = if self.prefix.is_empty() { name.to_string() } else { format!("{}.{name}", self.prefix) };
        VarBuilder { ckpt: self.ckpt, gpu: self.gpu, prefix }
    }

    pub fn get(&self, name: &str) -> Result<Tensor> {
        let full = if self.prefix.is_empty() { name.to_string() } else { format!("{}.{name}", self.prefix) };
        let host = self.ckpt.get(&full)?;
        Ok(self.gpu.upload(&full, &host.shape, &host.data)?)
    }
}

pub struct Linear {
    pub weight: Tensor,
    pub bias: Tensor,
}

impl Linear {
    pub fn load(vb: &VarBuilder) -> Result<Self> {
        Ok(Linear { weight: vb.get("weight")?, bias: vb.get("bias")? })
    }

    pub fn forward(&self, rec: &mut Recorder, x: &Tensor, act: Act, residual: Option<&Tensor>) -> Result<Tensor> {
        Ok(ops::linear(rec, x, &self.weight, &self.bias, act, residual)?)
    }
}

pub struct LayerNorm {
    pub weight: Tensor,
    pub bias: Tensor,
    pub eps: f32,
}

impl LayerNorm {
    pub fn load(vb: &VarBuilder, eps: f64) -> Result<Self> {
        Ok(LayerNorm { weight: vb.get("weight")?, bias: vb.get("bias")?, eps: eps as f32 })
    }

    pub fn forward(&self, rec: &mut Recorder, x: &Tensor) -> Result<Tensor> {
        Ok(ops::layernorm(rec, x, &self.weight, &self.bias, self.eps)?)
    }
}

pub struct PatchEmbed {
    pub proj: Linear,
}

impl PatchEmbed {
    pub fn load(vb: &VarBuilder) -> Result<Self> {
        Ok(PatchEmbed { proj: Linear::load(&vb.pp("proj"))? })
    }

    /// `[B, 3, N, N]` -> `[B, S, D]`, tokens in row-major grid order.
    pub fn forward(&self, rec: &mut Recorder, img: &Tensor) -> Result<Tensor> {
        Ok(ops::patch_embed(rec, img, &self.proj.weight, &self.proj.bias)?)
    }
}

pub struct Mlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl Mlp {
    pub fn load(vb: &VarBuilder) -> Result<Self> {
        Ok(Mlp { fc1: Linear::load(&vb.pp("fc1"))?, fc2: Linear::load(&vb.pp("fc2"))? })
    }

    /// `residual + fc2(gelu(fc1(x)))`, GELU and the residual fused into the matmuls.
    pub fn forward(&self, rec: &mut Recorder, x: &Tensor, residual: &Tensor) -> Result<Tensor> {
        let h = self.fc1.forward(rec, x, Act::Gelu, None)?;
        self.fc2.forward(rec, &h, Act::None, Some(residual))
    }
}

/// Self-attention with 2D RoPE on q and k.
pub struct Attention {
    pub qkv: Linear,
    pub proj: Linear,
    pub heads: usize,
}

impl Attention {
    pub fn load(vb: &VarBuilder, heads: usize) -> Result<Self> {
        Ok(Attention { qkv: Linear::load(&vb.pp("qkv"))?, proj: Linear::load(&vb.pp("proj"))?, heads })
    }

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

pub struct CrossAttention {
    pub projq: Linear,
    pub projk: Linear,
    pub projv: Linear,
    pub proj: Linear,
    pub heads: usize,
}

impl CrossAttention {
    pub fn load(vb: &VarBuilder, heads: usize) -> Result<Self> {
        Ok(CrossAttention {
            projq: Linear::load(&vb.pp("projq"))?,
            projk: Linear::load(&vb.pp("projk"))?,
            projv: Linear::load(&vb.pp("projv"))?,
            proj: Linear::load(&vb.pp("proj"))?,
            heads,
        })
    }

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
pub struct Block {
    pub norm1: LayerNorm,
    pub attn: Attention,
    pub norm2: LayerNorm,
    pub mlp: Mlp,
}

impl Block {
    pub fn load(vb: &VarBuilder, heads: usize, eps: f64) -> Result<Self> {
        Ok(Block {
            norm1: LayerNorm::load(&vb.pp("norm1"), eps)?,
            attn: Attention::load(&vb.pp("attn"), heads)?,
            norm2: LayerNorm::load(&vb.pp("norm2"), eps)?,
            mlp: Mlp::load(&vb.pp("mlp"))?,
        })
    }

    pub fn forward(&self, rec: &mut Recorder, x: &Tensor, rope: &Tensor) -> Result<Tensor> {
        let h = self.norm1.forward(rec, x)?;
        let x = self.attn.forward(rec, &h, rope, x)?;
        let h = self.norm2.forward(rec, &x)?;
        self.mlp.forward(rec, &h, &x)
    }
}

/// SPEC 5.2 DecoderBlock; `y` (the memory) is not modified, so its
/// `norm_y -> projk/projv` can be computed once ([`DecoderBlock::memory_kv`]).
pub struct DecoderBlock {
    pub norm1: LayerNorm,
    pub attn: Attention,
    pub norm_y: LayerNorm,
    pub norm2: LayerNorm,
    pub cross_attn: CrossAttention,
    pub norm3: LayerNorm,
    pub mlp: Mlp,
}

impl DecoderBlock {
    pub fn load(vb: &VarBuilder, heads: usize, eps: f64) -> Result<Self> {
        Ok(DecoderBlock {
            norm1: LayerNorm::load(&vb.pp("norm1"), eps)?,
            attn: Attention::load(&vb.pp("attn"), heads)?,
            norm_y: LayerNorm::load(&vb.pp("norm_y"), eps)?,
            norm2: LayerNorm::load(&vb.pp("norm2"), eps)?,
            cross_attn: CrossAttention::load(&vb.pp("cross_attn"), heads)?,
            norm3: LayerNorm::load(&vb.pp("norm3"), eps)?,
            mlp: Mlp::load(&vb.pp("mlp"))?,
        })
    }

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
