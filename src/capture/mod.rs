//! Your own object: a real capture (COLMAP, NeRF, LLFF; [`crate::data::capture`])
//! turned into a reference set, with the object's box found in it and a
//! figure to check it by eye.
//!
//! [`import`] reads the capture, removes lens distortion from every image
//! (and mask) once, optionally downscales, finds the box (given, from masks,
//! or from sparse points: [`object_box`]), puts the object frame on the box
//! (origin at its centre, axes along its edges, `scale` metres per capture
//! unit) and writes:
//! * the reference-set JSON and its images,
//! * `<stem>.capture.json`: the box in capture coordinates (`--box` reads
//!   the same nine numbers back), the scale, the frames and their roles,
//! * `<stem>_box.png`: the box projected on 8 views spread around the capture,
//! * optionally a BOP folder (train = references, test = held-out frames with
//!   their ground truth and boxes, the model a point cloud of the object, and
//!   `mask_visib/` from the capture's masks when it has them) that `evaluate`
//!   runs on unchanged.
//!
//! Everything is staged in a hidden folder and moved into place at the end:
//! a failed import leaves nothing half written.

use std::path::{Path, PathBuf};

use glam::DVec3;
use image::{imageops, GrayImage, RgbImage};
use thiserror::Error;

use crate::data::bop::{BopCamera, BopWriter, ModelInfo, ObjectAnnotation, SceneCamera};
use crate::data::capture::{Capture, CaptureCamera, CaptureFormat};
use crate::data::{DataError, PlyFormat, PlyMesh, RefSet, RefView};
use crate::geometry::{select_views, FpsStart, Intrinsics, Pose, ProxyBox, ProxyKind};

pub mod object_box;
pub mod triangulate;
pub mod undistort;

pub use object_box::{Mask, ObjectBox};

#[derive(Debug, Error)]
pub enum CaptureError {
    #[error(transparent)]
    Data(#[from] DataError),
    /// The box could not be found; the message says what to give instead.
    #[error("finding the object's box: {0}")]
    NoBox(String),
    /// An option that cannot work with this capture.
    #[error("{0}")]
    Options(String),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

type Result<T> = std::result::Result<T, CaptureError>;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CaptureError + '_ {
    move |source| CaptureError::Io { path: path.to_path_buf(), source }
}

/// Where masks come from.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum MaskSource {
    /// `masks/`, `mask/` or `images_mask/` in the capture folder, when present.
    #[default]
    Auto,
    Dir(PathBuf),
    None,
}

/// What [`import`] does.
#[derive(Clone, Debug)]
pub struct ImportOptions {
    /// Force a reader; `None` detects it.
    pub format: Option<CaptureFormat>,
    pub masks: MaskSource,
    /// The box in capture coordinates, `cx,cy,cz,sx,sy,sz[,rx,ry,rz]`
    /// ([`ObjectBox::from_params`]); wins over masks and points.
    pub object_box: Option<Vec<f64>>,
    /// Downscale images so that the longer side is at most this.
    pub max_side: Option<u32>,
    /// Hold out every `n`-th frame as a query: frames `i` with
    /// `i % n == offset` (default offset `n / 2`: with `n = 4` the 3rd, 7th, ...).
    pub every: Option<usize>,
    pub offset: Option<usize>,
    /// With `every`: the other way round, the every-`n`-th frames are the
    /// references and all others the queries (a sequence to track through in
    /// capture order from the references of a sparse subset).
    pub invert: bool,
    /// Write a BOP folder here.
    pub bop: Option<PathBuf>,
    /// The copy task in the BOP folder: train = `k` references by FPS, test =
    /// the same frames (does the network recognise its own references?).
    pub copy_task: Option<usize>,
    /// Metres per capture unit (1 when unknown: rotation errors and
    /// ADD(S)-0.1d do not depend on it).
    pub scale: f64,
    /// Draw `<stem>_box.png`.
    pub figure: bool,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            format: None,
            masks: MaskSource::Auto,
            object_box: None,
            max_side: None,
            every: None,
            offset: None,
            invert: false,
            bop: None,
            copy_task: None,
            scale: 1.0,
            figure: true,
        }
    }
}

/// How the box was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoxSource {
    Given,
    Masks,
    Points,
    /// Points triangulated from the images with the known poses.
    Triangulated,
}

impl BoxSource {
    pub fn name(&self) -> &'static str {
        match self {
            BoxSource::Given => "given (--box)",
            BoxSource::Masks => "visual hull of the masks",
            BoxSource::Points => "sparse points, dominant plane removed",
            BoxSource::Triangulated => "points triangulated from the images, dominant plane removed",
        }
    }
}

/// A frame's role in the import.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Reference,
    Query,
}

/// One imported frame.
#[derive(Clone, Debug)]
pub struct ImportedFrame {
    pub name: String,
    /// The undistorted (and resized) image written.
    pub image: PathBuf,
    /// Pinhole camera of that image.
    pub k: Intrinsics,
    pub width: u32,
    pub height: u32,
    /// Object-to-camera, metres (`scale`).
    pub pose: Pose,
    pub role: Role,
    /// IoU of the projected box's bounding rectangle with the mask's.
    pub mask_iou: Option<f64>,
    /// Share of the mask's pixels inside the projected box's silhouette.
    pub mask_coverage: Option<f64>,
}

/// What [`import`] did.
#[derive(Clone, Debug)]
pub struct ImportReport {
    pub format: CaptureFormat,
    pub sources: Vec<PathBuf>,
    pub notes: Vec<String>,
    pub object_box: ObjectBox,
    pub box_source: BoxSource,
    pub scale: f64,
    pub frames: Vec<ImportedFrame>,
    pub refset: PathBuf,
    pub summary: PathBuf,
    pub figure: Option<PathBuf>,
    pub bop: Option<PathBuf>,
    /// Frames that had a mask.
    pub masks: usize,
    /// Points in the BOP model (object points + 8 corners).
    pub model_points: usize,
}

impl ImportReport {
    /// Mean and minimum mask IoU over the frames that have a mask.
    pub fn mask_iou(&self) -> Option<(f64, f64)> {
        let v: Vec<f64> = self.frames.iter().filter_map(|f| f.mask_iou).collect();
        mean_min(&v)
    }

    /// Mean and minimum share of mask pixels inside the projected box.
    pub fn mask_coverage(&self) -> Option<(f64, f64)> {
        let v: Vec<f64> = self.frames.iter().filter_map(|f| f.mask_coverage).collect();
        mean_min(&v)
    }
}

fn mean_min(v: &[f64]) -> Option<(f64, f64)> {
    (!v.is_empty()).then(|| (v.iter().sum::<f64>() / v.len() as f64, v.iter().copied().fold(f64::MAX, f64::min)))
}

/// Share of a mask's pixels inside the silhouette of the projected box (the
/// convex hull of its corners); `None` when a corner is behind the camera or
/// the mask is empty.
pub fn mask_coverage(mask: &Mask, k: &Intrinsics, pose: &Pose, proxy: &ProxyBox) -> Option<f64> {
    let mut pts = Vec::new();
    for c in proxy.corners() {
        let (u, v) = k.project(pose.apply(c))?;
        pts.push(glam::DVec2::new(u, v));
    }
    let hull = convex_hull(pts);
    let (mut on, mut inside) = (0usize, 0usize);
    for (i, _) in mask.data.iter().enumerate().filter(|(_, &m)| m) {
        on += 1;
        let p = glam::DVec2::new((i % mask.width as usize) as f64, (i / mask.width as usize) as f64);
        let n = hull.len();
        // Counter-clockwise hull: inside when left of (or on) every edge.
        if (0..n).all(|j| (hull[(j + 1) % n] - hull[j]).perp_dot(p - hull[j]) >= -1e-9) {
            inside += 1;
        }
    }
    (on > 0).then(|| inside as f64 / on as f64)
}

/// Andrew's monotone chain, counter-clockwise (in image coordinates, y down,
/// "left of" is the positive cross product).
fn convex_hull(mut p: Vec<glam::DVec2>) -> Vec<glam::DVec2> {
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: glam::DVec2, a: glam::DVec2, b: glam::DVec2| (a - o).perp_dot(b - o);
    let mut lower: Vec<glam::DVec2> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<glam::DVec2> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Progress of a long import: `(stage, done, total)`.
pub type Progress<'a> = &'a mut dyn FnMut(&str, usize, usize);

/// Longest side of the masks used for carving (speed; the box is refined on
/// the voxel grid, not on pixels).
const CARVE_SIDE: u32 = 400;

/// Import the capture in `folder` into a reference set at `out` (see the module docs).
pub fn import(folder: &Path, out: &Path, opts: &ImportOptions, progress: Progress<'_>) -> Result<ImportReport> {
    if !(opts.scale.is_finite() && opts.scale > 0.0) {
        return Err(CaptureError::Options(format!("--scale {}: must be a positive number", opts.scale)));
    }
    if opts.invert && opts.every.is_none() {
        return Err(CaptureError::Options("--invert needs --every (which frames are the references)".into()));
    }
    if opts.every == Some(0) || opts.every == Some(1) {
        return Err(CaptureError::Options("--every must be at least 2 (every n-th frame a query)".into()));
    }
    if opts.max_side.is_some_and(|s| s < 16) {
        return Err(CaptureError::Options("--max-side must be at least 16 pixels".into()));
    }
    let given = opts
        .object_box
        .as_deref()
        .map(ObjectBox::from_params)
        .transpose()
        .map_err(|m| CaptureError::Options(format!("--box: {m}")))?;
    let capture = Capture::open(folder, opts.format)?;
    let mask_files = find_masks(&capture, &opts.masks)?;

    let out_dir = out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new(".")).to_path_buf();
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "refset".into());
    std::fs::create_dir_all(&out_dir).map_err(io(&out_dir))?;
    let stage = Staging::new(&out_dir)?;

    // Roles first: they decide where images go.
    let n = capture.frames.len();
    let roles: Vec<Role> = (0..n)
        .map(|i| match opts.every {
            Some(e) if (i % e == opts.offset.unwrap_or(e / 2) % e) != opts.invert => Role::Query,
            _ => Role::Reference,
        })
        .collect();
    if !roles.contains(&Role::Reference) {
        return Err(CaptureError::Options("no reference frame left after holding out queries".into()));
    }

    // Undistort, resize, write every image; masks for carving.
    let mut cams: Vec<CaptureCamera> = Vec::with_capacity(n);
    let mut staged: Vec<PathBuf> = Vec::with_capacity(n);
    let mut masks: Vec<Option<Mask>> = Vec::with_capacity(n);
    // Neither a given box, nor masks, nor sparse points: the box will come from
    // triangulation, which works on small grey copies made here.
    let triangulating = given.is_none() && mask_files.iter().flatten().count() < 3 && capture.points.len() < 10;
    let mut grey: Vec<triangulate::GreyFrame> = Vec::new();
    for (i, f) in capture.frames.iter().enumerate() {
        progress("undistorting images", i, n);
        let img = crate::data::load_rgb(&f.image)?;
        let img = undistort::undistort_rgb(&img, &f.camera);
        let (img, cam) = resize(img, &f.camera, opts.max_side);
        let path = stage.dir.join("images").join(format!("{:06}.jpg", i));
        save_jpeg(&img, &path)?;
        staged.push(path);
        if triangulating {
            grey.push(triangulate::GreyFrame::new(&img, &cam, f.pose));
        }
        masks.push(match &mask_files[i] {
            Some(p) => Some(load_mask(p, &f.camera, &cam)?),
            None => None,
        });
        cams.push(cam);
    }
    progress("undistorting images", n, n);

    // The box, in capture coordinates.
    progress("finding the box", 0, 1);
    let carve: Vec<(CaptureCamera, Mask)> =
        masks.iter().zip(&cams).filter_map(|(m, c)| m.as_ref().map(|m| downscale_mask(m, c))).collect();
    let (object_box, box_source, object_points) = if let Some(b) = given {
        let pts = capture.points.iter().copied().filter(|p| b.contains(*p, 0.0)).collect();
        (b, BoxSource::Given, pts)
    } else if carve.len() >= 3 {
        let views: Vec<object_box::MaskView<'_>> = capture
            .frames
            .iter()
            .zip(&masks)
            .filter(|(_, m)| m.is_some())
            .zip(&carve)
            .map(|((f, _), (cam, m))| object_box::MaskView { camera: *cam, pose: f.pose, mask: m })
            .collect();
        let (b, hull) = object_box::from_masks(&capture, &views, object_box::orbit_up(&capture))?;
        (b, BoxSource::Masks, thin(hull, 4000))
    } else if capture.points.len() >= 10 {
        let (b, fit) = object_box::from_points(&capture, &capture.points)?;
        (b, BoxSource::Points, fit.object_points)
    } else {
        // Neither masks nor points: triangulate corners with the known poses.
        debug_assert!(triangulating && grey.len() == n);
        let (c0, h0) = object_box::view_region(&capture)?;
        progress("triangulating points", 0, 1);
        let points = triangulate::triangulate(&grey, c0, h0, 40);
        progress("triangulating points", 1, 1);
        if points.len() < 10 {
            return Err(CaptureError::NoBox(format!(
                "the capture has neither masks nor sparse points, and only {} points could be triangulated from its \
                 images: give the box with --box cx,cy,cz,sx,sy,sz[,rx,ry,rz] (capture coordinates), or masks with \
                 --masks DIR",
                points.len()
            )));
        }
        let (b, fit) = object_box::from_points(&capture, &points)?;
        (b, BoxSource::Triangulated, fit.object_points)
    };
    progress("finding the box", 1, 1);

    // Object frame = box frame, in metres.
    let to_world = object_box.to_world();
    let s = opts.scale;
    let proxy = ProxyBox { centre: [0.0; 3], size: (object_box.size * s).to_array() };
    let mut frames: Vec<ImportedFrame> = Vec::with_capacity(n);
    for (i, f) in capture.frames.iter().enumerate() {
        let r = f.pose.r * to_world.r;
        let t = (f.pose.r * to_world.t + f.pose.t) * s;
        let cam = cams[i];
        let pose = Pose::new(r, t);
        let mask_iou = masks[i].as_ref().and_then(|m| {
            let rect = projected_rect(&cam.k, &pose, &proxy)?;
            let clip =
                [rect[0].max(0.0), rect[1].max(0.0), rect[2].min(cam.width as f64), rect[3].min(cam.height as f64)];
            Some(crate::geometry::rect_iou(clip, m.bounds()?))
        });
        let mask_coverage = masks[i].as_ref().and_then(|m| mask_coverage(m, &cam.k, &pose, &proxy));
        frames.push(ImportedFrame {
            name: f.name.clone(),
            image: staged[i].clone(),
            k: cam.k,
            width: cam.width,
            height: cam.height,
            pose,
            role: roles[i],
            mask_iou,
            mask_coverage,
        });
    }
    let model: Vec<DVec3> = object_points
        .iter()
        .map(|p| to_world.inverse().apply(*p) * s)
        .filter(|p| (p.abs() - DVec3::from_array(proxy.size) * 0.5).max_element() <= 1e-9)
        .chain(proxy.corners())
        .collect();

    // BOP folder (images move there) or the images folder beside the JSON.
    let image_dir = out_dir.join("images");
    let mut final_images: Vec<PathBuf> = (0..n).map(|i| image_dir.join(format!("{i:06}.jpg"))).collect();
    if let Some(bop) = &opts.bop {
        progress("writing the BOP folder", 0, 1);
        let staged_bop = stage.dir.join("bop");
        let splits = write_bop(&staged_bop, &frames, &masks, &proxy, &model, opts.copy_task)?;
        let rgb = |root: &Path, split: &str, i: usize| {
            root.join(split).join("000001").join("rgb").join(format!("{i:06}.jpg"))
        };
        for (i, f) in frames.iter().enumerate() {
            // Frames in neither split (the copy task's other references) keep
            // their image in train/ too, so the reference set stays whole.
            let (train, test) = splits[i];
            let train = train || !test;
            let mut first: Option<PathBuf> = None;
            for (split, on) in [("train", train), ("test", test)] {
                if !on {
                    continue;
                }
                let to = rgb(&staged_bop, split, i);
                std::fs::create_dir_all(to.parent().unwrap()).map_err(io(&to))?;
                match &first {
                    None => std::fs::rename(&f.image, &to).map_err(io(&to))?,
                    Some(from) => drop(std::fs::copy(from, &to).map_err(io(&to))?),
                }
                first.get_or_insert(to);
            }
            final_images[i] = rgb(bop, if train { "train" } else { "test" }, i);
        }
        stage.place(&staged_bop, bop)?;
        progress("writing the BOP folder", 1, 1);
    } else {
        stage.place(&stage.dir.join("images"), &image_dir)?;
    }
    for (f, p) in frames.iter_mut().zip(final_images) {
        f.image = p;
    }

    let refset = RefSet {
        proxy,
        kind: ProxyKind::Cuboid,
        views: frames
            .iter()
            .filter(|f| f.role == Role::Reference)
            .map(|f| RefView { image: f.image.clone(), k: f.k, pose: f.pose, bbox: None })
            .collect(),
    };
    refset.save(out)?;

    let figure = if opts.figure {
        progress("drawing the box figure", 0, 1);
        let path = out_dir.join(format!("{stem}_box.png"));
        let img = box_figure(&frames, &proxy, &masks)?;
        crate::data::save_rgb(&img, &path)?;
        progress("drawing the box figure", 1, 1);
        Some(path)
    } else {
        None
    };
    let summary = out_dir.join(format!("{stem}.capture.json"));
    let mut report = ImportReport {
        format: capture.format,
        sources: capture.sources.clone(),
        notes: capture.notes.clone(),
        object_box,
        box_source,
        scale: s,
        frames,
        refset: out.to_path_buf(),
        summary: summary.clone(),
        figure,
        bop: opts.bop.clone(),
        masks: masks.iter().filter(|m| m.is_some()).count(),
        model_points: model.len(),
    };
    if report.masks > 0 && report.masks < n {
        report.notes.push(format!("{} of {n} frames have a mask", report.masks));
    }
    crate::data::write_atomic(&summary, summary_json(&report, folder).as_bytes())?;
    Ok(report)
}

/// A hidden folder beside the outputs; removed when dropped.
struct Staging {
    dir: PathBuf,
}

impl Staging {
    fn new(out_dir: &Path) -> Result<Staging> {
        #[cfg(not(target_arch = "wasm32"))]
        let pid = std::process::id();
        #[cfg(target_arch = "wasm32")]
        let pid = 0;
        let dir = out_dir.join(format!(".mfos-import-{pid}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("images")).map_err(io(&dir))?;
        Ok(Staging { dir })
    }

    /// Move a staged folder to its final place, replacing an older one.
    fn place(&self, from: &Path, to: &Path) -> Result<()> {
        if to.exists() {
            std::fs::remove_dir_all(to).map_err(io(to))?;
        }
        if let Some(p) = to.parent() {
            std::fs::create_dir_all(p).map_err(io(p))?;
        }
        if std::fs::rename(from, to).is_err() {
            // Another file system: copy, then the staging folder goes.
            copy_dir(from, to)?;
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(io(to))?;
    for e in std::fs::read_dir(from).map_err(io(from))? {
        let p = e.map_err(io(from))?.path();
        let dest = to.join(p.file_name().unwrap_or_default());
        if p.is_dir() {
            copy_dir(&p, &dest)?;
        } else {
            std::fs::copy(&p, &dest).map_err(io(&dest))?;
        }
    }
    Ok(())
}

fn save_jpeg(img: &RgbImage, path: &Path) -> Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    let file = std::fs::File::create(path).map_err(io(path))?;
    let mut w = std::io::BufWriter::new(file);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut w, 95)
        .encode_image(img)
        .map_err(|source| DataError::Image { path: path.to_path_buf(), source })?;
    Ok(())
}

/// Downscale so the longer side is at most `max_side` (area-like filter); the
/// camera follows. Returns a pinhole camera (distortion already removed).
fn resize(img: RgbImage, cam: &CaptureCamera, max_side: Option<u32>) -> (RgbImage, CaptureCamera) {
    let pinhole = CaptureCamera { distortion: Default::default(), ..*cam };
    let (w, h) = img.dimensions();
    match max_side {
        Some(m) if w.max(h) > m => {
            let f = m as f64 / w.max(h) as f64;
            let (nw, nh) = (((w as f64 * f).round() as u32).max(1), ((h as f64 * f).round() as u32).max(1));
            (imageops::resize(&img, nw, nh, imageops::FilterType::Triangle), pinhole.resized(nw, nh))
        }
        _ => (img, pinhole),
    }
}

/// Masks of the capture's frames: a file whose stem is the image's, or the
/// image's followed by `-`, `_` or `.` (`12-removebg-preview.png`).
fn find_masks(capture: &Capture, source: &MaskSource) -> Result<Vec<Option<PathBuf>>> {
    let dir = match source {
        MaskSource::None => None,
        MaskSource::Dir(d) if !d.is_dir() => {
            return Err(CaptureError::Options(format!("--masks {}: not a folder", d.display())));
        }
        MaskSource::Dir(d) => Some(d.clone()),
        MaskSource::Auto => ["masks", "mask", "images_mask"].iter().map(|m| capture.root.join(m)).find(|d| d.is_dir()),
    };
    let Some(dir) = dir else { return Ok(vec![None; capture.frames.len()]) };
    let files = crate::data::capture::image_files(&dir)?;
    let stems: Vec<(String, &PathBuf)> =
        files.iter().map(|p| (p.file_stem().unwrap_or_default().to_string_lossy().into_owned(), p)).collect();
    let found: Vec<Option<PathBuf>> = capture
        .frames
        .iter()
        .map(|f| {
            let s = f.stem();
            stems
                .iter()
                .find(|(m, _)| *m == s)
                .or_else(|| {
                    stems
                        .iter()
                        .find(|(m, _)| m.strip_prefix(s.as_str()).is_some_and(|r| r.starts_with(['-', '_', '.'])))
                })
                .map(|(_, p)| (*p).clone())
        })
        .collect();
    if matches!(source, MaskSource::Dir(_)) && found.iter().all(Option::is_none) {
        return Err(CaptureError::Options(format!(
            "--masks {}: no file matches an image name (a mask is named like its image, e.g. {}.png)",
            dir.display(),
            capture.frames[0].stem()
        )));
    }
    Ok(found)
}

/// A mask file (alpha when it has one, else grey >= 128) at the frame's
/// undistorted, resized size.
fn load_mask(path: &Path, raw: &CaptureCamera, cam: &CaptureCamera) -> Result<Mask> {
    let img = crate::data::load_image(path)?;
    let grey: GrayImage = if img.color().has_alpha() {
        let rgba = img.to_rgba8();
        GrayImage::from_fn(rgba.width(), rgba.height(), |x, y| image::Luma([rgba.get_pixel(x, y)[3]]))
    } else {
        img.to_luma8()
    };
    // To the raw image size (masks are often smaller previews), undistort, then to the output size.
    let grey = imageops::resize(&grey, raw.width, raw.height, imageops::FilterType::Triangle);
    let grey = undistort::undistort_mask(&grey, raw);
    let grey = imageops::resize(&grey, cam.width, cam.height, imageops::FilterType::Triangle);
    Ok(Mask { width: cam.width, height: cam.height, data: grey.pixels().map(|p| p[0] >= 128).collect() })
}

fn downscale_mask(m: &Mask, cam: &CaptureCamera) -> (CaptureCamera, Mask) {
    let side = m.width.max(m.height);
    if side <= CARVE_SIDE {
        return (*cam, m.clone());
    }
    let f = CARVE_SIDE as f64 / side as f64;
    let (w, h) = (((m.width as f64 * f).round() as u32).max(1), ((m.height as f64 * f).round() as u32).max(1));
    let small = cam.resized(w, h);
    let mut data = vec![false; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            // The full-size pixel under this one's centre.
            let sx = (((x as f64 + 0.5) / f) as u32).min(m.width - 1);
            let sy = (((y as f64 + 0.5) / f) as u32).min(m.height - 1);
            data[(y * w + x) as usize] = m.data[(sy * m.width + sx) as usize];
        }
    }
    (small, Mask { width: w, height: h, data })
}

/// Every `k`-th point so that at most `max` remain.
fn thin(points: Vec<DVec3>, max: usize) -> Vec<DVec3> {
    let k = points.len().div_ceil(max.max(1)).max(1);
    points.into_iter().step_by(k).collect()
}

pub use crate::geometry::projected_proxy_rect as projected_rect;

/// Write the BOP files (not the images); returns per frame whether it is in
/// train and in test.
fn write_bop(
    root: &Path,
    frames: &[ImportedFrame],
    masks: &[Option<Mask>],
    proxy: &ProxyBox,
    model: &[DVec3],
    copy: Option<usize>,
) -> Result<Vec<(bool, bool)>> {
    let w = BopWriter::create(root)?;
    let first = &frames[0];
    w.write_camera(&BopCamera { k: first.k, width: first.width, height: first.height, depth_scale: None })?;
    let size = proxy.size;
    let mut diameter: f64 = 0.0;
    for (i, a) in model.iter().enumerate() {
        for b in &model[i + 1..] {
            diameter = diameter.max((*a - *b).length());
        }
    }
    w.write_models_info(&[ModelInfo {
        obj_id: 1,
        min: size.map(|s| -s / 2.0),
        size,
        diameter,
        symmetries_discrete: Vec::new(),
        symmetries_continuous: Vec::new(),
    }])?;
    let mesh = PlyMesh { vertices: model.iter().map(|p| p.to_array()).collect(), ..Default::default() };
    w.write_model(1, &mesh, PlyFormat::BinaryLittleEndian)?;
    let annotation = |f: &ImportedFrame| {
        let mut a = ObjectAnnotation::new(1, f.pose);
        if let Some(r) = projected_rect(&f.k, &f.pose, proxy) {
            let clip = [r[0].max(0.0), r[1].max(0.0), r[2].min(f.width as f64), r[3].min(f.height as f64)];
            let full = [r[0].floor(), r[1].floor(), (r[2] - r[0].floor()).ceil(), (r[3] - r[1].floor()).ceil()];
            if clip[2] > clip[0] && clip[3] > clip[1] {
                let (x0, y0) = (clip[0].floor(), clip[1].floor());
                a.bbox_visib = Some([x0, y0, (clip[2] - x0).ceil(), (clip[3] - y0).ceil()]);
                // The query box of an evaluation: the projected box clipped to the image.
                a.bbox_obj = a.bbox_visib;
            } else {
                a.bbox_obj = Some(full);
            }
        }
        a
    };
    let mut train = w.scene("train", 1);
    let mut test = w.scene("test", 1);
    let copy_set: Option<Vec<usize>> = match copy {
        Some(k) => {
            let refs: Vec<usize> = (0..frames.len()).filter(|&i| frames[i].role == Role::Reference).collect();
            let poses: Vec<Pose> = refs.iter().map(|&i| frames[i].pose).collect();
            let pick = select_views(&poses, DVec3::ZERO, k, FpsStart::First)
                .map_err(|e| CaptureError::Options(format!("--copy-task: {e}")))?;
            Some(pick.into_iter().map(|j| refs[j]).collect())
        }
        None => None,
    };
    let mut splits = Vec::with_capacity(frames.len());
    for (i, f) in frames.iter().enumerate() {
        let cam = SceneCamera { k: f.k, depth_scale: None };
        let (is_train, is_test) = match &copy_set {
            Some(set) => (set.contains(&i), set.contains(&i)),
            None => (f.role == Role::Reference, f.role == Role::Query),
        };
        splits.push((is_train, is_test));
        // The frame's mask (undistorted and scaled as its image) as BOP's
        // visible-object mask: what a detector or an objectness head is scored on.
        let mask = masks[i].as_ref().map(Mask::to_gray);
        for (on, scene) in [(is_train, &mut train), (is_test, &mut test)] {
            if !on {
                continue;
            }
            scene.add_image(i as u32, cam, None, vec![annotation(f)])?;
            if let Some(m) = &mask {
                crate::data::save_gray(m, scene.mask_visib_path(i as u32, 0))?;
            }
        }
    }
    train.finish()?;
    test.finish()?;
    Ok(splits)
}

/// The box on 8 frames spread around the capture (FPS of the viewing
/// directions): green box edges; with masks, the mask's bounding rectangle in
/// yellow and the box's in blue.
fn box_figure(frames: &[ImportedFrame], proxy: &ProxyBox, masks: &[Option<Mask>]) -> Result<RgbImage> {
    let poses: Vec<Pose> = frames.iter().map(|f| f.pose).collect();
    let mut pick = select_views(&poses, DVec3::ZERO, 8, FpsStart::First)
        .map_err(|e| CaptureError::Options(format!("box figure: {e}")))?;
    pick.sort();
    let mut panels = Vec::new();
    for &i in &pick {
        let f = &frames[i];
        let mut img = crate::data::load_rgb(&f.image)?;
        if let Some(m) = &masks[i] {
            tint_mask(&mut img, m);
            if let Some(b) = m.bounds() {
                draw_rect(&mut img, b, crate::viz::YELLOW);
            }
            if let Some(r) = projected_rect(&f.k, &f.pose, proxy) {
                draw_rect(&mut img, r, crate::viz::BLUE);
            }
        }
        let width = (img.width().max(img.height()) as f64 / 250.0).max(2.0);
        crate::viz::draw_box_width(&mut img, &f.k, &f.pose, proxy, crate::viz::GREEN, width);
        panels.push(crate::viz::resize_to_height(&img, 300));
    }
    let rows: Vec<RgbImage> = panels.chunks(4).map(|r| crate::viz::hstack(r, 4)).collect();
    Ok(crate::viz::vstack(&rows, 4))
}

fn tint_mask(img: &mut RgbImage, m: &Mask) {
    if (img.width(), img.height()) != (m.width, m.height) {
        return;
    }
    for (p, &on) in img.pixels_mut().zip(&m.data) {
        if !on {
            for c in p.0.iter_mut() {
                *c = (*c as f32 * 0.55) as u8;
            }
        }
    }
}

fn draw_rect(img: &mut RgbImage, r: [f64; 4], color: image::Rgb<u8>) {
    use glam::DVec2;
    let (a, b) = (DVec2::new(r[0] - 0.5, r[1] - 0.5), DVec2::new(r[2] - 0.5, r[3] - 0.5));
    let width = (img.width().max(img.height()) as f64 / 400.0).max(1.5);
    for (p, q) in
        [(a, DVec2::new(b.x, a.y)), (DVec2::new(b.x, a.y), b), (b, DVec2::new(a.x, b.y)), (DVec2::new(a.x, b.y), a)]
    {
        crate::viz::draw_line(img, p, q, color, width);
    }
}

fn summary_json(r: &ImportReport, folder: &Path) -> String {
    let num = |x: f64| if x.is_finite() { serde_json::json!(x) } else { serde_json::Value::Null };
    let frames: Vec<serde_json::Value> = r
        .frames
        .iter()
        .map(|f| {
            serde_json::json!({
                "name": f.name,
                "image": f.image.to_string_lossy(),
                "role": if f.role == Role::Query { "query" } else { "reference" },
                "mask_iou": f.mask_iou.map(num),
                "mask_coverage": f.mask_coverage.map(num),
            })
        })
        .collect();
    let b = r.object_box;
    let rot = b.to_world().r_row_major();
    let v = serde_json::json!({
        "capture": folder.to_string_lossy(),
        "format": r.format.name(),
        "sources": r.sources.iter().map(|p| p.to_string_lossy().into_owned()).collect::<Vec<_>>(),
        "notes": r.notes,
        "box": {
            "source": r.box_source.name(),
            "params": b.params().map(num).to_vec(),
            "centre": b.centre.to_array().map(num).to_vec(),
            "size": b.size.to_array().map(num).to_vec(),
            "rotation_row_major": rot.map(num).to_vec(),
            "about": "capture coordinates; --box takes the 9 params (cx,cy,cz,sx,sy,sz,rx,ry,rz degrees, R = Rz Ry Rx); \
                      the object frame of the reference set is this box's frame times scale",
        },
        "scale_m_per_unit": num(r.scale),
        "mask_iou": r.mask_iou().map(|(mean, min)| serde_json::json!({"mean": num(mean), "min": num(min)})),
        "mask_coverage": r.mask_coverage().map(|(mean, min)| serde_json::json!({"mean": num(mean), "min": num(min)})),
        "refset": r.refset.to_string_lossy(),
        "bop": r.bop.as_ref().map(|p| p.to_string_lossy().into_owned()),
        "frames": frames,
    });
    let mut s = serde_json::to_string_pretty(&v).unwrap_or_default();
    s.push('\n');
    s
}
