//! Which BOP views an evaluation uses: the instances of an object per split
//! and scene, reference candidates, the per-object plan, detections.

use super::*;

/// One annotated object instance in one image.
#[derive(Clone, Debug, PartialEq)]
pub struct BopView {
    pub split: String,
    pub scene_id: u32,
    pub im_id: u32,
    /// Index of the instance in the image's annotation list.
    pub gt_id: usize,
    pub k: Intrinsics,
    pub pose: Pose,
    pub bbox_obj: Option<[f64; 4]>,
    pub bbox_visib: Option<[f64; 4]>,
    pub rgb_path: PathBuf,
}

/// Every instance of `obj_id` in `split` (all scenes), in scene, image order.
pub fn object_views(ds: &BopDataset, split: &str, obj_id: u32) -> Result<Vec<BopView>> {
    let scenes = ds.scenes().context(|| format!("listing the scenes of {}", ds.root().display()))?;
    let mut out = Vec::new();
    for sid in scenes.into_iter().filter(|s| s.split == split) {
        out.extend(scene_views(ds, split, sid.scene_id, obj_id)?);
    }
    Ok(out)
}

/// Every instance of `obj_id` in one scene, in image order.
pub fn scene_views(ds: &BopDataset, split: &str, scene_id: u32, obj_id: u32) -> Result<Vec<BopView>> {
    let scene = ds.open_scene(split, scene_id).context(|| format!("scene {split}/{scene_id:06}"))?;
    let mut out = Vec::new();
    for img in scene.images() {
        for (gt_id, o) in img.objects.iter().enumerate().filter(|(_, o)| o.obj_id == obj_id) {
            out.push(BopView {
                split: split.to_string(),
                scene_id,
                im_id: img.im_id,
                gt_id,
                k: img.camera.k,
                pose: o.pose,
                bbox_obj: o.bbox_obj,
                bbox_visib: o.bbox_visib,
                rgb_path: img.rgb_path.clone(),
            });
        }
    }
    Ok(out)
}

/// References (crops from the projected proxy box, SPEC 3) for a list of views.
pub fn candidates(views: &[BopView]) -> Vec<ReferenceCandidate> {
    views.iter().map(|v| ReferenceCandidate { k: v.k, pose: v.pose, bbox: None }).collect()
}

/// The references and queries of one object.
#[derive(Clone, Debug)]
pub struct ObjectPlan {
    pub obj_id: u32,
    pub references: Vec<BopView>,
    /// `(global query index, view)`.
    pub queries: Vec<(usize, BopView)>,
}

/// Split every object's views into references and queries, number the
/// queries globally, apply `max_queries` and keep this shard's queries.
pub fn plan(ds: &BopDataset, cfg: &EvalConfig, shard: Option<Shard>) -> Result<Vec<ObjectPlan>> {
    let objects = if cfg.objects.is_empty() { ds.object_ids() } else { cfg.objects.clone() };
    let mut next = 0usize;
    let mut plans = Vec::new();
    for obj_id in objects {
        ds.model_info(obj_id).context(|| format!("object {obj_id}"))?;
        let (references, queries) = match &cfg.split {
            SplitMode::Splits { references, queries } => {
                (object_views(ds, references, obj_id)?, object_views(ds, queries, obj_id)?)
            }
            SplitMode::Every { split, n } => {
                let n = (*n).max(1);
                let all = object_views(ds, split, obj_id)?;
                let (r, q): (Vec<_>, Vec<_>) = all.into_iter().enumerate().partition(|(j, _)| j % n == 0);
                (r.into_iter().map(|x| x.1).collect(), q.into_iter().map(|x| x.1).collect())
            }
        };
        let mut numbered = Vec::new();
        for q in queries {
            if cfg.max_queries.is_some_and(|m| next >= m) {
                break;
            }
            if shard.is_none_or(|s| s.takes(next)) {
                numbered.push((next, q));
            }
            next += 1;
        }
        plans.push(ObjectPlan { obj_id, references, queries: numbered });
    }
    Ok(plans)
}

/// Best-scoring detection per `(scene_id, image_id, obj_id)` of a BOP
/// detections file, read by the BOP reader ([`crate::data::bop::read_detections`]).
pub fn load_detections(path: &Path) -> Result<HashMap<(u32, u32, u32), [f64; 4]>> {
    crate::data::bop::read_detections(path).context(|| format!("detections {}", path.display()))
}
