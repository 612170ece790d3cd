//! Reference view selection (SPEC 7): farthest-point sampling of viewing directions.
use glam::{DMat3, DVec3};
use mfos::geometry::{farthest_point_sampling, select_views, viewing_direction, FpsStart, GeometryError, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A camera at `dist` along direction `dir` (object frame) looking at the origin.
fn look_from(dir: DVec3, dist: f64) -> Pose {
    let z = -dir.normalize(); // camera z axis points at the object
    let up = if z.cross(DVec3::Y).length() > 1e-6 { DVec3::Y } else { DVec3::X };
    let x = up.cross(z).normalize();
    let y = z.cross(x);
    // Rows of R are the camera axes in the object frame.
    let r = DMat3::from_cols(x, y, z).transpose();
    let c = dir.normalize() * dist;
    Pose::new(r, -(r * c))
}

#[test]
fn axis_views_are_picked_first_among_clusters() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let axes = [DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
    let mut poses = Vec::new();
    let mut axis_idx = Vec::new();
    // Many views clustered within ~5 deg of a few directions near +x, +z...
    for axis in axes {
        for _ in 0..20 {
            let jitter =
                DVec3::new(rng.random_range(-0.08..0.08), rng.random_range(-0.08..0.08), rng.random_range(-0.08..0.08));
            poses.push(look_from((axis + DVec3::new(0.4, 0.4, 0.4) + jitter).normalize(), rng.random_range(0.5..1.5)));
        }
        // ... and the 6 axis-aligned views, interleaved at arbitrary positions.
        axis_idx.push(poses.len());
        poses.push(look_from(axis, 1.0));
    }
    for start in [FpsStart::Index(axis_idx[0]), FpsStart::Index(axis_idx[3])] {
        let sel = select_views(&poses, DVec3::ZERO, 6, start).unwrap();
        let mut got = sel.clone();
        got.sort();
        assert_eq!(got, axis_idx, "start {start:?}: selected {sel:?}");
    }
    // The directions themselves.
    let d = viewing_direction(&poses[axis_idx[4]], DVec3::ZERO).unwrap();
    assert!((d - DVec3::Z).length() < 1e-12);
}

#[test]
fn fps_properties() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let dirs: Vec<DVec3> = (0..200)
        .map(|_| DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)))
        .filter(|d: &DVec3| d.length() > 0.1)
        .collect();
    // Seeded start: deterministic, and different seeds usually differ.
    let a = farthest_point_sampling(&dirs, 16, FpsStart::Seeded(1)).unwrap();
    assert_eq!(a, farthest_point_sampling(&dirs, 16, FpsStart::Seeded(1)).unwrap());
    let b = farthest_point_sampling(&dirs, 16, FpsStart::Seeded(2)).unwrap();
    assert_ne!(a, b);
    // No duplicates; greedy: each new pick's min angle is non-increasing.
    let mut s = a.clone();
    s.sort();
    s.dedup();
    assert_eq!(s.len(), 16);
    let ang = |x: DVec3, y: DVec3| x.normalize().dot(y.normalize()).clamp(-1.0, 1.0).acos();
    let mut prev = f64::INFINITY;
    for i in 1..a.len() {
        let m = a[..i].iter().map(|&j| ang(dirs[a[i]], dirs[j])).fold(f64::INFINITY, f64::min);
        assert!(m <= prev + 1e-12);
        prev = m;
    }
    // First: starts at 0; second pick is the farthest from it.
    let f = farthest_point_sampling(&dirs, 2, FpsStart::First).unwrap();
    assert_eq!(f[0], 0);
    let far = (0..dirs.len()).max_by(|&x, &y| ang(dirs[0], dirs[x]).total_cmp(&ang(dirs[0], dirs[y]))).unwrap();
    assert_eq!(f[1], far);
    // Fewer views than K: all, once each.
    let all = farthest_point_sampling(&dirs[..5], 16, FpsStart::First).unwrap();
    assert_eq!(all.len(), 5);
    assert!(farthest_point_sampling(&[], 4, FpsStart::First).unwrap().is_empty());
}

#[test]
fn view_errors() {
    // Camera at the object centre has no direction.
    let p = Pose::new(DMat3::IDENTITY, DVec3::ZERO);
    assert_eq!(select_views(&[p], DVec3::ZERO, 1, FpsStart::First), Err(GeometryError::DegenerateView(0)));
    let q = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, f64::NAN));
    assert_eq!(
        select_views(&[look_from(DVec3::X, 1.0), q], DVec3::ZERO, 2, FpsStart::First),
        Err(GeometryError::DegenerateView(1))
    );
    assert!(farthest_point_sampling(&[DVec3::X], 1, FpsStart::Index(3)).is_err());
}
