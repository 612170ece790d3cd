//! Sparse points for a capture that has none (a NeRF `transforms.json`
//! without masks): corners of one frame matched along their epipolar
//! segment in a neighbouring frame by normalized cross-correlation,
//! triangulated with the known poses, and kept only when a third frame's
//! patch agrees. The box is then found from these points as from COLMAP's
//! ([`super::object_box::from_points`]).
//!
//! Images are worked on in grey at most [`SIDE`] pixels on the long side.

use glam::DVec3;
use image::GrayImage;

use crate::data::capture::CaptureCamera;
use crate::geometry::Pose;

/// Longest image side used for matching.
pub const SIDE: u32 = 320;
/// Patch half-size (7 x 7 patches).
const R: i64 = 3;
/// Corners per frame.
const CORNERS: usize = 250;

/// One frame for triangulation: grey image, its pinhole camera, its pose.
pub struct GreyFrame {
    pub img: GrayImage,
    pub camera: CaptureCamera,
    pub pose: Pose,
}

impl GreyFrame {
    /// The grey copy of an (undistorted) image, at most [`SIDE`] pixels on
    /// its long side, with the camera for that size.
    pub fn new(img: &image::RgbImage, camera: &CaptureCamera, pose: Pose) -> GreyFrame {
        let (w, h) = img.dimensions();
        let s = (SIDE as f64 / w.max(h) as f64).min(1.0);
        let (nw, nh) = (((w as f64 * s).round() as u32).max(1), ((h as f64 * s).round() as u32).max(1));
        let img =
            image::imageops::resize(&image::imageops::grayscale(img), nw, nh, image::imageops::FilterType::Triangle);
        GreyFrame { img, camera: camera.resized(nw, nh), pose }
    }

    fn centre(&self) -> DVec3 {
        self.pose.camera_centre_in_object()
    }

    fn at(&self, x: f64, y: f64) -> Option<f64> {
        let (w, h) = (self.img.width() as i64, self.img.height() as i64);
        let (x0, y0) = (x.floor() as i64, y.floor() as i64);
        if x0 < 0 || y0 < 0 || x0 + 1 >= w || y0 + 1 >= h {
            return None;
        }
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let p = |a: i64, b: i64| self.img.get_pixel(a as u32, b as u32)[0] as f64;
        Some(
            p(x0, y0) * (1.0 - fx) * (1.0 - fy)
                + p(x0 + 1, y0) * fx * (1.0 - fy)
                + p(x0, y0 + 1) * (1.0 - fx) * fy
                + p(x0 + 1, y0 + 1) * fx * fy,
        )
    }

    /// The zero-mean, unit-norm 7 x 7 patch around `(x, y)`; `None` near the
    /// border or on a flat patch.
    fn patch(&self, x: f64, y: f64) -> Option<[f64; 49]> {
        let mut v = [0.0; 49];
        let mut i = 0;
        for dy in -R..=R {
            for dx in -R..=R {
                v[i] = self.at(x + dx as f64, y + dy as f64)?;
                i += 1;
            }
        }
        let mean = v.iter().sum::<f64>() / 49.0;
        let norm = v.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>().sqrt();
        if norm < 20.0 {
            return None;
        }
        Some(v.map(|a| (a - mean) / norm))
    }
}

fn ncc(a: &[f64; 49], b: &[f64; 49]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Shi-Tomasi corners (smaller eigenvalue of the 5 x 5 structure tensor),
/// 7 x 7 non-maximum suppression, the strongest [`CORNERS`].
pub fn corners(img: &GrayImage) -> Vec<(f64, f64)> {
    let (w, h) = (img.width() as i64, img.height() as i64);
    if w < 16 || h < 16 {
        return Vec::new();
    }
    let g = |x: i64, y: i64| img.get_pixel(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32)[0] as f64;
    let mut score = vec![0.0f64; (w * h) as usize];
    for y in 4..h - 4 {
        for x in 4..w - 4 {
            let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let (px, py) = (x + dx, y + dy);
                    let ix = (g(px + 1, py) - g(px - 1, py)) / 2.0;
                    let iy = (g(px, py + 1) - g(px, py - 1)) / 2.0;
                    sxx += ix * ix;
                    syy += iy * iy;
                    sxy += ix * iy;
                }
            }
            let tr = sxx + syy;
            let det = sxx * syy - sxy * sxy;
            score[(y * w + x) as usize] = tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt();
        }
    }
    let max = score.iter().copied().fold(0.0, f64::max);
    let mut out = Vec::new();
    for y in 4..h - 4 {
        for x in 4..w - 4 {
            let s = score[(y * w + x) as usize];
            if s < 0.01 * max || s <= 0.0 {
                continue;
            }
            let is_max = (-3..=3).all(|dy| {
                (-3..=3).all(|dx| {
                    let (qx, qy) = (x + dx, y + dy);
                    qx < 0 || qy < 0 || qx >= w || qy >= h || score[(qy * w + qx) as usize] <= s
                })
            });
            if is_max {
                out.push((s, x as f64, y as f64));
            }
        }
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    out.truncate(CORNERS);
    out.into_iter().map(|(_, x, y)| (x, y)).collect()
}

fn angle(a: DVec3, b: DVec3) -> f64 {
    a.normalize().dot(b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Triangulated points around `look_at` (within `half` of it, in every
/// axis). `frames` are in capture order; at most `max_frames` of them (spread
/// evenly) start matches.
pub fn triangulate(frames: &[GreyFrame], look_at: DVec3, half: f64, max_frames: usize) -> Vec<DVec3> {
    let dirs: Vec<DVec3> = frames.iter().map(|f| f.centre() - look_at).collect();
    let step = frames.len().div_ceil(max_frames.max(1)).max(1);
    let mut points = Vec::new();
    for i in (0..frames.len()).step_by(step) {
        // Two partners 4-25 deg away (the closest), one to match, one to check.
        let mut near: Vec<(f64, usize)> = (0..frames.len())
            .filter(|&j| j != i)
            .map(|j| (angle(dirs[i], dirs[j]), j))
            .filter(|(a, _)| (4.0..=25.0).contains(a))
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        if near.len() < 2 {
            continue;
        }
        let (fi, fj) = (&frames[i], &frames[near[0].1]);
        let fk = &frames[near[1].1];
        let inv = fi.pose.inverse();
        let d0 = dirs[i].length();
        for (x, y) in corners(&fi.img) {
            let Some(pi) = fi.patch(x, y) else { continue };
            let k = fi.camera.k;
            let ray = inv.r * DVec3::new((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0).normalize();
            let c = fi.centre();
            // The ray's stretch inside the region around the look-at point.
            let (lo, hi) = ((d0 - 1.8 * half).max(0.05 * d0), d0 + 1.8 * half);
            let project = |f: &GreyFrame, d: f64| f.camera.project(&f.pose, c + ray * d);
            let (Some(a), Some(b)) = (project(fj, lo), project(fj, hi)) else { continue };
            let len = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
            let n = (len.ceil() as usize).clamp(2, 2000);
            let mut scores: Vec<(f64, f64)> = Vec::with_capacity(n);
            for s in 0..n {
                // Sample uniformly in the image: depth by inverse interpolation.
                let t = s as f64 / (n - 1) as f64;
                let inv_d = (1.0 / lo) * (1.0 - t) + (1.0 / hi) * t;
                let d = 1.0 / inv_d;
                let score = project(fj, d).and_then(|(u, v)| fj.patch(u, v)).map_or(-1.0, |pj| ncc(&pi, &pj));
                scores.push((score, d));
            }
            let best = scores.iter().enumerate().max_by(|a, b| a.1 .0.total_cmp(&b.1 .0)).map(|(s, v)| (s, *v));
            let Some((at, (score, d))) = best else { continue };
            if score < 0.85 {
                continue;
            }
            // Unique: nothing as good more than 3 samples away.
            let second =
                scores.iter().enumerate().filter(|(s, _)| s.abs_diff(at) > 3).map(|(_, v)| v.0).fold(-1.0, f64::max);
            if second > score - 0.1 {
                continue;
            }
            let p = c + ray * d;
            if (p - look_at).abs().max_element() > half {
                continue;
            }
            // A third view must agree.
            let agree =
                fk.camera.project(&fk.pose, p).and_then(|(u, v)| fk.patch(u, v)).is_some_and(|pk| ncc(&pi, &pk) > 0.7);
            if agree {
                points.push(p);
            }
        }
    }
    points
}
