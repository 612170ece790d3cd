//! Proxy pointmaps (SPEC 4): per pixel, the normalized object coordinates
//! `n = (X - c) / (s/2)` of the front-most intersection of the pixel-centre
//! ray with the proxy surface; `(0, 0, 0)` where the ray misses.
//!
//! Both kinds are rendered with the triangle rasterizer of [`super::raster`]:
//!
//! * `Cuboid`: the box as 12 triangles carrying `n` as a per-vertex attribute.
//!   `n` is affine on each face, so perspective-correct interpolation is exact
//!   (up to `f64` rounding) and equals a ray cast at every pixel centre.
//! * `Ellipsoid` (`|n| = 1`): a tessellated polytope that *circumscribes* the
//!   ellipsoid is rasterized to find candidate pixels (its silhouette contains
//!   the ellipsoid's), then each candidate is resolved by the **exact analytic
//!   ray-ellipsoid intersection** (the smaller root of a quadratic, in
//!   normalized coordinates). Coordinates, depth and the silhouette are
//!   therefore those of the true ellipsoid, not of the tessellation; pixels
//!   covered by the polytope but missed by the ellipsoid are invalid.
//!
//! Depth is the camera-frame `z` of the intersection (metres), 0 where invalid.
//! Intersections closer than the near plane (`1e-4` m) are ignored.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::camera::{Intrinsics, Pose, ProxyBox};
use super::error::{check_intrinsics, check_pose, check_proxy, GeometryError, Result};
use super::raster::{rasterize, Mesh, RasterOptions};

/// The proxy shape (SPEC 4).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProxyKind {
    /// The box surface (default).
    #[default]
    Cuboid,
    /// The ellipsoid inscribed in the box, `|n| = 1`.
    Ellipsoid,
}

/// A rendered proxy pointmap, `N x N`.
#[derive(Clone, Debug, PartialEq)]
pub struct Pointmap {
    pub size: usize,
    /// Normalized coordinates, channel-major `[3, N, N]`; 0 where invalid.
    pub coords: Vec<f32>,
    /// Validity mask `[N, N]` (row-major).
    pub mask: Vec<bool>,
    /// Camera-frame depth `z` (metres) `[N, N]`; 0 where invalid.
    pub depth: Vec<f32>,
}

impl Pointmap {
    /// Normalized coordinates at pixel `(u, v)`.
    pub fn at(&self, u: usize, v: usize) -> [f32; 3] {
        let np = self.size * self.size;
        let p = v * self.size + u;
        [self.coords[p], self.coords[np + p], self.coords[2 * np + p]]
    }
    pub fn valid(&self, u: usize, v: usize) -> bool {
        self.mask[v * self.size + u]
    }
    pub fn valid_count(&self) -> usize {
        self.mask.iter().filter(|m| **m).count()
    }
}

const NEAR: f64 = 1e-4;

/// The box as 12 outward-facing triangles (counter-clockwise seen from
/// outside); the per-vertex attribute (dim 3) is the normalized coordinate `n`.
pub fn cuboid_mesh(proxy: &ProxyBox) -> Result<Mesh> {
    check_proxy(proxy)?;
    let corners = proxy.corners(); // bits (x, y, z) = (i&1, i&2, i&4)
    let mut attrs = Vec::with_capacity(24);
    for i in 0..8 {
        for bit in [1, 2, 4] {
            attrs.push(if i & bit != 0 { 1.0f32 } else { -1.0 });
        }
    }
    // Faces as quads (a, b, c, d) counter-clockwise seen from outside.
    let quads: [[u32; 4]; 6] = [
        [0, 4, 6, 2], // -x
        [1, 3, 7, 5], // +x
        [0, 1, 5, 4], // -y
        [2, 6, 7, 3], // +y
        [0, 2, 3, 1], // -z
        [4, 5, 7, 6], // +z
    ];
    let mut tris = Vec::with_capacity(12);
    for q in quads {
        tris.push([q[0], q[1], q[2]]);
        tris.push([q[0], q[2], q[3]]);
    }
    Mesh::new(corners.to_vec(), tris)?.with_attributes(3, attrs)
}

/// A UV-sphere tessellation of the ellipsoid inscribed in the proxy box,
/// scaled so that the polytope circumscribes the ellipsoid (every face plane
/// is at normalized distance >= 1 from the centre). Per-vertex attribute:
/// the vertex's normalized coordinate (dim 3, `|n| >= 1`).
pub fn ellipsoid_mesh(proxy: &ProxyBox, rings: usize, segments: usize) -> Result<Mesh> {
    check_proxy(proxy)?;
    let rings = rings.max(2);
    let segments = segments.max(3);
    let mut unit = Vec::with_capacity((rings - 1) * segments + 2);
    unit.push(DVec3::new(0.0, 0.0, -1.0));
    for r in 1..rings {
        let th = std::f64::consts::PI * r as f64 / rings as f64;
        let (st, ct) = th.sin_cos();
        for s in 0..segments {
            let ph = 2.0 * std::f64::consts::PI * s as f64 / segments as f64;
            let (sp, cp) = ph.sin_cos();
            unit.push(DVec3::new(st * cp, st * sp, -ct));
        }
    }
    unit.push(DVec3::new(0.0, 0.0, 1.0));
    let top = (unit.len() - 1) as u32;
    let ring = |r: usize, s: usize| (1 + (r - 1) * segments + (s % segments)) as u32;
    let mut tris = Vec::new();
    for s in 0..segments {
        tris.push([0, ring(1, s + 1), ring(1, s)]);
        tris.push([top, ring(rings - 1, s), ring(rings - 1, s + 1)]);
    }
    for r in 1..rings - 1 {
        for s in 0..segments {
            let (a, b, c, d) = (ring(r, s), ring(r, s + 1), ring(r + 1, s + 1), ring(r + 1, s));
            tris.push([a, b, c]);
            tris.push([a, c, d]);
        }
    }
    // Scale so that the smallest face-plane distance is >= 1 (the polytope is
    // convex and contains the unit sphere).
    let mut min_d = f64::INFINITY;
    for t in &tris {
        let (a, b, c) = (unit[t[0] as usize], unit[t[1] as usize], unit[t[2] as usize]);
        let nrm = (b - a).cross(c - a);
        let len = nrm.length();
        if len > 0.0 {
            min_d = min_d.min(nrm.dot(a).abs() / len);
        }
    }
    let scale = (1.0 / min_d) * (1.0 + 1e-9);
    let mut attrs = Vec::with_capacity(unit.len() * 3);
    let verts = unit
        .iter()
        .map(|u| {
            let n = *u * scale;
            attrs.extend([n.x as f32, n.y as f32, n.z as f32]);
            proxy.denormalize(n)
        })
        .collect();
    Mesh::new(verts, tris)?.with_attributes(3, attrs)
}

/// Render the proxy pointmap of a view: crop camera `k`, pose, `n x n` pixels.
pub fn proxy_pointmap(proxy: &ProxyBox, kind: ProxyKind, k: &Intrinsics, pose: &Pose, n: usize) -> Result<Pointmap> {
    check_intrinsics(k)?;
    check_pose(pose)?;
    check_proxy(proxy)?;
    if n == 0 {
        return Err(GeometryError::InvalidImageSize { width: n, height: n });
    }
    let opts = RasterOptions { near: NEAR, cull_backfaces: false };
    let np = n * n;
    match kind {
        ProxyKind::Cuboid => {
            let mesh = cuboid_mesh(proxy)?;
            let out = rasterize(&mesh, k, pose, n, n, &opts)?;
            Ok(Pointmap { size: n, coords: out.attributes, mask: out.mask, depth: out.depth })
        }
        ProxyKind::Ellipsoid => {
            let mesh = ellipsoid_mesh(proxy, 24, 48)?;
            let out = rasterize(&mesh, k, pose, n, n, &opts)?;
            let mut pm = Pointmap { size: n, coords: vec![0.0; 3 * np], mask: vec![false; np], depth: vec![0.0; np] };
            // Ray origin and direction scale in normalized object coordinates.
            let rt = pose.r.transpose();
            let half = DVec3::from_array(proxy.size) * 0.5;
            let o = (pose.camera_centre_in_object() - DVec3::from_array(proxy.centre)) / half;
            let c = o.length_squared() - 1.0;
            for v in 0..n {
                for u in 0..n {
                    let p = v * n + u;
                    if !out.mask[p] {
                        continue;
                    }
                    // Camera ray with d.z = 1, so the ray parameter is the depth z.
                    let d_cam = DVec3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                    let d = (rt * d_cam) / half;
                    if let Some(z) = ray_unit_sphere(o, d, c) {
                        let q = o + d * z;
                        pm.mask[p] = true;
                        pm.depth[p] = z as f32;
                        pm.coords[p] = q.x as f32;
                        pm.coords[np + p] = q.y as f32;
                        pm.coords[2 * np + p] = q.z as f32;
                    }
                }
            }
            Ok(pm)
        }
    }
}

/// Smallest ray parameter `t > NEAR` with `|o + t d| = 1`; `c = |o|^2 - 1`.
fn ray_unit_sphere(o: DVec3, d: DVec3, c: f64) -> Option<f64> {
    let a = d.length_squared();
    let b = o.dot(d);
    let disc = b * b - a * c;
    if !(disc >= 0.0) || a == 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    // Numerically stable roots.
    let qv = -(b + b.signum() * sq);
    let (t1, t2) = if qv != 0.0 { (qv / a, c / qv) } else { (0.0, 0.0) };
    let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
    if lo > NEAR {
        Some(lo)
    } else if hi > NEAR {
        Some(hi)
    } else {
        None
    }
}
