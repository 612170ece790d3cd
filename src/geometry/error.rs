//! The one error type of the geometry module. Every variant names the bad input.

use thiserror::Error;

/// Errors of `mfos::geometry`. Geometry functions never panic on user data;
/// they return one of these instead.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeometryError {
    #[error("intrinsics: not invertible or not finite (fx={fx}, fy={fy}, cx={cx}, cy={cy})")]
    InvalidIntrinsics { fx: f64, fy: f64, cx: f64, cy: f64 },
    #[error("pose: rotation or translation is not finite")]
    NonFinitePose,
    #[error("proxy box: centre must be finite and size finite and > 0, got centre {centre:?}, size {size:?}")]
    InvalidProxy { centre: [f64; 3], size: [f64; 3] },

    #[error("crop: side must be finite and > 0 and the corner finite, got x0={x0}, y0={y0}, side={side}")]
    InvalidCrop { x0: f64, y0: f64, side: f64 },
    #[error("crop: 2D box must be finite with w, h >= 0 and not both 0, got [x={x}, y={y}, w={w}, h={h}]")]
    InvalidBox { x: f64, y: f64, w: f64, h: f64 },
    #[error("crop: scale factor must be finite and > 0, got {0}")]
    InvalidScale(f64),
    #[error("crop: output size must be > 0, got {0}")]
    InvalidOutputSize(usize),
    #[error("crop: need at least one finite 2D point to build a box, got {0} points")]
    NoPoints(usize),
    #[error("crop: proxy corner {corner} is not in front of the camera (z={z}); cannot build a reference box")]
    CornerBehindCamera { corner: usize, z: f64 },

    #[error("raster: image size must be > 0, got {width}x{height}")]
    InvalidImageSize { width: usize, height: usize },
    #[error("raster: near plane must be finite and > 0, got {0}")]
    InvalidNear(f64),
    #[error("mesh: vertex {0} is not finite")]
    NonFiniteVertex(usize),
    #[error("mesh: triangle {triangle} references vertex {index}, but the mesh has {count} vertices")]
    BadTriangleIndex { triangle: usize, index: u32, count: usize },
    #[error("mesh: attribute data has {got} values, expected {expected} ({dim} per vertex x {vertices} vertices)")]
    BadAttributeLength { got: usize, expected: usize, dim: usize, vertices: usize },

    #[error("pnp: need at least 4 correspondences, got {0}")]
    TooFewPoints(usize),
    #[error("pnp: {object} object points but {image} image points")]
    LengthMismatch { object: usize, image: usize },
    #[error("pnp: {got} weights for {expected} correspondences")]
    WeightLengthMismatch { got: usize, expected: usize },
    #[error("pnp: {what} {index} is not finite")]
    NonFiniteInput { what: &'static str, index: usize },
    #[error("pnp: weight {index} must be finite and >= 0, got {value}")]
    BadWeight { index: usize, value: f64 },
    #[error("pnp: degenerate configuration: {0}")]
    Degenerate(&'static str),
    #[error("pnp: no solution with the object in front of the camera")]
    NoSolution,
    #[error("pnp ransac: invalid option {name} = {value}")]
    InvalidOption { name: &'static str, value: f64 },
    #[error("pnp ransac: no pose found with at least 4 inliers ({0} iterations)")]
    RansacFailed(usize),

    #[error("views: view {0} has no viewing direction (camera at the object centre, or non-finite pose)")]
    DegenerateView(usize),

    #[error("metrics: the model has no vertices")]
    EmptyModel,
    #[error("metrics: model vertex {0} is not finite")]
    NonFiniteModel(usize),
}

pub type Result<T> = std::result::Result<T, GeometryError>;

pub(crate) fn check_intrinsics(k: &crate::geometry::Intrinsics) -> Result<()> {
    if k.is_valid() {
        Ok(())
    } else {
        Err(GeometryError::InvalidIntrinsics { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy })
    }
}

pub(crate) fn check_pose(p: &crate::geometry::Pose) -> Result<()> {
    if p.r.is_finite() && p.t.is_finite() {
        Ok(())
    } else {
        Err(GeometryError::NonFinitePose)
    }
}

pub(crate) fn check_proxy(p: &crate::geometry::ProxyBox) -> Result<()> {
    let ok = p.centre.iter().all(|v| v.is_finite()) && p.size.iter().all(|v| v.is_finite() && *v > 0.0);
    if ok {
        Ok(())
    } else {
        Err(GeometryError::InvalidProxy { centre: p.centre, size: p.size })
    }
}
