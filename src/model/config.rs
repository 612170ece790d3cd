//! MfosConfig: the JSON stored as `mfos_config` in a checkpoint (SPEC 5.1).

use serde::{Deserialize, Serialize};

use super::error::{ModelError, Result};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MfosConfig {
    pub img_size: usize,
    pub patch_size: usize,
    pub enc_embed_dim: usize,
    pub enc_depth: usize,
    pub enc_num_heads: usize,
    pub pose_depth: usize,
    pub pose_dec_depth: usize,
    pub dec_embed_dim: usize,
    pub dec_depth: usize,
    pub dec_num_heads: usize,
    pub mlp_ratio: f64,
    pub rope_freq: f64,
    pub norm_eps: f64,
    pub conf_mode: String,
    /// The checkpoint holds the objectness head (SPEC 5.3b): one logit per
    /// decoder token. Absent from the JSON when false, as in older files.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub objectness: bool,
}

impl MfosConfig {
    /// The paper's model: ViT-B encoder and decoder, 224 px crops.
    pub fn base() -> Self {
        MfosConfig {
            img_size: 224,
            patch_size: 16,
            enc_embed_dim: 768,
            enc_depth: 12,
            enc_num_heads: 12,
            pose_depth: 1,
            pose_dec_depth: 4,
            dec_embed_dim: 768,
            dec_depth: 12,
            dec_num_heads: 12,
            mlp_ratio: 4.0,
            rope_freq: 100.0,
            norm_eps: 1e-6,
            conf_mode: "exp".into(),
            objectness: false,
        }
    }

    /// Committed golden tests' configuration.
    pub fn tiny() -> Self {
        MfosConfig {
            img_size: 32,
            patch_size: 8,
            enc_embed_dim: 32,
            enc_depth: 2,
            enc_num_heads: 2,
            pose_depth: 1,
            pose_dec_depth: 1,
            dec_embed_dim: 48,
            dec_depth: 2,
            dec_num_heads: 2,
            objectness: true,
            ..Self::base()
        }
    }

    pub fn from_json(s: &str) -> Result<Self> {
        let c: MfosConfig = serde_json::from_str(s).map_err(|e| ModelError::Config(format!("{e} in {s}")))?;
        c.validate()?;
        Ok(c)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    pub fn grid(&self) -> usize {
        self.img_size / self.patch_size
    }

    /// Tokens per image, `S = G * G`.
    pub fn tokens(&self) -> usize {
        self.grid() * self.grid()
    }

    pub fn enc_head_dim(&self) -> usize {
        self.enc_embed_dim / self.enc_num_heads
    }

    pub fn dec_head_dim(&self) -> usize {
        self.dec_embed_dim / self.dec_num_heads
    }

    pub fn mlp_hidden(&self, dim: usize) -> usize {
        (dim as f64 * self.mlp_ratio).round() as usize
    }

    /// Confidence transform of the head's last channel.
    pub fn conf_mode(&self) -> super::head::ConfMode {
        match self.conf_mode.as_str() {
            "1+exp" => super::head::ConfMode::OnePlusExp,
            _ => super::head::ConfMode::Exp,
        }
    }

    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(x > 0.0)` also rejects NaN
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(ModelError::Config(m));
        if self.patch_size == 0 || self.img_size == 0 || !self.img_size.is_multiple_of(self.patch_size) {
            return bad(format!(
                "img_size {} must be a positive multiple of patch_size {}",
                self.img_size, self.patch_size
            ));
        }
        for (name, dim, heads) in
            [("enc", self.enc_embed_dim, self.enc_num_heads), ("dec", self.dec_embed_dim, self.dec_num_heads)]
        {
            if heads == 0 || !dim.is_multiple_of(heads) {
                return bad(format!("{name}_embed_dim {dim} is not divisible by {name}_num_heads {heads}"));
            }
            let hd = dim / heads;
            if !hd.is_multiple_of(4) || hd > crate::gpu::ops::MAX_HEAD_DIM {
                return bad(format!(
                    "{name} head_dim {hd} must be a multiple of 4 (2D RoPE) and at most {} (attention kernels)",
                    crate::gpu::ops::MAX_HEAD_DIM
                ));
            }
        }
        if !(self.mlp_ratio > 0.0) || !(self.enc_embed_dim as f64 * self.mlp_ratio).fract().eq(&0.0) {
            return bad(format!("mlp_ratio {} must give an integer hidden size", self.mlp_ratio));
        }
        if !(self.rope_freq > 0.0) || !(self.norm_eps > 0.0) {
            return bad(format!("rope_freq {} and norm_eps {} must be positive", self.rope_freq, self.norm_eps));
        }
        if self.conf_mode != "exp" && self.conf_mode != "1+exp" {
            return bad(format!("conf_mode {:?} must be \"exp\" or \"1+exp\"", self.conf_mode));
        }
        Ok(())
    }
}
