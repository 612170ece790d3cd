//! COLMAP sparse models: `cameras`, `images`, `points3D`, as text (`.txt`) or
//! binary (`.bin`, little-endian), following COLMAP's `read_write_model`
//! layout. Camera models: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL,
//! OPENCV; the others are refused by name.
//!
//! Poses are world-to-camera in OpenCV axes; COLMAP puts the centre of the
//! top-left pixel at (0.5, 0.5), so `cx, cy` move by -0.5 here.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat, DVec3};

use super::{Capture, CaptureCamera, CaptureFormat, CaptureFrame, Distortion};
use crate::data::error::{DataError, Result};
use crate::geometry::{Intrinsics, Pose};

/// A COLMAP camera as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapCamera {
    pub id: u32,
    pub model: String,
    pub width: u64,
    pub height: u64,
    pub params: Vec<f64>,
}

/// A registered image as stored (`qvec` w first).
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    pub qvec: [f64; 4],
    pub tvec: [f64; 3],
    pub camera_id: u32,
    pub name: String,
}

/// A sparse model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ColmapModel {
    pub cameras: Vec<ColmapCamera>,
    pub images: Vec<ColmapImage>,
    pub points: Vec<DVec3>,
}

/// `(id, name, number of parameters)` of every COLMAP camera model, in
/// COLMAP's id order.
const MODELS: [(i32, &str, usize); 11] = [
    (0, "SIMPLE_PINHOLE", 3),
    (1, "PINHOLE", 4),
    (2, "SIMPLE_RADIAL", 4),
    (3, "RADIAL", 5),
    (4, "OPENCV", 8),
    (5, "OPENCV_FISHEYE", 8),
    (6, "FULL_OPENCV", 12),
    (7, "FOV", 5),
    (8, "SIMPLE_RADIAL_FISHEYE", 4),
    (9, "RADIAL_FISHEYE", 5),
    (10, "THIN_PRISM_FISHEYE", 12),
];
const SUPPORTED: [&str; 5] = ["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"];

/// The model folder under `root` and whether it is binary: `sparse/0/`,
/// `sparse/`, then `root` itself; `.bin` before `.txt`.
pub fn find_model(root: &Path) -> Option<(PathBuf, bool)> {
    for dir in [root.join("sparse").join("0"), root.join("sparse"), root.to_path_buf()] {
        for binary in [true, false] {
            let ext = if binary { "bin" } else { "txt" };
            if ["cameras", "images"].iter().all(|f| dir.join(format!("{f}.{ext}")).is_file()) {
                return Some((dir, binary));
            }
        }
    }
    None
}

impl ColmapModel {
    /// Read `cameras`, `images` and (when present) `points3D` from `dir`.
    pub fn read(dir: &Path, binary: bool) -> Result<ColmapModel> {
        let ext = if binary { "bin" } else { "txt" };
        let file = |f: &str| dir.join(format!("{f}.{ext}"));
        let read = |p: &Path| std::fs::read(p).map_err(|e| DataError::io(p, e));
        let (cp, ip, pp) = (file("cameras"), file("images"), file("points3D"));
        let (cb, ib) = (read(&cp)?, read(&ip)?);
        let pb = if pp.is_file() { Some(read(&pp)?) } else { None };
        if binary {
            Ok(ColmapModel {
                cameras: parse_cameras_bin(&cb, &cp)?,
                images: parse_images_bin(&ib, &ip)?,
                points: pb.map(|b| parse_points_bin(&b, &pp)).transpose()?.unwrap_or_default(),
            })
        } else {
            let text = |b: &[u8], p: &Path| {
                String::from_utf8(b.to_vec()).map_err(|_| fmt_err(p, "(file)".into(), "not UTF-8 text"))
            };
            Ok(ColmapModel {
                cameras: parse_cameras_txt(&text(&cb, &cp)?, &cp)?,
                images: parse_images_txt(&text(&ib, &ip)?, &ip)?,
                points: pb.map(|b| parse_points_txt(&text(&b, &pp)?, &pp)).transpose()?.unwrap_or_default(),
            })
        }
    }
}

/// Intrinsics (OpenCV pixel convention) and distortion of a supported model.
pub fn camera_of(c: &ColmapCamera, path: &Path) -> Result<CaptureCamera> {
    let p = &c.params;
    let bad = |msg: String| fmt_err(path, format!("camera {}", c.id), msg);
    let n = MODELS.iter().find(|m| m.1 == c.model).map(|m| m.2);
    if !SUPPORTED.contains(&c.model.as_str()) {
        return Err(bad(format!(
            "camera model {} is not supported (supported: {}); undistort the images with COLMAP's \
             image_undistorter and import its PINHOLE model",
            c.model,
            SUPPORTED.join(", ")
        )));
    }
    if Some(p.len()) != n {
        return Err(bad(format!("{} takes {} parameters, got {}", c.model, n.unwrap_or(0), p.len())));
    }
    if p.iter().any(|x| !x.is_finite()) {
        return Err(bad(format!("non-finite parameter in {:?}", p)));
    }
    let (fx, fy, cx, cy, d) = match c.model.as_str() {
        "SIMPLE_PINHOLE" => (p[0], p[0], p[1], p[2], Distortion::default()),
        "PINHOLE" => (p[0], p[1], p[2], p[3], Distortion::default()),
        "SIMPLE_RADIAL" => (p[0], p[0], p[1], p[2], Distortion { k1: p[3], ..Default::default() }),
        "RADIAL" => (p[0], p[0], p[1], p[2], Distortion { k1: p[3], k2: p[4], ..Default::default() }),
        _ => (p[0], p[1], p[2], p[3], Distortion { k1: p[4], k2: p[5], p1: p[6], p2: p[7] }),
    };
    let (width, height) = match (u32::try_from(c.width), u32::try_from(c.height)) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => (w, h),
        _ => return Err(bad(format!("image size {} x {} is not usable", c.width, c.height))),
    };
    Ok(CaptureCamera { k: Intrinsics::new(fx, fy, cx - 0.5, cy - 0.5), width, height, distortion: d })
}

/// World-to-camera pose of an image (`qvec` normalized; a zero or non-finite
/// quaternion is an error).
pub fn pose_of(im: &ColmapImage, path: &Path) -> Result<Pose> {
    let [w, x, y, z] = im.qvec;
    let q = DQuat::from_xyzw(x, y, z, w);
    let n = q.length();
    if !n.is_finite() || n < 1e-6 || im.tvec.iter().any(|t| !t.is_finite()) {
        return Err(fmt_err(
            path,
            format!("image {} ({})", im.id, im.name),
            format!("unusable pose: qvec {:?} tvec {:?}", im.qvec, im.tvec),
        ));
    }
    Ok(Pose::new(DMat3::from_quat(q / n), DVec3::from_array(im.tvec)))
}

/// A capture from the model in `dir`; images in `root/images/` (COLMAP's
/// default), frames sorted by image name.
pub fn read_capture(root: &Path, dir: &Path, binary: bool) -> Result<Capture> {
    let model = ColmapModel::read(dir, binary)?;
    let ext = if binary { "bin" } else { "txt" };
    let (cp, ip) = (dir.join(format!("cameras.{ext}")), dir.join(format!("images.{ext}")));
    let mut cams = HashMap::new();
    for c in &model.cameras {
        if cams.insert(c.id, camera_of(c, &cp)?).is_some() {
            return Err(fmt_err(&cp, format!("camera {}", c.id), "camera id listed twice"));
        }
    }
    let image_dir = root.join("images");
    let mut frames = Vec::new();
    for im in &model.images {
        let camera = *cams.get(&im.camera_id).ok_or_else(|| {
            fmt_err(
                &ip,
                format!("image {} ({})", im.id, im.name),
                format!("camera {} is not in {}", im.camera_id, cp.display()),
            )
        })?;
        let image = image_dir.join(&im.name);
        if !image.is_file() {
            return Err(fmt_err(
                &ip,
                format!("image {} ({})", im.id, im.name),
                format!("no image file {} for this pose", image.display()),
            ));
        }
        frames.push(CaptureFrame { name: im.name.clone(), image, camera, pose: pose_of(im, &ip)? });
    }
    frames.sort_by(|a, b| a.name.cmp(&b.name));
    let mut sources = vec![cp, ip];
    let pp = dir.join(format!("points3D.{ext}"));
    if pp.is_file() {
        sources.push(pp);
    }
    let format = if binary { CaptureFormat::ColmapBinary } else { CaptureFormat::ColmapText };
    Ok(Capture { root: root.to_path_buf(), format, sources, frames, points: model.points, notes: Vec::new() })
}

fn fmt_err(path: &Path, at: String, msg: impl Into<String>) -> DataError {
    DataError::Format { path: path.to_path_buf(), at, msg: msg.into() }
}

// ---------------------------------------------------------------- text

/// Non-comment lines with their 1-based numbers (blank lines kept: an image's
/// keypoint line may be empty).
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.starts_with('#'))
}

struct Fields<'a> {
    it: std::str::SplitWhitespace<'a>,
    path: &'a Path,
    line: usize,
}

impl<'a> Fields<'a> {
    fn new(l: &'a str, path: &'a Path, line: usize) -> Self {
        Fields { it: l.split_whitespace(), path, line }
    }
    fn next(&mut self, what: &str) -> Result<&'a str> {
        self.it.next().ok_or_else(|| fmt_err(self.path, format!("line {}", self.line), format!("missing {what}")))
    }
    fn parse<T: std::str::FromStr>(&mut self, what: &str) -> Result<T> {
        let s = self.next(what)?;
        s.parse().map_err(|_| fmt_err(self.path, format!("line {}, {what}", self.line), format!("cannot read {s:?}")))
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        let x: f64 = self.parse(what)?;
        if !x.is_finite() {
            return Err(fmt_err(self.path, format!("line {}, {what}", self.line), format!("{x} is not finite")));
        }
        Ok(x)
    }
}

pub fn parse_cameras_txt(text: &str, path: &Path) -> Result<Vec<ColmapCamera>> {
    let mut out = Vec::new();
    for (line, l) in data_lines(text).filter(|(_, l)| !l.is_empty()) {
        let mut f = Fields::new(l, path, line);
        let id = f.parse("CAMERA_ID")?;
        let model = f.next("MODEL")?.to_string();
        let width = f.parse("WIDTH")?;
        let height = f.parse("HEIGHT")?;
        let mut params = Vec::new();
        for s in f.it.by_ref() {
            params.push(
                s.parse::<f64>()
                    .map_err(|_| fmt_err(path, format!("line {line}, PARAMS"), format!("cannot read {s:?}")))?,
            );
        }
        if !MODELS.iter().any(|m| m.1 == model) {
            return Err(fmt_err(path, format!("line {line}, MODEL"), format!("unknown camera model {model:?}")));
        }
        out.push(ColmapCamera { id, model, width, height, params });
    }
    Ok(out)
}

pub fn parse_images_txt(text: &str, path: &Path) -> Result<Vec<ColmapImage>> {
    let mut out = Vec::new();
    let mut lines = data_lines(text);
    while let Some((line, l)) = lines.next() {
        if l.is_empty() {
            continue;
        }
        let mut f = Fields::new(l, path, line);
        let id = f.parse("IMAGE_ID")?;
        let mut qvec = [0.0; 4];
        for (q, n) in qvec.iter_mut().zip(["QW", "QX", "QY", "QZ"]) {
            *q = f.f64(n)?;
        }
        let mut tvec = [0.0; 3];
        for (t, n) in tvec.iter_mut().zip(["TX", "TY", "TZ"]) {
            *t = f.f64(n)?;
        }
        let camera_id = f.parse("CAMERA_ID")?;
        // Names may hold spaces: the rest of the line.
        let name = f.it.collect::<Vec<_>>().join(" ");
        if name.is_empty() {
            return Err(fmt_err(path, format!("line {line}"), "missing NAME"));
        }
        // The keypoint line that follows is not needed.
        lines.next();
        out.push(ColmapImage { id, qvec, tvec, camera_id, name });
    }
    Ok(out)
}

pub fn parse_points_txt(text: &str, path: &Path) -> Result<Vec<DVec3>> {
    let mut out = Vec::new();
    for (line, l) in data_lines(text).filter(|(_, l)| !l.is_empty()) {
        let mut f = Fields::new(l, path, line);
        let _id: u64 = f.parse("POINT3D_ID")?;
        out.push(DVec3::new(f.f64("X")?, f.f64("Y")?, f.f64("Z")?));
    }
    Ok(out)
}

// ---------------------------------------------------------------- binary

struct Bin<'a> {
    b: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Bin<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if self.b.len() - self.pos < n {
            return Err(fmt_err(
                self.path,
                format!("byte {}", self.pos),
                format!("file ends inside {what} (truncated?)"),
            ));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u64(&mut self, what: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    fn i32(&mut self, what: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    fn id(&mut self, what: &str) -> Result<u32> {
        let at = self.pos;
        let v = self.i32(what)?;
        u32::try_from(v).map_err(|_| fmt_err(self.path, format!("byte {at}"), format!("negative {what} {v}")))
    }
    /// A record count, refused when the rest of the file cannot hold that
    /// many records of at least `min_size` bytes (no huge allocation).
    fn count(&mut self, what: &str, min_size: usize) -> Result<usize> {
        let at = self.pos;
        let n = self.u64(what)?;
        let left = (self.b.len() - self.pos) as u64;
        if n > left / min_size.max(1) as u64 {
            return Err(fmt_err(
                self.path,
                format!("byte {at}"),
                format!("{n} {what} do not fit in the {left} bytes left (corrupt or truncated file)"),
            ));
        }
        Ok(n as usize)
    }
    fn skip(&mut self, n: u64, size: u64, what: &str) -> Result<()> {
        let bytes = n.checked_mul(size).and_then(|b| usize::try_from(b).ok()).unwrap_or(usize::MAX);
        self.take(bytes, what).map(|_| ())
    }
    fn finish(&self) -> Result<()> {
        if self.pos != self.b.len() {
            return Err(fmt_err(
                self.path,
                format!("byte {}", self.pos),
                format!("{} bytes after the last record", self.b.len() - self.pos),
            ));
        }
        Ok(())
    }
}

pub fn parse_cameras_bin(b: &[u8], path: &Path) -> Result<Vec<ColmapCamera>> {
    let mut r = Bin { b, pos: 0, path };
    let n = r.count("cameras", 24)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let id = r.id("camera id")?;
        let at = r.pos;
        let model_id = r.i32("model id")?;
        let Some(&(_, name, np)) = MODELS.iter().find(|m| m.0 == model_id) else {
            return Err(fmt_err(
                path,
                format!("byte {at}"),
                format!("camera {id}: unknown camera model id {model_id}"),
            ));
        };
        let width = r.u64("width")?;
        let height = r.u64("height")?;
        let mut params = Vec::with_capacity(np);
        for _ in 0..np {
            params.push(r.f64("camera parameters")?);
        }
        out.push(ColmapCamera { id, model: name.to_string(), width, height, params });
    }
    r.finish()?;
    Ok(out)
}

pub fn parse_images_bin(b: &[u8], path: &Path) -> Result<Vec<ColmapImage>> {
    let mut r = Bin { b, pos: 0, path };
    let n = r.count("images", 73)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let id = r.id("image id")?;
        let mut qvec = [0.0; 4];
        for q in &mut qvec {
            *q = r.f64("qvec")?;
        }
        let mut tvec = [0.0; 3];
        for t in &mut tvec {
            *t = r.f64("tvec")?;
        }
        let camera_id = r.id("camera id")?;
        let at = r.pos;
        let rest = &b[r.pos..];
        let len = rest.iter().position(|&c| c == 0).ok_or_else(|| {
            fmt_err(path, format!("byte {at}"), format!("image {id}: name without its terminating zero (truncated?)"))
        })?;
        let name = std::str::from_utf8(&rest[..len])
            .map_err(|_| fmt_err(path, format!("byte {at}"), format!("image {id}: name is not UTF-8")))?
            .to_string();
        r.take(len + 1, "image name")?;
        let np = r.u64("number of keypoints")?;
        r.skip(np, 24, "keypoints")?;
        out.push(ColmapImage { id, qvec, tvec, camera_id, name });
    }
    r.finish()?;
    Ok(out)
}

pub fn parse_points_bin(b: &[u8], path: &Path) -> Result<Vec<DVec3>> {
    let mut r = Bin { b, pos: 0, path };
    let n = r.count("points", 51)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        r.u64("point id")?;
        let p = DVec3::new(r.f64("xyz")?, r.f64("xyz")?, r.f64("xyz")?);
        r.take(3, "rgb")?;
        r.f64("error")?;
        let tl = r.u64("track length")?;
        r.skip(tl, 8, "track")?;
        if p.is_finite() {
            out.push(p);
        }
    }
    r.finish()?;
    Ok(out)
}
