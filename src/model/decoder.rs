//! Decoder: query tokens cross-attend to the tokens of all references at once.
//!
//! The memory `M` never changes across decoder blocks, so each block's
//! `norm_y -> projk (+RoPE) / projv` is computed once per reference set and
//! cached in a [`ReferenceSet`] (SPEC 5.3: exact, not an approximation).

use crate::gpu::ops;
use crate::gpu::{Act, Recorder, Tensor};

use super::blocks::{BlockDims, DecoderBlock, LayerNorm, Linear, MemoryKv, VarBuilder};
use super::config::MfosConfig;
use super::error::{ModelError, Result};

pub struct Decoder<T = Tensor> {
    pub decoder_embed: Linear<T>,
    pub blocks: Vec<DecoderBlock<T>>,
    pub norm: LayerNorm<T>,
}

/// An encoded reference set: per decoder block, the cached keys and values of
/// the memory `[1, K*S, dec_dim]`, shared by every query of the object.
pub struct ReferenceSet {
    pub num_refs: usize,
    pub memory: Vec<MemoryKv>,
}

impl ReferenceSet {
    /// Memory tokens every cross-attention attends to (K x N unless pruned).
    pub fn tokens(&self) -> usize {
        self.memory.first().map_or(0, |m| m.k.shape()[1])
    }

    /// Keep only memory rows `keep[r]` (r over the K x N reference-major rows)
    /// in every block. Keys already carry their RoPE positions, so the kept
    /// tokens keep theirs; contiguous runs are copied buffer to buffer, and a
    /// mask that keeps every row returns the set as it is.
    pub fn prune(self, rec: &mut Recorder, keep: &[bool]) -> Result<ReferenceSet> {
        if keep.len() == self.tokens() && keep.iter().all(|&k| k) {
            return Ok(self);
        }
        self.gather(rec, keep, self.num_refs)
    }

    /// A new set of the rows `keep[r]` (copied, even when every row is kept),
    /// counted as `num_refs` references.
    pub(crate) fn gather(&self, rec: &mut Recorder, keep: &[bool], num_refs: usize) -> Result<ReferenceSet> {
        let rows = self.tokens();
        if keep.len() != rows {
            return Err(ModelError::Input {
                what: "memory mask".into(),
                message: format!("{} entries for {rows} memory tokens", keep.len()),
            });
        }
        let mut runs: Vec<(usize, usize)> = Vec::new();
        for (r, _) in keep.iter().enumerate().filter(|(_, &k)| k) {
            match runs.last_mut() {
                Some((start, len)) if *start + *len == r => *len += 1,
                _ => runs.push((r, 1)),
            }
        }
        let kept: usize = runs.iter().map(|r| r.1).sum();
        if kept == 0 {
            return Err(ModelError::Input { what: "memory mask".into(), message: "keeps no token".into() });
        }
        let gather = |rec: &mut Recorder, t: &Tensor| -> Result<Tensor> {
            let d = t.shape()[2];
            let out = rec.alloc(&format!("{} (pruned)", t.name()), &[1, kept, d])?;
            let mut off = 0;
            for &(start, len) in &runs {
                rec.copy(t, start * d, &out, off * d, len * d)?;
                off += len;
            }
            Ok(out)
        };
        let memory = self
            .memory
            .iter()
            .map(|m| Ok(MemoryKv { k: gather(rec, &m.k)?, v: gather(rec, &m.v)?, shared: m.shared }))
            .collect::<Result<_>>()?;
        Ok(ReferenceSet { num_refs, memory })
    }
}

impl std::fmt::Debug for ReferenceSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ReferenceSet({} refs, {} blocks, {} bytes)", self.num_refs, self.memory.len(), self.bytes())
    }
}

impl ReferenceSet {
    /// GPU bytes held by the cache.
    pub fn bytes(&self) -> u64 {
        self.memory.iter().map(MemoryKv::bytes).sum()
    }
}

impl<T> Decoder<T> {
    pub fn load(vb: &VarBuilder<T>, c: &MfosConfig) -> Result<Self> {
        let d = BlockDims::decoder(c);
        Ok(Decoder {
            decoder_embed: Linear::load(&vb.pp("decoder_embed"), c.enc_embed_dim, d.dim)?,
            blocks: (0..c.dec_depth)
                .map(|i| DecoderBlock::load(&vb.pp("dec_blocks").pp(i), d))
                .collect::<Result<_>>()?,
            norm: LayerNorm::load(&vb.pp("dec_norm"), d.dim, d.eps)?,
        })
    }
}

impl Decoder {
    /// `M = concat_i decoder_embed(F'_i)` as `[1, K*S, dec]`.
    pub fn embed_memory(&self, rec: &mut Recorder, f_aug: &Tensor) -> Result<Tensor> {
        let m = self.decoder_embed.forward(rec, f_aug, Act::None, None)?;
        let (k, s, d) = (m.shape()[0], m.shape()[1], m.shape()[2]);
        Ok(m.reshape(&[1, k * s, d])?)
    }

    /// The per-block caches of a memory (`rope` holds the S grid positions;
    /// memory row r has the position of token r mod S, i.e. each reference's own grid).
    pub fn build_memory(&self, rec: &mut Recorder, f_aug: &Tensor, rope: &Tensor) -> Result<ReferenceSet> {
        let m = self.embed_memory(rec, f_aug)?;
        let memory = self.blocks.iter().map(|b| b.memory_kv(rec, &m, rope, true)).collect::<Result<_>>()?;
        Ok(ReferenceSet { num_refs: f_aug.shape()[0], memory })
    }

    /// `Z = dec_norm(dec_blocks(decoder_embed(F_q), M))` for `Nq` packed queries.
    pub fn forward(&self, rec: &mut Recorder, fq: &Tensor, refs: &ReferenceSet, rope: &Tensor) -> Result<Tensor> {
        let mut x = self.decoder_embed.forward(rec, fq, Act::None, None)?;
        for (blk, mem) in self.blocks.iter().zip(&refs.memory) {
            x = blk.forward(rec, &x, mem, rope)?;
        }
        self.norm.forward(rec, &x)
    }

    /// The paper's formulation, for equivalence tests and benchmarks: each query
    /// separately, memory projections recomputed in every block.
    pub fn forward_uncached(&self, rec: &mut Recorder, fq: &Tensor, f_aug: &Tensor, rope: &Tensor) -> Result<Tensor> {
        let m = self.embed_memory(rec, f_aug)?;
        let mut outs = Vec::new();
        for i in 0..fq.shape()[0] {
            let q = ops::slice_batch(rec, fq, i, 1)?;
            let mut x = self.decoder_embed.forward(rec, &q, Act::None, None)?;
            for blk in &self.blocks {
                let mem = blk.memory_kv(rec, &m, rope, true)?;
                x = blk.forward(rec, &x, &mem, rope)?;
            }
            outs.push(self.norm.forward(rec, &x)?);
        }
        Ok(ops::concat_batch(rec, &outs, "decoder_out")?)
    }
}
