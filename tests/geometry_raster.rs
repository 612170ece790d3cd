//! Rasterizer and proxy pointmaps (SPEC 4): analytic cases, agreement with an
//! independent ray-cast reference on random poses, proxies partly behind the
//! camera or outside the crop, and the general attribute interpolation.
mod geometry_common;

use geometry_common::{random_pose, rng};
use glam::{DMat3, DVec3};
use mfos::geometry::{
    cuboid_mesh, proxy_pointmap, rasterize, Intrinsics, Mesh, Pose, ProxyBox, ProxyKind, RasterOptions,
};
use rand::Rng;

const NEAR: f64 = 1e-4;

/// Independent reference: per-pixel ray cast (slab method for the box, the
/// quadratic for the ellipsoid), in normalized coordinates. Returns (n, depth).
fn ray_cast(
    proxy: &ProxyBox,
    kind: ProxyKind,
    k: &Intrinsics,
    pose: &Pose,
    u: usize,
    v: usize,
) -> Option<(DVec3, f64)> {
    let d_cam = DVec3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
    let half = DVec3::from_array(proxy.size) / 2.0;
    let o = (-(pose.r.transpose() * pose.t) - DVec3::from_array(proxy.centre)) / half;
    let d = (pose.r.transpose() * d_cam) / half;
    let t = match kind {
        ProxyKind::Cuboid => {
            let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
            for a in 0..3 {
                if d[a].abs() < 1e-300 {
                    if o[a].abs() > 1.0 {
                        return None;
                    }
                    continue;
                }
                let (ta, tb) = ((-1.0 - o[a]) / d[a], (1.0 - o[a]) / d[a]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
            if t0 > t1 {
                return None;
            }
            if t0 > NEAR {
                t0
            } else if t1 > NEAR {
                t1
            } else {
                return None;
            }
        }
        ProxyKind::Ellipsoid => {
            let (a, b, c) = (d.dot(d), 2.0 * o.dot(d), o.dot(o) - 1.0);
            let disc = b * b - 4.0 * a * c;
            if disc < 0.0 {
                return None;
            }
            let (ta, tb) = ((-b - disc.sqrt()) / (2.0 * a), (-b + disc.sqrt()) / (2.0 * a));
            if ta > NEAR {
                ta
            } else if tb > NEAR {
                tb
            } else {
                return None;
            }
        }
    };
    Some((o + d * t, t))
}

struct Cmp {
    interior: usize,
    max_err: f64,
    max_depth_err: f64,
    mask_mismatch_interior: usize,
    mask_mismatch_edge: usize,
}

fn compare(proxy: &ProxyBox, kind: ProxyKind, k: &Intrinsics, pose: &Pose, n: usize) -> Cmp {
    let pm = proxy_pointmap(proxy, kind, k, pose, n).unwrap();
    let refs: Vec<Option<(DVec3, f64)>> = (0..n * n).map(|p| ray_cast(proxy, kind, k, pose, p % n, p / n)).collect();
    let mut c = Cmp { interior: 0, max_err: 0.0, max_depth_err: 0.0, mask_mismatch_interior: 0, mask_mismatch_edge: 0 };
    for v in 0..n {
        for u in 0..n {
            let p = v * n + u;
            // "Away from edges": the 3x3 neighbourhood has uniform reference validity.
            let mut edge = u == 0 || v == 0 || u == n - 1 || v == n - 1;
            if !edge {
                let me = refs[p].is_some();
                for dv in -1i64..=1 {
                    for du in -1i64..=1 {
                        let q = ((v as i64 + dv) * n as i64 + u as i64 + du) as usize;
                        edge |= refs[q].is_some() != me;
                    }
                }
            }
            if pm.valid(u, v) != refs[p].is_some() {
                if edge {
                    c.mask_mismatch_edge += 1;
                } else {
                    c.mask_mismatch_interior += 1;
                }
                continue;
            }
            if edge {
                continue;
            }
            if let Some((nr, z)) = refs[p] {
                c.interior += 1;
                let got = pm.at(u, v);
                let e = (DVec3::new(got[0] as f64, got[1] as f64, got[2] as f64) - nr).abs().max_element();
                c.max_err = c.max_err.max(e);
                let dz = (pm.depth[p] as f64 - z).abs() / z;
                c.max_depth_err = c.max_depth_err.max(dz);
            } else {
                assert_eq!(pm.at(u, v), [0.0; 3]);
                assert_eq!(pm.depth[p], 0.0);
            }
        }
    }
    c
}

fn head_on(n: usize, f: f64) -> (Intrinsics, Pose, ProxyBox) {
    let c = (n as f64 - 1.0) / 2.0;
    (
        Intrinsics::new(f, f, c, c),
        Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1.0)),
        ProxyBox { centre: [0.0; 3], size: [0.2, 0.2, 0.2] },
    )
}

#[test]
fn cuboid_head_on_analytic() {
    let n = 65;
    let (k, pose, proxy) = head_on(n, 100.0);
    let pm = proxy_pointmap(&proxy, ProxyKind::Cuboid, &k, &pose, n).unwrap();
    let c = n / 2;
    // Centre pixel: the front face (object z = -0.1), normalized (0, 0, -1), depth 0.9.
    let p = pm.at(c, c);
    assert!(p[0].abs() < 1e-6 && p[1].abs() < 1e-6 && (p[2] + 1.0).abs() < 1e-6, "{p:?}");
    assert!((pm.depth[c * n + c] - 0.9).abs() < 1e-6);
    // Silhouette: front face half width 100 * 0.1 / 0.9 = 11.1 px -> pixels |du| <= 11.
    for du in -16i64..=16 {
        let u = (c as i64 + du) as usize;
        assert_eq!(pm.valid(u, c), du.abs() <= 11, "du = {du}");
        assert_eq!(pm.valid(c, u), du.abs() <= 11, "dv = {du}");
    }
    assert_eq!(pm.valid_count(), 23 * 23, "watertight: every pixel of the face exactly once");
    // Pixel (c + 5, c - 3): n = (X, Y, -1) with X = 5 * 0.9 / 100 / 0.1.
    let p = pm.at(c + 5, c - 3);
    assert!(
        (p[0] as f64 - 0.45).abs() < 1e-6 && (p[1] as f64 + 0.27).abs() < 1e-6 && (p[2] + 1.0).abs() < 1e-6,
        "{p:?}"
    );
    // Seen from the other side (rotated 180 deg about y): the +z face.
    let flip = Pose::new(DMat3::from_rotation_y(std::f64::consts::PI), DVec3::new(0.0, 0.0, 1.0));
    let p = proxy_pointmap(&proxy, ProxyKind::Cuboid, &k, &flip, n).unwrap().at(c, c);
    assert!((p[2] - 1.0).abs() < 1e-6, "{p:?}");
}

#[test]
fn ellipsoid_head_on_analytic() {
    let n = 65;
    let (k, pose, proxy) = head_on(n, 100.0);
    let pm = proxy_pointmap(&proxy, ProxyKind::Ellipsoid, &k, &pose, n).unwrap();
    let c = n / 2;
    let p = pm.at(c, c);
    assert!(p[0].abs() < 1e-6 && p[1].abs() < 1e-6 && (p[2] + 1.0).abs() < 1e-6, "{p:?}");
    assert!((pm.depth[c * n + c] - 0.9).abs() < 1e-6);
    // Sphere of radius 0.1 at distance 1: silhouette radius f * tan(asin(0.1)) = 10.05 px.
    for du in -14i64..=14 {
        assert_eq!(pm.valid((c as i64 + du) as usize, c), du.abs() <= 10, "du = {du}");
    }
    // Every valid pixel is on the unit sphere.
    for v in 0..n {
        for u in 0..n {
            if pm.valid(u, v) {
                let q = pm.at(u, v);
                let r = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
                assert!((r - 1.0).abs() < 1e-5, "|n| = {r}");
            }
        }
    }
}

#[test]
fn pointmaps_agree_with_ray_cast_on_random_poses() {
    let mut r = rng(11);
    let n = 96;
    for kind in [ProxyKind::Cuboid, ProxyKind::Ellipsoid] {
        let (mut max_err, mut max_dz, mut interior, mut edge_mismatch) = (0.0f64, 0.0f64, 0, 0);
        for _ in 0..12 {
            let proxy = ProxyBox {
                centre: [r.random_range(-0.02..0.02), r.random_range(-0.02..0.02), r.random_range(-0.02..0.02)],
                size: [r.random_range(0.05..0.3), r.random_range(0.05..0.3), r.random_range(0.05..0.3)],
            };
            let dist = r.random_range(0.4..1.2);
            let pose = random_pose(&mut r, dist);
            let f = r.random_range(100.0..250.0);
            let k = Intrinsics::new(
                f,
                f * r.random_range(0.95..1.05),
                47.5 + r.random_range(-5.0..5.0),
                47.5 + r.random_range(-5.0..5.0),
            );
            let c = compare(&proxy, kind, &k, &pose, n);
            assert_eq!(c.mask_mismatch_interior, 0, "{kind:?}: mask differs away from edges");
            assert!(c.interior > 50, "{kind:?}: too few interior pixels ({})", c.interior);
            max_err = max_err.max(c.max_err);
            max_dz = max_dz.max(c.max_depth_err);
            interior += c.interior;
            edge_mismatch += c.mask_mismatch_edge;
        }
        println!("{kind:?}: {interior} interior pixels, max |n - n_ref| = {max_err:.3e}, max rel depth err = {max_dz:.3e}, silhouette-pixel mask mismatches = {edge_mismatch}");
        assert!(max_err < 1e-4, "{kind:?}: max coordinate error {max_err}");
        assert!(max_dz < 1e-5, "{kind:?}: max depth error {max_dz}");
    }
}

#[test]
fn proxy_partly_behind_camera_or_outside() {
    let n = 64;
    let k = Intrinsics::new(60.0, 60.0, 31.5, 31.5);
    let proxy = ProxyBox { centre: [0.0; 3], size: [0.2, 0.2, 0.2] };
    for kind in [ProxyKind::Cuboid, ProxyKind::Ellipsoid] {
        // Straddles z = 0, camera outside it.
        let wide = Intrinsics::new(25.0, 25.0, 31.5, 31.5);
        let pose = Pose::new(DMat3::from_rotation_y(0.3), DVec3::new(0.13, 0.02, 0.0));
        let c = compare(&proxy, kind, &wide, &pose, n);
        assert_eq!(c.mask_mismatch_interior, 0);
        assert!(c.interior > 0 && c.max_err < 1e-4, "{kind:?} straddling: {} px, err {}", c.interior, c.max_err);
        // Camera inside the proxy: every ray hits the far side.
        let pose = Pose::new(DMat3::from_rotation_x(0.2), DVec3::new(0.01, 0.0, 0.02));
        let c = compare(&proxy, kind, &k, &pose, n);
        assert_eq!(c.mask_mismatch_interior, 0);
        assert!(c.interior > 1000 && c.max_err < 1e-4, "{kind:?} inside: {} px, err {}", c.interior, c.max_err);
        // Entirely behind the camera, and entirely outside the crop: empty, no panic.
        for t in [DVec3::new(0.0, 0.0, -1.0), DVec3::new(5.0, 0.0, 1.0), DVec3::new(0.0, -3.0, 0.5)] {
            let pm = proxy_pointmap(&proxy, kind, &k, &Pose::new(DMat3::IDENTITY, t), n).unwrap();
            assert_eq!(pm.valid_count(), 0, "{kind:?} {t}");
            assert!(pm.coords.iter().all(|v| *v == 0.0) && pm.depth.iter().all(|v| *v == 0.0));
        }
    }
}

#[test]
fn pointmap_layout_and_errors() {
    let (k, pose, proxy) = head_on(32, 50.0);
    let pm = proxy_pointmap(&proxy, ProxyKind::Cuboid, &k, &pose, 32).unwrap();
    assert_eq!(pm.coords.len(), 3 * 32 * 32);
    assert_eq!(pm.mask.len(), 32 * 32);
    assert_eq!(pm.depth.len(), 32 * 32);
    assert!(proxy_pointmap(&proxy, ProxyKind::Cuboid, &k, &pose, 0).is_err());
    let bad_k = Intrinsics::new(f64::NAN, 1.0, 0.0, 0.0);
    assert!(proxy_pointmap(&proxy, ProxyKind::Cuboid, &bad_k, &pose, 8).is_err());
    let bad_proxy = ProxyBox { centre: [0.0; 3], size: [0.0, 1.0, 1.0] };
    assert!(proxy_pointmap(&bad_proxy, ProxyKind::Ellipsoid, &k, &pose, 8).is_err());
    let bad_pose = Pose::new(DMat3::IDENTITY, DVec3::new(f64::INFINITY, 0.0, 1.0));
    assert!(proxy_pointmap(&proxy, ProxyKind::Cuboid, &k, &bad_pose, 8).is_err());
    assert_eq!(serde_json::to_string(&ProxyKind::Ellipsoid).unwrap(), "\"ellipsoid\"");
}

/// The general rasterizer: a textured triangle (UV + colour attributes) on a
/// slanted plane; perspective-correct attributes and depth vs the exact
/// ray-plane intersection; depth test between overlapping triangles.
#[test]
fn rasterizer_perspective_correct_attributes_and_depth_test() {
    let verts = vec![DVec3::new(-0.3, -0.2, 0.0), DVec3::new(0.35, -0.25, 0.2), DVec3::new(0.0, 0.3, -0.25)];
    // attributes: u, v, r, g, b
    let attrs = vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.5, 1.0, 0.0, 0.0, 1.0];
    let mesh = Mesh::new(verts.clone(), vec![[0, 1, 2]]).unwrap().with_attributes(5, attrs.clone()).unwrap();
    let k = Intrinsics::new(120.0, 110.0, 40.0, 36.0);
    let pose = Pose::new(DMat3::from_rotation_x(0.6) * DMat3::from_rotation_y(-0.4), DVec3::new(0.02, -0.01, 1.0));
    let out = rasterize(&mesh, &k, &pose, 80, 72, &RasterOptions::default()).unwrap();
    assert!(out.covered_count() > 500);
    let cam: Vec<DVec3> = verts.iter().map(|v| pose.apply(*v)).collect();
    let nrm = (cam[1] - cam[0]).cross(cam[2] - cam[0]);
    let mut max_err = 0.0f64;
    for v in 0..72 {
        for u in 0..80 {
            if !out.covered(u, v) {
                continue;
            }
            let d = DVec3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
            let t = nrm.dot(cam[0]) / nrm.dot(d);
            let x = d * t;
            // Barycentrics of x in the 3D triangle.
            let area = nrm.length_squared();
            let b1 = (x - cam[0]).cross(cam[2] - cam[0]).dot(nrm) / area;
            let b2 = (cam[1] - cam[0]).cross(x - cam[0]).dot(nrm) / area;
            let b0 = 1.0 - b1 - b2;
            for c in 0..5 {
                let expect = b0 * attrs[c] as f64 + b1 * attrs[5 + c] as f64 + b2 * attrs[10 + c] as f64;
                max_err = max_err.max((out.attribute(c, u, v) as f64 - expect).abs());
            }
            assert!((out.depth[v * 80 + u] as f64 - t).abs() < 1e-5 * t);
            assert_eq!(out.triangle[v * 80 + u], 0);
        }
    }
    println!("textured triangle: max attribute error {max_err:.2e}");
    assert!(max_err < 1e-5);

    // Depth test: two overlapping squares; the nearer one wins regardless of order.
    let quad =
        |z: f64, s: f64| vec![DVec3::new(-s, -s, z), DVec3::new(s, -s, z), DVec3::new(s, s, z), DVec3::new(-s, s, z)];
    for near_first in [true, false] {
        let (a, b) = if near_first { (quad(0.0, 0.1), quad(0.2, 0.3)) } else { (quad(0.2, 0.3), quad(0.0, 0.1)) };
        let mut v = a;
        v.extend(b);
        let id = |z: f64| if (z == 0.0) == near_first { 1.0f32 } else { 2.0 };
        let attr: Vec<f32> = (0..8).map(|i| if i < 4 { id(0.0) } else { id(1.0) }).collect();
        let mesh =
            Mesh::new(v, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]).unwrap().with_attributes(1, attr).unwrap();
        let k = Intrinsics::new(100.0, 100.0, 31.5, 31.5);
        let out = rasterize(
            &mesh,
            &k,
            &Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1.0)),
            64,
            64,
            &RasterOptions::default(),
        )
        .unwrap();
        assert_eq!(out.attribute(0, 31, 31), 1.0, "near square must win (near_first={near_first})");
        assert!((out.depth[31 * 64 + 31] - 1.0).abs() < 1e-6);
        assert_eq!(out.attribute(0, 10, 10), 2.0);
    }

    // Back-face culling: the cuboid's visible faces are front faces.
    let proxy = ProxyBox { centre: [0.0; 3], size: [0.2, 0.2, 0.2] };
    let mesh = cuboid_mesh(&proxy).unwrap();
    let pose = Pose::new(DMat3::from_rotation_y(0.5) * DMat3::from_rotation_x(0.4), DVec3::new(0.0, 0.0, 1.0));
    let k = Intrinsics::new(100.0, 100.0, 31.5, 31.5);
    let a = rasterize(&mesh, &k, &pose, 64, 64, &RasterOptions::default()).unwrap();
    let b = rasterize(&mesh, &k, &pose, 64, 64, &RasterOptions { cull_backfaces: true, ..Default::default() }).unwrap();
    assert_eq!(a.mask, b.mask);
    assert_eq!(a.attributes, b.attributes);

    // Input validation.
    assert!(Mesh::new(vec![DVec3::ZERO], vec![[0, 1, 0]]).is_err());
    assert!(Mesh::new(vec![DVec3::NAN], vec![]).is_err());
    assert!(Mesh::new(vec![DVec3::ZERO], vec![]).unwrap().with_attributes(2, vec![0.0]).is_err());
    assert!(rasterize(&mesh, &k, &pose, 0, 4, &RasterOptions::default()).is_err());
    assert!(rasterize(&mesh, &k, &pose, 4, 4, &RasterOptions { near: 0.0, ..Default::default() }).is_err());
}
