//! BOP datasets (SPEC 9), read and written.
//!
//! ```text
//! root/camera.json                      {"fx","fy","cx","cy","width","height","depth_scale"?}
//! root/models/models_info.json          {"<obj_id>": {"min_x".., "size_x".., "diameter", "symmetries_*"?}}
//! root/models/obj_000001.ply
//! root/<split>/<scene:06>/scene_camera.json   {"<im_id>": {"cam_K": [9], "depth_scale"?}}
//! root/<split>/<scene:06>/scene_gt.json       {"<im_id>": [{"obj_id", "cam_R_m2c", "cam_t_m2c"}]}
//! root/<split>/<scene:06>/scene_gt_info.json  {"<im_id>": [{"bbox_obj", "bbox_visib", ..}]}
//! root/<split>/<scene:06>/rgb/<im_id:06>.png|.jpg
//! ```
//!
//! Files are in millimetres; everything handed out is in metres (SPEC 2).
//! Boxes in files follow bop_toolkit (`w = xmax - xmin` of inclusive pixel
//! indices); everything handed out is in edge coordinates (`w` + 1), the
//! estimator's convention. Detection files are taken as given (a detector's
//! x, y, w, h is already an extent).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use glam::DVec3;
use image::RgbImage;
use serde_json::{json, Value as Json};

use super::error::{read_text, write_bytes, DataError, Result};
use super::json::{self, keyed_object, Node};
use super::ply::{self, PlyFormat, PlyMesh};
use crate::geometry::checks::{check_intrinsics_matrix, check_rotation};
use crate::geometry::{Intrinsics, Pose, ProxyBox};

const MM: f64 = 1e-3;

/// Looser than the reference-set check: some public BOP conversions store
/// rotations with only ~6 significant digits.
const BOP_ROTATION_TOLERANCE: f64 = 1e-3;

/// `camera.json`: the dataset's default camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BopCamera {
    pub k: Intrinsics,
    pub width: u32,
    pub height: u32,
    pub depth_scale: Option<f64>,
}

/// A continuous symmetry: rotation about `axis` through `offset` (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContinuousSymmetry {
    pub axis: [f64; 3],
    pub offset: [f64; 3],
}

/// An object's entry in `models_info.json`, in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    pub obj_id: u32,
    /// Minimum corner of the model's axis-aligned box.
    pub min: [f64; 3],
    /// Full extent along x, y, z.
    pub size: [f64; 3],
    pub diameter: f64,
    /// 4x4 row-major transforms, translation in metres.
    pub symmetries_discrete: Vec<[f64; 16]>,
    pub symmetries_continuous: Vec<ContinuousSymmetry>,
}

impl ModelInfo {
    /// The proxy box of the object: its models_info box (SPEC 9).
    pub fn proxy_box(&self) -> ProxyBox {
        let centre = [0, 1, 2].map(|i| self.min[i] + self.size[i] / 2.0);
        ProxyBox { centre, size: self.size }
    }

    /// Whether the dataset lists any symmetry (use ADD-S for it).
    pub fn symmetric(&self) -> bool {
        !self.symmetries_discrete.is_empty() || !self.symmetries_continuous.is_empty()
    }
}

/// A per-image camera from `scene_camera.json`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneCamera {
    pub k: Intrinsics,
    pub depth_scale: Option<f64>,
}

/// One annotated object instance in an image (`scene_gt` + `scene_gt_info`).
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectAnnotation {
    pub obj_id: u32,
    /// Object-to-camera, metres.
    pub pose: Pose,
    /// Box of the whole silhouette (may extend past the image), x, y, w, h px in
    /// edge coordinates (the file's w and h plus one; see the module docs).
    pub bbox_obj: Option<[f64; 4]>,
    /// Box of the visible pixels; `None` when not visible or not annotated.
    pub bbox_visib: Option<[f64; 4]>,
    pub px_count_visib: Option<u64>,
    pub visib_fract: Option<f64>,
}

impl ObjectAnnotation {
    pub fn new(obj_id: u32, pose: Pose) -> Self {
        Self { obj_id, pose, bbox_obj: None, bbox_visib: None, px_count_visib: None, visib_fract: None }
    }
}

/// One image of a scene with its camera and annotations.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageEntry {
    pub im_id: u32,
    /// `rgb/{im_id:06}.png`, or `.jpg` when only that exists.
    pub rgb_path: PathBuf,
    pub camera: SceneCamera,
    pub objects: Vec<ObjectAnnotation>,
}

impl ImageEntry {
    pub fn load_rgb(&self) -> Result<RgbImage> {
        super::load_rgb(&self.rgb_path)
    }

    /// The first instance of `obj_id` in this image with its index in the
    /// image's annotation list (BOP's `gt_id`, used in mask file names).
    pub fn object(&self, obj_id: u32) -> Option<(usize, &ObjectAnnotation)> {
        self.objects.iter().enumerate().find(|(_, o)| o.obj_id == obj_id)
    }
}

/// A split and scene number, e.g. `("test", 2)`.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SceneId {
    pub split: String,
    pub scene_id: u32,
}

/// An opened dataset root (camera and models info read, scenes on demand).
#[derive(Clone, Debug)]
pub struct BopDataset {
    root: PathBuf,
    camera: Option<BopCamera>,
    models: BTreeMap<u32, ModelInfo>,
}

impl BopDataset {
    /// Open a dataset root; `camera.json` is optional, `models/models_info.json`
    /// is required.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let cam_path = root.join("camera.json");
        let camera = if cam_path.is_file() { Some(read_camera(&cam_path)?) } else { None };
        let models = read_models_info(&root.join("models").join("models_info.json"))?;
        Ok(Self { root, camera, models })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn camera(&self) -> Option<&BopCamera> {
        self.camera.as_ref()
    }

    pub fn object_ids(&self) -> Vec<u32> {
        self.models.keys().copied().collect()
    }

    pub fn model_info(&self, obj_id: u32) -> Result<&ModelInfo> {
        self.models.get(&obj_id).ok_or_else(|| DataError::NotFound {
            path: self.models_info_path(),
            what: "object",
            id: obj_id.into(),
        })
    }

    pub fn models_info_path(&self) -> PathBuf {
        self.root.join("models").join("models_info.json")
    }

    pub fn proxy_box(&self, obj_id: u32) -> Result<ProxyBox> {
        self.model_info(obj_id).map(ModelInfo::proxy_box)
    }

    /// Object diameter in metres.
    pub fn diameter(&self, obj_id: u32) -> Result<f64> {
        self.model_info(obj_id).map(|m| m.diameter)
    }

    pub fn model_path(&self, obj_id: u32) -> PathBuf {
        self.root.join("models").join(format!("obj_{obj_id:06}.ply"))
    }

    /// The model mesh with vertices (and their offsets) in metres.
    pub fn load_model(&self, obj_id: u32) -> Result<PlyMesh> {
        let mut mesh = ply::read_ply(self.model_path(obj_id))?;
        for v in &mut mesh.vertices {
            *v = v.map(|x| x * MM);
        }
        Ok(mesh)
    }

    /// Model vertices in metres (for the metrics).
    pub fn load_model_vertices(&self, obj_id: u32) -> Result<Vec<DVec3>> {
        Ok(self.load_model(obj_id)?.vertices.into_iter().map(DVec3::from_array).collect())
    }

    /// Every `<split>/<scene>` folder holding a `scene_camera.json`, sorted.
    pub fn scenes(&self) -> Result<Vec<SceneId>> {
        let mut out = Vec::new();
        for (split, dir) in subdirs(&self.root)? {
            if split.starts_with("models") {
                continue;
            }
            for (name, sdir) in subdirs(&dir)? {
                let Ok(scene_id) = name.parse::<u32>() else { continue };
                if sdir.join("scene_camera.json").is_file() {
                    out.push(SceneId { split: split.clone(), scene_id });
                }
            }
        }
        out.sort();
        Ok(out)
    }

    pub fn scene_dir(&self, split: &str, scene_id: u32) -> PathBuf {
        self.root.join(split).join(format!("{scene_id:06}"))
    }

    /// Read a scene's camera and annotation files.
    pub fn open_scene(&self, split: &str, scene_id: u32) -> Result<Scene> {
        Scene::open(self.scene_dir(split, scene_id), SceneId { split: split.to_string(), scene_id })
    }
}

/// A scene's cameras and annotations, read once.
#[derive(Clone, Debug)]
pub struct Scene {
    pub id: SceneId,
    pub dir: PathBuf,
    cameras: BTreeMap<u32, SceneCamera>,
    gt: BTreeMap<u32, Vec<ObjectAnnotation>>,
}

impl Scene {
    /// `scene_camera.json` is required; `scene_gt.json` and
    /// `scene_gt_info.json` are read when present.
    pub fn open(dir: PathBuf, id: SceneId) -> Result<Scene> {
        let cameras = read_scene_camera(&dir.join("scene_camera.json"))?;
        let gt_path = dir.join("scene_gt.json");
        let mut gt = if gt_path.is_file() { read_scene_gt(&gt_path)? } else { BTreeMap::new() };
        let info_path = dir.join("scene_gt_info.json");
        if info_path.is_file() {
            merge_gt_info(&info_path, &mut gt)?;
        }
        let cam_path = dir.join("scene_camera.json");
        if let Some(&im) = gt.keys().find(|im| !cameras.contains_key(im)) {
            return Err(DataError::NotFound { path: cam_path, what: "camera for annotated image", id: im.into() });
        }
        Ok(Scene { id, dir, cameras, gt })
    }

    pub fn image_ids(&self) -> Vec<u32> {
        self.cameras.keys().copied().collect()
    }

    pub fn image(&self, im_id: u32) -> Result<ImageEntry> {
        let camera = *self.cameras.get(&im_id).ok_or_else(|| DataError::NotFound {
            path: self.dir.join("scene_camera.json"),
            what: "image",
            id: im_id.into(),
        })?;
        Ok(self.entry(im_id, camera))
    }

    /// All images in id order.
    pub fn images(&self) -> impl Iterator<Item = ImageEntry> + '_ {
        self.cameras.iter().map(|(&im, &cam)| self.entry(im, cam))
    }

    /// `(im_id, annotation)` for every instance of `obj_id` in the scene.
    pub fn annotations_of(&self, obj_id: u32) -> impl Iterator<Item = (u32, &ObjectAnnotation)> + '_ {
        self.gt
            .iter()
            .flat_map(move |(&im, objs)| objs.iter().filter(move |o| o.obj_id == obj_id).map(move |o| (im, o)))
    }

    /// Path of the RGB image: png preferred, jpg when only that exists.
    pub fn rgb_path(&self, im_id: u32) -> PathBuf {
        let png = self.dir.join("rgb").join(format!("{im_id:06}.png"));
        let jpg = png.with_extension("jpg");
        if !png.is_file() && jpg.is_file() {
            jpg
        } else {
            png
        }
    }

    fn entry(&self, im_id: u32, camera: SceneCamera) -> ImageEntry {
        ImageEntry {
            im_id,
            rgb_path: self.rgb_path(im_id),
            camera,
            objects: self.gt.get(&im_id).cloned().unwrap_or_default(),
        }
    }
}

fn subdirs(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let e = e.map_err(|e| DataError::io(dir, e))?;
        let path = e.path();
        if let (true, Some(name)) = (path.is_dir(), e.file_name().to_str()) {
            out.push((name.to_string(), path));
        }
    }
    out.sort();
    Ok(out)
}

// ---------------------------------------------------------------- reading

/// An object keyed by decimal ids, e.g. image or object ids.
fn for_each_id(root: Node<'_>, what: &str, mut f: impl FnMut(u32, Node<'_>) -> Result<()>) -> Result<()> {
    root.for_each_entry(|key, n| {
        let id = key.parse::<u32>().map_err(|_| n.err(format!("key {key:?} is not an {what} id")))?;
        f(id, n)
    })
}

/// Append "(image I, object O)" to a field error so it reads without the file.
fn with_ids(e: DataError, im_id: u32, obj_id: Option<u32>) -> DataError {
    match e {
        DataError::Field { path, line, field, msg } => {
            let ids = match obj_id {
                Some(o) => format!("image {im_id}, object {o}"),
                None => format!("image {im_id}"),
            };
            DataError::Field { path, line, field, msg: format!("{msg} ({ids})") }
        }
        e => e,
    }
}

fn read_camera(path: &Path) -> Result<BopCamera> {
    json::with_root(&read_text(path)?, path, |r| {
        let k = Intrinsics::new(
            r.get("fx", |n| n.f64())?,
            r.get("fy", |n| n.f64())?,
            r.get("cx", |n| n.f64())?,
            r.get("cy", |n| n.f64())?,
        );
        if !k.is_valid() {
            return Err(r.err("fx and fy must be non-zero"));
        }
        Ok(BopCamera {
            k,
            width: r.get("width", |n| n.u32())?,
            height: r.get("height", |n| n.u32())?,
            depth_scale: r.opt("depth_scale", |n| n.f64())?,
        })
    })
}

fn read_models_info(path: &Path) -> Result<BTreeMap<u32, ModelInfo>> {
    let mut out = BTreeMap::new();
    json::with_root(&read_text(path)?, path, |r| {
        for_each_id(r, "object", |obj_id, n| {
            out.insert(obj_id, parse_model_info(obj_id, n)?);
            Ok(())
        })
    })?;
    Ok(out)
}

fn parse_model_info(obj_id: u32, n: Node<'_>) -> Result<ModelInfo> {
    let mm = |key: &str| n.get(key, |v| v.f64()).map(|x| x * MM);
    let positive_mm = |key: &str| {
        n.get(key, |v| {
            let x = v.f64()?;
            if x > 0.0 {
                Ok(x * MM)
            } else {
                Err(v.err(format!("must be positive, got {x} (object {obj_id})")))
            }
        })
    };
    let min = [mm("min_x")?, mm("min_y")?, mm("min_z")?];
    let size = [positive_mm("size_x")?, positive_mm("size_y")?, positive_mm("size_z")?];
    let diameter = positive_mm("diameter")?;
    let mut discrete = Vec::new();
    n.opt("symmetries_discrete", |s| {
        s.for_each_item(|_, m| {
            let mut t = m.nums::<16>()?;
            for i in [3, 7, 11] {
                t[i] *= MM;
            }
            discrete.push(t);
            Ok(())
        })
    })?;
    let mut continuous = Vec::new();
    n.opt("symmetries_continuous", |s| {
        s.for_each_item(|_, c| {
            let axis = c.get("axis", |a| a.nums::<3>())?;
            let offset = c.get("offset", |o| o.nums::<3>())?.map(|x| x * MM);
            continuous.push(ContinuousSymmetry { axis, offset });
            Ok(())
        })
    })?;
    Ok(ModelInfo { obj_id, min, size, diameter, symmetries_discrete: discrete, symmetries_continuous: continuous })
}

fn read_scene_camera(path: &Path) -> Result<BTreeMap<u32, SceneCamera>> {
    let mut out = BTreeMap::new();
    json::with_root(&read_text(path)?, path, |r| {
        for_each_id(r, "image", |im, n| {
            let k = n.get("cam_K", |k| {
                let m = k.nums::<9>()?;
                check_intrinsics_matrix(&m).map_or(Ok(Intrinsics::from_row_major(&m)), |e| Err(k.err(e)))
            });
            let depth_scale = n.opt("depth_scale", |d| d.f64());
            let cam = SceneCamera { k: k.map_err(|e| with_ids(e, im, None))?, depth_scale: depth_scale? };
            out.insert(im, cam);
            Ok(())
        })
    })?;
    Ok(out)
}

fn read_scene_gt(path: &Path) -> Result<BTreeMap<u32, Vec<ObjectAnnotation>>> {
    let mut out = BTreeMap::new();
    json::with_root(&read_text(path)?, path, |r| {
        for_each_id(r, "image", |im, list| {
            let mut objs = Vec::new();
            list.for_each_item(|_, o| {
                let obj_id = o.get("obj_id", |v| v.u32()).map_err(|e| with_ids(e, im, None))?;
                let pose = parse_pose(o).map_err(|e| with_ids(e, im, Some(obj_id)))?;
                objs.push(ObjectAnnotation::new(obj_id, pose));
                Ok(())
            })?;
            out.insert(im, objs);
            Ok(())
        })
    })?;
    Ok(out)
}

/// A BOP detections file (a list of `{scene_id, image_id, category_id, bbox,
/// score}`, `bbox` x, y, w, h in pixels, `score` optional): the best-scoring
/// box per `(scene_id, image_id, obj_id)`.
pub fn read_detections(path: &Path) -> Result<HashMap<(u32, u32, u32), [f64; 4]>> {
    let mut best: HashMap<(u32, u32, u32), (f64, [f64; 4])> = HashMap::new();
    json::with_root(&read_text(path)?, path, |r| {
        r.for_each_item(|_, d| {
            let key =
                (d.get("scene_id", |v| v.u32())?, d.get("image_id", |v| v.u32())?, d.get("category_id", |v| v.u32())?);
            let bbox = d.get("bbox", |b| b.nums::<4>())?;
            let score = d.opt("score", |s| s.f64())?.unwrap_or(0.0);
            let e = best.entry(key).or_insert((f64::NEG_INFINITY, bbox));
            if score > e.0 {
                *e = (score, bbox);
            }
            Ok(())
        })
    })?;
    Ok(best.into_iter().map(|(k, v)| (k, v.1)).collect())
}

fn parse_pose(o: Node<'_>) -> Result<Pose> {
    let r = o.get("cam_R_m2c", |r| {
        let m = r.nums::<9>()?;
        check_rotation(&m, BOP_ROTATION_TOLERANCE).map_or(Ok(m), |e| Err(r.err(e)))
    })?;
    let t = o.get("cam_t_m2c", |t| t.nums::<3>())?;
    Ok(Pose::from_row_major(&r, t.map(|x| x * MM)))
}

/// A BOP box in edge coordinates, or `None` for `[-1, -1, -1, -1]` (not visible).
///
/// BOP files store boxes as bop_toolkit's `calc_2d_bbox` computes them: the
/// top-left pixel and `xmax - xmin`, `ymax - ymin` of the inclusive pixel
/// indices, so a one-pixel silhouette has w = h = 0. In memory (and in the
/// estimator's API) a box covers `[x, x + w)` in edge coordinates, so the
/// reader adds one pixel to w and h and [`bbox_json`] takes it off again.
fn parse_bbox(n: Node<'_>) -> Result<Option<[f64; 4]>> {
    let b = n.nums::<4>()?;
    Ok((b[2] >= 0.0 && b[3] >= 0.0).then_some([b[0], b[1], b[2] + 1.0, b[3] + 1.0]))
}

fn merge_gt_info(path: &Path, gt: &mut BTreeMap<u32, Vec<ObjectAnnotation>>) -> Result<()> {
    json::with_root(&read_text(path)?, path, |r| {
        for_each_id(r, "image", |im, list| {
            let Some(objs) = gt.get_mut(&im) else {
                return Err(list.err(format!("image {im} is not in scene_gt.json")));
            };
            let len = count_items(list)?;
            if len != objs.len() {
                return Err(list.err(format!("{len} entries, but scene_gt.json has {} for image {im}", objs.len())));
            }
            list.for_each_item(|i, n| {
                let o = &mut objs[i];
                let ids = |e| with_ids(e, im, Some(o.obj_id));
                let bbox_obj = n.opt("bbox_obj", parse_bbox).map_err(ids)?.flatten();
                let bbox_visib = n.opt("bbox_visib", parse_bbox).map_err(ids)?.flatten();
                let px = n.opt("px_count_visib", |v| v.u64()).map_err(ids)?;
                let fract = n.opt("visib_fract", |v| v.f64()).map_err(ids)?;
                (o.bbox_obj, o.bbox_visib, o.px_count_visib, o.visib_fract) = (bbox_obj, bbox_visib, px, fract);
                Ok(())
            })
        })
    })
}

fn count_items(list: Node<'_>) -> Result<usize> {
    let mut n = 0;
    list.for_each_item(|_, _| {
        n += 1;
        Ok(())
    })?;
    Ok(n)
}

// ---------------------------------------------------------------- writing

/// Writes a BOP dataset (used by the synthetic scene generator).
#[derive(Clone, Debug)]
pub struct BopWriter {
    root: PathBuf,
}

impl BopWriter {
    pub fn create(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        std::fs::create_dir_all(&root).map_err(|e| DataError::io(&root, e))?;
        Ok(Self { root })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn write_camera(&self, cam: &BopCamera) -> Result<()> {
        let w = "camera.json";
        let mut v = json!({
            "cx": json::finite(cam.k.cx, w)?, "cy": json::finite(cam.k.cy, w)?,
            "fx": json::finite(cam.k.fx, w)?, "fy": json::finite(cam.k.fy, w)?,
            "height": cam.height, "width": cam.width,
        });
        if let Some(d) = cam.depth_scale {
            v["depth_scale"] = json::finite(d, w)?;
        }
        write_json(&self.root.join("camera.json"), &v)
    }

    /// `models/models_info.json` (metres in, millimetres out).
    pub fn write_models_info(&self, models: &[ModelInfo]) -> Result<()> {
        let mut entries: Vec<(u64, Json)> = Vec::new();
        for m in models {
            entries.push((m.obj_id.into(), model_info_json(m)?));
        }
        entries.sort_by_key(|e| e.0);
        let path = self.root.join("models").join("models_info.json");
        write_bytes(&path, keyed_object(entries).as_bytes())
    }

    /// `models/obj_XXXXXX.ply` from a mesh in metres.
    pub fn write_model(&self, obj_id: u32, mesh_m: &PlyMesh, format: PlyFormat) -> Result<()> {
        let mut mm = mesh_m.clone();
        for v in &mut mm.vertices {
            *v = v.map(|x| x / MM);
        }
        ply::write_ply(self.root.join("models").join(format!("obj_{obj_id:06}.ply")), &mm, format)
    }

    pub fn scene(&self, split: &str, scene_id: u32) -> SceneWriter {
        SceneWriter {
            dir: self.root.join(split).join(format!("{scene_id:06}")),
            cameras: BTreeMap::new(),
            gt: BTreeMap::new(),
        }
    }
}

/// Collects a scene's images and writes the three JSON files on `finish`.
#[derive(Clone, Debug)]
pub struct SceneWriter {
    dir: PathBuf,
    cameras: BTreeMap<u32, SceneCamera>,
    gt: BTreeMap<u32, Vec<ObjectAnnotation>>,
}

impl SceneWriter {
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn rgb_path(&self, im_id: u32) -> PathBuf {
        self.dir.join("rgb").join(format!("{im_id:06}.png"))
    }

    /// BOP's `mask_visib/{im_id:06}_{gt_id:06}.png`.
    pub fn mask_visib_path(&self, im_id: u32, gt_id: usize) -> PathBuf {
        self.dir.join("mask_visib").join(format!("{im_id:06}_{gt_id:06}.png"))
    }

    /// Record an image (and save its RGB as PNG when given).
    pub fn add_image(
        &mut self,
        im_id: u32,
        camera: SceneCamera,
        rgb: Option<&RgbImage>,
        objects: Vec<ObjectAnnotation>,
    ) -> Result<()> {
        if let Some(img) = rgb {
            super::save_rgb(img, self.rgb_path(im_id))?;
        }
        self.cameras.insert(im_id, camera);
        self.gt.insert(im_id, objects);
        Ok(())
    }

    /// Write `scene_camera.json`, `scene_gt.json` and `scene_gt_info.json`.
    pub fn finish(&self) -> Result<()> {
        let mut cams = Vec::new();
        for (&im, c) in &self.cameras {
            let what = format!("scene_camera.json image {im}");
            let mut v = json!({ "cam_K": json::finite_array(&c.k.to_row_major(), &what)? });
            if let Some(d) = c.depth_scale {
                v["depth_scale"] = json::finite(d, &what)?;
            }
            cams.push((im.into(), v));
        }
        let (mut gts, mut infos) = (Vec::new(), Vec::new());
        for (&im, objs) in &self.gt {
            let mut g = Vec::new();
            let mut i = Vec::new();
            for o in objs {
                let what = format!("scene_gt.json image {im} object {}", o.obj_id);
                g.push(json!({
                    "cam_R_m2c": json::finite_array(&o.pose.r_row_major(), &what)?,
                    "cam_t_m2c": json::finite_array(&(o.pose.t / MM).to_array(), &what)?,
                    "obj_id": o.obj_id,
                }));
                i.push(gt_info_json(o, &what)?);
            }
            gts.push((im.into(), Json::Array(g)));
            infos.push((im.into(), Json::Array(i)));
        }
        write_bytes(&self.dir.join("scene_camera.json"), keyed_object(cams).as_bytes())?;
        write_bytes(&self.dir.join("scene_gt.json"), keyed_object(gts).as_bytes())?;
        write_bytes(&self.dir.join("scene_gt_info.json"), keyed_object(infos).as_bytes())
    }
}

fn write_json(path: &Path, v: &Json) -> Result<()> {
    let mut s =
        serde_json::to_string_pretty(v).map_err(|e| DataError::invalid(path.display().to_string(), e.to_string()))?;
    s.push('\n');
    write_bytes(path, s.as_bytes())
}

fn model_info_json(m: &ModelInfo) -> Result<Json> {
    let what = format!("models_info object {}", m.obj_id);
    let f = |x: f64| json::finite(x / MM, &what);
    let mut v = json!({
        "diameter": f(m.diameter)?,
        "min_x": f(m.min[0])?, "min_y": f(m.min[1])?, "min_z": f(m.min[2])?,
        "size_x": f(m.size[0])?, "size_y": f(m.size[1])?, "size_z": f(m.size[2])?,
    });
    if !m.symmetries_discrete.is_empty() {
        let mut list = Vec::new();
        for t in &m.symmetries_discrete {
            let mut t = *t;
            for i in [3, 7, 11] {
                t[i] /= MM;
            }
            list.push(json::finite_array(&t, &what)?);
        }
        v["symmetries_discrete"] = Json::Array(list);
    }
    if !m.symmetries_continuous.is_empty() {
        let mut list = Vec::new();
        for c in &m.symmetries_continuous {
            let offset = c.offset.map(|x| x / MM);
            list.push(
                json!({ "axis": json::finite_array(&c.axis, &what)?, "offset": json::finite_array(&offset, &what)? }),
            );
        }
        v["symmetries_continuous"] = Json::Array(list);
    }
    Ok(v)
}

/// Boxes in bop_toolkit's convention (see [`parse_bbox`]): as integers when
/// they are (BOP's style), `-1`s when absent.
fn bbox_json(b: Option<[f64; 4]>, what: &str) -> Result<Json> {
    let Some(b) = b else { return Ok(json!([-1, -1, -1, -1])) };
    let mut out = Vec::new();
    for x in [b[0], b[1], (b[2] - 1.0).max(0.0), (b[3] - 1.0).max(0.0)] {
        if x.fract() == 0.0 && x.abs() < 1e15 {
            out.push(json!(x as i64));
        } else {
            out.push(json::finite(x, what)?);
        }
    }
    Ok(Json::Array(out))
}

fn gt_info_json(o: &ObjectAnnotation, what: &str) -> Result<Json> {
    let mut v = json!({ "bbox_obj": bbox_json(o.bbox_obj, what)?, "bbox_visib": bbox_json(o.bbox_visib, what)? });
    if let Some(px) = o.px_count_visib {
        v["px_count_visib"] = json!(px);
    }
    if let Some(f) = o.visib_fract {
        v["visib_fract"] = json::finite(f, what)?;
    }
    Ok(v)
}
