//! Image encoder (shared by query and reference crops): patch_embed, enc_blocks, enc_norm.

use crate::gpu::{Recorder, Tensor};

use super::blocks::{Block, LayerNorm, PatchEmbed, VarBuilder};
use super::config::MfosConfig;
use super::error::Result;

pub struct ImageEncoder {
    pub patch_embed: PatchEmbed,
    pub blocks: Vec<Block>,
    pub norm: LayerNorm,
}

impl ImageEncoder {
    pub fn load(vb: &VarBuilder, c: &MfosConfig) -> Result<Self> {
        let blocks = (0..c.enc_depth)
            .map(|i| Block::load(&vb.pp("enc_blocks").pp(i), c.enc_num_heads, c.norm_eps))
            .collect::<Result<_>>()?;
        Ok(ImageEncoder {
            patch_embed: PatchEmbed::load(&vb.pp("patch_embed"))?,
            blocks,
            norm: LayerNorm::load(&vb.pp("enc_norm"), c.norm_eps)?,
        })
    }

    /// `[B, 3, N, N]` normalised crops -> `F` `[B, S, enc_dim]`.
    pub fn forward(&self, rec: &mut Recorder, imgs: &Tensor, rope: &Tensor) -> Result<Tensor> {
        let mut x = self.patch_embed.forward(rec, imgs)?;
        for blk in &self.blocks {
            x = blk.forward(rec, &x, rope)?;
        }
        self.norm.forward(rec, &x)
    }
}
