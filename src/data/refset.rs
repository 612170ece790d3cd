//! The project's reference-set file (SPEC 9): the proxy box and a list of
//! posed reference views.
//!
//! ```json
//! {
//!   "proxy": {"centre": [0, 0, 0.02], "size": [0.1, 0.08, 0.05], "kind": "cuboid"},
//!   "views": [
//!     {"image": "rgb/000000.png", "K": [600, 0, 320, 0, 600, 240, 0, 0, 1],
//!      "R": [1, 0, 0, 0, 1, 0, 0, 0, 1], "t": [0, 0, 0.5], "box": [280, 200, 80, 80]}
//!   ]
//! }
//! ```
//!
//! Metres; `K`, `R` row-major; `R, t` object-to-camera; `box` (x, y, w, h in
//! pixels) optional; `kind` optional (default `cuboid`). Relative image paths
//! are relative to the JSON file's folder. In memory, `RefView::image` is the
//! path as it opens from the current directory (the folder joined in).

use std::path::{Component, Path, PathBuf};

use image::RgbImage;

use super::error::{read_text, write_bytes, DataError, Result};
use super::json::{self, Node};
use crate::geometry::checks::{check_box, check_intrinsics_matrix, check_rotation, check_size};
pub use crate::geometry::ProxyKind;
use crate::geometry::{Intrinsics, Pose, ProxyBox};

/// Largest accepted `max |R^T R - I|`: files written with ~6 decimals pass,
/// a matrix that is not a rotation does not.
pub const ROTATION_TOLERANCE: f64 = 1e-4;

/// The proxy kind's name in the file.
pub fn kind_name(kind: ProxyKind) -> &'static str {
    match kind {
        ProxyKind::Cuboid => "cuboid",
        ProxyKind::Ellipsoid => "ellipsoid",
    }
}

/// A proxy kind's name as the file (and the Python binding) writes it.
pub fn parse_kind(s: &str) -> Option<ProxyKind> {
    match s {
        "cuboid" => Some(ProxyKind::Cuboid),
        "ellipsoid" => Some(ProxyKind::Ellipsoid),
        _ => None,
    }
}

/// One posed reference view.
#[derive(Clone, Debug, PartialEq)]
pub struct RefView {
    /// Image path, usable as is (relative to the current directory or absolute).
    pub image: PathBuf,
    pub k: Intrinsics,
    /// Object-to-camera pose, metres.
    pub pose: Pose,
    /// Optional 2D box (x, y, w, h) in pixels; without it crops use the
    /// projected proxy box (SPEC 3).
    pub bbox: Option<[f64; 4]>,
}

impl RefView {
    pub fn load_image(&self) -> Result<RgbImage> {
        super::load_rgb(&self.image)
    }
}

/// A proxy box and its posed reference views.
#[derive(Clone, Debug, PartialEq)]
pub struct RefSet {
    pub proxy: ProxyBox,
    pub kind: ProxyKind,
    pub views: Vec<RefView>,
}

impl RefSet {
    /// Read and validate a reference-set file.
    pub fn load(path: impl AsRef<Path>) -> Result<RefSet> {
        let path = path.as_ref();
        Self::from_json(&read_text(path)?, path)
    }

    /// Parse the text of a file at `path` (used for messages and to resolve
    /// relative image paths).
    pub fn from_json(text: &str, path: &Path) -> Result<RefSet> {
        let base = path.parent().unwrap_or(Path::new(""));
        json::with_root(text, path, |root| {
            let (proxy, kind) = root.get("proxy", parse_proxy)?;
            let mut views = Vec::new();
            root.get("views", |vs| {
                vs.for_each_item(|_, v| {
                    views.push(parse_view(v, base)?);
                    Ok(())
                })
            })?;
            Ok(RefSet { proxy, kind, views })
        })
    }

    /// Validate and write the file; image paths under the file's folder are
    /// written relative to it.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let text = self.to_json(path)?;
        write_bytes(path, text.as_bytes())
    }

    /// The file text for a file that will live at `path`.
    pub fn to_json(&self, path: &Path) -> Result<String> {
        self.validate()?;
        let base = path.parent().unwrap_or(Path::new(""));
        let p = &self.proxy;
        let mut out = format!(
            "{{\n  \"proxy\": {{\"centre\": {}, \"size\": {}, \"kind\": \"{}\"}},\n  \"views\": [",
            json::number_list(&p.centre, "proxy.centre")?,
            json::number_list(&p.size, "proxy.size")?,
            kind_name(self.kind)
        );
        for (i, v) in self.views.iter().enumerate() {
            out.push_str(if i == 0 { "\n    " } else { ",\n    " });
            out.push_str(&view_json(v, i, base)?);
        }
        out.push_str(if self.views.is_empty() { "]\n}\n" } else { "\n  ]\n}\n" });
        Ok(out)
    }

    /// The checks `load` makes, for a set built in memory.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: String, msg: String| DataError::invalid(format!("reference set: {field}"), msg);
        if let Some(msg) = check_size(&self.proxy.size) {
            return Err(bad("proxy.size".into(), msg));
        }
        if self.proxy.centre.iter().any(|c| !c.is_finite()) {
            return Err(bad("proxy.centre".into(), "not finite".into()));
        }
        for (i, v) in self.views.iter().enumerate() {
            let checks = [
                ("K", check_intrinsics_matrix(&v.k.to_row_major())),
                ("R", check_rotation(&v.pose.r_row_major(), ROTATION_TOLERANCE)),
                ("t", (!v.pose.t.is_finite()).then(|| "not finite".to_string())),
                ("box", v.bbox.as_ref().and_then(check_box)),
            ];
            for (field, msg) in checks {
                if let Some(msg) = msg {
                    return Err(bad(format!("views[{i}].{field}"), msg));
                }
            }
        }
        Ok(())
    }
}

fn parse_proxy(n: Node<'_>) -> Result<(ProxyBox, ProxyKind)> {
    let centre = n.get("centre", |c| c.nums::<3>())?;
    let size = n.get("size", |s| {
        let v = s.nums::<3>()?;
        check_size(&v).map_or(Ok(v), |m| Err(s.err(m)))
    })?;
    let kind = n
        .opt("kind", |k| {
            let s = k.str()?;
            parse_kind(s).ok_or_else(|| k.err(format!("unknown proxy kind {s:?} (cuboid or ellipsoid)")))
        })?
        .unwrap_or_default();
    Ok((ProxyBox { centre, size }, kind))
}

fn parse_view(v: Node<'_>, base: &Path) -> Result<RefView> {
    let image = v.get("image", |p| {
        let s = p.str()?;
        if s.is_empty() {
            return Err(p.err("empty image path"));
        }
        Ok(base.join(s))
    })?;
    let k = v.get("K", |k| {
        let m = k.nums::<9>()?;
        check_intrinsics_matrix(&m).map_or(Ok(Intrinsics::from_row_major(&m)), |e| Err(k.err(e)))
    })?;
    let r = v.get("R", |r| {
        let m = r.nums::<9>()?;
        check_rotation(&m, ROTATION_TOLERANCE).map_or(Ok(m), |e| Err(r.err(e)))
    })?;
    let t = v.get("t", |t| t.nums::<3>())?;
    let bbox = v.opt("box", |b| {
        let m = b.nums::<4>()?;
        check_box(&m).map_or(Ok(m), |e| Err(b.err(e)))
    })?;
    Ok(RefView { image, k, pose: Pose::from_row_major(&r, t), bbox })
}

fn view_json(v: &RefView, i: usize, base: &Path) -> Result<String> {
    let what = |f: &str| format!("reference set: views[{i}].{f}");
    let image = path_for_file(&v.image, base);
    let image = image.to_str().ok_or_else(|| DataError::invalid(what("image"), "path is not valid UTF-8"))?.to_string();
    let mut s = format!(
        "{{\"image\": {}, \"K\": {}, \"R\": {}, \"t\": {}",
        serde_json::Value::String(image),
        json::number_list(&v.k.to_row_major(), &what("K"))?,
        json::number_list(&v.pose.r_row_major(), &what("R"))?,
        json::number_list(&v.pose.t.to_array(), &what("t"))?
    );
    if let Some(b) = &v.bbox {
        s.push_str(&format!(", \"box\": {}", json::number_list(b, &what("box"))?));
    }
    s.push('}');
    Ok(s)
}

/// How to write `image` in a file whose folder is `base`: relative when both
/// are relative or both absolute, else as given.
pub fn path_for_file(image: &Path, base: &Path) -> PathBuf {
    relative_to(image, base).unwrap_or_else(|| image.to_path_buf())
}

/// Lexical relative path from folder `base` to `path` (`..` where needed);
/// `None` when it cannot be known without touching the file system.
pub fn relative_to(path: &Path, base: &Path) -> Option<PathBuf> {
    if path.is_absolute() != base.is_absolute() {
        return None;
    }
    let (p, b) = (clean_components(path), clean_components(base));
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    // Sharing only `/` means unrelated trees: an absolute path reads better.
    if path.is_absolute() && common <= 1 {
        return None;
    }
    // A `..` left in the base means we would need to know the real folder name.
    if b[common..].iter().any(|c| matches!(c, Component::ParentDir)) {
        return None;
    }
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &p[common..] {
        out.push(c.as_os_str());
    }
    Some(out)
}

fn clean_components(p: &Path) -> Vec<Component<'_>> {
    p.components().filter(|c| !matches!(c, Component::CurDir)).collect()
}
