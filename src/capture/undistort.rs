//! Lens distortion removed from images, once, at import: each output pixel
//! of the pinhole camera (same `K`, same size) samples the distorted image
//! where the lens put that ray, bilinearly, black outside (OpenCV's
//! `undistort` with `newCameraMatrix = K`, `INTER_LINEAR`, `BORDER_CONSTANT`).

use image::{GrayImage, Luma, Rgb, RgbImage};

use crate::data::capture::CaptureCamera;

/// The distorted-image position of every output pixel, row-major.
fn source_positions(cam: &CaptureCamera, width: u32, height: u32) -> impl Iterator<Item = (u32, u32, f64, f64)> + '_ {
    let k = cam.k;
    (0..height).flat_map(move |v| {
        (0..width).map(move |u| {
            let (x, y) = ((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
            let (xd, yd) = cam.distortion.apply(x, y);
            (u, v, k.fx * xd + k.cx, k.fy * yd + k.cy)
        })
    })
}

/// The undistorted image (the input when the camera has no distortion).
pub fn undistort_rgb(img: &RgbImage, cam: &CaptureCamera) -> RgbImage {
    if cam.distortion.is_zero() {
        return img.clone();
    }
    let (w, h) = img.dimensions();
    let mut out = RgbImage::new(w, h);
    for (u, v, su, sv) in source_positions(cam, w, h) {
        out.put_pixel(u, v, Rgb(bilinear(img, su, sv)));
    }
    out
}

/// The undistorted mask (nearest sample: masks stay binary).
pub fn undistort_mask(mask: &GrayImage, cam: &CaptureCamera) -> GrayImage {
    if cam.distortion.is_zero() {
        return mask.clone();
    }
    let (w, h) = mask.dimensions();
    let mut out = GrayImage::new(w, h);
    for (u, v, su, sv) in source_positions(cam, w, h) {
        let (x, y) = (su.round(), sv.round());
        if x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64 {
            out.put_pixel(u, v, Luma([mask.get_pixel(x as u32, y as u32)[0]]));
        }
    }
    out
}

fn bilinear(img: &RgbImage, x: f64, y: f64) -> [u8; 3] {
    let (w, h) = (img.width() as i64, img.height() as i64);
    if !(x > -1.0 && y > -1.0 && x < w as f64 && y < h as f64) {
        return [0; 3];
    }
    let (x0, y0) = (x.floor() as i64, y.floor() as i64);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let mut acc = [0.0f64; 3];
    for (dx, dy, wgt) in
        [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
    {
        let (px, py) = (x0 + dx, y0 + dy);
        if px >= 0 && py >= 0 && px < w && py < h {
            let p = img.get_pixel(px as u32, py as u32);
            for c in 0..3 {
                acc[c] += wgt * p[c] as f64;
            }
        }
    }
    acc.map(|a| a.round().clamp(0.0, 255.0) as u8)
}
