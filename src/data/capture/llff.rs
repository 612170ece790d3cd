//! LLFF `poses_bounds.npy`: float64 N x 17, row i for the i-th image of
//! `images/` in file-name order. `row[..15]` is the 3 x 5 matrix
//! `[R | t | (H, W, f)]` with `R` camera-to-world, columns (down, right,
//! back), `t` the camera centre; `row[15..17]` the near/far depth bounds. The
//! principal point is the image centre; there is no distortion.

use std::path::Path;

use glam::{DMat3, DVec3};

use super::npy::read_array2;
use super::{image_files, orthonormalize, pose_from_c2w, Capture, CaptureCamera, CaptureFormat, CaptureFrame};
use crate::data::error::{DataError, Result};
use crate::geometry::Intrinsics;

/// One row: the frame's camera (for `H x W` images) and its world-to-camera pose.
pub fn frame_of(row: &[f64], name: &str, image: &Path, path: &Path, i: usize) -> Result<CaptureFrame> {
    let bad = |msg: String| DataError::Format { path: path.to_path_buf(), at: format!("row {i} ({name})"), msg };
    if row.iter().any(|x| !x.is_finite()) {
        return Err(bad("non-finite value in the pose row".into()));
    }
    let m = |r: usize, c: usize| row[r * 5 + c];
    let (h, w, f) = (m(0, 4), m(1, 4), m(2, 4));
    if !(h >= 1.0 && w >= 1.0 && f > 0.0 && h < 1e6 && w < 1e6) {
        return Err(bad(format!("unusable (H, W, f) = ({h}, {w}, {f})")));
    }
    let col = |c: usize| DVec3::new(m(0, c), m(1, c), m(2, c));
    // LLFF (down, right, back) -> OpenCV (right, down, forward).
    let c2w = orthonormalize(DMat3::from_cols(col(1), col(0), -col(2)));
    let camera = CaptureCamera {
        k: Intrinsics::new(f, f, w / 2.0 - 0.5, h / 2.0 - 0.5),
        width: w.round() as u32,
        height: h.round() as u32,
        distortion: Default::default(),
    };
    Ok(CaptureFrame { name: name.to_string(), image: image.to_path_buf(), camera, pose: pose_from_c2w(c2w, col(3)) })
}

pub fn read_capture(root: &Path, path: &Path) -> Result<Capture> {
    let a = read_array2(path)?;
    if a.cols != 17 {
        return Err(DataError::Format {
            path: path.to_path_buf(),
            at: "header".into(),
            msg: format!("{} columns: LLFF poses_bounds has 17 (15 pose + 2 bounds)", a.cols),
        });
    }
    let dir = root.join("images");
    let images = image_files(&dir)?;
    if images.len() != a.rows {
        return Err(DataError::invalid(
            format!("capture {}", root.display()),
            format!(
                "{} has {} pose rows but {} has {} images: LLFF pairs row i with the i-th image by name",
                path.display(),
                a.rows,
                dir.display(),
                images.len()
            ),
        ));
    }
    let mut frames = Vec::new();
    for (i, img) in images.iter().enumerate() {
        let name = img.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        frames.push(frame_of(&a.row(i)[..15], &name, img, path, i)?);
    }
    Ok(Capture {
        root: root.to_path_buf(),
        format: CaptureFormat::Llff,
        sources: vec![path.to_path_buf()],
        frames,
        points: Vec::new(),
        notes: Vec::new(),
    })
}
