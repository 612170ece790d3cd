//! The synthetic objects' meshes: boxes, cylinders, ellipsoids and L shapes
//! with per-vertex normals, built in object coordinates (metres).

use super::*;

pub(super) fn bounds(vertices: &[DVec3]) -> (DVec3, DVec3) {
    let min = vertices.iter().fold(DVec3::splat(f64::INFINITY), |a, v| a.min(*v));
    let max = vertices.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, v| a.max(*v));
    (min, max)
}

#[derive(Default)]
pub(super) struct MeshBuilder {
    pub(super) vertices: Vec<DVec3>,
    pub(super) normals: Vec<DVec3>,
    pub(super) triangles: Vec<[u32; 3]>,
}

impl MeshBuilder {
    pub(super) fn vertex(&mut self, p: DVec3, n: DVec3) -> u32 {
        self.vertices.push(p);
        self.normals.push(n);
        (self.vertices.len() - 1) as u32
    }

    /// A flat quad (corners in order around it) with its own vertices so that
    /// the shading normal is the face normal.
    pub(super) fn quad(&mut self, c: [DVec3; 4], n: DVec3) {
        let i = c.map(|p| self.vertex(p, n));
        self.triangles.push([i[0], i[1], i[2]]);
        self.triangles.push([i[0], i[2], i[3]]);
    }

    pub(super) fn add_box(&mut self, lo: DVec3, hi: DVec3) {
        let p = |x: bool, y: bool, z: bool| {
            DVec3::new(if x { hi.x } else { lo.x }, if y { hi.y } else { lo.y }, if z { hi.z } else { lo.z })
        };
        let (f, t) = (false, true);
        self.quad([p(f, f, f), p(f, t, f), p(t, t, f), p(t, f, f)], -DVec3::Z);
        self.quad([p(f, f, t), p(t, f, t), p(t, t, t), p(f, t, t)], DVec3::Z);
        self.quad([p(f, f, f), p(t, f, f), p(t, f, t), p(f, f, t)], -DVec3::Y);
        self.quad([p(f, t, f), p(f, t, t), p(t, t, t), p(t, t, f)], DVec3::Y);
        self.quad([p(f, f, f), p(f, f, t), p(f, t, t), p(f, t, f)], -DVec3::X);
        self.quad([p(t, f, f), p(t, t, f), p(t, t, t), p(t, f, t)], DVec3::X);
    }

    /// Axis z, centred at the origin; smooth side, flat caps.
    pub(super) fn add_cylinder(&mut self, r: f64, h: f64, segments: usize) {
        let ring = |i: usize| {
            let a = TAU * i as f64 / segments as f64;
            DVec3::new(a.cos(), a.sin(), 0.0)
        };
        let (zb, zt) = (-h / 2.0, h / 2.0);
        let base = self.vertices.len() as u32;
        for i in 0..segments {
            let d = ring(i);
            self.vertex(d * r + DVec3::Z * zb, d);
            self.vertex(d * r + DVec3::Z * zt, d);
        }
        for i in 0..segments as u32 {
            let j = (i + 1) % segments as u32;
            let (a, b, c, d) = (base + 2 * i, base + 2 * j, base + 2 * j + 1, base + 2 * i + 1);
            self.triangles.push([a, b, c]);
            self.triangles.push([a, c, d]);
        }
        for (z, n) in [(zb, -DVec3::Z), (zt, DVec3::Z)] {
            let centre = self.vertex(DVec3::Z * z, n);
            let first = self.vertices.len() as u32;
            for i in 0..segments {
                self.vertex(ring(i) * r + DVec3::Z * z, n);
            }
            for i in 0..segments as u32 {
                self.triangles.push([centre, first + i, first + (i + 1) % segments as u32]);
            }
        }
    }

    /// A UV sphere scaled to semi-axes `axes`, with exact ellipsoid normals.
    pub(super) fn add_ellipsoid(&mut self, axes: DVec3, rings: usize, segments: usize) {
        let base = self.vertices.len() as u32;
        for i in 0..=rings {
            let theta = PI * i as f64 / rings as f64;
            for j in 0..segments {
                let phi = TAU * j as f64 / segments as f64;
                let s = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
                self.vertex(s * axes, (s / axes).normalize());
            }
        }
        let idx = |i: usize, j: usize| base + (i * segments + j % segments) as u32;
        for i in 0..rings {
            for j in 0..segments {
                let (a, b, c, d) = (idx(i, j), idx(i, j + 1), idx(i + 1, j + 1), idx(i + 1, j));
                if i > 0 {
                    self.triangles.push([a, b, c]);
                }
                if i + 1 < rings {
                    self.triangles.push([a, c, d]);
                }
            }
        }
    }

    /// An L profile in the xy plane (corner at the origin, legs along +x and
    /// +y of thickness `t`) extruded along z by `d`. Its box is off-centre.
    pub(super) fn add_l_shape(&mut self, w: f64, h: f64, d: f64, t: f64) {
        let outline = [(0.0, 0.0), (w, 0.0), (w, t), (t, t), (t, h), (0.0, h)];
        let at = |(x, y): (f64, f64), z: f64| DVec3::new(x, y, z);
        // Caps: the L is the union of two rectangles.
        for (z, n) in [(0.0, -DVec3::Z), (d, DVec3::Z)] {
            self.quad([at((0.0, 0.0), z), at((w, 0.0), z), at((w, t), z), at((0.0, t), z)], n);
            self.quad([at((0.0, t), z), at((t, t), z), at((t, h), z), at((0.0, h), z)], n);
        }
        // Sides: outline is counter-clockwise, so the outward normal is (dy, -dx).
        for i in 0..outline.len() {
            let (a, b) = (outline[i], outline[(i + 1) % outline.len()]);
            let n = DVec3::new(b.1 - a.1, a.0 - b.0, 0.0).normalize();
            self.quad([at(a, 0.0), at(b, 0.0), at(b, d), at(a, d)], n);
        }
    }

    pub(super) fn bounds(&self) -> (DVec3, DVec3) {
        bounds(&self.vertices)
    }

    /// Rotate then translate the vertices (and rotate the normals) from `start` on.
    pub(super) fn transform_from(&mut self, start: usize, rot: DMat3, offset: DVec3) {
        for v in &mut self.vertices[start..] {
            *v = rot * *v + offset;
        }
        for n in &mut self.normals[start..] {
            *n = (rot * *n).normalize();
        }
    }
}
