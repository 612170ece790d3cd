//! Pinhole intrinsics and object-to-camera poses (SPEC 2).
//!
//! Conventions: OpenCV camera (x right, y down, z forward), pixel centres at
//! integer coordinates, `X_cam = R X_obj + t`, metres.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics without distortion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { fx, fy, cx, cy }
    }

    /// From a row-major 3x3 matrix `[fx, 0, cx, 0, fy, cy, 0, 0, 1]` (skew ignored).
    pub fn from_row_major(k: &[f64; 9]) -> Self {
        Self { fx: k[0], fy: k[4], cx: k[2], cy: k[5] }
    }

    pub fn to_row_major(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// Project a camera-frame point; `None` when it is not in front of the camera.
    pub fn project(&self, p: DVec3) -> Option<(f64, f64)> {
        if p.z <= 0.0 {
            return None;
        }
        Some((self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Whether the matrix can be inverted (non-zero, finite focal lengths).
    pub fn is_valid(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy].iter().all(|v| v.is_finite())
            && self.fx.abs() > 1e-12
            && self.fy.abs() > 1e-12
    }
}

/// Object-to-camera rigid transform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub r: DMat3,
    pub t: DVec3,
}

impl Pose {
    pub const IDENTITY: Pose = Pose { r: DMat3::IDENTITY, t: DVec3::ZERO };

    pub fn new(r: DMat3, t: DVec3) -> Self {
        Self { r, t }
    }

    /// From a row-major rotation (as stored in BOP / our JSON) and a translation.
    pub fn from_row_major(r: &[f64; 9], t: [f64; 3]) -> Self {
        // glam is column-major: transpose the row-major array.
        let m = DMat3::from_cols_array(r).transpose();
        Self { r: m, t: DVec3::from_array(t) }
    }

    pub fn r_row_major(&self) -> [f64; 9] {
        self.r.transpose().to_cols_array()
    }

    /// Object point to camera frame.
    pub fn apply(&self, x: DVec3) -> DVec3 {
        self.r * x + self.t
    }

    /// Camera centre in the object frame (`-R^T t`).
    pub fn camera_centre_in_object(&self) -> DVec3 {
        -(self.r.transpose() * self.t)
    }

    pub fn inverse(&self) -> Pose {
        let rt = self.r.transpose();
        Pose { r: rt, t: -(rt * self.t) }
    }
}

/// The proxy box: centre and full size along the object axes (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProxyBox {
    pub centre: [f64; 3],
    pub size: [f64; 3],
}

impl ProxyBox {
    /// Normalized reference coordinates `n = (X - c) / (s/2)` (SPEC 4).
    pub fn normalize(&self, x: DVec3) -> DVec3 {
        (x - DVec3::from_array(self.centre)) / (DVec3::from_array(self.size) * 0.5)
    }

    /// Inverse of [`ProxyBox::normalize`]: `X = c + n * s/2`.
    pub fn denormalize(&self, n: DVec3) -> DVec3 {
        DVec3::from_array(self.centre) + n * (DVec3::from_array(self.size) * 0.5)
    }

    /// The 8 corners in the object frame, index bits (x, y, z) = (i&1, i&2, i&4).
    pub fn corners(&self) -> [DVec3; 8] {
        let mut out = [DVec3::ZERO; 8];
        for (i, c) in out.iter_mut().enumerate() {
            let n = DVec3::new(
                if i & 1 != 0 { 1.0 } else { -1.0 },
                if i & 2 != 0 { 1.0 } else { -1.0 },
                if i & 4 != 0 { 1.0 } else { -1.0 },
            );
            *c = self.denormalize(n);
        }
        out
    }
}
