//! Pictures for humans: projected proxy boxes, coordinate and confidence maps,
//! and the composed "estimate" figure.
//!
//! Pixel `(u, v)` has its centre at integer coordinates (SPEC 2), so a
//! projected point `(u, v)` lights the pixels around `(round(u), round(v))`.
//! Nothing here panics on odd input: points behind the camera are clipped,
//! off-image lines are skipped, non-finite values are drawn black.

use glam::{DVec2, DVec3};
use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};

use thiserror::Error;

use crate::geometry::{Intrinsics, Pose, ProxyBox};

pub const GREEN: Rgb<u8> = Rgb([0, 230, 64]);
pub const RED: Rgb<u8> = Rgb([240, 40, 40]);
pub const BLUE: Rgb<u8> = Rgb([40, 120, 255]);
pub const YELLOW: Rgb<u8> = Rgb([255, 220, 0]);
/// Background between panels.
pub const PANEL_BG: Rgb<u8> = Rgb([24, 24, 24]);

/// Line width used for boxes, in pixels.
pub const BOX_LINE_WIDTH: f64 = 2.0;

/// Camera-frame depth below which a box edge is cut (metres).
const NEAR: f64 = 1e-4;

/// The 12 edges of a box as pairs of [`ProxyBox::corners`] indices
/// (corners differ in exactly one index bit).
pub const BOX_EDGES: [(usize, usize); 12] =
    [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)];

// ---------------------------------------------------------------- lines

/// Anti-aliased line of `width` pixels between two image points (round caps).
pub fn draw_line(img: &mut RgbImage, a: DVec2, b: DVec2, color: Rgb<u8>, width: f64) {
    let hw = (width.max(0.5)) / 2.0;
    let (w, h) = (img.width() as f64, img.height() as f64);
    let margin = hw + 2.0;
    let Some((a, b)) = clip_segment(a, b, -margin, -margin, w - 1.0 + margin, h - 1.0 + margin) else {
        return;
    };
    // Walk the major axis so every pixel is visited once.
    let steep = (b.y - a.y).abs() > (b.x - a.x).abs();
    let (sa, sb) = if steep { (DVec2::new(a.y, a.x), DVec2::new(b.y, b.x)) } else { (a, b) };
    let (sa, sb) = if sa.x <= sb.x { (sa, sb) } else { (sb, sa) };
    let (major_len, minor_len) = if steep { (h, w) } else { (w, h) };
    let slope: f64 = if sb.x > sa.x { (sb.y - sa.y) / (sb.x - sa.x) } else { 0.0 };
    let reach = hw * (1.0 + slope * slope).sqrt() + 1.5;
    let x0 = (sa.x - hw - 1.0).floor().max(0.0) as i64;
    let x1 = (sb.x + hw + 1.0).ceil().min(major_len - 1.0) as i64;
    for x in x0..=x1 {
        let yc = sa.y + ((x as f64).clamp(sa.x, sb.x) - sa.x) * slope;
        let y0 = (yc - reach).floor().max(0.0) as i64;
        let y1 = (yc + reach).ceil().min(minor_len - 1.0) as i64;
        for y in y0..=y1 {
            let p = DVec2::new(x as f64, y as f64);
            let cover = (hw + 0.5 - distance_to_segment(p, sa, sb)).clamp(0.0, 1.0);
            if cover > 0.0 {
                let (u, v) = if steep { (y, x) } else { (x, y) };
                blend(img, u as u32, v as u32, color, cover);
            }
        }
    }
}

fn distance_to_segment(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let ab = b - a;
    let len2 = ab.length_squared();
    let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (p - (a + ab * t)).length()
}

fn blend(img: &mut RgbImage, u: u32, v: u32, color: Rgb<u8>, alpha: f64) {
    if let Some(px) = img.get_pixel_mut_checked(u, v) {
        for c in 0..3 {
            let mixed = px.0[c] as f64 * (1.0 - alpha) + color.0[c] as f64 * alpha;
            px.0[c] = mixed.round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Liang-Barsky: the part of segment `a b` inside the rectangle, if any.
fn clip_segment(a: DVec2, b: DVec2, xmin: f64, ymin: f64, xmax: f64, ymax: f64) -> Option<(DVec2, DVec2)> {
    if !(a.is_finite() && b.is_finite()) {
        return None;
    }
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-d.x, a.x - xmin), (d.x, xmax - a.x), (-d.y, a.y - ymin), (d.y, ymax - a.y)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1).then(|| (a + d * t0, a + d * t1))
}

/// A camera-frame segment, cut at the near plane, projected and drawn.
pub fn draw_segment_3d(img: &mut RgbImage, k: &Intrinsics, p: DVec3, q: DVec3, color: Rgb<u8>, width: f64) {
    let Some((p, q)) = clip_near(p, q) else { return };
    if let (Some(a), Some(b)) = (k.project(p), k.project(q)) {
        draw_line(img, DVec2::new(a.0, a.1), DVec2::new(b.0, b.1), color, width);
    }
}

fn clip_near(p: DVec3, q: DVec3) -> Option<(DVec3, DVec3)> {
    if !(p.is_finite() && q.is_finite()) || (p.z < NEAR && q.z < NEAR) {
        return None;
    }
    let cut =
        |inside: DVec3, outside: DVec3| inside + (outside - inside) * ((NEAR - inside.z) / (outside.z - inside.z));
    Some(match (p.z >= NEAR, q.z >= NEAR) {
        (true, true) => (p, q),
        (true, false) => (p, cut(p, q)),
        _ => (cut(q, p), q),
    })
}

/// The 12 edges of `proxy` seen by camera `k` at `pose`, [`BOX_LINE_WIDTH`] wide.
pub fn draw_box(img: &mut RgbImage, k: &Intrinsics, pose: &Pose, proxy: &ProxyBox, color: Rgb<u8>) {
    draw_box_width(img, k, pose, proxy, color, BOX_LINE_WIDTH);
}

pub fn draw_box_width(img: &mut RgbImage, k: &Intrinsics, pose: &Pose, proxy: &ProxyBox, color: Rgb<u8>, width: f64) {
    let cam = proxy.corners().map(|c| pose.apply(c));
    for (i, j) in BOX_EDGES {
        draw_segment_3d(img, k, cam[i], cam[j], color, width);
    }
}

/// What a picture cannot be drawn from.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum VizError {
    /// A map whose length does not match its width and height.
    #[error("{what}: {got} values, expected {want}")]
    Length { what: String, got: usize, want: usize },
}

// ---------------------------------------------------------------- maps

fn check_len(what: &str, got: usize, want: usize) -> Result<(), VizError> {
    if got == want {
        Ok(())
    } else {
        Err(VizError::Length { what: what.to_string(), got, want })
    }
}

/// Colour a channel-major `[3, H, W]` map of normalized coordinates in
/// `[-1, 1]` (x -> red, y -> green, z -> blue); black where `valid` is false
/// or a value is not finite.
pub fn coords_to_rgb(
    coords: &[f32],
    width: usize,
    height: usize,
    valid: Option<&[bool]>,
) -> Result<RgbImage, VizError> {
    let n = width * height;
    check_len("coordinate map", coords.len(), 3 * n)?;
    if let Some(m) = valid {
        check_len("coordinate mask", m.len(), n)?;
    }
    let mut img = RgbImage::new(width as u32, height as u32);
    for (p, px) in img.pixels_mut().enumerate() {
        let c = [coords[p], coords[n + p], coords[2 * n + p]];
        if valid.is_some_and(|m| !m[p]) || c.iter().any(|x| !x.is_finite()) {
            continue;
        }
        *px = Rgb(c.map(|x| (((x + 1.0) * 0.5).clamp(0.0, 1.0) * 255.0).round() as u8));
    }
    Ok(img)
}

/// `conf >= threshold` per pixel (NaN counts as below).
pub fn confidence_mask(conf: &[f32], threshold: f32) -> Vec<bool> {
    conf.iter().map(|&c| c >= threshold).collect()
}

/// Colour range of a confidence panel: 0 up to the largest finite value, at
/// least `tau_min + 1` so a flat map does not look confident.
pub fn confidence_range(conf: &[f32], tau_min: f32) -> (f32, f32) {
    let hi = conf.iter().copied().filter(|c| c.is_finite()).fold(tau_min + 1.0, f32::max);
    (0.0, hi)
}

/// Heat map of an `[H, W]` map with viridis, `lo` -> dark, `hi` -> bright;
/// non-finite values are black.
pub fn confidence_to_rgb(conf: &[f32], width: usize, height: usize, lo: f32, hi: f32) -> Result<RgbImage, VizError> {
    check_len("confidence map", conf.len(), width * height)?;
    let span = if hi > lo { (hi - lo) as f64 } else { 1.0 };
    let mut img = RgbImage::new(width as u32, height as u32);
    for (px, &c) in img.pixels_mut().zip(conf) {
        if c.is_finite() {
            *px = viridis((c - lo) as f64 / span);
        }
    }
    Ok(img)
}

/// Viridis sampled at nine evenly spaced points, linearly interpolated:
/// perceptually ordered dark blue -> green -> yellow, readable in grey.
const VIRIDIS: [[u8; 3]; 9] = [
    [68, 1, 84],
    [72, 36, 117],
    [59, 82, 139],
    [44, 114, 142],
    [33, 145, 140],
    [34, 168, 132],
    [94, 201, 98],
    [173, 220, 48],
    [253, 231, 37],
];

/// The viridis colour at `t` (clamped to `[0, 1]`; NaN gives the low end).
pub fn viridis(t: f64) -> Rgb<u8> {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    Rgb([0, 1, 2].map(|c| (a[c] as f64 + (b[c] as f64 - a[c] as f64) * f).round() as u8))
}

// ---------------------------------------------------------------- layout

/// Scale to `height` keeping the aspect ratio; small maps are enlarged with
/// nearest neighbour so that network pixels stay visible as blocks.
pub fn resize_to_height(img: &RgbImage, height: u32) -> RgbImage {
    if img.height() == height || img.width() == 0 || img.height() == 0 {
        return img.clone();
    }
    let width = ((img.width() as f64 * height as f64 / img.height() as f64).round() as u32).max(1);
    let filter = if height > img.height() { FilterType::Nearest } else { FilterType::Triangle };
    imageops::resize(img, width, height.max(1), filter)
}

/// Panels side by side, top-aligned, `gap` pixels apart on [`PANEL_BG`].
pub fn hstack(panels: &[RgbImage], gap: u32) -> RgbImage {
    let h = panels.iter().map(|p| p.height()).max().unwrap_or(0);
    let w = panels.iter().map(|p| p.width()).sum::<u32>() + gap * panels.len().saturating_sub(1) as u32;
    let mut out = RgbImage::from_pixel(w.max(1), h.max(1), PANEL_BG);
    let mut x = 0;
    for p in panels {
        imageops::replace(&mut out, p, x as i64, 0);
        x += p.width() + gap;
    }
    out
}

/// Panels one above the other, left-aligned, `gap` pixels apart.
pub fn vstack(panels: &[RgbImage], gap: u32) -> RgbImage {
    let w = panels.iter().map(|p| p.width()).max().unwrap_or(0);
    let h = panels.iter().map(|p| p.height()).sum::<u32>() + gap * panels.len().saturating_sub(1) as u32;
    let mut out = RgbImage::from_pixel(w.max(1), h.max(1), PANEL_BG);
    let mut y = 0;
    for p in panels {
        imageops::replace(&mut out, p, 0, y as i64);
        y += p.height() + gap;
    }
    out
}

/// Thumbnails of side `side` in rows of at most `max_width` pixels.
pub fn thumbnail_strip(thumbs: &[RgbImage], side: u32, max_width: u32, gap: u32) -> RgbImage {
    let side = side.max(1);
    let per_row = (((max_width + gap) / (side + gap)).max(1)) as usize;
    let rows: Vec<RgbImage> = thumbs
        .chunks(per_row)
        .map(|row| {
            let cells: Vec<RgbImage> = row.iter().map(|t| square_thumb(t, side)).collect();
            hstack(&cells, gap)
        })
        .collect();
    vstack(&rows, gap)
}

fn square_thumb(img: &RgbImage, side: u32) -> RgbImage {
    if img.width() == 0 || img.height() == 0 {
        return RgbImage::from_pixel(side, side, PANEL_BG);
    }
    imageops::resize(img, side, side, FilterType::Triangle)
}

/// A reference crop, its crop camera and pose, for the thumbnail strip.
#[derive(Clone, Copy, Debug)]
pub struct RefThumb<'a> {
    pub image: &'a RgbImage,
    pub k: Intrinsics,
    pub pose: Pose,
}

/// A row-major map of `width x height` pixels (`channels` planes, channel-major).
#[derive(Clone, Copy, Debug)]
pub struct MapView<'a> {
    pub data: &'a [f32],
    pub width: usize,
    pub height: usize,
}

/// Everything the estimate figure shows.
#[derive(Clone, Debug)]
pub struct EstimateParts<'a> {
    pub query: &'a RgbImage,
    /// Full-image intrinsics of the query.
    pub k: Intrinsics,
    pub proxy: ProxyBox,
    /// The estimate, drawn in [`GREEN`].
    pub pred: Option<Pose>,
    /// Ground truth, drawn first (underneath) in `gt_color`.
    pub gt: Option<Pose>,
    pub gt_color: Rgb<u8>,
    /// Predicted coordinates `[3, N, N]` in `[-1, 1]`.
    pub coords: Option<MapView<'a>>,
    /// Predicted confidence `[N, N]`.
    pub conf: Option<MapView<'a>>,
    /// Pixels with confidence below this are black in the coordinate panel.
    pub conf_threshold: f32,
    /// Colour range of the confidence panel.
    pub conf_range: (f32, f32),
    pub refs: Vec<RefThumb<'a>>,
}

impl<'a> EstimateParts<'a> {
    pub fn new(query: &'a RgbImage, k: Intrinsics, proxy: ProxyBox) -> Self {
        Self {
            query,
            k,
            proxy,
            pred: None,
            gt: None,
            gt_color: BLUE,
            coords: None,
            conf: None,
            conf_threshold: f32::NEG_INFINITY,
            conf_range: (0.0, 1.0),
            refs: Vec::new(),
        }
    }
}

/// Gap between panels, pixels.
pub const PANEL_GAP: u32 = 4;

/// (query with boxes) | coordinates | confidence, then a strip of reference
/// crops with their proxy boxes. Map panels are scaled to the query's height;
/// thumbnails are a quarter of it (at least 32 px), wrapped to the row width.
pub fn estimate_figure(parts: &EstimateParts<'_>) -> Result<RgbImage, VizError> {
    let mut query = parts.query.clone();
    if let Some(gt) = &parts.gt {
        draw_box(&mut query, &parts.k, gt, &parts.proxy, parts.gt_color);
    }
    if let Some(pred) = &parts.pred {
        draw_box(&mut query, &parts.k, pred, &parts.proxy, GREEN);
    }
    let h = query.height();
    let mut panels = vec![query];
    if let Some(c) = &parts.coords {
        let valid = match &parts.conf {
            Some(conf) if conf.width == c.width && conf.height == c.height => {
                check_len("confidence map", conf.data.len(), conf.width * conf.height)?;
                Some(confidence_mask(conf.data, parts.conf_threshold))
            }
            _ => None,
        };
        panels.push(resize_to_height(&coords_to_rgb(c.data, c.width, c.height, valid.as_deref())?, h));
    }
    if let Some(c) = &parts.conf {
        let (lo, hi) = parts.conf_range;
        panels.push(resize_to_height(&confidence_to_rgb(c.data, c.width, c.height, lo, hi)?, h));
    }
    let top = hstack(&panels, PANEL_GAP);
    if parts.refs.is_empty() {
        return Ok(top);
    }
    let thumbs: Vec<RgbImage> = parts
        .refs
        .iter()
        .map(|r| {
            let mut t = r.image.clone();
            draw_box(&mut t, &r.k, &r.pose, &parts.proxy, YELLOW);
            t
        })
        .collect();
    let strip = thumbnail_strip(&thumbs, (h / 4).max(32), top.width(), PANEL_GAP);
    Ok(vstack(&[top, strip], PANEL_GAP))
}
