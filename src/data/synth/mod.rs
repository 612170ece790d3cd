//! Synthetic BOP scenes: textured simple objects on procedural backgrounds,
//! rendered with the geometry rasterizer, with exact annotations.
//!
//! Layout written under the output folder (one scene per object, scene id =
//! object id):
//!
//! ```text
//! camera.json, models/models_info.json, models/obj_XXXXXX.ply   (mm, BOP)
//! train/XXXXXX/...   the first `refs` views: the references
//! test/XXXXXX/...    the remaining views: the queries
//! refsets/obj_XXXXXX.json   reference-set file listing the train views
//! ```
//!
//! Each scene folder holds `rgb/`, `mask_visib/`, `scene_camera.json`,
//! `scene_gt.json` and `scene_gt_info.json`. Everything is a function of the
//! seed: every object draws from its own ChaCha stream, so the same seed gives
//! byte-identical files, and adding objects does not change the earlier ones.

use std::f64::consts::{PI, TAU};
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use image::{GrayImage, Luma, Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::bop::{BopCamera, BopWriter, ModelInfo, ObjectAnnotation, SceneCamera};
use super::error::{DataError, Result};
use super::ply::{PlyFormat, PlyMesh};
use super::refset::{RefSet, RefView};
use crate::geometry::{rasterize, Intrinsics, Mesh, Pose, ProxyKind, RasterOptions};

mod hdri;
mod mesh;
mod photo;
mod scan;
mod texture;

pub use hdri::{load_envs, EnvMap};
use mesh::*;
pub use photo::PhotoAssets;
use photo::*;
use scan::sample_uv;
pub use scan::{load_obj, load_scans, ScanMesh};
use texture::*;
pub use texture::{Pattern, PhotoMap, Texture};

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    pub seed: u64,
    pub objects: u32,
    /// Views per object (references + queries).
    pub views: u32,
    /// The first `refs` views of each object are references (split `train`).
    pub refs: u32,
    pub width: u32,
    pub height: u32,
    /// Focal length in pixels (fx = fy).
    pub focal: f64,
    /// Range of the object's projected size as a fraction of the image side.
    pub fill: (f64, f64),
    pub ply_format: PlyFormat,
    /// What objects, textures and backgrounds look like.
    pub style: SynthStyle,
    /// Also (or only) write each scene's images as one `rgb.npy` array
    /// `[views, H, W, 3]` uint8, for training machines without an image decoder.
    pub npy: NpyImages,
    /// The queries (the views after `refs`) follow one smooth camera path
    /// around the object in image order, as a video would (for tracking),
    /// instead of independent random views.
    pub sequence: bool,
    /// Fraction of the objects (photo and scan styles) placed in one of the
    /// HDR environments of [`PhotoAssets::envs`] instead of over a photo:
    /// the background is the environment seen along each camera ray and the
    /// light matches it (see `hdri.rs`). 0 draws nothing extra, so the
    /// other sets keep their bytes for a seed.
    pub hdri: f64,
    /// The queries (views after `refs`) put the object anywhere in the
    /// image, as an uncropped photo does: the camera turns about its centre
    /// so that the object's centre projects to a random pixel at least its
    /// projected radius (at most 45 % of the side) from the edges. For
    /// detection; the references stay centred.
    pub scatter: bool,
}

/// Where a scene's RGB images go.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NpyImages {
    /// `rgb/{im_id:06}.png` only (BOP).
    #[default]
    No,
    /// `rgb.npy` and no PNGs nor masks (fast; a training-only folder that
    /// the BOP reader cannot evaluate on).
    Only,
}

/// The look of a synthetic dataset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SynthStyle {
    /// Single primitives with checker, stripe or noise textures (the tests' scenes).
    #[default]
    Classic,
    /// Training-grade data: primitives and compositions of 2-3 primitives with
    /// free aspect ratios, multi-scale coloured noise textures (no period, so a
    /// patch's colours say where on the object it is), coloured-noise
    /// backgrounds with distractor shapes, and varied light strength and tint.
    Rich,
    /// Rich's shapes, light and cameras with real photographs: photo textures
    /// (triplanar in object coordinates) on most objects, real photos as
    /// backgrounds, and a camera's defects (blur, sensor noise, JPEG). Needs
    /// [`PhotoAssets`] ([`generate_with`]).
    Photo,
    /// Scanned objects with their photo texture atlases (the YCB scans,
    /// [`PhotoAssets::scans`]), object `i` the scan `(i - 1) % count`, under
    /// the photo style's light, backgrounds and camera defects.
    Scan,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            objects: 2,
            views: 40,
            refs: 16,
            width: 256,
            height: 256,
            focal: 280.0,
            fill: (0.35, 0.7),
            ply_format: PlyFormat::BinaryLittleEndian,
            style: SynthStyle::Classic,
            npy: NpyImages::No,
            sequence: false,
            hdri: 0.0,
            scatter: false,
        }
    }
}

impl SynthConfig {
    fn validate(&self) -> Result<()> {
        let bad = |msg: &str| Err(DataError::invalid("synth config", msg));
        if self.width == 0 || self.height == 0 || self.width > 8192 || self.height > 8192 {
            return bad("image size must be between 1 and 8192");
        }
        if !(self.focal.is_finite() && self.focal > 0.0) {
            return bad("focal length must be positive");
        }
        let (lo, hi) = self.fill;
        if !(lo > 0.0 && lo <= hi && hi <= 2.0) {
            return bad("fill range must satisfy 0 < min <= max <= 2");
        }
        if self.refs > self.views {
            return bad("refs must not exceed views");
        }
        if !(0.0..=1.0).contains(&self.hdri) {
            return bad("hdri must be a fraction between 0 and 1");
        }
        if self.objects > 999_999 {
            return bad("at most 999999 objects");
        }
        Ok(())
    }

    pub fn intrinsics(&self) -> Intrinsics {
        let c = |n: u32| (n as f64 - 1.0) / 2.0; // image centre, pixel-centre convention
        Intrinsics::new(self.focal, self.focal, c(self.width), c(self.height))
    }
}

/// Which simple mesh an object is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    Cuboid,
    Cylinder,
    Ellipsoid,
    LShape,
    /// A box with one or two more primitives (box, cylinder, ellipsoid)
    /// attached at random offsets and orientations ([`SynthStyle::Rich`] only).
    Composite,
    /// A scanned mesh ([`SynthStyle::Scan`]).
    Scan,
}

const SHAPES: [Shape; 4] = [Shape::Cuboid, Shape::Cylinder, Shape::Ellipsoid, Shape::LShape];

/// One synthetic object: its mesh (metres, outward normals) and texture.
#[derive(Clone, Debug)]
pub struct SynthObject {
    pub obj_id: u32,
    pub shape: Shape,
    pub vertices: Vec<DVec3>,
    pub normals: Vec<DVec3>,
    pub triangles: Vec<[u32; 3]>,
    pub texture: Texture,
    /// Per-vertex UVs of a scanned mesh (empty for the primitives).
    pub uvs: Vec<[f64; 2]>,
    /// The scan's texture atlas instead of `texture`'s albedo: index into
    /// [`PhotoAssets::scans`] and a per-channel gain.
    pub scan: Option<(usize, [f64; 3])>,
}

impl SynthObject {
    /// A random object of the given style.
    pub fn random_styled(obj_id: u32, rng: &mut ChaCha8Rng, style: SynthStyle) -> Self {
        match style {
            SynthStyle::Classic => Self::random(obj_id, rng),
            SynthStyle::Rich => Self::random_rich(obj_id, rng),
            // Without assets a photo or scan object keeps its coloured noise.
            SynthStyle::Photo | SynthStyle::Scan => Self::random_photo(obj_id, rng, 0),
        }
    }

    /// A [`SynthStyle::Photo`] object: a rich shape; 85 % of them get one of
    /// `textures` photo textures (the rest keep coloured noise).
    pub fn random_photo(obj_id: u32, rng: &mut ChaCha8Rng, textures: usize) -> Self {
        let mut o = Self::random_rich(obj_id, rng);
        let (min, max) = o.bounds();
        let extent = (max - min).max_element();
        let photo = rng.random_bool(0.85) && textures > 0;
        let m = PhotoMap {
            texture: rng.random_range(0..textures.max(1)),
            scale: extent * rng.random_range(1.0..2.0),
            offsets: [[0.0; 2]; 6].map(|_| [rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)]),
            gain: [0; 3].map(|_| rng.random_range(0.85..1.15)),
        };
        if photo {
            o.texture.photo = Some(m);
            o.texture.spots.truncate(rng.random_range(0..2));
        }
        o
    }

    /// A [`SynthStyle::Scan`] object: scan `(obj_id - 1) % scans.len()` (its
    /// mesh and atlas with a small white-balance gain); the light comes from a
    /// rich object's texture seed drawn from the same stream.
    pub fn random_scan(obj_id: u32, rng: &mut ChaCha8Rng, scans: &[ScanMesh]) -> Self {
        let base = Self::random_rich(obj_id, rng);
        if scans.is_empty() {
            return base;
        }
        let i = (obj_id.max(1) as usize - 1) % scans.len();
        let m = &scans[i];
        let gain = [0; 3].map(|_| rng.random_range(0.9..1.1));
        SynthObject {
            obj_id,
            shape: Shape::Scan,
            vertices: m.vertices.clone(),
            normals: m.normals.clone(),
            triangles: m.triangles.clone(),
            texture: base.texture,
            uvs: m.uvs.clone(),
            scan: Some((i, gain)),
        }
    }

    /// A [`SynthStyle::Rich`] object: a primitive (40 %) or a composition.
    pub fn random_rich(obj_id: u32, rng: &mut ChaCha8Rng) -> Self {
        let mut b = MeshBuilder::default();
        let dim = |rng: &mut ChaCha8Rng| rng.random_range(0.03..0.15);
        let shape = if rng.random_bool(0.4) {
            let shape = SHAPES[rng.random_range(0..SHAPES.len())];
            match shape {
                Shape::Cuboid => {
                    let s = DVec3::new(dim(rng), dim(rng), dim(rng));
                    b.add_box(-s / 2.0, s / 2.0);
                }
                Shape::Cylinder => {
                    let (r, h) = (dim(rng) / 2.0, dim(rng));
                    b.add_cylinder(r, h, 40);
                }
                Shape::Ellipsoid => {
                    let axes = DVec3::new(dim(rng), dim(rng), dim(rng)) / 2.0;
                    b.add_ellipsoid(axes, 16, 32);
                }
                _ => {
                    let (w, h, d) = (dim(rng) + 0.03, dim(rng) + 0.03, dim(rng) * 0.6 + 0.01);
                    b.add_l_shape(w, h, d, 0.35 * w.min(h));
                }
            }
            shape
        } else {
            let base = DVec3::new(dim(rng), dim(rng), dim(rng));
            b.add_box(-base / 2.0, base / 2.0);
            for _ in 0..rng.random_range(1..=2) {
                let start = b.vertices.len();
                let part = base
                    * DVec3::new(rng.random_range(0.3..0.8), rng.random_range(0.3..0.8), rng.random_range(0.3..0.8));
                match rng.random_range(0..3) {
                    0 => b.add_box(-part / 2.0, part / 2.0),
                    1 => b.add_cylinder(part.x.min(part.y) / 2.0, part.z, 32),
                    _ => b.add_ellipsoid(part / 2.0, 12, 24),
                }
                // Centre the part on the base's surface along a random axis.
                let axis = rng.random_range(0..3);
                let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let mut offset = DVec3::new(
                    rng.random_range(-0.3..0.3) * base.x,
                    rng.random_range(-0.3..0.3) * base.y,
                    rng.random_range(-0.3..0.3) * base.z,
                );
                offset[axis] = sign * base[axis] * 0.5;
                let rot = DMat3::from_axis_angle(random_unit(rng), rng.random_range(0.0..PI));
                b.transform_from(start, rot, offset);
            }
            Shape::Composite
        };
        let (min, max) = b.bounds();
        let texture = Texture::random_rich(rng, (min + max) / 2.0, (max - min).max_element());
        Self::built(obj_id, shape, b, texture)
    }

    /// A primitive object from its built mesh (no UVs, no scan).
    fn built(obj_id: u32, shape: Shape, b: MeshBuilder, texture: Texture) -> Self {
        SynthObject {
            obj_id,
            shape,
            vertices: b.vertices,
            normals: b.normals,
            triangles: b.triangles,
            texture,
            uvs: Vec::new(),
            scan: None,
        }
    }

    /// A random shape, size and texture.
    pub fn random(obj_id: u32, rng: &mut ChaCha8Rng) -> Self {
        let shape = SHAPES[rng.random_range(0..SHAPES.len())];
        let mut b = MeshBuilder::default();
        let mut dim = || rng.random_range(0.04..0.14);
        match shape {
            Shape::Cuboid => {
                let s = DVec3::new(dim(), dim(), dim());
                b.add_box(-s / 2.0, s / 2.0);
            }
            Shape::Cylinder => {
                let (r, h) = (dim() / 2.0, dim());
                b.add_cylinder(r, h, 48);
            }
            Shape::Ellipsoid => {
                let axes = DVec3::new(dim(), dim(), dim()) / 2.0;
                b.add_ellipsoid(axes, 20, 40);
            }
            Shape::LShape | Shape::Composite | Shape::Scan => {
                let (w, h, d) = (dim() + 0.03, dim() + 0.03, dim() * 0.6);
                b.add_l_shape(w, h, d, 0.35 * w.min(h));
            }
        }
        let (min, max) = b.bounds();
        let texture = Texture::random(rng, (min + max) / 2.0, (max - min).max_element());
        Self::built(obj_id, shape, b, texture)
    }

    /// Axis-aligned bounds `(min, max)` of the vertices.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        bounds(&self.vertices)
    }

    /// Largest distance between two vertices (BOP's diameter), metres.
    pub fn diameter(&self) -> f64 {
        let mut best = 0.0f64;
        for (i, a) in self.vertices.iter().enumerate() {
            for b in &self.vertices[i + 1..] {
                best = best.max(a.distance_squared(*b));
            }
        }
        best.sqrt()
    }

    pub fn model_info(&self) -> ModelInfo {
        let (min, max) = self.bounds();
        ModelInfo {
            obj_id: self.obj_id,
            min: min.to_array(),
            size: (max - min).to_array(),
            diameter: self.diameter(),
            // Textures break every geometric symmetry.
            symmetries_discrete: Vec::new(),
            symmetries_continuous: Vec::new(),
        }
    }

    /// The model as a PLY mesh in metres, coloured by the texture.
    pub fn ply_mesh(&self) -> PlyMesh {
        let colors = self.vertices.iter().map(|v| self.texture.albedo(*v).map(to_u8)).collect();
        PlyMesh {
            vertices: self.vertices.iter().map(|v| v.to_array()).collect(),
            normals: Some(self.normals.iter().map(|n| n.to_array()).collect()),
            colors: Some(colors),
            faces: self.triangles.clone(),
        }
    }

    /// The rasterizer mesh: attributes are the object point and the normal.
    /// The rasterizer's mesh; attributes per vertex: position, normal and,
    /// for a scan, its UV (8 channels instead of 6).
    fn raster_mesh(&self) -> Result<Mesh> {
        let uv = self.uvs.len() == self.vertices.len() && !self.uvs.is_empty();
        let per = if uv { 8 } else { 6 };
        let mut attrs = Vec::with_capacity(self.vertices.len() * per);
        for (i, (v, n)) in self.vertices.iter().zip(&self.normals).enumerate() {
            attrs.extend([v.x, v.y, v.z, n.x, n.y, n.z].map(|x| x as f32));
            if uv {
                attrs.extend(self.uvs[i].map(|x| x as f32));
            }
        }
        let geo = |source| DataError::Geometry { what: format!("synthetic object {}", self.obj_id), source };
        Mesh::new(self.vertices.clone(), self.triangles.clone())
            .and_then(|m| m.with_attributes(per, attrs))
            .map_err(geo)
    }
}

/// A rendered view: colour image, visibility mask and annotation boxes.
#[derive(Clone, Debug)]
pub struct RenderedView {
    pub rgb: RgbImage,
    pub mask: GrayImage,
    pub annotation: ObjectAnnotation,
}

/// Render `obj` at `pose` over a random background with a random light.
pub fn render_view(
    obj: &SynthObject,
    k: &Intrinsics,
    pose: &Pose,
    w: u32,
    h: u32,
    rng: &mut ChaCha8Rng,
) -> Result<RenderedView> {
    render_view_styled(obj, k, pose, w, h, rng, SynthStyle::Classic)
}

/// [`render_view`] with the background and light of `style`.
pub fn render_view_styled(
    obj: &SynthObject,
    k: &Intrinsics,
    pose: &Pose,
    w: u32,
    h: u32,
    rng: &mut ChaCha8Rng,
    style: SynthStyle,
) -> Result<RenderedView> {
    render_view_with(obj, k, pose, w, h, rng, style, None, 0.0)
}

/// [`render_view_styled`] with the photographs of the photo style; `hdri` is
/// [`SynthConfig::hdri`].
#[allow(clippy::too_many_arguments)]
pub fn render_view_with(
    obj: &SynthObject,
    k: &Intrinsics,
    pose: &Pose,
    w: u32,
    h: u32,
    rng: &mut ChaCha8Rng,
    style: SynthStyle,
    assets: Option<&PhotoAssets>,
    hdri: f64,
) -> Result<RenderedView> {
    let mesh = obj.raster_mesh()?;
    let geo = |source| DataError::Geometry { what: format!("rendering object {}", obj.obj_id), source };
    let out = rasterize(&mesh, k, pose, w as usize, h as usize, &RasterOptions::default()).map_err(geo)?;
    // Per-channel colour of the ambient and key light: white unless the
    // object sits in an HDR environment.
    let (mut ambient_rgb, mut key_rgb) = ([1.0; 3], [1.0; 3]);
    let (mut rgb, light, ambient, tint) = match style {
        SynthStyle::Classic => {
            let rgb = background(rng, w, h);
            let light = DVec3::new(rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8), -1.0).normalize();
            (rgb, light, rng.random_range(0.25..0.45), [1.0; 3])
        }
        SynthStyle::Rich | SynthStyle::Photo | SynthStyle::Scan => {
            // A static object under static light, as in a multi-view capture:
            // the light is fixed in the object frame (drawn from the object's
            // texture seed), so a surface point has the same shade in every
            // view; each view adds only a small exposure and white-balance change.
            let mut obj_rng = ChaCha8Rng::seed_from_u64(obj.texture.noise_seed as u64 ^ 0x11_9e37);
            let mut light_obj = random_unit(&mut obj_rng);
            let mut ambient = obj_rng.random_range(0.45..0.7);
            let tint = [0; 3].map(|_| obj_rng.random_range(0.9..1.1));
            // The environment is the object's, so it is drawn from the
            // object's stream (after its other draws: hdri = 0 changes nothing).
            let env = match assets {
                Some(a) if hdri > 0.0 && !a.envs.is_empty() && style != SynthStyle::Rich => {
                    obj_rng.random_bool(hdri).then(|| {
                        (
                            &a.envs[obj_rng.random_range(0..a.envs.len())],
                            obj_rng.random_range(0.0..TAU),
                            obj_rng.random_range(0.6..1.5),
                        )
                    })
                }
                _ => None,
            };
            let rgb = match (style, assets, env) {
                (_, _, Some((e, yaw, gain))) => {
                    light_obj = DMat3::from_rotation_z(-yaw) * e.key_dir;
                    ambient = e.ambient;
                    (ambient_rgb, key_rgb) = (e.ambient_rgb, e.key_rgb);
                    e.background(k, pose.r, yaw, gain * rng.random_range(0.9..1.1), w, h)
                }
                (SynthStyle::Photo | SynthStyle::Scan, Some(a), None) => photo_background(rng, a, w, h),
                _ => rich_background(rng, w, h),
            };
            let exposure = rng.random_range(0.9..1.1);
            let tint = tint.map(|t| t * exposure * rng.random_range(0.97..1.03));
            (rgb, pose.r * light_obj, ambient, tint)
        }
    };
    let mut mask = GrayImage::new(w, h);
    let npix = (w * h) as usize;
    let at = |c: usize, p: usize| out.attributes[c * npix + p] as f64;
    for p in (0..npix).filter(|&p| out.mask[p]) {
        let x = DVec3::new(at(0, p), at(1, p), at(2, p));
        let n = pose.r * DVec3::new(at(3, p), at(4, p), at(5, p)).normalize_or_zero();
        let direct = (1.0 - ambient) * n.dot(light).max(0.0);
        let scan = obj.scan.and_then(|(i, gain)| Some((assets?.scans.get(i)?, gain))).filter(|_| out.attr_dim == 8);
        let albedo = match scan {
            Some((m, gain)) => {
                let c = sample_uv(&m.texture, [at(6, p), at(7, p)]);
                [0, 1, 2].map(|i| (c[i] * gain[i]).clamp(0.0, 1.0))
            }
            None => obj.texture.albedo_with(x, DVec3::new(at(3, p), at(4, p), at(5, p)), assets),
        };
        let (u, v) = ((p % w as usize) as u32, (p / w as usize) as u32);
        let c = [0, 1, 2].map(|i| to_u8(albedo[i] * (ambient * ambient_rgb[i] + direct * key_rgb[i]) * tint[i]));
        rgb.put_pixel(u, v, Rgb(c));
        mask.put_pixel(u, v, Luma([255]));
    }
    if matches!(style, SynthStyle::Photo | SynthStyle::Scan) {
        camera_defects(&mut rgb, rng);
    }
    let mut annotation = ObjectAnnotation::new(obj.obj_id, *pose);
    annotation.bbox_obj = projected_bbox(obj, k, pose);
    let visible = out.covered_count() as u64;
    annotation.bbox_visib = mask_bbox(&mask);
    annotation.px_count_visib = Some(visible);
    annotation.visib_fract = Some(visible_fraction(obj, &mesh, k, pose, w, h, visible, annotation.bbox_obj)?);
    Ok(RenderedView { rgb, mask, annotation })
}

/// Box of the pixels whose centres can be inside the silhouette: all
/// projected vertices lie in `[x, x + w - 1] x [y, y + h - 1]` (BOP's inclusive
/// pixel convention); may extend past the image.
fn projected_bbox(obj: &SynthObject, k: &Intrinsics, pose: &Pose) -> Option<[f64; 4]> {
    let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
    for v in &obj.vertices {
        let (u, w) = k.project(pose.apply(*v))?;
        lo = (lo.0.min(u), lo.1.min(w));
        hi = (hi.0.max(u), hi.1.max(w));
    }
    let (x, y) = (lo.0.floor(), lo.1.floor());
    Some([x, y, hi.0.ceil() - x + 1.0, hi.1.ceil() - y + 1.0])
}

fn mask_bbox(mask: &GrayImage) -> Option<[f64; 4]> {
    let mut b: Option<(u32, u32, u32, u32)> = None;
    for (x, y, p) in mask.enumerate_pixels() {
        if p.0[0] > 0 {
            b = Some(match b {
                None => (x, y, x, y),
                Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
            });
        }
    }
    b.map(|(x0, y0, x1, y1)| [x0 as f64, y0 as f64, (x1 - x0 + 1) as f64, (y1 - y0 + 1) as f64])
}

/// Visible / whole silhouette. Single-object scenes only lose pixels at the
/// image border, so the whole silhouette is rendered on a 3x canvas only then.
#[allow(clippy::too_many_arguments)]
fn visible_fraction(
    obj: &SynthObject,
    mesh: &Mesh,
    k: &Intrinsics,
    pose: &Pose,
    w: u32,
    h: u32,
    visible: u64,
    bbox_obj: Option<[f64; 4]>,
) -> Result<f64> {
    let inside =
        bbox_obj.is_some_and(|b| b[0] >= 0.0 && b[1] >= 0.0 && b[0] + b[2] <= w as f64 && b[1] + b[3] <= h as f64);
    if inside || visible == 0 {
        return Ok(if visible == 0 { 0.0 } else { 1.0 });
    }
    let big = Intrinsics::new(k.fx, k.fy, k.cx + w as f64, k.cy + h as f64);
    let geo = |source| DataError::Geometry { what: format!("rendering object {}", obj.obj_id), source };
    let all = rasterize(mesh, &big, pose, 3 * w as usize, 3 * h as usize, &RasterOptions::default()).map_err(geo)?;
    Ok(visible as f64 / all.covered_count().max(1) as f64)
}

/// A camera on a sphere around the object: uniform direction, distance so the
/// object fills `fill` of the image, a small aim offset and a random roll.
pub fn sample_pose(rng: &mut ChaCha8Rng, obj: &SynthObject, cfg: &SynthConfig) -> Pose {
    let (min, max) = obj.bounds();
    let centre = (min + max) / 2.0;
    let radius = (max - min).length() / 2.0;
    let side = cfg.width.min(cfg.height) as f64;
    let fill = rng.random_range(cfg.fill.0..=cfg.fill.1);
    let distance = (cfg.focal * 2.0 * radius / (fill * side)).max(radius * 1.5);
    let eye = centre + random_unit(rng) * distance;
    let aim = centre + random_unit(rng) * radius * rng.random_range(0.0..0.25);
    let z = (aim - eye).normalize();
    let (x0, roll) = match cfg.style {
        SynthStyle::Classic => (z.any_orthonormal_vector(), rng.random_range(0.0..TAU)),
        SynthStyle::Rich | SynthStyle::Photo | SynthStyle::Scan => {
            // An upright capture, as people photograph references: image up
            // (-y) follows the object's +z axis, within +-25 degrees of roll.
            let up = DVec3::Z - z * z.z;
            let y0 = if up.length() > 1e-3 { -up.normalize() } else { z.any_orthonormal_vector() };
            (y0.cross(z), rng.random_range(-25f64..25.0).to_radians())
        }
    };
    let x = x0 * roll.cos() + z.cross(x0) * roll.sin();
    let y = z.cross(x);
    // Columns are the camera axes in the object frame; transpose for m2c.
    let r = DMat3::from_cols(x, y, z).transpose();
    Pose::new(r, -(r * eye))
}

/// View `i` of `n` on a smooth path around the object: one turn in azimuth
/// from a random start, elevation swinging between 10 and 50 degrees, the
/// distance breathing by +-15 % about the one of the middle fill, upright
/// with a slow roll of at most 10 degrees (the path's own draws come from
/// `path`, drawn once per object).
pub fn sequence_pose(obj: &SynthObject, cfg: &SynthConfig, path: [f64; 3], i: u32, n: u32) -> Pose {
    let (min, max) = obj.bounds();
    let centre = (min + max) / 2.0;
    let radius = (max - min).length() / 2.0;
    let side = cfg.width.min(cfg.height) as f64;
    let fill = 0.5 * (cfg.fill.0 + cfg.fill.1);
    let s = i as f64 / n.max(1) as f64;
    let distance =
        (cfg.focal * 2.0 * radius / (fill * side)).max(radius * 1.5) * (1.0 + 0.15 * (TAU * s * 1.5 + path[2]).sin());
    let az = path[0] + TAU * s;
    let el = (30.0 + 20.0 * (TAU * s * 2.0 + path[1]).sin()).to_radians();
    let eye = centre + DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * distance;
    let z = (centre - eye).normalize();
    let up = DVec3::Z - z * z.z;
    let y0 = -up.normalize();
    let x0 = y0.cross(z);
    let roll = (10.0 * (TAU * s).sin()).to_radians();
    let x = x0 * roll.cos() + z.cross(x0) * roll.sin();
    let y = z.cross(x);
    let r = DMat3::from_cols(x, y, z).transpose();
    Pose::new(r, -(r * eye))
}

/// [`SynthConfig::scatter`]: `pose` turned about the camera centre so that
/// the object's centre lands on a random pixel away from the edges.
pub fn scatter_pose(rng: &mut ChaCha8Rng, obj: &SynthObject, cfg: &SynthConfig, k: &Intrinsics, pose: Pose) -> Pose {
    let (min, max) = obj.bounds();
    let c = pose.apply((min + max) / 2.0);
    let radius_px = k.fx * (max - min).length() / 2.0 / c.z.max(1e-9);
    let mut pick = |extent: f64| {
        let m = radius_px.min(0.45 * extent);
        if 2.0 * m >= extent {
            0.5 * extent
        } else {
            rng.random_range(m..extent - m)
        }
    };
    let (u, v) = (pick(cfg.width as f64), pick(cfg.height as f64));
    let to = DVec3::new((u - 0.5 - k.cx) / k.fx, (v - 0.5 - k.cy) / k.fy, 1.0).normalize();
    let q = DMat3::from_quat(glam::DQuat::from_rotation_arc(c.normalize(), to));
    Pose::new(q * pose.r, q * pose.t)
}

/// What [`generate`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthSummary {
    pub objects: Vec<(u32, Shape)>,
    pub images: usize,
    pub refsets: Vec<PathBuf>,
}

/// Write a whole dataset under `out`; `progress(done, total)` after each image.
pub fn generate(out: &Path, cfg: &SynthConfig, progress: impl FnMut(usize, usize)) -> Result<SynthSummary> {
    generate_with(out, cfg, None, progress)
}

/// [`generate`] with the photographs of [`SynthStyle::Photo`] (required for it).
pub fn generate_with(
    out: &Path,
    cfg: &SynthConfig,
    assets: Option<&PhotoAssets>,
    mut progress: impl FnMut(usize, usize),
) -> Result<SynthSummary> {
    cfg.validate()?;
    if cfg.style == SynthStyle::Photo && assets.is_none() {
        return Err(DataError::invalid("synth config", "the photo style needs photo assets (textures, backgrounds)"));
    }
    if cfg.style == SynthStyle::Scan && assets.is_none_or(|a| a.scans.is_empty()) {
        return Err(DataError::invalid("synth config", "the scan style needs photo assets with scans (objects/ycb)"));
    }
    let writer = BopWriter::create(out)?;
    let k = cfg.intrinsics();
    writer.write_camera(&BopCamera { k, width: cfg.width, height: cfg.height, depth_scale: None })?;
    let total = (cfg.objects * cfg.views) as usize;
    let mut summary = SynthSummary { objects: Vec::new(), images: 0, refsets: Vec::new() };
    let mut infos = Vec::new();
    for obj_id in 1..=cfg.objects {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        rng.set_stream(obj_id as u64);
        let obj = match (cfg.style, assets) {
            (SynthStyle::Photo, Some(a)) => SynthObject::random_photo(obj_id, &mut rng, a.textures.len()),
            (SynthStyle::Scan, Some(a)) => SynthObject::random_scan(obj_id, &mut rng, &a.scans),
            _ => SynthObject::random_styled(obj_id, &mut rng, cfg.style),
        };
        writer.write_model(obj_id, &obj.ply_mesh(), cfg.ply_format)?;
        infos.push(obj.model_info());
        let mut train = writer.scene("train", obj_id);
        let mut test = writer.scene("test", obj_id);
        let mut views = Vec::new();
        let (mut train_rgb, mut test_rgb) = (Vec::new(), Vec::new());
        let npy = cfg.npy == NpyImages::Only;
        // Drawn only for sequences, so other sets keep their bytes for a seed.
        let path = if cfg.sequence { [0; 3].map(|_| rng.random_range(0.0..TAU)) } else { [0.0; 3] };
        for view in 0..cfg.views {
            let pose = if cfg.sequence && view >= cfg.refs {
                sequence_pose(&obj, cfg, path, view - cfg.refs, cfg.views - cfg.refs)
            } else {
                sample_pose(&mut rng, &obj, cfg)
            };
            // Drawn only for scattered queries, so other sets keep their bytes.
            let pose = if cfg.scatter && view >= cfg.refs { scatter_pose(&mut rng, &obj, cfg, &k, pose) } else { pose };
            let r = render_view_with(&obj, &k, &pose, cfg.width, cfg.height, &mut rng, cfg.style, assets, cfg.hdri)?;
            let (scene, im_id) = if view < cfg.refs { (&mut train, view) } else { (&mut test, view - cfg.refs) };
            if npy {
                let buf = if view < cfg.refs { &mut train_rgb } else { &mut test_rgb };
                buf.extend_from_slice(r.rgb.as_raw());
                scene.add_image(im_id, SceneCamera { k, depth_scale: None }, None, vec![r.annotation])?;
            } else {
                crate::data::save_gray(&r.mask, scene.mask_visib_path(im_id, 0))?;
                scene.add_image(im_id, SceneCamera { k, depth_scale: None }, Some(&r.rgb), vec![r.annotation])?;
            }
            if view < cfg.refs {
                views.push(RefView { image: scene.rgb_path(im_id), k, pose, bbox: None });
            }
            summary.images += 1;
            progress(summary.images, total);
        }
        train.finish()?;
        test.finish()?;
        if npy {
            let (w, h) = (cfg.width as usize, cfg.height as usize);
            for (split, buf, count) in [("train", &train_rgb, cfg.refs), ("test", &test_rgb, cfg.views - cfg.refs)] {
                if count > 0 {
                    let path = out.join(split).join(format!("{obj_id:06}")).join("rgb.npy");
                    write_npy_u8(&path, &[count as usize, h, w, 3], buf)?;
                }
            }
        }
        let refset = RefSet { proxy: obj.model_info().proxy_box(), kind: ProxyKind::Cuboid, views };
        let path = out.join("refsets").join(format!("obj_{obj_id:06}.json"));
        refset.save(&path)?;
        summary.refsets.push(path);
        summary.objects.push((obj_id, obj.shape));
    }
    writer.write_models_info(&infos)?;
    Ok(summary)
}

/// A NumPy `.npy` (format 1.0) file of uint8 data in C order.
fn write_npy_u8(path: &Path, shape: &[usize], data: &[u8]) -> Result<()> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '|u1', 'fortran_order': False, 'shape': {tuple}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + data.len());
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(data);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}
