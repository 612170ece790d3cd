//! Lens undistortion of the capture import against OpenCV's `undistort`
//! (`weights_convert/cv_fixtures.py`), for the lens parameters of two shared
//! real captures (tensorf_mydata: OPENCV k1 k2 p1 p2; beer_can: SIMPLE_RADIAL).

mod geometry_common;

use geometry_common::Fixture;
use mfos::capture::undistort::undistort_rgb;
use mfos::data::capture::{CaptureCamera, Distortion};
use mfos::geometry::Intrinsics;

#[test]
fn undistort_matches_opencv_on_the_shared_captures_lenses() {
    let fx = Fixture::load("undistort.safetensors");
    for i in 0..2 {
        let shape = fx.shape(&format!("image_{i}"));
        let (h, w) = (shape[0] as u32, shape[1] as u32);
        let img = image::RgbImage::from_raw(w, h, fx.u8(&format!("image_{i}"))).unwrap();
        let want = fx.u8(&format!("undistorted_{i}"));
        let k = fx.f64(&format!("k_{i}"));
        let d = fx.f64(&format!("dist_{i}"));
        let cam = CaptureCamera {
            k: Intrinsics::new(k[0], k[4], k[2], k[5]),
            width: w,
            height: h,
            distortion: Distortion { k1: d[0], k2: d[1], p1: d[2], p2: d[3] },
        };
        let got = undistort_rgb(&img, &cam).into_raw();
        let diff: Vec<i32> = got.iter().zip(&want).map(|(a, b)| (*a as i32 - *b as i32).abs()).collect();
        let max = *diff.iter().max().unwrap();
        let mean = diff.iter().sum::<i32>() as f64 / diff.len() as f64;
        let over1 = diff.iter().filter(|d| **d > 1).count() as f64 / diff.len() as f64;
        // Against the input: the lens moves pixels by more than rounding.
        let moved = img.as_raw().iter().zip(&want).filter(|(a, b)| a != b).count() as f64 / diff.len() as f64;
        eprintln!(
            "undistort case {i} ({w} x {h}, {d:?}): vs OpenCV max abs {max}, mean {mean:.3}, {:.2} % over 1 level; \
             {:.1} % of OpenCV's pixels differ from the input",
            100.0 * over1,
            100.0 * moved
        );
        // OpenCV's remap interpolates in fixed point (5 fractional bits):
        // off by one level here and there, more only at hard edges.
        assert!(mean < 0.5 && over1 < 0.02, "case {i}: mean {mean:.3}, {:.2} % over 1", 100.0 * over1);
        assert!(moved > 0.3, "case {i}: the fixture barely distorts ({:.1} %)", 100.0 * moved);
    }
}
