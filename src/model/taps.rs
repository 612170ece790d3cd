//! Every intermediate tensor ("tap") of a forward pass, named as in the PyTorch
//! reference's `forward` dict: how a port is checked against a PyTorch model.

use crate::gpu::{Recorder, Tensor};

use super::error::{ModelError, Result};
use super::weights::HostTensor;
use super::Mfos;

/// Tap names in pipeline order.
/// `objectness` only when the checkpoint holds that head.
pub const TAP_NAMES: [&str; 8] =
    ["query_features", "ref_features", "pose_tokens", "ref_augmented", "decoder_out", "coords", "conf", "objectness"];

fn input<'a>(inputs: &'a [(String, HostTensor)], name: &str) -> Option<&'a HostTensor> {
    inputs.iter().find(|(n, _)| n == name).map(|(_, t)| t)
}

fn count(model: &Mfos, name: &str, t: &HostTensor) -> Result<usize> {
    let n = model.config().img_size;
    match t.shape.as_slice() {
        [b, 3, h, w] if *h == n && *w == n => Ok(*b),
        other => {
            Err(ModelError::Input { what: name.into(), message: format!("shape {other:?}, expected [B, 3, {n}, {n}]") })
        }
    }
}

/// Run the network on `query_images` (and, for a full checkpoint, `ref_images`
/// and `ref_pointmaps`) and return every tap as (name, host tensor). With an
/// encoder-only (CroCo) checkpoint, or without reference inputs, only
/// `query_features` is produced.
pub async fn compute_taps(model: &Mfos, inputs: &[(String, HostTensor)]) -> Result<Vec<(String, HostTensor)>> {
    let gpu = model.gpu();
    let q = input(inputs, "query_images")
        .ok_or_else(|| ModelError::Input { what: "inputs".into(), message: "no `query_images` tensor".into() })?;
    let nq = count(model, "query_images", q)?;
    let qt = model.upload_images("query_images", &q.data, nq)?;
    let mut rec = Recorder::new(gpu);
    let fq = model.encode_images(&mut rec, &qt)?;
    let mut out: Vec<(String, Tensor)> = vec![("query_features".into(), fq.clone())];
    let refs = (input(inputs, "ref_images"), input(inputs, "ref_pointmaps"));
    let full = model.pose_encoder.is_some() && model.head.is_some();
    let mut head = None;
    let mut objectness = None;
    if let (true, (Some(ri), Some(rp))) = (full, refs) {
        let k = count(model, "ref_images", ri)?;
        if count(model, "ref_pointmaps", rp)? != k {
            return Err(ModelError::Input {
                what: "ref_pointmaps".into(),
                message: format!("{:?} does not match ref_images {:?}", rp.shape, ri.shape),
            });
        }
        let fr = model.encode_images(&mut rec, &model.upload_images("ref_images", &ri.data, k)?)?;
        let (p, f_aug) = model.encode_pose(&mut rec, &fr, &model.upload_images("ref_pointmaps", &rp.data, k)?)?;
        let set = model.build_memory(&mut rec, &f_aug)?;
        let z = model.decode(&mut rec, &fq, &set)?;
        head = Some(model.run_head(&mut rec, &z)?);
        objectness = model.run_objectness(&mut rec, &z)?;
        out.extend([
            ("ref_features".into(), fr),
            ("pose_tokens".into(), p),
            ("ref_augmented".into(), f_aug),
            ("decoder_out".into(), z),
        ]);
    }
    rec.submit()?;
    let mut taps = Vec::new();
    for (name, t) in out {
        let data = t.read(gpu).await?;
        taps.push((name, HostTensor { shape: t.shape().to_vec(), data }));
    }
    if let Some(h) = head {
        let pred = model.split_head(&h.read(gpu).await?, nq);
        let n = pred.size;
        taps.push(("coords".into(), HostTensor { shape: vec![nq, 3, n, n], data: pred.coords }));
        taps.push(("conf".into(), HostTensor { shape: vec![nq, 1, n, n], data: pred.conf }));
    }
    if let Some(o) = objectness {
        let data = o.read(gpu).await?;
        taps.push(("objectness".into(), HostTensor { shape: vec![nq, data.len() / nq.max(1)], data }));
    }
    Ok(taps)
}
