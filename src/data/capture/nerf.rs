//! NeRF `transforms.json` (instant-ngp, nerfstudio, the original NeRF
//! synthetic sets): per frame a `file_path` and a camera-to-world
//! `transform_matrix` in OpenGL axes (x right, y up, looking along -z).
//! Intrinsics `fl_x, fl_y, cx, cy, w, h, k1, k2, p1, p2` at the top level or
//! per frame (the frame's win), or only `camera_angle_x` (`cx, cy` then the
//! image centre). `w, h` default to the image file's size. A `file_path`
//! without an extension gets the first of .png, .jpg, .jpeg that exists; a
//! path whose folder does not exist is looked up by file name in the other
//! split folders (`train`, `val`, `test`), a common slip of public sets.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::{orthonormalize, pose_from_c2w, Capture, CaptureCamera, CaptureFormat, CaptureFrame, Distortion};
use crate::data::error::{read_text, Result};
use crate::data::json::{with_root, Node};
use crate::geometry::Intrinsics;

/// `transforms.json`, or else every `transforms_{train,val,test}.json`.
pub fn find_files(root: &Path) -> Vec<PathBuf> {
    let single = root.join("transforms.json");
    if single.is_file() {
        return vec![single];
    }
    ["train", "val", "test"].iter().map(|s| root.join(format!("transforms_{s}.json"))).filter(|p| p.is_file()).collect()
}

#[derive(Clone, Copy, Default)]
struct Intr {
    fl_x: Option<f64>,
    fl_y: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    w: Option<f64>,
    h: Option<f64>,
    angle_x: Option<f64>,
    angle_y: Option<f64>,
    k: [Option<f64>; 4],
}

impl Intr {
    fn read(n: &Node<'_>) -> Result<Intr> {
        let num = |k: &str| n.opt(k, |v| v.f64());
        Ok(Intr {
            fl_x: num("fl_x")?,
            fl_y: num("fl_y")?,
            cx: num("cx")?,
            cy: num("cy")?,
            w: num("w")?,
            h: num("h")?,
            angle_x: num("camera_angle_x")?,
            angle_y: num("camera_angle_y")?,
            k: [num("k1")?, num("k2")?, num("p1")?, num("p2")?],
        })
    }

    /// Frame values over the file's.
    fn over(self, base: Intr) -> Intr {
        let o = |a: Option<f64>, b: Option<f64>| a.or(b);
        Intr {
            fl_x: o(self.fl_x, base.fl_x),
            fl_y: o(self.fl_y, base.fl_y),
            cx: o(self.cx, base.cx),
            cy: o(self.cy, base.cy),
            w: o(self.w, base.w),
            h: o(self.h, base.h),
            angle_x: o(self.angle_x, base.angle_x),
            angle_y: o(self.angle_y, base.angle_y),
            k: [0, 1, 2, 3].map(|i| o(self.k[i], base.k[i])),
        }
    }
}

/// Where a `file_path` is on disk (see the module docs), and whether it was
/// found in another split folder.
fn resolve(base: &Path, file_path: &str) -> Option<(PathBuf, bool)> {
    let rel = PathBuf::from(file_path.trim_start_matches("./"));
    let with_ext = |p: &Path| -> Option<PathBuf> {
        if p.extension().is_some() && p.is_file() {
            return Some(p.to_path_buf());
        }
        ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"]
            .iter()
            .map(|e| {
                let mut s = p.as_os_str().to_os_string();
                s.push(format!(".{e}"));
                PathBuf::from(s)
            })
            .find(|c| c.is_file())
    };
    if let Some(p) = with_ext(&base.join(&rel)) {
        return Some((p, false));
    }
    let file = rel.file_name()?;
    ["train", "val", "test"].iter().find_map(|s| with_ext(&base.join(s).join(file))).map(|p| (p, true))
}

pub fn read_capture(root: &Path, files: &[PathBuf]) -> Result<Capture> {
    let mut frames: Vec<CaptureFrame> = Vec::new();
    let mut moved = 0usize;
    for path in files {
        let base = path.parent().unwrap_or(Path::new(""));
        let text = read_text(path)?;
        with_root(&text, path, |root_node| {
            let global = Intr::read(&root_node)?;
            root_node.get("frames", |fs| {
                fs.for_each_item(|_, f| {
                    let file_path = f.get("file_path", |p| p.str().map(str::to_string))?;
                    let (image, elsewhere) = f.get("file_path", |p| {
                        resolve(base, &file_path).ok_or_else(|| {
                            p.err(format!(
                                "no image file {} (also tried .png, .jpg, .jpeg)",
                                base.join(&file_path).display()
                            ))
                        })
                    })?;
                    moved += elsewhere as usize;
                    let m = f.get("transform_matrix", |t| {
                        let mut rows = Vec::new();
                        t.for_each_item(|_, r| {
                            rows.push(r.nums::<4>()?);
                            Ok(())
                        })?;
                        if rows.len() != 4 && rows.len() != 3 {
                            return Err(t.err(format!("expected a 4 x 4 matrix, got {} rows", rows.len())));
                        }
                        Ok(rows)
                    })?;
                    let col = |c: usize| DVec3::new(m[0][c], m[1][c], m[2][c]);
                    // OpenGL (x right, y up, z back) -> OpenCV: flip y and z.
                    let c2w = orthonormalize(DMat3::from_cols(col(0), -col(1), -col(2)));
                    let intr = Intr::read(&f)?.over(global);
                    let camera = f.get("transform_matrix", |t| camera_of(&intr, &image).map_err(|m| t.err(m)))?;
                    let name = file_path.trim_start_matches("./").to_string();
                    if !frames.iter().any(|x| x.image == image) {
                        frames.push(CaptureFrame { name, image, camera, pose: pose_from_c2w(c2w, col(3)) });
                    }
                    Ok(())
                })
            })
        })?;
    }
    frames.sort_by(|a, b| a.image.file_name().cmp(&b.image.file_name()).then(a.name.cmp(&b.name)));
    let mut notes = Vec::new();
    if moved > 0 {
        notes.push(format!(
            "{moved} file_path(s) named a folder that does not exist; found by file name in another split folder"
        ));
    }
    Ok(Capture {
        root: root.to_path_buf(),
        format: CaptureFormat::Nerf,
        sources: files.to_vec(),
        frames,
        points: Vec::new(),
        notes,
    })
}

fn camera_of(i: &Intr, image: &Path) -> std::result::Result<CaptureCamera, String> {
    let (w, h) = match (i.w, i.h) {
        (Some(w), Some(h)) => (w, h),
        _ => {
            let (w, h) = crate::data::image_size(image).map_err(|e| e.to_string())?;
            (w as f64, h as f64)
        }
    };
    if !(w >= 1.0 && h >= 1.0 && w < 1e6 && h < 1e6) {
        return Err(format!("unusable image size {w} x {h}"));
    }
    let from_angle = |a: Option<f64>, side: f64| {
        a.filter(|a| *a > 0.0 && *a < std::f64::consts::PI).map(|a| 0.5 * side / (0.5 * a).tan())
    };
    let fx = i.fl_x.or_else(|| from_angle(i.angle_x, w)).ok_or("no focal length (fl_x or camera_angle_x)")?;
    let fy = i.fl_y.or_else(|| from_angle(i.angle_y, h)).unwrap_or(fx);
    // The NeRF convention samples pixel centres at +0.5: OpenCV's cx is 0.5 less.
    let cx = i.cx.unwrap_or(w / 2.0) - 0.5;
    let cy = i.cy.unwrap_or(h / 2.0) - 0.5;
    let [k1, k2, p1, p2] = i.k.map(|k| k.unwrap_or(0.0));
    Ok(CaptureCamera {
        k: Intrinsics::new(fx, fy, cx, cy),
        width: w.round() as u32,
        height: h.round() as u32,
        distortion: Distortion { k1, k2, p1, p2 },
    })
}
