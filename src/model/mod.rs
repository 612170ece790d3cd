//! The MFOS network on the GPU, mirroring the PyTorch module tree (SPEC 5).
//!
//! ```no_run
//! # async fn demo(gpu: mfos::gpu::Gpu, q: Vec<f32>, ri: Vec<f32>, rp: Vec<f32>) -> Result<(), mfos::model::ModelError> {
//! use mfos::model::{Checkpoint, Mfos};
//! let ckpt = Checkpoint::from_file("weights.safetensors".as_ref())?;
//! let model = Mfos::load(&gpu, &ckpt)?;
//! let n = model.config().img_size;
//! let refs = model.reference_set(&ri, &rp, ri.len() / (3 * n * n))?;   // once per object
//! let out = model.predict(&q, 1, &refs).await?;                         // per query batch
//! # Ok(()) }
//! ```

mod blocks;
mod config;
mod decoder;
mod encoder;
mod error;
mod head;
mod pose_encoder;
mod taps;
mod weights;

pub use blocks::{
    Attention, Block, BlockDims, CrossAttention, DecoderBlock, GpuUpload, LayerNorm, Linear, MemoryKv, Mlp, PatchEmbed,
    VarBuilder, WeightSource,
};
pub use config::MfosConfig;
pub use decoder::{Decoder, ReferenceSet};
pub use encoder::ImageEncoder;
pub use error::{ModelError, Result};
pub use head::{ConfMode, Head, Objectness};
pub use pose_encoder::PoseEncoder;
pub use taps::{compute_taps, TAP_NAMES};
pub use weights::{expected_tensors, read_f32_tensors, Checkpoint, Contents, HostTensor, FORMAT_VERSION};

use crate::gpu::ops;
use crate::gpu::{Gpu, Recorder, Tensor};

/// Default cap on the GPU memory of one reference set's decoder cache.
pub const DEFAULT_MEMORY_BUDGET: u64 = 4 << 30;

/// Per-pixel network output for a batch of queries.
#[derive(Clone, Debug)]
pub struct Prediction {
    pub num_queries: usize,
    pub size: usize,
    /// `[Nq, 3, N, N]` normalized proxy coordinates.
    pub coords: Vec<f32>,
    /// `[Nq, 1, N, N]` confidence tau.
    pub conf: Vec<f32>,
    /// `[Nq, S]` objectness logits, when the checkpoint holds the head (SPEC 5.3b).
    pub objectness: Option<Vec<f32>>,
}

impl Prediction {
    /// Coordinates `[3, N, N]` and confidence `[N, N]` of query `i`.
    pub fn query(&self, i: usize) -> (&[f32], &[f32]) {
        let n2 = self.size * self.size;
        (&self.coords[i * 3 * n2..(i + 1) * 3 * n2], &self.conf[i * n2..(i + 1) * n2])
    }

    /// Objectness logits `[S]` of query `i`, when the model has the head.
    pub fn objectness(&self, i: usize) -> Option<&[f32]> {
        let o = self.objectness.as_ref()?;
        let s = o.len() / self.num_queries.max(1);
        o.get(i * s..(i + 1) * s)
    }
}

/// The network's modules in state_dict order, generic over what holds a weight
/// (`Tensor` on the GPU; `()` when [`expected_tensors`] only collects names and
/// shapes). The one place that says which modules a checkpoint holds.
pub struct Modules<T = Tensor> {
    pub encoder: ImageEncoder<T>,
    /// Absent from a CroCo initialisation ([`Contents::CrocoInit`]), as is the head.
    pub pose_encoder: Option<PoseEncoder<T>>,
    pub decoder: Decoder<T>,
    pub head: Option<Head<T>>,
    /// Only when the config says `objectness` (and the checkpoint is full).
    pub objectness: Option<Objectness<T>>,
}

impl<T> Modules<T> {
    pub fn load(vb: &VarBuilder<T>, c: &MfosConfig, contents: Contents) -> Result<Self> {
        let full = contents == Contents::Full;
        Ok(Modules {
            encoder: ImageEncoder::load(vb, c)?,
            pose_encoder: if full { Some(PoseEncoder::load(vb, c)?) } else { None },
            decoder: Decoder::load(vb, c)?,
            head: if full {
                Some(Head::load(&vb.pp("head"), c.dec_embed_dim, c.patch_size, c.conf_mode())?)
            } else {
                None
            },
            objectness: if full && c.objectness {
                Some(Objectness::load(&vb.pp("objectness"), c.dec_embed_dim)?)
            } else {
                None
            },
        })
    }
}

/// How the weight matrices (everything `ops::linear` reads: about all of the
/// parameters) are stored on the GPU; arithmetic is f32 either way.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightPrecision {
    /// f16 when the adapter has `SHADER_F16` and the checkpoint stores its
    /// matrices as f16 (so nothing is rounded), else f32.
    #[default]
    Auto,
    F32,
    /// f16, rounding f32 checkpoints to nearest; an error without `SHADER_F16`.
    F16,
}

impl std::str::FromStr for WeightPrecision {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "f32" => Ok(Self::F32),
            "f16" => Ok(Self::F16),
            other => Err(format!("weight precision {other:?}: auto | f32 | f16")),
        }
    }
}

/// The loaded network: weights on the GPU, its config and the kernels it runs.
pub struct Mfos {
    gpu: Gpu,
    config: MfosConfig,
    pub encoder: ImageEncoder,
    pub pose_encoder: Option<PoseEncoder>,
    pub decoder: Decoder,
    pub head: Option<Head>,
    pub objectness: Option<Objectness>,
    rope_enc: Tensor,
    rope_dec: Tensor,
    /// Cap on one reference set's cache (bytes); see [`DEFAULT_MEMORY_BUDGET`].
    pub memory_budget: u64,
    /// Most images per batch chunk (default: as many as the binding-size limit
    /// allows); lower it to trade speed for peak memory.
    pub batch_cap: usize,
    f16_matrices: bool,
}

fn grid_positions(g: usize) -> Vec<[i32; 2]> {
    (0..g * g).map(|n| [(n / g) as i32, (n % g) as i32]).collect()
}

impl Mfos {
    /// Upload a checked checkpoint ([`WeightPrecision::Auto`]). A CroCo
    /// initialisation loads too, for the image encoder alone.
    pub fn load(gpu: &Gpu, ckpt: &Checkpoint) -> Result<Mfos> {
        Self::load_with(gpu, ckpt, WeightPrecision::Auto)
    }

    /// Upload a checked checkpoint with its weight matrices stored as `precision` says.
    pub fn load_with(gpu: &Gpu, ckpt: &Checkpoint, precision: WeightPrecision) -> Result<Mfos> {
        let c = &ckpt.config;
        let f16_matrices = match precision {
            WeightPrecision::Auto => gpu.has_f16() && ckpt.f16_matrices,
            WeightPrecision::F32 => false,
            WeightPrecision::F16 if gpu.has_f16() => true,
            WeightPrecision::F16 => {
                return Err(ModelError::Input {
                    what: "weight precision".into(),
                    message: format!("f16 weights need SHADER_F16, which {} lacks", gpu.adapter_info().name),
                })
            }
        };
        let Modules { encoder, pose_encoder, decoder, head, objectness } =
            Modules::load(&VarBuilder::new(&GpuUpload { ckpt, gpu, f16_matrices }), c, ckpt.contents)?;
        let pos = grid_positions(c.grid());
        Ok(Mfos {
            gpu: gpu.clone(),
            config: c.clone(),
            encoder,
            pose_encoder,
            decoder,
            head,
            objectness,
            rope_enc: ops::rope_table(gpu, &pos, c.enc_head_dim(), c.rope_freq as f32)?,
            rope_dec: ops::rope_table(gpu, &pos, c.dec_head_dim(), c.rope_freq as f32)?,
            memory_budget: DEFAULT_MEMORY_BUDGET,
            batch_cap: usize::MAX,
            f16_matrices,
        })
    }

    /// The weight matrices are stored as f16 on the GPU.
    pub fn f16_weights(&self) -> bool {
        self.f16_matrices
    }

    pub fn config(&self) -> &MfosConfig {
        &self.config
    }

    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    fn pose_encoder(&self) -> Result<&PoseEncoder> {
        self.pose_encoder.as_ref().ok_or(ModelError::NotInCheckpoint("the pose encoder"))
    }

    fn head(&self) -> Result<&Head> {
        self.head.as_ref().ok_or(ModelError::NotInCheckpoint("the head"))
    }

    /// Upload `count` normalized images `[count, 3, N, N]` after checking the length.
    pub fn upload_images(&self, what: &str, data: &[f32], count: usize) -> Result<Tensor> {
        let n = self.config.img_size;
        if count == 0 || data.len() != count * 3 * n * n {
            return Err(ModelError::Input {
                what: what.into(),
                message: format!("expected [{count}, 3, {n}, {n}] = {} floats, got {}", count * 3 * n * n, data.len()),
            });
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::Input { what: what.into(), message: format!("non-finite value at index {i}") });
        }
        Ok(self.gpu.upload(what, &[count, 3, n, n], data)?)
    }

    /// How many images of this model fit one batch under the binding-size limit
    /// (the MLP hidden activations `[B*S, 4*dim]` are the largest tensor).
    pub fn max_batch(&self) -> usize {
        let c = &self.config;
        let widest =
            [3 * c.enc_embed_dim, c.mlp_hidden(c.enc_embed_dim), 3 * c.dec_embed_dim, c.mlp_hidden(c.dec_embed_dim)]
                .into_iter()
                .max()
                .unwrap_or(1);
        let per_image = (c.tokens() * widest * 4) as u64;
        let fits = (self.gpu.limits().max_storage_buffer_binding_size / per_image).max(1) as usize;
        fits.min(self.batch_cap.max(1))
    }

    /// Run `f` on matching batch chunks of `inputs` (large batches are split to
    /// fit device limits) and concatenate each of its outputs, named `names`.
    fn chunked_many<const I: usize, const O: usize>(
        &self,
        rec: &mut Recorder,
        inputs: [&Tensor; I],
        names: [&str; O],
        mut f: impl FnMut(&mut Recorder, [Tensor; I]) -> Result<[Tensor; O]>,
    ) -> Result<[Tensor; O]> {
        let b = inputs[0].shape()[0];
        let step = self.max_batch();
        if b <= step {
            return f(rec, inputs.map(Tensor::clone));
        }
        let mut parts: [Vec<Tensor>; O] = std::array::from_fn(|_| Vec::new());
        for start in (0..b).step_by(step) {
            let len = step.min(b - start);
            let mut chunk = Vec::with_capacity(I);
            for t in inputs {
                chunk.push(ops::slice_batch(rec, t, start, len)?);
            }
            let Ok(chunk) = <[Tensor; I]>::try_from(chunk) else { unreachable!("one slice per input") };
            for (acc, out) in parts.iter_mut().zip(f(rec, chunk)?) {
                acc.push(out);
            }
        }
        let mut outs = Vec::with_capacity(O);
        for (p, name) in parts.iter().zip(names) {
            outs.push(ops::concat_batch(rec, p, name)?);
        }
        let Ok(outs) = <[Tensor; O]>::try_from(outs) else { unreachable!("one concatenation per output") };
        Ok(outs)
    }

    fn chunked(
        &self,
        rec: &mut Recorder,
        t: &Tensor,
        name: &str,
        mut f: impl FnMut(&mut Recorder, &Tensor) -> Result<Tensor>,
    ) -> Result<Tensor> {
        let [out] = self.chunked_many(rec, [t], [name], |rec, [x]| Ok([f(rec, &x)?]))?;
        Ok(out)
    }

    /// Image encoder: `[B, 3, N, N]` -> `F` `[B, S, enc]`.
    pub fn encode_images(&self, rec: &mut Recorder, imgs: &Tensor) -> Result<Tensor> {
        self.chunked(rec, imgs, "features", |rec, x| self.encoder.forward(rec, x, &self.rope_enc))
    }

    /// Pose encoder: (`P`, `F'`) for reference features and pointmaps.
    pub fn encode_pose(&self, rec: &mut Recorder, feats: &Tensor, pointmaps: &Tensor) -> Result<(Tensor, Tensor)> {
        let pe = self.pose_encoder()?;
        let [p, f_aug] =
            self.chunked_many(rec, [feats, pointmaps], ["pose_tokens", "ref_augmented"], |rec, [f, pm]| {
                let (p, f) = pe.forward(rec, &f, &pm, &self.rope_enc)?;
                Ok([p, f])
            })?;
        Ok((p, f_aug))
    }

    /// Bytes a reference set of `k` views takes (keys + values of every decoder block).
    pub fn reference_set_bytes(&self, k: usize) -> u64 {
        let c = &self.config;
        (c.dec_depth * 2 * k * c.tokens() * c.dec_embed_dim * 4) as u64
    }

    fn check_memory(&self, k: usize) -> Result<()> {
        let c = &self.config;
        let needed = self.reference_set_bytes(k);
        let per_tensor = (k * c.tokens() * c.dec_embed_dim * 4) as u64;
        let max_binding = self.gpu.limits().max_storage_buffer_binding_size;
        let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
        if per_tensor > max_binding {
            return Err(ModelError::Memory {
                refs: k,
                needed_mib: mib(needed),
                budget_mib: mib(self.memory_budget),
                why: format!("one block's keys take {:.1} MiB, over the device's max_storage_buffer_binding_size of {:.1} MiB: use fewer references", mib(per_tensor), mib(max_binding)),
            });
        }
        if needed > self.memory_budget {
            return Err(ModelError::Memory {
                refs: k,
                needed_mib: mib(needed),
                budget_mib: mib(self.memory_budget),
                why: "raise Mfos::memory_budget or use fewer references".into(),
            });
        }
        Ok(())
    }

    /// Decoder memory caches from augmented reference features `F'` `[K, S, enc]`.
    pub fn build_memory(&self, rec: &mut Recorder, f_aug: &Tensor) -> Result<ReferenceSet> {
        self.check_memory(f_aug.shape()[0])?;
        self.decoder.build_memory(rec, f_aug, &self.rope_dec)
    }

    /// Encode a reference set once: crops `[K, 3, N, N]` and proxy pointmaps `[K, 3, N, N]`.
    pub fn reference_set(&self, images: &[f32], pointmaps: &[f32], k: usize) -> Result<ReferenceSet> {
        self.reference_set_pruned(images, pointmaps, k, None)
    }

    /// As [`Mfos::reference_set`], keeping in the decoder memory only the
    /// tokens of `keep` (K x N, reference-major; [`Mfos::silhouette_tokens`]).
    pub fn reference_set_pruned(
        &self,
        images: &[f32],
        pointmaps: &[f32],
        k: usize,
        keep: Option<&[bool]>,
    ) -> Result<ReferenceSet> {
        self.check_memory(k)?;
        let imgs = self.upload_images("reference images", images, k)?;
        let pms = self.upload_images("reference pointmaps", pointmaps, k)?;
        let mut rec = Recorder::new(&self.gpu);
        let f = self.encode_images(&mut rec, &imgs)?;
        let (_, f_aug) = self.encode_pose(&mut rec, &f, &pms)?;
        let mut refs = self.build_memory(&mut rec, &f_aug)?;
        if let Some(keep) = keep {
            refs = refs.prune(&mut rec, keep)?;
        }
        rec.submit()?;
        Ok(refs)
    }

    /// The memory of references `refs` of `set` (indices into its K, each
    /// at most once; kept in `set`'s order), copied on the GPU. Each
    /// reference's tokens are encoded on their own (the pose encoder and the
    /// memory projections work per reference), so this is the memory that
    /// encoding just those references would give, without encoding them again.
    /// `set` must be unpruned (K x N rows).
    pub fn reference_subset(&self, set: &ReferenceSet, refs: &[usize]) -> Result<ReferenceSet> {
        let n = self.config.tokens();
        let bad = |message: String| ModelError::Input { what: "reference subset".into(), message };
        if set.tokens() != set.num_refs * n {
            return Err(bad(format!(
                "the set holds {} memory tokens, not {} x {n}: a pruned set (memory_dilation) has no whole references",
                set.tokens(),
                set.num_refs
            )));
        }
        if refs.is_empty() {
            return Err(bad("no reference chosen".into()));
        }
        let mut keep = vec![false; set.tokens()];
        for &r in refs {
            if r >= set.num_refs {
                return Err(bad(format!("reference {r} of a set of {}", set.num_refs)));
            }
            if keep[r * n] {
                return Err(bad(format!("reference {r} chosen twice")));
            }
            keep[r * n..(r + 1) * n].fill(true);
        }
        let mut rec = Recorder::new(&self.gpu);
        let out = set.gather(&mut rec, &keep, refs.len())?;
        rec.submit()?;
        Ok(out)
    }

    /// Tokens (K x N, reference-major) whose patch lies within `dilation`
    /// patches (Chebyshev) of a patch that holds proxy points: pointmaps
    /// `[K, 3, N, N]`, 0 off the proxy.
    pub fn silhouette_tokens(&self, pointmaps: &[f32], k: usize, dilation: usize) -> Vec<bool> {
        let (n, ps, g) = (self.config.img_size, self.config.patch_size, self.config.grid());
        let mut keep = vec![false; k * g * g];
        for r in 0..k {
            let pm = &pointmaps[r * 3 * n * n..(r + 1) * 3 * n * n];
            let mut hit = vec![false; g * g];
            for y in 0..n {
                for x in 0..n {
                    let i = y * n + x;
                    if pm[i] != 0.0 || pm[n * n + i] != 0.0 || pm[2 * n * n + i] != 0.0 {
                        hit[(y / ps).min(g - 1) * g + (x / ps).min(g - 1)] = true;
                    }
                }
            }
            let d = dilation as isize;
            for py in 0..g as isize {
                for px in 0..g as isize {
                    let near = (-d..=d).any(|dy| {
                        (-d..=d).any(|dx| {
                            let (y, x) = (py + dy, px + dx);
                            (0..g as isize).contains(&y)
                                && (0..g as isize).contains(&x)
                                && hit[(y * g as isize + x) as usize]
                        })
                    });
                    keep[r * g * g + (py * g as isize + px) as usize] = near;
                }
            }
        }
        keep
    }

    /// Decoder for `Nq` queries packed against one reference set. Large query batches are chunked.
    pub fn decode(&self, rec: &mut Recorder, fq: &Tensor, refs: &ReferenceSet) -> Result<Tensor> {
        if refs.memory.len() != self.decoder.blocks.len() {
            return Err(ModelError::Input {
                what: "reference set".into(),
                message: format!(
                    "built for {} decoder blocks, model has {}",
                    refs.memory.len(),
                    self.decoder.blocks.len()
                ),
            });
        }
        self.chunked(rec, fq, "decoder_out", |rec, x| self.decoder.forward(rec, x, refs, &self.rope_dec))
    }

    /// The paper's formulation (per query, memory projections recomputed).
    pub fn decode_uncached(&self, rec: &mut Recorder, fq: &Tensor, f_aug: &Tensor) -> Result<Tensor> {
        self.decoder.forward_uncached(rec, fq, f_aug, &self.rope_dec)
    }

    /// Head: `Z` -> `[Nq, 4, N, N]` (3 coordinate channels, then confidence).
    pub fn run_head(&self, rec: &mut Recorder, z: &Tensor) -> Result<Tensor> {
        self.head()?.forward(rec, z)
    }

    /// Split a head output `[Nq, 4, N, N]` read back to the host.
    pub fn split_head(&self, raw: &[f32], nq: usize) -> Prediction {
        let n = self.config.img_size;
        let n2 = n * n;
        let mut coords = Vec::with_capacity(nq * 3 * n2);
        let mut conf = Vec::with_capacity(nq * n2);
        for q in raw.chunks(4 * n2).take(nq) {
            coords.extend_from_slice(&q[..3 * n2]);
            conf.extend_from_slice(&q[3 * n2..]);
        }
        Prediction { num_queries: nq, size: n, coords, conf, objectness: None }
    }

    /// Objectness logits `[Nq, S, 1]` of `Z`; `None` without the head.
    pub fn run_objectness(&self, rec: &mut Recorder, z: &Tensor) -> Result<Option<Tensor>> {
        self.objectness.as_ref().map(|o| o.forward(rec, z)).transpose()
    }

    /// Encoder + packed decoder + head for `nq` normalized query crops.
    pub async fn predict(&self, query_images: &[f32], nq: usize, refs: &ReferenceSet) -> Result<Prediction> {
        let q = self.upload_images("query images", query_images, nq)?;
        let mut rec = Recorder::new(&self.gpu);
        let fq = self.encode_images(&mut rec, &q)?;
        let z = self.decode(&mut rec, &fq, refs)?;
        let out = self.run_head(&mut rec, &z)?;
        let obj = self.run_objectness(&mut rec, &z)?;
        rec.submit()?;
        let raw = out.read(&self.gpu).await?;
        let mut pred = self.split_head(&raw, nq);
        if let Some(o) = obj {
            pred.objectness = Some(o.read(&self.gpu).await?);
        }
        Ok(pred)
    }
}
