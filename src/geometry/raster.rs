//! A general CPU triangle rasterizer with a depth test and perspective-correct
//! per-vertex attributes (SPEC 4).
//!
//! * Camera: OpenCV pinhole ([`Intrinsics`]) and object-to-camera [`Pose`];
//!   pixel `(u, v)` is sampled at its centre, integer coordinates.
//! * Triangles are clipped against the near plane `z = near` in camera space
//!   (geometry behind the camera is never projected), then rasterized with
//!   edge functions evaluated in `f64` with a consistent tie rule, so a pixel
//!   centre lying exactly on an edge shared by two triangles is covered by
//!   exactly one of them (no cracks, no double coverage).
//! * Depth is the camera-frame `z` (not the ray length); smaller wins.
//! * Attributes are interpolated perspective-correctly (linearly in 3D), in
//!   `f64`, stored as `f32` channel-major `[dim, H, W]`.
//!
//! ```
//! use mfos::geometry::{Intrinsics, Pose, Mesh, rasterize, RasterOptions};
//! use glam::{DMat3, DVec3};
//! let mesh = Mesh::new(
//!     vec![DVec3::new(-1.0, -1.0, 0.0), DVec3::new(1.0, -1.0, 0.0), DVec3::new(0.0, 1.0, 0.0)],
//!     vec![[0, 1, 2]],
//! ).unwrap()
//! .with_attributes(2, vec![0.0, 0.0, 1.0, 0.0, 0.5, 1.0]).unwrap(); // per-vertex UV
//! let k = Intrinsics::new(50.0, 50.0, 31.5, 31.5);
//! let pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 4.0));
//! let out = rasterize(&mesh, &k, &pose, 64, 64, &RasterOptions::default()).unwrap();
//! assert!(out.covered(31, 31));
//! ```

use glam::{DVec2, DVec3};

use super::camera::{Intrinsics, Pose};
use super::error::{check_intrinsics, check_pose, GeometryError, Result};

/// A triangle mesh with optional per-vertex attributes (`attr_dim` floats per
/// vertex, interleaved: vertex `i` owns `attributes[i*dim .. (i+1)*dim]`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<DVec3>,
    pub triangles: Vec<[u32; 3]>,
    pub attr_dim: usize,
    pub attributes: Vec<f32>,
}

impl Mesh {
    /// A mesh without attributes. Checks indices and finiteness.
    pub fn new(vertices: Vec<DVec3>, triangles: Vec<[u32; 3]>) -> Result<Self> {
        if let Some(i) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(GeometryError::NonFiniteVertex(i));
        }
        for (t, tri) in triangles.iter().enumerate() {
            for &idx in tri {
                if idx as usize >= vertices.len() {
                    return Err(GeometryError::BadTriangleIndex { triangle: t, index: idx, count: vertices.len() });
                }
            }
        }
        Ok(Self { vertices, triangles, attr_dim: 0, attributes: Vec::new() })
    }

    /// Attach per-vertex attributes (`dim` values per vertex, interleaved).
    /// Several attributes (UV + colour, ...) are simply concatenated per vertex.
    pub fn with_attributes(mut self, dim: usize, data: Vec<f32>) -> Result<Self> {
        let expected = dim * self.vertices.len();
        if data.len() != expected {
            return Err(GeometryError::BadAttributeLength {
                got: data.len(),
                expected,
                dim,
                vertices: self.vertices.len(),
            });
        }
        self.attr_dim = dim;
        self.attributes = data;
        Ok(self)
    }

    /// The attributes of vertex `i` (empty slice when out of range or no attributes).
    pub fn attribute(&self, i: usize) -> &[f32] {
        self.attributes.get(i * self.attr_dim..(i + 1) * self.attr_dim).unwrap_or(&[])
    }
}

/// Rasterizer options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RasterOptions {
    /// Near clipping plane (camera `z`, metres). Default `1e-4`.
    pub near: f64,
    /// Skip triangles whose front side (counter-clockwise winding seen from the
    /// front, i.e. right-hand-rule normal towards the camera) faces away. Default off.
    pub cull_backfaces: bool,
}

impl Default for RasterOptions {
    fn default() -> Self {
        Self { near: 1e-4, cull_backfaces: false }
    }
}

/// Output buffers, all row-major `H x W` (attributes channel-major `[dim, H, W]`).
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOutput {
    pub width: usize,
    pub height: usize,
    pub attr_dim: usize,
    /// Interpolated attributes `[attr_dim, H, W]`; 0 where not covered.
    pub attributes: Vec<f32>,
    /// Camera-frame depth `z`; 0 where not covered.
    pub depth: Vec<f32>,
    /// Coverage mask.
    pub mask: Vec<bool>,
    /// Index of the visible triangle; `u32::MAX` where not covered.
    pub triangle: Vec<u32>,
    /// Barycentric coordinates (w.r.t. the visible triangle's 3 vertices, in 3D,
    /// i.e. perspective-correct), `[H, W, 3]`; 0 where not covered.
    pub barycentric: Vec<[f64; 3]>,
}

impl RenderOutput {
    pub fn covered(&self, u: usize, v: usize) -> bool {
        u < self.width && v < self.height && self.mask[v * self.width + u]
    }
    /// Attribute `c` at pixel `(u, v)`.
    pub fn attribute(&self, c: usize, u: usize, v: usize) -> f32 {
        self.attributes[(c * self.height + v) * self.width + u]
    }
    pub fn covered_count(&self) -> usize {
        self.mask.iter().filter(|m| **m).count()
    }
}

/// A clipped polygon vertex: camera-space point and barycentrics w.r.t. the
/// original triangle.
#[derive(Clone, Copy)]
struct ClipVert {
    p: DVec3,
    b: DVec3,
}

/// Exactly antisymmetric edge function: `edge(a, b, p) == -edge(b, a, p)` bit for bit.
#[inline]
fn edge(a: DVec2, b: DVec2, p: DVec2) -> f64 {
    let swap = (a.x, a.y) > (b.x, b.y);
    let (a, b) = if swap { (b, a) } else { (a, b) };
    let e = (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
    if swap {
        -e
    } else {
        e
    }
}

/// Tie rule for a pixel exactly on edge `a -> b` (interior on the positive
/// side): true for exactly one of the two directions of an edge.
#[inline]
fn owns_edge(a: DVec2, b: DVec2) -> bool {
    let d = b - a;
    d.y > 0.0 || (d.y == 0.0 && d.x < 0.0)
}

/// Rasterize `mesh` seen by camera `k` at `pose` into a `width x height` image.
pub fn rasterize(
    mesh: &Mesh,
    k: &Intrinsics,
    pose: &Pose,
    width: usize,
    height: usize,
    opts: &RasterOptions,
) -> Result<RenderOutput> {
    check_intrinsics(k)?;
    check_pose(pose)?;
    if width == 0 || height == 0 {
        return Err(GeometryError::InvalidImageSize { width, height });
    }
    if !(opts.near.is_finite() && opts.near > 0.0) {
        return Err(GeometryError::InvalidNear(opts.near));
    }
    if mesh.attributes.len() != mesh.attr_dim * mesh.vertices.len() {
        return Err(GeometryError::BadAttributeLength {
            got: mesh.attributes.len(),
            expected: mesh.attr_dim * mesh.vertices.len(),
            dim: mesh.attr_dim,
            vertices: mesh.vertices.len(),
        });
    }
    let npix = width * height;
    let mut zbuf = vec![f64::INFINITY; npix];
    let mut tri_id = vec![u32::MAX; npix];
    let mut bary = vec![[0.0f64; 3]; npix];
    let cam: Vec<DVec3> = mesh.vertices.iter().map(|v| pose.apply(*v)).collect();
    let near = opts.near;
    let project = |p: DVec3| DVec2::new(k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);

    let mut poly: Vec<ClipVert> = Vec::with_capacity(4);
    for (ti, tri) in mesh.triangles.iter().enumerate() {
        let idx = [tri[0] as usize, tri[1] as usize, tri[2] as usize];
        if idx.iter().any(|&i| i >= cam.len()) {
            return Err(GeometryError::BadTriangleIndex {
                triangle: ti,
                index: *tri.iter().max().unwrap_or(&0),
                count: cam.len(),
            });
        }
        let v = [cam[idx[0]], cam[idx[1]], cam[idx[2]]];
        if opts.cull_backfaces {
            let nrm = (v[1] - v[0]).cross(v[2] - v[0]);
            if nrm.dot(v[0]) >= 0.0 {
                continue;
            }
        }
        if v.iter().all(|p| p.z < near) {
            continue;
        }
        // Clip against z >= near (Sutherland-Hodgman on one plane).
        poly.clear();
        let bs = [DVec3::X, DVec3::Y, DVec3::Z];
        for i in 0..3 {
            let j = (i + 1) % 3;
            let (pi, pj) = (v[i], v[j]);
            let (ini, inj) = (pi.z >= near, pj.z >= near);
            if ini {
                poly.push(ClipVert { p: pi, b: bs[i] });
            }
            if ini != inj {
                let s = (near - pi.z) / (pj.z - pi.z);
                let mut p = pi + (pj - pi) * s;
                p.z = near;
                poly.push(ClipVert { p, b: bs[i] + (bs[j] - bs[i]) * s });
            }
        }
        if poly.len() < 3 {
            continue;
        }
        for f in 1..poly.len() - 1 {
            raster_sub(
                [poly[0], poly[f], poly[f + 1]],
                ti as u32,
                &project,
                width,
                height,
                &mut zbuf,
                &mut tri_id,
                &mut bary,
            );
        }
    }

    // Resolve attributes.
    let dim = mesh.attr_dim;
    let mut attributes = vec![0f32; dim * npix];
    let mut depth = vec![0f32; npix];
    let mut mask = vec![false; npix];
    for p in 0..npix {
        let t = tri_id[p];
        if t == u32::MAX {
            bary[p] = [0.0; 3];
            continue;
        }
        mask[p] = true;
        depth[p] = zbuf[p] as f32;
        if dim > 0 {
            let tri = mesh.triangles[t as usize];
            let b = bary[p];
            for c in 0..dim {
                let a = b[0] * mesh.attributes[tri[0] as usize * dim + c] as f64
                    + b[1] * mesh.attributes[tri[1] as usize * dim + c] as f64
                    + b[2] * mesh.attributes[tri[2] as usize * dim + c] as f64;
                attributes[c * npix + p] = a as f32;
            }
        }
    }
    Ok(RenderOutput { width, height, attr_dim: dim, attributes, depth, mask, triangle: tri_id, barycentric: bary })
}

#[allow(clippy::too_many_arguments)]
fn raster_sub(
    tri: [ClipVert; 3],
    id: u32,
    project: &impl Fn(DVec3) -> DVec2,
    width: usize,
    height: usize,
    zbuf: &mut [f64],
    tri_id: &mut [u32],
    bary: &mut [[f64; 3]],
) {
    let mut s = [project(tri[0].p), project(tri[1].p), project(tri[2].p)];
    let mut t = tri;
    if !s.iter().all(|p| p.is_finite()) {
        return;
    }
    let mut area = edge(s[0], s[1], s[2]);
    if area == 0.0 || !area.is_finite() {
        return;
    }
    if area < 0.0 {
        s.swap(1, 2);
        t.swap(1, 2);
        area = -area;
    }
    let minx = s[0].x.min(s[1].x).min(s[2].x).ceil().max(0.0);
    let maxx = s[0].x.max(s[1].x).max(s[2].x).floor().min(width as f64 - 1.0);
    let miny = s[0].y.min(s[1].y).min(s[2].y).ceil().max(0.0);
    let maxy = s[0].y.max(s[1].y).max(s[2].y).floor().min(height as f64 - 1.0);
    if minx > maxx || miny > maxy {
        return;
    }
    let inv_z = [1.0 / t[0].p.z, 1.0 / t[1].p.z, 1.0 / t[2].p.z];
    // Edge i is opposite vertex i: e0 = edge(s1, s2), e1 = edge(s2, s0), e2 = edge(s0, s1).
    let own = [owns_edge(s[1], s[2]), owns_edge(s[2], s[0]), owns_edge(s[0], s[1])];
    let inv_area = 1.0 / area;
    for y in (miny as usize)..=(maxy as usize) {
        for x in (minx as usize)..=(maxx as usize) {
            let p = DVec2::new(x as f64, y as f64);
            let w = [edge(s[1], s[2], p), edge(s[2], s[0], p), edge(s[0], s[1], p)];
            let inside = (0..3).all(|i| w[i] > 0.0 || (w[i] == 0.0 && own[i]));
            if !inside {
                continue;
            }
            let q = [w[0] * inv_area * inv_z[0], w[1] * inv_area * inv_z[1], w[2] * inv_area * inv_z[2]];
            let sum = q[0] + q[1] + q[2];
            if !(sum > 0.0) {
                continue;
            }
            let z = 1.0 / sum;
            let pix = y * width + x;
            if z < zbuf[pix] {
                zbuf[pix] = z;
                tri_id[pix] = id;
                let l = [q[0] * z, q[1] * z, q[2] * z];
                let b = t[0].b * l[0] + t[1].b * l[1] + t[2].b * l[2];
                bary[pix] = [b.x, b.y, b.z];
            }
        }
    }
}
