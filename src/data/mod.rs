//! Data formats: the project's reference-set JSON, BOP datasets, synthetic scenes.
//!
//! Units are metres in memory; the BOP boundary converts from/to millimetres.

pub mod bop;
pub mod capture;
pub mod error;
mod json;
pub mod ply;
pub mod refset;
pub mod synth;

pub use bop::{
    BopCamera, BopDataset, BopWriter, ImageEntry, ModelInfo, ObjectAnnotation, Scene, SceneCamera, SceneWriter,
};
pub use error::{write_bytes as write_atomic, DataError, Result};
pub use ply::{PlyFormat, PlyMesh};
pub use refset::{RefSet, RefView};

use std::path::Path;

use image::RgbImage;

/// Most pixels an image file may hold (the header is read first; 100 Mpx is
/// 300 MB as RGB).
pub const MAX_IMAGE_PIXELS: u64 = 100_000_000;
/// Longest image side accepted.
pub const MAX_IMAGE_SIDE: u32 = 20_000;
/// Most memory the decoder may allocate for one image.
const MAX_DECODE_BYTES: u64 = 1 << 30;

/// Load an image file as 8-bit RGB (grey and RGBA are converted). The format
/// comes from the file's first bytes (the extension only when they say
/// nothing); the size in its header is checked against [`MAX_IMAGE_PIXELS`]
/// and [`MAX_IMAGE_SIDE`] before any pixel is decoded.
pub fn load_rgb(path: impl AsRef<Path>) -> Result<RgbImage> {
    Ok(load_image(path)?.to_rgb8())
}

/// [`load_rgb`]'s checked decoding, keeping the file's channels (an alpha
/// channel is a mask for the capture import).
pub fn load_image(path: impl AsRef<Path>) -> Result<image::DynamicImage> {
    let path = path.as_ref();
    let (width, height) = image_size(path)?;
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE || width as u64 * height as u64 > MAX_IMAGE_PIXELS {
        return Err(DataError::ImageTooLarge { path: path.to_path_buf(), width, height });
    }
    let mut r = open_image(path)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(width);
    limits.max_image_height = Some(height);
    limits.max_alloc = Some(MAX_DECODE_BYTES);
    r.limits(limits);
    r.decode().map_err(|e| image_error(path, e))
}

/// The size of an image file from its header (nothing decoded).
pub fn image_size(path: impl AsRef<Path>) -> Result<(u32, u32)> {
    let path = path.as_ref();
    open_image(path)?.into_dimensions().map_err(|e| image_error(path, e))
}

fn open_image(path: &Path) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>> {
    image::ImageReader::open(path).and_then(|r| r.with_guessed_format()).map_err(|e| DataError::io(path, e))
}

fn image_error(path: &Path, source: image::ImageError) -> DataError {
    match source {
        image::ImageError::IoError(e) => DataError::io(path, e),
        source => DataError::Image { path: path.to_path_buf(), source },
    }
}

/// Whether a path names an image file by its extension (jpg, jpeg, png, any case).
pub fn is_image_path(p: &Path) -> bool {
    let ext = p.extension().map(|x| x.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    matches!(ext.as_str(), "jpg" | "jpeg" | "png")
}

/// Save an RGB image; the format follows the extension (png, jpg).
pub fn save_rgb(img: &RgbImage, path: impl AsRef<Path>) -> Result<()> {
    save_image(img, path.as_ref())
}

/// Save a grey image (a mask); the format follows the extension.
pub fn save_gray(img: &image::GrayImage, path: impl AsRef<Path>) -> Result<()> {
    save_image(img, path.as_ref())
}

/// Creates the parent folder first.
fn save_image<P: image::PixelWithColorType>(img: &image::ImageBuffer<P, Vec<P::Subpixel>>, path: &Path) -> Result<()>
where
    [P::Subpixel]: image::EncodableLayout,
{
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    img.save(path).map_err(|source| DataError::Image { path: path.to_path_buf(), source })
}
