//! CPU geometry: cameras and crops, proxy pointmaps, view selection, PnP, metrics.
//! Nothing here knows about the GPU or the network.
pub mod camera;

pub use camera::{Intrinsics, Pose, ProxyBox};
