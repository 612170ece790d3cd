//! Head: a linear layer to p*p*4 values per token, unpatchified to per-pixel
//! normalized proxy coordinates (3 channels) and a confidence (SPEC 5.3).

use crate::gpu::ops::{self, LastChannel};
use crate::gpu::{Act, Recorder, Tensor};

use super::blocks::{Linear, VarBuilder};
use super::error::Result;

/// How the head turns its last channel into the confidence `tau` (SPEC 5.3;
/// the checkpoint config's `conf_mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfMode {
    /// `tau = exp(x)` (the paper).
    Exp,
    /// `tau = 1 + exp(x)` (DUSt3R's form).
    OnePlusExp,
}

impl ConfMode {
    fn last_channel(self) -> LastChannel {
        match self {
            ConfMode::Exp => LastChannel::Exp,
            ConfMode::OnePlusExp => LastChannel::OnePlusExp,
        }
    }
}

pub struct Head<T = Tensor> {
    pub linear: Linear<T>,
    pub patch: usize,
    pub conf_mode: ConfMode,
}

impl<T> Head<T> {
    /// `dim` decoder features -> `patch * patch * 4` values per token.
    pub fn load(vb: &VarBuilder<T>, dim: usize, patch: usize, conf_mode: ConfMode) -> Result<Self> {
        Ok(Head { linear: Linear::load(vb, dim, patch * patch * 4)?, patch, conf_mode })
    }
}

impl Head {
    /// `Z` `[Nq, S, dec]` -> `[Nq, 4, N, N]`: channels 0..3 coordinates, 3 confidence.
    pub fn forward(&self, rec: &mut Recorder, z: &Tensor) -> Result<Tensor> {
        let t = self.linear.forward(rec, z, Act::None, None)?;
        Ok(ops::unpatchify(rec, &t, self.patch, 4, self.conf_mode.last_channel())?)
    }
}

/// Objectness: a linear layer to one logit per decoder token, "this patch
/// shows the references' object" (SPEC 5.3b). Fitted on the frozen network's
/// decoder outputs (weights_convert/train_objectness.py); detection ranks and
/// places its candidates with it.
pub struct Objectness<T = Tensor> {
    pub linear: Linear<T>,
}

impl<T> Objectness<T> {
    pub fn load(vb: &VarBuilder<T>, dim: usize) -> Result<Self> {
        Ok(Objectness { linear: Linear::load(vb, dim, 1)? })
    }
}

impl Objectness {
    /// `Z` `[Nq, S, dec]` -> logits `[Nq, S, 1]`.
    pub fn forward(&self, rec: &mut Recorder, z: &Tensor) -> Result<Tensor> {
        self.linear.forward(rec, z, Act::None, None)
    }
}
