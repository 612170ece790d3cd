//! Crops (SPEC 3): resampling vs OpenCV's warpAffine on committed fixtures,
//! the crop camera vs projection of random 3D points, the pixel maps, errors.
mod geometry_common;

use geometry_common::{rng, Fixture};
use glam::{DVec2, DVec3};
use image::RgbImage;
use mfos::geometry::{
    crop_image, crop_with_intrinsics, normalize_chw, CropBox, GeometryError, Intrinsics, Pose, ProxyBox, IMAGENET_MEAN,
    IMAGENET_STD,
};
use rand::Rng;

#[test]
fn crops_match_opencv_warp_affine() {
    let fx = Fixture::load("crops.safetensors");
    let shape = fx.shape("image");
    let (h, w) = (shape[0] as u32, shape[1] as u32);
    let img = RgbImage::from_raw(w, h, fx.u8("image")).unwrap();
    let boxes = fx.f64("boxes");
    let mut worst_mean = 0.0f64;
    for (i, b) in boxes.chunks_exact(4).enumerate() {
        let (x0, y0, side, n) = (b[0], b[1], b[2], b[3] as usize);
        let crop = CropBox::new(x0, y0, side).unwrap();
        let ours = crop_image(&img, &crop, n).unwrap();
        let cv = fx.u8(&format!("crop_{i}"));
        assert_eq!(ours.as_raw().len(), cv.len(), "crop {i} size");
        let diffs: Vec<f64> = ours.as_raw().iter().zip(&cv).map(|(a, b)| (*a as f64 - *b as f64).abs()).collect();
        let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
        let max = diffs.iter().cloned().fold(0.0, f64::max);
        println!("crop {i:2}: x0={x0:7.2} y0={y0:7.2} L={side:6.2} N={n:2}  mean|diff|={mean:.4}  max|diff|={max}");
        assert!(mean <= 1.0, "crop {i}: mean abs diff {mean} > 1 grey level");
        assert!(max <= 8.0, "crop {i}: max abs diff {max}");
        worst_mean = worst_mean.max(mean);
    }
    println!("worst mean abs diff vs OpenCV: {worst_mean:.4}");
}

#[test]
fn crop_intrinsics_agree_with_projection() {
    let mut r = rng(7);
    for _ in 0..200 {
        let k = Intrinsics::new(
            r.random_range(300.0..900.0),
            r.random_range(300.0..900.0),
            r.random_range(200.0..400.0),
            r.random_range(150.0..300.0),
        );
        let crop =
            CropBox::new(r.random_range(-50.0..500.0), r.random_range(-50.0..400.0), r.random_range(20.0..400.0))
                .unwrap();
        let n = r.random_range(16..300usize);
        let kc = crop.intrinsics(&k, n);
        let p = DVec3::new(r.random_range(-0.3..0.3), r.random_range(-0.3..0.3), r.random_range(0.2..3.0));
        let (u, v) = k.project(p).unwrap();
        let full = DVec2::new(u, v);
        let (uc, vc) = kc.project(p).unwrap();
        let mapped = crop.full_to_crop(n, full);
        assert!((mapped - DVec2::new(uc, vc)).length() < 1e-9 * (1.0 + mapped.length()), "{mapped} vs ({uc}, {vc})");
        let back = crop.crop_to_full(n, mapped);
        assert!((back - full).length() < 1e-9 * (1.0 + full.length()));
        let m = crop.affine_full_to_crop(n);
        let am = DVec2::new(m[0][0] * u + m[0][1] * v + m[0][2], m[1][0] * u + m[1][1] * v + m[1][2]);
        assert!((am - mapped).length() < 1e-9 * (1.0 + am.length()));
    }
}

#[test]
fn crop_geometry_conventions() {
    // Crop pixel centre (0,0) of a crop aligned with the image, L == N, is pixel (0,0).
    let c = CropBox::new(0.0, 0.0, 10.0).unwrap();
    assert_eq!(c.crop_to_full(10, DVec2::ZERO), DVec2::ZERO);
    // L = 2N: crop pixel 0 covers full pixels 0..2, centre at 0.5.
    let c = CropBox::new(0.0, 0.0, 20.0).unwrap();
    assert_eq!(c.crop_to_full(10, DVec2::ZERO), DVec2::new(0.5, 0.5));
    // from_bbox: square of side s*max(w,h) centred on the box centre.
    let c = CropBox::from_bbox([10.0, 20.0, 40.0, 20.0], 1.2).unwrap();
    assert!((c.side - 48.0).abs() < 1e-12);
    assert!((c.x0 + c.side / 2.0 - 30.0).abs() < 1e-12 && (c.y0 + c.side / 2.0 - 30.0).abs() < 1e-12);
    // square_box: the square box that crops back to it (side 48 / 1.2 = 40, same centre).
    let b = c.square_box(1.2);
    assert!((b[0] - 10.0).abs() < 1e-12 && (b[1] - 10.0).abs() < 1e-12 && b[2] == b[3] && (b[2] - 40.0).abs() < 1e-12);
    let back = CropBox::from_bbox(b, 1.2).unwrap();
    assert!((back.x0 - c.x0).abs() < 1e-12 && (back.y0 - c.y0).abs() < 1e-12 && (back.side - c.side).abs() < 1e-12);
    // Reference crop from the projected proxy corners.
    let k = Intrinsics::new(500.0, 500.0, 319.5, 239.5);
    let pose = Pose::new(glam::DMat3::IDENTITY, DVec3::new(0.0, 0.0, 1.0));
    let proxy = ProxyBox { centre: [0.0; 3], size: [0.2, 0.2, 0.2] };
    let c = CropBox::for_proxy(&k, &pose, &proxy, 1.0).unwrap();
    // Nearest face at z = 0.9: half width 500 * 0.1 / 0.9 px around the principal point.
    let half = 500.0 * 0.1 / 0.9;
    assert!((c.side - 2.0 * half).abs() < 1e-9, "{c:?}");
    assert!((c.x0 - (319.5 + 0.5 - half)).abs() < 1e-9);
    let behind = Pose::new(glam::DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.05));
    assert!(matches!(CropBox::for_proxy(&k, &behind, &proxy, 1.2), Err(GeometryError::CornerBehindCamera { .. })));
}

#[test]
fn crop_edge_cases_and_errors() {
    let img = RgbImage::from_pixel(8, 6, image::Rgb([200, 100, 50]));
    // Fully outside: black.
    let out = crop_image(&img, &CropBox::new(100.0, 100.0, 5.0).unwrap(), 4).unwrap();
    assert!(out.as_raw().iter().all(|v| *v == 0));
    // Identity crop reproduces the image.
    let id = crop_image(&img, &CropBox::new(0.0, 0.0, 8.0).unwrap(), 8).unwrap();
    assert_eq!(&id.as_raw()[..3], &[200, 100, 50]);
    assert!(matches!(CropBox::new(0.0, 0.0, 0.0), Err(GeometryError::InvalidCrop { .. })));
    assert!(matches!(CropBox::new(f64::NAN, 0.0, 1.0), Err(GeometryError::InvalidCrop { .. })));
    assert!(matches!(CropBox::from_bbox([0.0, 0.0, 0.0, 0.0], 1.2), Err(GeometryError::InvalidBox { .. })));
    assert!(matches!(CropBox::from_bbox([0.0, 0.0, 1.0, 1.0], -1.0), Err(GeometryError::InvalidScale(_))));
    assert!(matches!(CropBox::from_points(&[], 1.2), Err(GeometryError::NoPoints(0))));
    let bad = CropBox { x0: 0.0, y0: 0.0, side: -3.0 };
    assert!(crop_image(&img, &bad, 4).is_err());
    assert!(matches!(
        crop_image(&img, &CropBox::new(0.0, 0.0, 4.0).unwrap(), 0),
        Err(GeometryError::InvalidOutputSize(0))
    ));
    let k = Intrinsics::new(0.0, 1.0, 0.0, 0.0);
    let e = crop_with_intrinsics(&img, &k, &CropBox::new(0.0, 0.0, 4.0).unwrap(), 4).unwrap_err();
    assert!(e.to_string().contains("intrinsics"), "{e}");
}

#[test]
fn normalize_chw_layout_and_values() {
    let mut img = RgbImage::new(3, 2);
    img.put_pixel(2, 1, image::Rgb([255, 0, 128]));
    let t = normalize_chw(&img);
    assert_eq!(t.len(), 3 * 6);
    let (row, col, width) = (1, 2, 3);
    let idx = row * width + col;
    assert!((t[idx] - (1.0 - IMAGENET_MEAN[0]) / IMAGENET_STD[0]).abs() < 1e-6);
    assert!((t[6 + idx] - (0.0 - IMAGENET_MEAN[1]) / IMAGENET_STD[1]).abs() < 1e-6);
    assert!((t[12 + idx] - (128.0 / 255.0 - IMAGENET_MEAN[2]) / IMAGENET_STD[2]).abs() < 1e-6);
    assert!((t[0] - (0.0 - IMAGENET_MEAN[0]) / IMAGENET_STD[0]).abs() < 1e-6);
}
