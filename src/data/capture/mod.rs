//! Real multi-view captures with poses, as structure-from-motion tools write
//! them: COLMAP sparse models (text and binary), NeRF `transforms.json`
//! (instant-ngp / nerfstudio), LLFF `poses_bounds.npy`.
//!
//! Every reader hands out the same [`Capture`]: frames in capture order (by
//! image name; NeRF: file order), each with its camera in the project's
//! convention (OpenCV axes, pixel centres at integer coordinates, intrinsics
//! for the image *as it is on disk*) and its world-to-camera pose in capture
//! units (arbitrary scale). The formats' own conventions are converted here:
//!
//! | format | pose stored | axes | principal point |
//! |---|---|---|---|
//! | COLMAP | world-to-camera, quaternion (w, x, y, z) + t | OpenCV | pixel centres at 0.5 |
//! | NeRF | camera-to-world 4x4 | OpenGL (x right, y up, looks along -z) | pixel centres at 0.5 |
//! | LLFF | camera-to-world 3x5 `[R t hwf]` | columns (down, right, back) | image centre |
//!
//! Lens distortion is carried as [`Distortion`]; the capture import removes it
//! from the images ([`crate::capture`]), it is never ignored.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::error::{DataError, Result};
use crate::geometry::{Intrinsics, Pose};

pub mod colmap;
pub mod llff;
pub mod nerf;
pub mod npy;

/// OpenCV's radial-tangential lens model (`k1, k2, p1, p2`); COLMAP's
/// SIMPLE_RADIAL (`k`) and RADIAL (`k1, k2`) are special cases.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
}

impl Distortion {
    pub fn is_zero(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2].iter().all(|&c| c == 0.0)
    }

    /// Distort normalized image coordinates (`x = X/Z, y = Y/Z`), as OpenCV's
    /// `projectPoints` does.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    fn is_finite(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2].iter().all(|c| c.is_finite())
    }
}

/// A frame's camera: pinhole intrinsics for the image on disk, its size and
/// its lens distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CaptureCamera {
    pub k: Intrinsics,
    pub width: u32,
    pub height: u32,
    pub distortion: Distortion,
}

impl CaptureCamera {
    /// The camera of the same lens for an image resampled to `width x height`
    /// (`u' = (u + 0.5) s - 0.5`); distortion acts on normalized coordinates
    /// and does not change.
    pub fn resized(&self, width: u32, height: u32) -> CaptureCamera {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        let k =
            Intrinsics::new(self.k.fx * sx, self.k.fy * sy, (self.k.cx + 0.5) * sx - 0.5, (self.k.cy + 0.5) * sy - 0.5);
        CaptureCamera { k, width, height, distortion: self.distortion }
    }

    /// Project a world point seen by a camera at `pose` (distortion applied):
    /// pixel coordinates, or `None` behind the camera.
    pub fn project(&self, pose: &Pose, x: DVec3) -> Option<(f64, f64)> {
        let p = pose.apply(x);
        if p.z <= 1e-12 {
            return None;
        }
        let (xd, yd) = self.distortion.apply(p.x / p.z, p.y / p.z);
        Some((self.k.fx * xd + self.k.cx, self.k.fy * yd + self.k.cy))
    }
}

/// One posed image of a capture.
#[derive(Clone, Debug, PartialEq)]
pub struct CaptureFrame {
    /// The image's name as the capture lists it (COLMAP name, LLFF file name,
    /// NeRF `file_path`).
    pub name: String,
    /// The image file as it opens from the current directory.
    pub image: PathBuf,
    pub camera: CaptureCamera,
    /// World-to-camera, OpenCV axes, capture units.
    pub pose: Pose,
}

impl CaptureFrame {
    /// The camera centre in world coordinates.
    pub fn centre(&self) -> DVec3 {
        self.pose.camera_centre_in_object()
    }

    /// The viewing direction (camera +z) in world coordinates.
    pub fn axis(&self) -> DVec3 {
        self.pose.r.transpose() * DVec3::Z
    }

    /// The file stem of the image (mask files are matched by it).
    pub fn stem(&self) -> String {
        self.image.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
    }
}

/// Which reader produced a capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaptureFormat {
    ColmapText,
    ColmapBinary,
    Nerf,
    Llff,
}

impl CaptureFormat {
    pub fn name(&self) -> &'static str {
        match self {
            CaptureFormat::ColmapText => "COLMAP (text)",
            CaptureFormat::ColmapBinary => "COLMAP (binary)",
            CaptureFormat::Nerf => "NeRF transforms.json",
            CaptureFormat::Llff => "LLFF poses_bounds.npy",
        }
    }

    /// Parse a `--format` value: `colmap`, `nerf`, `llff`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "colmap" | "colmap-bin" | "colmap-binary" => Some(CaptureFormat::ColmapBinary),
            "colmap-text" | "colmap-txt" => Some(CaptureFormat::ColmapText),
            "nerf" | "transforms" => Some(CaptureFormat::Nerf),
            "llff" => Some(CaptureFormat::Llff),
            _ => None,
        }
    }
}

/// A posed multi-view capture in world (capture) coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct Capture {
    /// The capture folder.
    pub root: PathBuf,
    pub format: CaptureFormat,
    /// The pose file(s) read.
    pub sources: Vec<PathBuf>,
    /// Frames in capture order.
    pub frames: Vec<CaptureFrame>,
    /// Sparse 3D points in world coordinates (COLMAP `points3D`; empty when the
    /// capture has none).
    pub points: Vec<DVec3>,
    /// What the reader adjusted, for the user to read (intrinsics scaled to the
    /// images on disk, paths found elsewhere, ...).
    pub notes: Vec<String>,
}

impl Capture {
    /// Open a capture folder, detecting its format: a COLMAP model
    /// (`sparse/0/`, `sparse/` or the folder itself; binary before text), else
    /// NeRF `transforms*.json`, else LLFF `poses_bounds.npy`. `format` forces one.
    pub fn open(root: impl AsRef<Path>, format: Option<CaptureFormat>) -> Result<Capture> {
        let root = root.as_ref();
        if !root.is_dir() {
            return Err(DataError::invalid(
                format!("capture {}", root.display()),
                "not a folder (give the folder that holds the images and the pose files)",
            ));
        }
        let colmap = colmap::find_model(root);
        let nerf = nerf::find_files(root);
        let llff = root.join("poses_bounds.npy");
        let mut cap = match format {
            Some(CaptureFormat::ColmapBinary | CaptureFormat::ColmapText) => {
                let (dir, binary) =
                    colmap.ok_or_else(|| no_files(root, "a COLMAP model (cameras, images, points3D)"))?;
                colmap::read_capture(root, &dir, binary)?
            }
            Some(CaptureFormat::Nerf) if nerf.is_empty() => return Err(no_files(root, "transforms*.json")),
            Some(CaptureFormat::Nerf) => nerf::read_capture(root, &nerf)?,
            Some(CaptureFormat::Llff) if !llff.is_file() => return Err(no_files(root, "poses_bounds.npy")),
            Some(CaptureFormat::Llff) => llff::read_capture(root, &llff)?,
            None => {
                if let Some((dir, binary)) = colmap {
                    colmap::read_capture(root, &dir, binary)?
                } else if !nerf.is_empty() {
                    nerf::read_capture(root, &nerf)?
                } else if llff.is_file() {
                    llff::read_capture(root, &llff)?
                } else {
                    return Err(no_files(
                        root,
                        "pose files: a COLMAP model (sparse/0/*.bin or *.txt), transforms.json or poses_bounds.npy",
                    ));
                }
            }
        };
        cap.fit_intrinsics_to_images()?;
        cap.validate()?;
        Ok(cap)
    }

    /// Scale each frame's intrinsics to the size of its image file when the
    /// poses were made for a different size (downscaled copies are common).
    fn fit_intrinsics_to_images(&mut self) -> Result<()> {
        let mut scaled: Vec<(u32, u32, u32, u32)> = Vec::new();
        for f in &mut self.frames {
            let (w, h) = super::image_size(&f.image)?;
            if (w, h) == (f.camera.width, f.camera.height) {
                continue;
            }
            let (sx, sy) = (w as f64 / f.camera.width as f64, h as f64 / f.camera.height as f64);
            if (sx / sy - 1.0).abs() > 0.01 {
                return Err(DataError::invalid(
                    format!("capture frame {}", f.name),
                    format!(
                        "the image {} is {w} x {h} but its camera describes {} x {}: a different aspect ratio, so the \
                         image is not a resized copy (cropped?)",
                        f.image.display(),
                        f.camera.width,
                        f.camera.height
                    ),
                ));
            }
            let key = (f.camera.width, f.camera.height, w, h);
            if !scaled.contains(&key) {
                scaled.push(key);
            }
            f.camera = f.camera.resized(w, h);
        }
        for (w0, h0, w, h) in scaled {
            self.notes.push(format!(
                "the poses describe {w0} x {h0} images, the files are {w} x {h}: intrinsics scaled by {:.4}",
                w as f64 / w0 as f64
            ));
        }
        Ok(())
    }

    /// Every pose a rotation with a finite translation, every camera finite
    /// with positive focal lengths, at least two frames, no name twice.
    pub fn validate(&self) -> Result<()> {
        if self.frames.len() < 2 {
            return Err(DataError::invalid(
                format!("capture {}", self.root.display()),
                format!("{} posed frame(s): a capture needs at least 2", self.frames.len()),
            ));
        }
        let mut names = std::collections::HashSet::new();
        for f in &self.frames {
            let bad = |msg: String| DataError::invalid(format!("capture frame {}", f.name), msg);
            if !names.insert(f.name.as_str()) {
                return Err(bad("listed twice".into()));
            }
            let r = f.pose.r_row_major();
            if let Some(m) = crate::geometry::checks::check_rotation(&r, 1e-4) {
                return Err(bad(format!("pose rotation: {m}")));
            }
            if !f.pose.t.is_finite() {
                return Err(bad("pose translation is not finite".into()));
            }
            let k = &f.camera.k;
            if !k.is_valid() || k.fx <= 0.0 || k.fy <= 0.0 || !f.camera.distortion.is_finite() {
                return Err(bad(format!(
                    "camera: fx {} fy {} cx {} cy {} distortion {:?} (need finite values, positive focal lengths)",
                    k.fx, k.fy, k.cx, k.cy, f.camera.distortion
                )));
            }
            if f.camera.width == 0 || f.camera.height == 0 {
                return Err(bad("camera: zero image size".into()));
            }
        }
        Ok(())
    }

    /// The point closest to all optical axes (least squares): where the
    /// capture looks, usually the object.
    pub fn look_at(&self) -> Option<DVec3> {
        let (mut a, mut b) = (DMat3::ZERO, DVec3::ZERO);
        for f in &self.frames {
            let d = f.axis().normalize();
            let p = DMat3::IDENTITY - outer(d, d);
            a += p;
            b += p * f.centre();
        }
        (a.determinant().abs() > 1e-9).then(|| a.inverse() * b).filter(|p| p.is_finite())
    }

    /// The capture's "up": minus the mean of the cameras' image-down axes
    /// (people hold cameras upright; on a turntable the tilts cancel).
    pub fn mean_up(&self) -> DVec3 {
        let s: DVec3 = self.frames.iter().map(|f| -(f.pose.r.transpose() * DVec3::Y)).sum();
        s.normalize_or(DVec3::Z)
    }
}

pub(crate) fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

fn no_files(root: &Path, what: &str) -> DataError {
    DataError::invalid(format!("capture {}", root.display()), format!("no {what} found"))
}

/// Image files of a folder (jpg, jpeg, png, any case), sorted by name as
/// LLFF and COLMAP list them.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut out = Vec::new();
    for e in rd {
        let p = e.map_err(|e| DataError::io(dir, e))?.path();
        if p.is_file() && super::is_image_path(&p) {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// A camera-to-world rotation with OpenCV columns and the camera centre ->
/// world-to-camera pose.
pub(crate) fn pose_from_c2w(c2w: DMat3, centre: DVec3) -> Pose {
    let r = c2w.transpose();
    Pose::new(r, -(r * centre))
}

/// Re-orthonormalize a rotation stored with few digits (polar iteration), so
/// files written with 6 decimals pass the rotation check; a matrix that is
/// not nearly a rotation is returned as it is, for the check to refuse.
pub(crate) fn orthonormalize(m: DMat3) -> DMat3 {
    let e = m.transpose() * m - DMat3::IDENTITY;
    if !e.is_finite() || e.to_cols_array().iter().any(|x| x.abs() > 1e-3) {
        return m;
    }
    let mut r = m;
    for _ in 0..8 {
        let inv_t = r.inverse().transpose();
        if !inv_t.is_finite() {
            return m;
        }
        r = (r + inv_t) * 0.5;
    }
    r
}
