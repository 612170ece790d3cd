//! Square crops, the crop camera and network-input normalization (SPEC 2, 3).
//!
//! A crop is a square `[x0, x0 + L] x [y0, y0 + L]` of the full image in
//! continuous *edge* coordinates (the image spans `[0, W] x [0, H]`),
//! resampled to `N x N`. Crop pixel centre `(u', v')` samples the full-image
//! position (centre coordinates)
//!
//! ```text
//! u = x0 - 0.5 + (u' + 0.5) L / N,    v = y0 - 0.5 + (v' + 0.5) L / N
//! ```
//!
//! bilinearly, with black (0) outside the image: exactly what
//! `cv2.warpAffine(img, M, (N, N), flags=INTER_LINEAR, borderMode=BORDER_CONSTANT)`
//! computes with `M = CropBox::affine_full_to_crop(N)` (up to OpenCV's 1/32
//! pixel fixed-point rounding).

use glam::DVec2;
use image::RgbImage;

use super::camera::{Intrinsics, Pose, ProxyBox};
use super::error::{check_intrinsics, check_pose, check_proxy, GeometryError, Result};

/// ImageNet mean used by the network input (SPEC 2).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation used by the network input (SPEC 2).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Default crop scale `s` (SPEC 3): side `L = s * max(w, h)`.
pub const DEFAULT_CROP_SCALE: f64 = 1.2;

/// A square crop region in full-image edge coordinates.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CropBox {
    /// Left edge (edge coordinates: the image spans `[0, W]`).
    pub x0: f64,
    /// Top edge.
    pub y0: f64,
    /// Side length `L` in full-image pixels.
    pub side: f64,
}

impl CropBox {
    pub fn new(x0: f64, y0: f64, side: f64) -> Result<Self> {
        if !(x0.is_finite() && y0.is_finite() && side.is_finite() && side > 0.0) {
            return Err(GeometryError::InvalidCrop { x0, y0, side });
        }
        Ok(Self { x0, y0, side })
    }

    /// Square of side `scale * max(w, h)` centred on the centre of the 2D box
    /// `[x, y, w, h]` (edge coordinates, as BOP's `bbox_obj`).
    pub fn from_bbox(bbox: [f64; 4], scale: f64) -> Result<Self> {
        let [x, y, w, h] = bbox;
        if !(bbox.iter().all(|v| v.is_finite()) && w >= 0.0 && h >= 0.0 && (w > 0.0 || h > 0.0)) {
            return Err(GeometryError::InvalidBox { x, y, w, h });
        }
        if !(scale.is_finite() && scale > 0.0) {
            return Err(GeometryError::InvalidScale(scale));
        }
        let side = scale * w.max(h);
        Self::new(x + 0.5 * w - 0.5 * side, y + 0.5 * h - 0.5 * side, side)
    }

    /// The square box `[x, y, s, s]` whose [`CropBox::from_bbox`] at `scale`
    /// is this crop (`s = side / scale`, same centre): the box to hand the
    /// estimator again to get this crop back.
    pub fn square_box(&self, scale: f64) -> [f64; 4] {
        let s = self.side / scale;
        [self.x0 + 0.5 * (self.side - s), self.y0 + 0.5 * (self.side - s), s, s]
    }

    /// The crop for a set of 2D points given in pixel-*centre* coordinates (e.g.
    /// projections): their bounding box (converted to edge coordinates), then
    /// [`CropBox::from_bbox`]. Non-finite points are ignored.
    pub fn from_points(points: &[DVec2], scale: f64) -> Result<Self> {
        let mut lo = DVec2::splat(f64::INFINITY);
        let mut hi = DVec2::splat(f64::NEG_INFINITY);
        let mut count = 0;
        for p in points.iter().filter(|p| p.is_finite()) {
            lo = lo.min(*p);
            hi = hi.max(*p);
            count += 1;
        }
        if count == 0 {
            return Err(GeometryError::NoPoints(points.len()));
        }
        // Centre coordinates -> edge coordinates: +0.5.
        Self::from_bbox([lo.x + 0.5, lo.y + 0.5, hi.x - lo.x, hi.y - lo.y], scale)
    }

    /// Reference crop (SPEC 3): the box of the 8 projected proxy-box corners.
    /// Errors if a corner is not in front of the camera.
    pub fn for_proxy(k: &Intrinsics, pose: &Pose, proxy: &ProxyBox, scale: f64) -> Result<Self> {
        check_intrinsics(k)?;
        check_pose(pose)?;
        check_proxy(proxy)?;
        let mut pts = Vec::with_capacity(8);
        for (i, c) in proxy.corners().iter().enumerate() {
            let pc = pose.apply(*c);
            match k.project(pc) {
                Some((u, v)) => pts.push(DVec2::new(u, v)),
                None => return Err(GeometryError::CornerBehindCamera { corner: i, z: pc.z }),
            }
        }
        Self::from_points(&pts, scale)
    }

    /// Crop pixel (centre coordinates) -> full-image pixel (centre coordinates).
    pub fn crop_to_full(&self, n: usize, p: DVec2) -> DVec2 {
        let s = self.side / n as f64;
        DVec2::new(self.x0 - 0.5 + (p.x + 0.5) * s, self.y0 - 0.5 + (p.y + 0.5) * s)
    }

    /// Full-image pixel (centre coordinates) -> crop pixel (centre coordinates).
    pub fn full_to_crop(&self, n: usize, p: DVec2) -> DVec2 {
        let s = n as f64 / self.side;
        DVec2::new((p.x - self.x0 + 0.5) * s - 0.5, (p.y - self.y0 + 0.5) * s - 0.5)
    }

    /// The crop camera `K'` (SPEC 3).
    pub fn intrinsics(&self, k: &Intrinsics, n: usize) -> Intrinsics {
        let s = n as f64 / self.side;
        Intrinsics {
            fx: k.fx * s,
            fy: k.fy * s,
            cx: (k.cx - self.x0 + 0.5) * s - 0.5,
            cy: (k.cy - self.y0 + 0.5) * s - 0.5,
        }
    }

    /// The 2x3 affine matrix mapping full-image pixels to crop pixels (centre
    /// coordinates), i.e. the `M` of `cv2.warpAffine(img, M, (N, N))`.
    pub fn affine_full_to_crop(&self, n: usize) -> [[f64; 3]; 2] {
        let s = n as f64 / self.side;
        [[s, 0.0, (0.5 - self.x0) * s - 0.5], [0.0, s, (0.5 - self.y0) * s - 0.5]]
    }
}

/// Per output index: (first source index, weight of the first, weight of the second).
fn axis_taps(n: usize, start: f64, step: f64) -> Vec<(i64, f32, f32)> {
    (0..n)
        .map(|i| {
            let x = start - 0.5 + (i as f64 + 0.5) * step;
            let x0 = x.floor();
            let a = (x - x0) as f32;
            (x0 as i64, 1.0 - a, a)
        })
        .collect()
}

/// Bounding rectangle `(x0, y0, x1, y1)` (edge coordinates) of the projected
/// proxy corners; `None` when a corner is behind the camera.
pub fn projected_proxy_rect(k: &Intrinsics, pose: &Pose, proxy: &ProxyBox) -> Option<[f64; 4]> {
    let mut r = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    for c in proxy.corners() {
        let (u, v) = k.project(pose.apply(c))?;
        r = [r[0].min(u + 0.5), r[1].min(v + 0.5), r[2].max(u + 0.5), r[3].max(v + 0.5)];
    }
    Some(r)
}

/// Resample the crop to `n x n` RGB (bilinear, black outside the image).
pub fn crop_image(img: &RgbImage, crop: &CropBox, n: usize) -> Result<RgbImage> {
    if n == 0 {
        return Err(GeometryError::InvalidOutputSize(n));
    }
    let c = CropBox::new(crop.x0, crop.y0, crop.side)?;
    let (w, h) = (img.width() as i64, img.height() as i64);
    let step = c.side / n as f64;
    let xs = axis_taps(n, c.x0, step);
    let ys = axis_taps(n, c.y0, step);
    let src = img.as_raw();
    let fetch = |x: i64, y: i64| -> [f32; 3] {
        if x < 0 || y < 0 || x >= w || y >= h {
            [0.0; 3]
        } else {
            let o = ((y * w + x) * 3) as usize;
            [src[o] as f32, src[o + 1] as f32, src[o + 2] as f32]
        }
    };
    let mut out = vec![0u8; n * n * 3];
    for (j, &(y0, wy0, wy1)) in ys.iter().enumerate() {
        if y0 + 1 < 0 || y0 >= h {
            continue;
        }
        for (i, &(x0, wx0, wx1)) in xs.iter().enumerate() {
            if x0 + 1 < 0 || x0 >= w {
                continue;
            }
            let p00 = fetch(x0, y0);
            let p10 = fetch(x0 + 1, y0);
            let p01 = fetch(x0, y0 + 1);
            let p11 = fetch(x0 + 1, y0 + 1);
            let o = (j * n + i) * 3;
            for ch in 0..3 {
                let top = p00[ch] * wx0 + p10[ch] * wx1;
                let bot = p01[ch] * wx0 + p11[ch] * wx1;
                let v = top * wy0 + bot * wy1;
                out[o + ch] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    // Buffer length is n*n*3 by construction.
    RgbImage::from_raw(n as u32, n as u32, out).ok_or(GeometryError::InvalidOutputSize(n))
}

/// Crop an image and compute the crop camera in one go.
pub fn crop_with_intrinsics(
    img: &RgbImage,
    k: &Intrinsics,
    crop: &CropBox,
    n: usize,
) -> Result<(RgbImage, Intrinsics)> {
    check_intrinsics(k)?;
    Ok((crop_image(img, crop, n)?, crop.intrinsics(k, n)))
}

/// Network input (SPEC 2): `(x/255 - mean) / std`, channel-major `[3, H, W]`.
pub fn normalize_chw(img: &RgbImage) -> Vec<f32> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let plane = w * h;
    let mut out = vec![0f32; 3 * plane];
    for (i, px) in img.as_raw().chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * plane + i] = (px[c] as f32 / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        }
    }
    out
}

/// IoU of two rectangles `(x0, y0, x1, y1)`.
pub fn rect_iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: [f64; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}
