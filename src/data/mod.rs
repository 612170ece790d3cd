//! Data formats: the project's reference-set JSON, BOP datasets, synthetic scenes.
//!
//! Units are metres in memory; the BOP boundary converts from/to millimetres.

pub mod bop;
pub mod error;
mod json;
pub mod ply;
pub mod refset;
pub mod synth;

pub use bop::{
    BopCamera, BopDataset, BopWriter, ImageEntry, ModelInfo, ObjectAnnotation, Scene, SceneCamera, SceneWriter,
};
pub use error::{DataError, Result};
pub use ply::{PlyFormat, PlyMesh};
pub use refset::{RefSet, RefView};

use std::path::Path;

use image::RgbImage;

/// Load an image file as 8-bit RGB (grey and RGBA are converted).
pub fn load_rgb(path: impl AsRef<Path>) -> Result<RgbImage> {
    let path = path.as_ref();
    let img = image::open(path).map_err(|source| match source {
        image::ImageError::IoError(e) => DataError::io(path, e),
        source => DataError::Image { path: path.to_path_buf(), source },
    })?;
    Ok(img.to_rgb8())
}

/// Save an RGB image; the format follows the extension (png, jpg).
pub fn save_rgb(img: &RgbImage, path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    img.save(path).map_err(|source| DataError::Image { path: path.to_path_buf(), source })
}
