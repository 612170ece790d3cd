//! The object's box in capture coordinates, three ways:
//!
//! * **masks**: visual-hull carving of a voxel grid around the point the
//!   cameras look at (two passes, the second over the first hull's bounds),
//!   then the tightest box whose vertical axis is the capture's up;
//! * **sparse points** (COLMAP `points3D`): the dominant plane (table, floor,
//!   wall) found by RANSAC and removed, the points seen by most frames near
//!   the look-at point kept, the tightest box aligned with that plane
//!   (2nd-98th percentile extents, the bottom face put on the plane);
//! * **given** by the user ([`ObjectBox::from_params`]).
//!
//! The box frame is the object frame of the import: origin at the box centre,
//! axes along the box edges (z = up / the plane normal), right-handed.

use glam::{DMat3, DVec3, EulerRot};
use rand::{Rng, SeedableRng};

use super::CaptureError;
use crate::data::capture::{Capture, CaptureCamera};
use crate::geometry::Pose;
use crate::stats::{median_point, upper_median};

/// An oriented box in capture coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectBox {
    pub centre: DVec3,
    /// Full edge lengths along the box axes.
    pub size: DVec3,
    /// Box axes in capture coordinates (columns).
    pub rotation: DMat3,
}

impl ObjectBox {
    /// From `cx, cy, cz, sx, sy, sz[, rx, ry, rz]` (rotation in degrees,
    /// `R = Rz Ry Rx`), the form `--box` takes and the import's summary writes.
    pub fn from_params(p: &[f64]) -> Result<ObjectBox, String> {
        if p.len() != 6 && p.len() != 9 {
            return Err(format!("expected 6 or 9 numbers (cx,cy,cz,sx,sy,sz[,rx,ry,rz]), got {}", p.len()));
        }
        if p.iter().any(|x| !x.is_finite()) {
            return Err("non-finite number".into());
        }
        if p[3..6].iter().any(|&s| s <= 0.0) {
            return Err(format!("sizes must be positive, got {:?}", &p[3..6]));
        }
        let rotation = if p.len() == 9 {
            let [rx, ry, rz] = [p[6], p[7], p[8]].map(f64::to_radians);
            DMat3::from_euler(EulerRot::ZYX, rz, ry, rx)
        } else {
            DMat3::IDENTITY
        };
        Ok(ObjectBox { centre: DVec3::new(p[0], p[1], p[2]), size: DVec3::new(p[3], p[4], p[5]), rotation })
    }

    /// The 9 numbers [`ObjectBox::from_params`] reads back.
    pub fn params(&self) -> [f64; 9] {
        let (rz, ry, rx) = self.rotation.to_euler(EulerRot::ZYX);
        let (c, s) = (self.centre, self.size);
        [c.x, c.y, c.z, s.x, s.y, s.z, rx.to_degrees(), ry.to_degrees(), rz.to_degrees()]
    }

    /// Box frame -> capture frame, as a pose (`X_world = R X_box + c`).
    pub fn to_world(&self) -> Pose {
        Pose::new(self.rotation, self.centre)
    }

    /// The 8 corners in capture coordinates.
    pub fn corners(&self) -> [DVec3; 8] {
        let mut out = [DVec3::ZERO; 8];
        for (i, c) in out.iter_mut().enumerate() {
            let n = DVec3::new([-0.5, 0.5][i & 1], [-0.5, 0.5][(i >> 1) & 1], [-0.5, 0.5][(i >> 2) & 1]);
            *c = self.centre + self.rotation * (n * self.size);
        }
        out
    }

    /// Whether a capture-frame point lies inside (with a relative margin).
    pub fn contains(&self, p: DVec3, margin: f64) -> bool {
        let q = self.rotation.transpose() * (p - self.centre);
        (q.abs() - self.size * (0.5 + margin)).max_element() <= 0.0
    }
}

/// A binary object mask at the size of its camera.
#[derive(Clone, Debug)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub data: Vec<bool>,
}

impl Mask {
    pub fn at(&self, u: f64, v: f64) -> Option<bool> {
        let (x, y) = (u.round(), v.round());
        (x >= 0.0 && y >= 0.0 && x < self.width as f64 && y < self.height as f64)
            .then(|| self.data[y as usize * self.width as usize + x as usize])
    }

    /// As a grey image: 255 on the object, 0 elsewhere (BOP's `mask_visib`).
    pub fn to_gray(&self) -> image::GrayImage {
        let px = self.data.iter().map(|&on| if on { 255 } else { 0 }).collect();
        image::GrayImage::from_raw(self.width, self.height, px).expect("a mask holds width x height pixels")
    }

    /// Bounding rectangle `(x0, y0, x1, y1)` of the object pixels (edge coordinates).
    pub fn bounds(&self) -> Option<[f64; 4]> {
        let mut b = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
        for (i, _) in self.data.iter().enumerate().filter(|(_, &m)| m) {
            let (x, y) = ((i % self.width as usize) as f64, (i / self.width as usize) as f64);
            b = [b[0].min(x), b[1].min(y), b[2].max(x + 1.0), b[3].max(y + 1.0)];
        }
        (b[0] <= b[2]).then_some(b)
    }
}

/// A view for carving: its camera (pinhole at the mask's size), pose, mask.
pub struct MaskView<'a> {
    pub camera: CaptureCamera,
    pub pose: Pose,
    pub mask: &'a Mask,
}

/// The region a capture can see around its look-at point: centre and half side.
pub fn view_region(capture: &Capture) -> Result<(DVec3, f64), CaptureError> {
    let c0 = capture.look_at().ok_or_else(|| {
        CaptureError::NoBox("the optical axes do not meet (all cameras parallel?): give the box with --box".into())
    })?;
    let mut halves: Vec<f64> = capture
        .frames
        .iter()
        .map(|f| {
            let d = (f.centre() - c0).length();
            let cam = &f.camera;
            d * (cam.width as f64 / cam.k.fx).min(cam.height as f64 / cam.k.fy) / 2.0
        })
        .filter(|h| h.is_finite() && *h > 0.0)
        .collect();
    halves.sort_by(f64::total_cmp);
    let h0 = *halves.get(halves.len() / 2).ok_or_else(|| CaptureError::NoBox("no usable camera".into()))?;
    Ok((c0, h0))
}

/// Voxel centres of the visual hull (its largest 6-connected part: stray
/// voxels that few views constrain are dropped) and the voxel size.
pub fn visual_hull(views: &[MaskView<'_>], centre: DVec3, half: DVec3, n: usize) -> (Vec<DVec3>, f64) {
    let voxel = 2.0 * half.max_element() / n as f64;
    let dims = (2.0 * half / voxel).ceil().max(DVec3::ONE).as_uvec3();
    let (nx, ny, nz) = (dims.x as usize, dims.y as usize, dims.z as usize);
    let origin = centre - half;
    let at = |ix: usize, iy: usize, iz: usize| origin + (DVec3::new(ix as f64, iy as f64, iz as f64) + 0.5) * voxel;
    let mut kept = vec![false; nx * ny * nz];
    let min_seen = views.len().div_ceil(2).max(1);
    for iz in 0..nz {
        for iy in 0..ny {
            for ix in 0..nx {
                let p = at(ix, iy, iz);
                let (mut seen, mut missed) = (0usize, 0usize);
                for v in views {
                    if let Some((u, w)) = v.camera.project(&v.pose, p) {
                        match v.mask.at(u, w) {
                            Some(true) => seen += 1,
                            Some(false) => missed += 1,
                            None => {}
                        }
                    }
                    // A voxel outside more than 2 % of the silhouettes is carved.
                    if missed * 50 > views.len() {
                        break;
                    }
                }
                kept[(iz * ny + iy) * nx + ix] = seen >= min_seen && missed * 50 <= views.len();
            }
        }
    }
    // Largest connected part.
    let mut label = vec![0u32; kept.len()];
    let (mut best, mut best_size, mut next) = (0u32, 0usize, 0u32);
    let mut stack = Vec::new();
    for start in 0..kept.len() {
        if !kept[start] || label[start] != 0 {
            continue;
        }
        next += 1;
        let mut size = 0;
        label[start] = next;
        stack.push(start);
        while let Some(i) = stack.pop() {
            size += 1;
            let (ix, iy, iz) = (i % nx, (i / nx) % ny, i / (nx * ny));
            let mut visit = |j: usize| {
                if kept[j] && label[j] == 0 {
                    label[j] = next;
                    stack.push(j);
                }
            };
            if ix > 0 {
                visit(i - 1)
            }
            if ix + 1 < nx {
                visit(i + 1)
            }
            if iy > 0 {
                visit(i - nx)
            }
            if iy + 1 < ny {
                visit(i + nx)
            }
            if iz > 0 {
                visit(i - nx * ny)
            }
            if iz + 1 < nz {
                visit(i + nx * ny)
            }
        }
        if size > best_size {
            (best, best_size) = (next, size);
        }
    }
    let points = (0..kept.len())
        .filter(|&i| label[i] == best && best > 0)
        .map(|i| at(i % nx, (i / nx) % ny, i / (nx * ny)))
        .collect();
    (points, voxel)
}

/// The capture's vertical: the normal of the plane the camera centres lie
/// near (an orbit or a turntable), turned to the cameras' mean up; the mean
/// up itself when the centres do not span a plane or the normal is more than
/// 45 deg from it.
pub fn orbit_up(capture: &Capture) -> DVec3 {
    let up = capture.mean_up();
    let c: Vec<DVec3> = capture.frames.iter().map(|f| f.centre()).collect();
    let (_, ev) = principal_axes(&c);
    // The centres must spread in two directions (not a line, not a blob).
    if ev[1].0 <= 4.0 * ev[0].0.max(0.0) || ev[1].0.is_nan() || !ev[0].1.is_finite() {
        return up;
    }
    let n = ev[0].1.normalize();
    let n = if n.dot(up) < 0.0 { -n } else { n };
    if n.dot(up) >= std::f64::consts::FRAC_1_SQRT_2 {
        n
    } else {
        up
    }
}

/// Box from masks: two carving passes, then the tightest up-aligned box.
pub fn from_masks(
    capture: &Capture,
    views: &[MaskView<'_>],
    up: DVec3,
) -> Result<(ObjectBox, Vec<DVec3>), CaptureError> {
    let (c0, h0) = view_region(capture)?;
    let (hull, _) = visual_hull(views, c0, DVec3::splat(h0), 48);
    if hull.is_empty() {
        return Err(CaptureError::NoBox(
            "the masks carve the whole region away (do they mark the object white / opaque?)".into(),
        ));
    }
    let (lo, hi) = bounds(&hull);
    let margin = 2.0 * 2.0 * h0 / 48.0;
    let (centre, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0 + margin);
    let (hull, voxel) = visual_hull(views, centre, half, 96);
    if hull.len() < 8 {
        return Err(CaptureError::NoBox(format!(
            "the visual hull has {} voxels: masks inconsistent with the poses",
            hull.len()
        )));
    }
    let b = min_volume_box(&hull, up, 45.0, voxel);
    Ok((b, hull))
}

/// A plane `n . x = d` with unit normal.
#[derive(Clone, Copy, Debug)]
pub struct Plane {
    pub normal: DVec3,
    pub d: f64,
}

impl Plane {
    pub fn distance(&self, p: DVec3) -> f64 {
        self.normal.dot(p) - self.d
    }
}

/// The dominant plane of a point cloud by RANSAC (seeded), refined by least
/// squares on its inliers; `None` when no plane holds `min_fraction` of them.
pub fn dominant_plane(points: &[DVec3], threshold: f64, min_fraction: f64, seed: u64) -> Option<(Plane, usize)> {
    if points.len() < 3 {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(Plane, usize)> = None;
    for _ in 0..1000 {
        let [a, b, c] = [0; 3].map(|_| points[rng.random_range(0..points.len())]);
        let n = (b - a).cross(c - a);
        if n.length() < 1e-12 {
            continue;
        }
        let n = n.normalize();
        let plane = Plane { normal: n, d: n.dot(a) };
        let count = points.iter().filter(|p| plane.distance(**p).abs() < threshold).count();
        if best.is_none_or(|(_, c)| count > c) {
            best = Some((plane, count));
        }
    }
    let (plane, _) = best?;
    let inliers: Vec<DVec3> = points.iter().copied().filter(|p| plane.distance(*p).abs() < threshold).collect();
    let (mean, axes) = principal_axes(&inliers);
    let mut n = if axes[0].1.is_finite() { axes[0].1.normalize() } else { plane.normal };
    if n.dot(plane.normal) < 0.0 {
        n = -n;
    }
    let refined = Plane { normal: n, d: n.dot(mean) };
    let count = points.iter().filter(|p| refined.distance(**p).abs() < threshold).count();
    (count as f64 >= min_fraction * points.len() as f64).then_some((refined, count))
}

/// Mean and principal axes of a point set: the eigenvalues of its scatter
/// matrix with their unit eigenvectors, smallest first.
fn principal_axes(points: &[DVec3]) -> (DVec3, [(f64, DVec3); 3]) {
    let mean = points.iter().sum::<DVec3>() / points.len().max(1) as f64;
    let mut cov = DMat3::ZERO;
    for p in points {
        cov += crate::data::capture::outer(*p - mean, *p - mean);
    }
    let e = nalgebra::Matrix3::from_fn(|r, c| cov.col(c)[r]).symmetric_eigen();
    let mut ev = [0, 1, 2].map(|i| {
        let v = e.eigenvectors.column(i);
        (e.eigenvalues[i], DVec3::new(v[0], v[1], v[2]))
    });
    ev.sort_by(|a, b| a.0.total_cmp(&b.0));
    (mean, ev)
}

/// What the sparse-point box found, for the user to read.
#[derive(Clone, Debug)]
pub struct PointsFit {
    pub plane: Option<Plane>,
    pub plane_inliers: usize,
    /// Points kept as the object's.
    pub object_points: Vec<DVec3>,
}

/// Box from sparse points (see the module docs).
pub fn from_points(capture: &Capture, points: &[DVec3]) -> Result<(ObjectBox, PointsFit), CaptureError> {
    let (c0, h0) = view_region(capture)?;
    let dist: Vec<f64> = capture.frames.iter().map(|f| (f.centre() - c0).length()).collect();
    let scene = upper_median(&dist);
    // Points most frames see (the object stays in view; background does not).
    let seen = |p: DVec3| {
        let n = capture
            .frames
            .iter()
            .filter(|f| {
                f.camera.project(&f.pose, p).is_some_and(|(u, v)| {
                    u >= 0.0 && v >= 0.0 && u < f.camera.width as f64 && v < f.camera.height as f64
                })
            })
            .count();
        n as f64 >= 0.8 * capture.frames.len() as f64
    };
    let near: Vec<DVec3> = points.iter().copied().filter(|p| (*p - c0).abs().max_element() <= h0).collect();
    let centres: Vec<DVec3> = capture.frames.iter().map(|f| f.centre()).collect();
    let threshold = 0.01 * scene;
    let plane = support_plane(points, &centres, c0, threshold);
    let mut obj: Vec<DVec3> = near
        .iter()
        .copied()
        .filter(|p| plane.is_none_or(|(pl, _)| pl.distance(*p) > 2.0 * threshold))
        .filter(|p| seen(*p))
        .collect();
    if obj.len() < 10 {
        return Err(CaptureError::NoBox(format!(
            "{} sparse points left on the object after removing the plane and the background: give masks (--masks) \
             or the box (--box)",
            obj.len()
        )));
    }
    // Keep the cluster: points within 3 median distances of the median point.
    let med = median_point(&obj);
    let md = upper_median(&obj.iter().map(|p| (*p - med).length()).collect::<Vec<_>>());
    obj.retain(|p| (*p - med).length() <= 3.0 * md);
    let up = plane.map(|(p, _)| p.normal).unwrap_or_else(|| capture.mean_up());
    let mut b = tightest_box(&obj, up, 0.02, 0.0);
    // An object resting on the plane: its bottom face goes down to it.
    if let Some((pl, _)) = plane {
        let bottom = pl.distance(b.centre) - b.size.z / 2.0;
        if bottom > 0.0 && bottom < 0.5 * b.size.z && b.rotation.col(2).dot(pl.normal) > 0.99 {
            b.size.z += bottom;
            b.centre -= pl.normal * (bottom / 2.0);
        }
    }
    let (plane, plane_inliers) = plane.map_or((None, 0), |(p, n)| (Some(p), n));
    Ok((b, PointsFit { plane, plane_inliers, object_points: obj }))
}

/// The plane the object stands on (or hangs on): of the dominant planes found
/// one after the other (up to 4), the one with the most points that has all
/// but 5 % of the cameras on one side and the look-at point on theirs; its
/// normal points to the cameras.
pub fn support_plane(points: &[DVec3], cameras: &[DVec3], look_at: DVec3, threshold: f64) -> Option<(Plane, usize)> {
    let mut rest: Vec<DVec3> = points.to_vec();
    for round in 0..4 {
        let (mut plane, _) = dominant_plane(&rest, threshold, 0.05, 7 + round)?;
        let above = cameras.iter().filter(|c| plane.distance(**c) > 0.0).count();
        if above * 2 < cameras.len() {
            plane = Plane { normal: -plane.normal, d: -plane.d };
        }
        let above = cameras.iter().filter(|c| plane.distance(**c) > 0.0).count();
        if above as f64 >= 0.95 * cameras.len() as f64 && plane.distance(look_at) > -threshold {
            let count = points.iter().filter(|p| plane.distance(**p).abs() < threshold).count();
            return Some((plane, count));
        }
        rest.retain(|p| plane.distance(*p).abs() >= threshold);
    }
    None
}

fn bounds(points: &[DVec3]) -> (DVec3, DVec3) {
    points.iter().fold((DVec3::splat(f64::MAX), DVec3::splat(f64::MIN)), |(lo, hi), p| (lo.min(*p), hi.max(*p)))
}

/// The box with vertical axis `up` of least footprint over yaw (0.5 deg
/// steps) around `points`; extents trimmed to the `trim`..`1 - trim`
/// quantiles and grown by `pad` (a voxel).
pub fn tightest_box(points: &[DVec3], up: DVec3, trim: f64, pad: f64) -> ObjectBox {
    let up = up.normalize();
    let e1 = up.any_orthonormal_vector();
    let e2 = up.cross(e1);
    let extent = |axis: DVec3| -> (f64, f64) {
        let mut v: Vec<f64> = points.iter().map(|p| p.dot(axis)).collect();
        if trim > 0.0 {
            v.sort_by(f64::total_cmp);
            let i = ((v.len() as f64 * trim) as usize).min(v.len() - 1);
            (v[i], v[v.len() - 1 - i])
        } else {
            v.iter().fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(*x), b.max(*x)))
        }
    };
    let mut best = (f64::MAX, 0.0);
    for step in 0..180 {
        let th = (step as f64 * 0.5).to_radians();
        let a = e1 * th.cos() + e2 * th.sin();
        let (lo_a, hi_a) = extent(a);
        let (lo_b, hi_b) = extent(up.cross(a));
        let area = (hi_a - lo_a) * (hi_b - lo_b);
        if area < best.0 {
            best = (area, th);
        }
    }
    let a = e1 * best.1.cos() + e2 * best.1.sin();
    let b = up.cross(a);
    let axes = [a, b, up];
    let ext = axes.map(extent);
    let centre = axes.iter().zip(&ext).map(|(ax, (lo, hi))| *ax * ((lo + hi) / 2.0)).sum();
    let size = DVec3::from_array(ext.map(|(lo, hi)| hi - lo + pad));
    ObjectBox { centre, size, rotation: DMat3::from_cols(a, b, up) }
}

/// The least-volume box whose vertical axis is within `max_tilt_deg` of `up`
/// (coarse 5 deg grid of axes, then 1 deg around the best; yaw by
/// [`tightest_box`]): a carton gets its faces, a head the box of its pose.
pub fn min_volume_box(points: &[DVec3], up: DVec3, max_tilt_deg: f64, pad: f64) -> ObjectBox {
    let step = points.len().div_ceil(3000).max(1);
    let sample: Vec<DVec3> = points.iter().copied().step_by(step).collect();
    let up = up.normalize();
    let (e1, e2) = (up.any_orthonormal_vector(), up.cross(up.any_orthonormal_vector()));
    let axis = |tilt: f64, az: f64| {
        let (t, a) = (tilt.to_radians(), az.to_radians());
        (up * t.cos() + (e1 * a.cos() + e2 * a.sin()) * t.sin()).normalize()
    };
    let volume = |b: &ObjectBox| b.size.x * b.size.y * b.size.z;
    let mut best = tightest_box(&sample, up, 0.0, pad);
    let mut best_axis = up;
    let mut tilt = 5.0;
    while tilt <= max_tilt_deg + 1e-9 {
        let n_az = ((360.0 * (tilt.to_radians()).sin() / 5.0).ceil() as usize).max(4);
        for k in 0..n_az {
            let a = axis(tilt, 360.0 * k as f64 / n_az as f64);
            let b = tightest_box(&sample, a, 0.0, pad);
            if volume(&b) < volume(&best) {
                (best, best_axis) = (b, a);
            }
        }
        tilt += 5.0;
    }
    // Refine: 1 deg steps within 3 deg of the best axis.
    let (f1, f2) = (best_axis.any_orthonormal_vector(), best_axis.cross(best_axis.any_orthonormal_vector()));
    for i in -3i32..=3 {
        for j in -3i32..=3 {
            let a = (best_axis + f1 * (i as f64).to_radians() + f2 * (j as f64).to_radians()).normalize();
            if a.dot(up) < max_tilt_deg.to_radians().cos() {
                continue;
            }
            let b = tightest_box(&sample, a, 0.0, pad);
            if volume(&b) < volume(&best) {
                (best, best_axis) = (b, a);
            }
        }
    }
    // Extents from every point along the chosen axes.
    let axes = [best.rotation.col(0), best.rotation.col(1), best.rotation.col(2)];
    let ext =
        axes.map(|ax| points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.dot(ax)), hi.max(p.dot(ax)))));
    let centre = axes.iter().zip(&ext).map(|(ax, (lo, hi))| *ax * ((lo + hi) / 2.0)).sum();
    let size = DVec3::from_array(ext.map(|(lo, hi)| hi - lo + pad));
    ObjectBox { centre, size, rotation: best.rotation }
}
