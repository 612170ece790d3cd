//! Pose encoder (reference views only): a pointmap ViT whose tokens are injected
//! into the image tokens by decoder blocks.

use crate::gpu::{Recorder, Tensor};

use super::blocks::{Block, BlockDims, DecoderBlock, LayerNorm, PatchEmbed, VarBuilder};
use super::config::MfosConfig;
use super::error::Result;

pub struct PoseEncoder<T = Tensor> {
    pub pose_embed: PatchEmbed<T>,
    pub pose_blocks: Vec<Block<T>>,
    pub pose_norm: LayerNorm<T>,
    pub pose_dec_blocks: Vec<DecoderBlock<T>>,
    pub pose_dec_norm: LayerNorm<T>,
}

impl<T> PoseEncoder<T> {
    /// Encoder-sized throughout (the pointmap patches embed like the image's).
    pub fn load(vb: &VarBuilder<T>, c: &MfosConfig) -> Result<Self> {
        let d = BlockDims::encoder(c);
        Ok(PoseEncoder {
            pose_embed: PatchEmbed::load(&vb.pp("pose_embed"), d.dim, c.patch_size)?,
            pose_blocks: (0..c.pose_depth)
                .map(|i| Block::load(&vb.pp("pose_blocks").pp(i), d))
                .collect::<Result<_>>()?,
            pose_norm: LayerNorm::load(&vb.pp("pose_norm"), d.dim, d.eps)?,
            pose_dec_blocks: (0..c.pose_dec_depth)
                .map(|i| DecoderBlock::load(&vb.pp("pose_dec_blocks").pp(i), d))
                .collect::<Result<_>>()?,
            pose_dec_norm: LayerNorm::load(&vb.pp("pose_dec_norm"), d.dim, d.eps)?,
        })
    }
}

impl PoseEncoder {
    /// `F` `[K, S, enc]`, pointmaps `[K, 3, N, N]` -> (`P`, `F'`), both `[K, S, enc]`.
    /// Each reference's image tokens attend to its own pointmap tokens.
    pub fn forward(
        &self,
        rec: &mut Recorder,
        feats: &Tensor,
        pointmaps: &Tensor,
        rope: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let mut p = self.pose_embed.forward(rec, pointmaps)?;
        for blk in &self.pose_blocks {
            p = blk.forward(rec, &p, rope)?;
        }
        let p = self.pose_norm.forward(rec, &p)?;
        let mut x = feats.clone();
        for blk in &self.pose_dec_blocks {
            let mem = blk.memory_kv(rec, &p, rope, false)?;
            x = blk.forward(rec, &x, &mem, rope)?;
        }
        let f_aug = self.pose_dec_norm.forward(rec, &x)?;
        Ok((p, f_aug))
    }
}
