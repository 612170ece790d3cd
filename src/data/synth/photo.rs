//! The photo style's real photographs (textures and backgrounds) and its
//! camera defects (blur, noise, JPEG).

use super::*;

/// The real photographs the [`SynthStyle::Photo`] style draws from.
#[derive(Clone, PartialEq)]
pub struct PhotoAssets {
    pub textures: Vec<RgbImage>,
    pub backgrounds: Vec<RgbImage>,
    /// Scanned objects for [`SynthStyle::Scan`] (empty unless loaded).
    pub scans: Vec<ScanMesh>,
    /// HDR environments for [`SynthConfig::hdri`] (empty unless loaded).
    pub envs: Vec<EnvMap>,
}

impl std::fmt::Debug for PhotoAssets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "PhotoAssets {{ {} textures, {} backgrounds, {} scans, {} environments }}",
            self.textures.len(),
            self.backgrounds.len(),
            self.scans.len(),
            self.envs.len()
        )
    }
}

impl PhotoAssets {
    /// Every jpg/png under the texture folders and the background folders
    /// (recursively, in name order). Textures are cut to at most 256 px
    /// squares, backgrounds kept whole.
    pub fn from_dirs(textures: &[PathBuf], backgrounds: &[PathBuf]) -> Result<PhotoAssets> {
        let list = |dirs: &[PathBuf]| -> Result<Vec<PathBuf>> {
            let mut out = Vec::new();
            for d in dirs {
                collect_images(d, &mut out)?;
            }
            out.sort();
            Ok(out)
        };
        let mut tex = Vec::new();
        for p in list(textures)? {
            let img = crate::data::load_rgb(&p)?;
            let side = img.width().min(img.height());
            let sq = image::imageops::crop_imm(&img, (img.width() - side) / 2, (img.height() - side) / 2, side, side)
                .to_image();
            tex.push(if side > 256 {
                image::imageops::resize(&sq, 256, 256, image::imageops::FilterType::Triangle)
            } else {
                sq
            });
        }
        let bgs = list(backgrounds)?.iter().map(crate::data::load_rgb).collect::<Result<Vec<_>>>()?;
        if tex.is_empty() || bgs.is_empty() {
            return Err(DataError::invalid(
                "photo assets",
                format!("{} textures and {} backgrounds found: the photo style needs both", tex.len(), bgs.len()),
            ));
        }
        Ok(PhotoAssets { textures: tex, backgrounds: bgs, scans: Vec::new(), envs: Vec::new() })
    }

    /// The shared data folder's layout: textures from `textures/dtd`,
    /// `textures/polyhaven` and the YCB scans' photo textures
    /// (`objects/ycb`), backgrounds from `backgrounds/bsds500`, the YCB
    /// scans themselves (`objects/ycb/*.obj`) for [`SynthStyle::Scan`], and
    /// the HDR environments of `backgrounds/hdri` (if present) for
    /// [`SynthConfig::hdri`].
    pub fn from_shared(root: &Path) -> Result<PhotoAssets> {
        let t = ["textures/dtd", "textures/polyhaven", "objects/ycb"].map(|d| root.join(d));
        let mut a = Self::from_dirs(&t, &[root.join("backgrounds/bsds500")])?;
        a.scans = load_scans(&root.join("objects/ycb"))?;
        a.envs = load_envs(&root.join("backgrounds/hdri"))?;
        Ok(a)
    }
}

pub(super) fn collect_images(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    for e in rd {
        let p = e.map_err(|e| DataError::io(dir, e))?.path();
        if p.is_dir() {
            collect_images(&p, out)?;
        } else if crate::data::is_image_path(&p) {
            out.push(p);
        }
    }
    Ok(())
}

/// A [`SynthStyle::Photo`] background: a random crop (40-100 % of the short
/// side, any position, mirrored half the time) of a real photo, resized.
pub(super) fn photo_background(rng: &mut ChaCha8Rng, a: &PhotoAssets, w: u32, h: u32) -> RgbImage {
    let src = &a.backgrounds[rng.random_range(0..a.backgrounds.len())];
    let side = (src.width().min(src.height()) as f64 * rng.random_range(0.4..1.0)).max(8.0) as u32;
    let (cw, ch) = if w >= h { (side, (side * h / w).max(1)) } else { ((side * w / h).max(1), side) };
    let x0 = rng.random_range(0..=src.width().saturating_sub(cw));
    let y0 = rng.random_range(0..=src.height().saturating_sub(ch));
    let crop = image::imageops::crop_imm(src, x0, y0, cw.min(src.width()), ch.min(src.height())).to_image();
    let mut out = image::imageops::resize(&crop, w, h, image::imageops::FilterType::Triangle);
    if rng.random_bool(0.5) {
        image::imageops::flip_horizontal_in_place(&mut out);
    }
    out
}

/// A phone camera's defects over the whole image: defocus blur (30 %),
/// sensor noise (sigma 0-6 levels) and a JPEG round trip (50 %, quality 55-95).
pub(super) fn camera_defects(img: &mut RgbImage, rng: &mut ChaCha8Rng) {
    if rng.random_bool(0.3) {
        *img = image::imageops::blur(img, rng.random_range(0.4..1.2) as f32);
    }
    let sigma = rng.random_range(0.0..6.0);
    if sigma > 0.5 {
        for p in img.pixels_mut() {
            for c in p.0.iter_mut() {
                // Sum of uniforms ~ Gaussian (Irwin-Hall), cheap and seeded.
                let g: f64 = (0..4).map(|_| rng.random_range(-1.0..1.0)).sum::<f64>() * 0.866;
                *c = (*c as f64 + g * sigma).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    if rng.random_bool(0.5) {
        let q = rng.random_range(55..=95u8);
        let mut buf = Vec::new();
        let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, q);
        if img.write_with_encoder(enc).is_ok() {
            if let Ok(dec) = image::load_from_memory_with_format(&buf, image::ImageFormat::Jpeg) {
                *img = dec.to_rgb8();
            }
        }
    }
}
