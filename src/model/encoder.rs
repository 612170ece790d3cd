//! Image encoder (shared by query and reference crops): patch_embed, enc_blocks, enc_norm.

use crate::gpu::{Recorder, Tensor};

use super::blocks::{Block, BlockDims, LayerNorm, PatchEmbed, VarBuilder};
use super::config::MfosConfig;
use super::error::Result;

pub struct ImageEncoder<T = Tensor> {
    pub patch_embed: PatchEmbed<T>,
    pub blocks: Vec<Block<T>>,
    pub norm: LayerNorm<T>,
}

impl<T> ImageEncoder<T> {
    pub fn load(vb: &VarBuilder<T>, c: &MfosConfig) -> Result<Self> {
        let d = BlockDims::encoder(c);
        Ok(ImageEncoder {
            patch_embed: PatchEmbed::load(&vb.pp("patch_embed"), d.dim, c.patch_size)?,
            blocks: (0..c.enc_depth).map(|i| Block::load(&vb.pp("enc_blocks").pp(i), d)).collect::<Result<_>>()?,
            norm: LayerNorm::load(&vb.pp("enc_norm"), d.dim, d.eps)?,
        })
    }
}

impl ImageEncoder {
    /// `[B, 3, N, N]` normalised crops -> `F` `[B, S, enc_dim]`.
    pub fn forward(&self, rec: &mut Recorder, imgs: &Tensor, rope: &Tensor) -> Result<Tensor> {
        let mut x = self.patch_embed.forward(rec, imgs)?;
        for blk in &self.blocks {
            x = blk.forward(rec, &x, rope)?;
        }
        self.norm.forward(rec, &x)
    }
}
