//! Metrics (SPEC 8) on hand-computed cases, including a symmetric object
//! where ADD-S is 0 and ADD is not, and the exact k-d tree nearest neighbour.
use glam::{DMat3, DVec3};
use mfos::geometry::{
    add, add_correct, add_s, cm_deg, model_diameter, proj2d, rotation_error_deg, translation_error, GeometryError,
    Intrinsics, ModelIndex, Pose,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn cube_corners(h: f64) -> Vec<DVec3> {
    (0..8)
        .map(|i| {
            DVec3::new(
                if i & 1 != 0 { h } else { -h },
                if i & 2 != 0 { h } else { -h },
                if i & 4 != 0 { h } else { -h },
            )
        })
        .collect()
}

#[test]
fn add_and_translation_hand_computed() {
    let model = cube_corners(0.05);
    let gt = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1.0));
    let est = Pose::new(DMat3::IDENTITY, DVec3::new(0.003, 0.004, 1.0));
    assert!((add(&model, &gt, &est).unwrap() - 0.005).abs() < 1e-12);
    assert!((add_s(&model, &gt, &est).unwrap() - 0.005).abs() < 1e-12);
    assert!((translation_error(&gt, &est) - 0.005).abs() < 1e-12);
    assert!(rotation_error_deg(&gt, &est).abs() < 1e-6);
    assert!(cm_deg(&gt, &est, 1.0));
    let est2 = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1.02));
    assert!(!cm_deg(&gt, &est2, 1.0) && cm_deg(&gt, &est2, 3.0));
    assert!((model_diameter(&model).unwrap() - 0.1 * 3f64.sqrt()).abs() < 1e-12);
    assert!(add_correct(0.005, 0.1, 0.1) && !add_correct(0.011, 0.1, 0.1));
}

#[test]
fn symmetric_object_add_s_zero_add_not() {
    // A cube rotated by 90 deg about z maps its vertex set onto itself.
    let model = cube_corners(0.05);
    let gt = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1.0));
    let est = Pose::new(DMat3::from_rotation_z(std::f64::consts::FRAC_PI_2), DVec3::new(0.0, 0.0, 1.0));
    let adds = add_s(&model, &gt, &est).unwrap();
    let a = add(&model, &gt, &est).unwrap();
    assert!(adds < 1e-12, "ADD-S {adds}");
    // Each corner moves to its neighbour along x or y: distance 0.1 m.
    assert!((a - 0.1).abs() < 1e-12, "ADD {a}");
    assert!((rotation_error_deg(&gt, &est) - 90.0).abs() < 1e-9);
    assert!(!cm_deg(&gt, &est, 5.0));
}

#[test]
fn rotation_error_hand_computed() {
    let gt = Pose::new(DMat3::from_rotation_x(0.3), DVec3::Z);
    for deg in [0.0f64, 1.0, 10.0, 90.0, 179.0, 180.0] {
        let est = Pose::new(DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 2.0) / 3.0, deg.to_radians()) * gt.r, DVec3::Z);
        assert!((rotation_error_deg(&gt, &est) - deg).abs() < 1e-5, "{deg}");
    }
}

#[test]
fn proj2d_hand_computed() {
    let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0);
    let model = cube_corners(0.05);
    let gt = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1.0));
    // A lateral shift of 1 mm in x shifts every projection by 500 * 0.001 / z.
    let est = Pose::new(DMat3::IDENTITY, DVec3::new(0.001, 0.0, 1.0));
    let expect = (500.0 * 0.001 / 0.95 + 500.0 * 0.001 / 1.05) / 2.0;
    assert!((proj2d(&model, &k, &gt, &est).unwrap() - expect).abs() < 1e-12);
    // Behind the camera: infinite.
    let behind = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -1.0));
    assert_eq!(proj2d(&model, &k, &gt, &behind).unwrap(), f64::INFINITY);
}

#[test]
fn add_s_kdtree_is_exact_and_fast() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let model: Vec<DVec3> = (0..10_000)
        .map(|_| DVec3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.05..0.05), rng.random_range(-0.03..0.03)))
        .collect();
    let idx = ModelIndex::new(&model).unwrap();
    let gt = Pose::new(DMat3::from_rotation_y(0.2), DVec3::new(0.0, 0.0, 0.8));
    let est = Pose::new(DMat3::from_rotation_y(0.23) * DMat3::from_rotation_x(0.05), DVec3::new(0.004, -0.002, 0.81));
    let fast = idx.add_s(&gt, &est).unwrap();
    // Brute force on a subset of query vertices vs the tree.
    let rt = est.r.transpose();
    for x in model.iter().step_by(97) {
        let q = rt * (gt.apply(*x) - est.t);
        let brute = model.iter().map(|y| y.distance(q)).fold(f64::INFINITY, f64::min);
        assert_eq!(idx.nearest_distance(q), brute);
    }
    let brute_adds: f64 = model
        .iter()
        .take(500)
        .map(|x| {
            let p = gt.apply(*x);
            model.iter().map(|y| est.apply(*y).distance(p)).fold(f64::INFINITY, f64::min)
        })
        .sum::<f64>()
        / 500.0;
    let tree_adds: f64 =
        model.iter().take(500).map(|x| idx.nearest_distance(rt * (gt.apply(*x) - est.t))).sum::<f64>() / 500.0;
    assert!((brute_adds - tree_adds).abs() < 1e-12);
    // Its speed against brute force is measured by examples/bench_geometry.rs.
    assert!(fast <= idx.add(&gt, &est).unwrap());
}

#[test]
fn metric_errors() {
    let gt = Pose::new(DMat3::IDENTITY, DVec3::Z);
    assert_eq!(add(&[], &gt, &gt), Err(GeometryError::EmptyModel));
    assert_eq!(add_s(&[], &gt, &gt), Err(GeometryError::EmptyModel));
    assert_eq!(add(&[DVec3::NAN], &gt, &gt), Err(GeometryError::NonFiniteModel(0)));
    let bad = Pose::new(DMat3::IDENTITY, DVec3::new(f64::NAN, 0.0, 0.0));
    assert!(add(&[DVec3::ZERO], &gt, &bad).is_err());
    assert!(proj2d(&[DVec3::ZERO], &Intrinsics::new(0.0, 1.0, 0.0, 0.0), &gt, &gt).is_err());
}
