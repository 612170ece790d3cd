//! CPU geometry: cameras and crops, proxy pointmaps, view selection, PnP, metrics.
//! Nothing here knows about the GPU or the network.
//!
//! * [`camera`]: [`Intrinsics`], [`Pose`] (object-to-camera), [`ProxyBox`] (SPEC 2, 4).
//! * [`checks`]: raw K, R, box and size arrays checked before use (files, bindings).
//! * [`crop`]: square crops, the crop camera, `normalize_chw` (SPEC 2, 3).
//! * [`raster`]: a general triangle rasterizer (depth test, perspective-correct
//!   per-vertex attributes) (SPEC 4).
//! * [`pointmap`]: proxy pointmaps for the cuboid and the ellipsoid (SPEC 4).
//! * [`views`]: farthest-point sampling of viewing directions (SPEC 7).
//! * [`pnp`]: SQPnP, RANSAC, Levenberg-Marquardt (SPEC 6).
//! * [`metrics`]: ADD, ADD-S, Proj2D, rotation/translation errors, n cm - n deg (SPEC 8).
//!
//! Errors: one enum, [`GeometryError`]; nothing here panics on user data.

// `!(x > 0.0)` is used on purpose throughout: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
pub mod camera;
pub mod checks;
pub mod crop;
pub mod error;
pub mod metrics;
pub mod pnp;
pub mod pointmap;
pub mod raster;
pub mod views;

pub use camera::{Intrinsics, Pose, ProxyBox};
pub use crop::{
    crop_image, crop_with_intrinsics, normalize_chw, projected_proxy_rect, rect_iou, CropBox, DEFAULT_CROP_SCALE,
    IMAGENET_MEAN, IMAGENET_STD,
};
pub use error::GeometryError;
pub use metrics::{
    add, add_correct, add_s, cm_deg, model_diameter, proj2d, rotation_error, rotation_error_deg, translation_error,
    ModelIndex,
};
pub use pnp::{
    normalize_points, refine_lm, reprojection_errors, solve_pnp, solve_pnp_ransac, sqpnp, PnpResult, RansacOptions,
    SqpnpSolution,
};
pub use pointmap::{cuboid_mesh, ellipsoid_mesh, proxy_pointmap, Pointmap, ProxyKind};
pub use raster::{rasterize, Mesh, RasterOptions, RenderOutput};
pub use views::{farthest_point_sampling, select_views, viewing_direction, FpsStart};
