//! Visualization: box pixels land where the projection says, clipping never
//! panics, map colours, and the composed figure's layout.

use glam::{DMat3, DVec2, DVec3};
use image::{Rgb, RgbImage};
use mfos::geometry::{Intrinsics, Pose, ProxyBox};
use mfos::viz::{self, EstimateParts, MapView, RefThumb, BOX_EDGES, GREEN, PANEL_GAP};

fn camera() -> Intrinsics {
    Intrinsics::new(200.0, 210.0, 99.5, 101.0)
}

fn proxy() -> ProxyBox {
    ProxyBox { centre: [0.01, -0.02, 0.0], size: [0.4, 0.3, 0.2] }
}

fn pose() -> Pose {
    Pose::new(DMat3::from_axis_angle(DVec3::new(1.0, 1.0, 0.2).normalize(), 0.5), DVec3::new(0.02, 0.01, 1.0))
}

fn projected_edges(k: &Intrinsics, pose: &Pose, p: &ProxyBox) -> Vec<(DVec2, DVec2)> {
    let c = p.corners().map(|c| {
        let (u, v) = k.project(pose.apply(c)).unwrap();
        DVec2::new(u, v)
    });
    BOX_EDGES.iter().map(|&(i, j)| (c[i], c[j])).collect()
}

fn dist(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
    (p - (a + ab * t)).length()
}

fn is_black(px: &Rgb<u8>) -> bool {
    px.0 == [0, 0, 0]
}

#[test]
fn box_pixels_land_on_the_projected_edges() {
    let (k, pose, proxy) = (camera(), pose(), proxy());
    let mut img = RgbImage::new(200, 200);
    viz::draw_box(&mut img, &k, &pose, &proxy, GREEN);
    let edges = projected_edges(&k, &pose, &proxy);
    let (mut on, mut off) = (0, 0);
    for (x, y, px) in img.enumerate_pixels() {
        let p = DVec2::new(x as f64, y as f64);
        let d = edges.iter().map(|&(a, b)| dist(p, a, b)).fold(f64::INFINITY, f64::min);
        if d <= 0.5 {
            // Fully covered by a 2 px line: exactly the line colour.
            assert_eq!(px.0, GREEN.0, "pixel ({x}, {y}) at {d:.2} px from an edge");
            on += 1;
        } else if d > 1.5 + 1e-9 {
            assert!(is_black(px), "pixel ({x}, {y}) at {d:.2} px from every edge is {px:?}");
            off += 1;
        }
    }
    assert!(on > 300 && off > 30000, "on {on}, off {off}");
}

#[test]
fn corners_behind_the_camera_are_clipped() {
    let (k, proxy) = (camera(), proxy());
    // The camera sits inside the box: half of the corners are behind it; the
    // front face (z = 0.15) is seen with a wide image.
    let inside = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.05));
    let wide = Intrinsics::new(200.0, 200.0, 399.5, 399.5);
    let mut img = RgbImage::new(800, 800);
    viz::draw_box(&mut img, &wide, &inside, &proxy, GREEN);
    let (u, v) = wide.project(inside.apply(proxy.corners()[7])).unwrap();
    assert_eq!(img.get_pixel(u.round() as u32, v.round() as u32).0, GREEN.0);

    // Entirely behind: nothing drawn.
    let behind = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -1.0));
    let mut img = RgbImage::new(200, 200);
    viz::draw_box(&mut img, &k, &behind, &proxy, GREEN);
    assert!(img.pixels().all(is_black));

    // Corners just in front of the camera project to enormous coordinates.
    let grazing = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.1 + 1e-9));
    let mut img = RgbImage::new(200, 200);
    viz::draw_box(&mut img, &k, &grazing, &proxy, GREEN);

    // Non-finite poses and empty images are ignored.
    let nan = Pose::new(DMat3::IDENTITY, DVec3::new(f64::NAN, 0.0, 1.0));
    viz::draw_box(&mut img, &k, &nan, &proxy, GREEN);
    viz::draw_box(&mut RgbImage::new(0, 0), &k, &pose(), &proxy, GREEN);
}

#[test]
fn a_horizontal_line_is_two_pixels_thick() {
    let mut img = RgbImage::new(20, 10);
    viz::draw_line(&mut img, DVec2::new(2.0, 4.5), DVec2::new(17.0, 4.5), GREEN, 2.0);
    for x in 2..=17 {
        assert_eq!(img.get_pixel(x, 4).0, GREEN.0);
        assert_eq!(img.get_pixel(x, 5).0, GREEN.0);
        assert!(is_black(img.get_pixel(x, 2)) && is_black(img.get_pixel(x, 7)));
    }
}

#[test]
fn coordinate_and_confidence_colours() {
    let n = 2;
    // Pixel 0: (-1, 0, 1); pixel 1: masked; pixel 2: NaN; pixel 3: (1, 1, -1).
    let coords = vec![-1.0, 0.5, 0.0, 1.0, 0.0, 0.5, 0.0, 1.0, 1.0, 0.5, f32::NAN, -1.0];
    let valid = [true, false, true, true];
    let img = viz::coords_to_rgb(&coords, n, n, Some(&valid)).unwrap();
    assert_eq!(img.get_pixel(0, 0).0, [0, 128, 255]);
    assert_eq!(img.get_pixel(1, 0).0, [0, 0, 0]);
    assert_eq!(img.get_pixel(0, 1).0, [0, 0, 0]);
    assert_eq!(img.get_pixel(1, 1).0, [255, 255, 0]);
    assert!(viz::coords_to_rgb(&coords[..11], n, n, None).is_err());

    let conf = [0.0, 0.5, 2.0, f32::NAN];
    let img = viz::confidence_to_rgb(&conf, 2, 2, 0.0, 2.0).unwrap();
    assert_eq!(img.get_pixel(0, 0).0, [68, 1, 84]);
    assert_eq!(img.get_pixel(0, 1).0, [253, 231, 37]);
    assert_eq!(img.get_pixel(1, 1).0, [0, 0, 0]);
    // Viridis gets brighter along the ramp.
    let luma = |c: Rgb<u8>| 0.3 * c.0[0] as f64 + 0.59 * c.0[1] as f64 + 0.11 * c.0[2] as f64;
    for i in 0..20 {
        assert!(luma(viz::viridis(i as f64 / 20.0)) < luma(viz::viridis((i + 1) as f64 / 20.0)));
    }
}

#[test]
fn thumbnail_strip_wraps_rows() {
    let thumbs: Vec<RgbImage> = (0..10).map(|i| RgbImage::from_pixel(50, 40, Rgb([i * 20, 0, 0]))).collect();
    let strip = viz::thumbnail_strip(&thumbs, 20, 100, 4);
    assert_eq!(strip.dimensions(), (4 * 20 + 3 * 4, 3 * 20 + 2 * 4));
    assert_eq!(strip.get_pixel(24 + 10, 10).0, [20, 0, 0]); // second thumbnail
    assert_eq!(strip.get_pixel(10, 24 + 10).0, [80, 0, 0]); // first of the second row
}

#[test]
fn estimate_figure_layout() {
    let k = Intrinsics::new(150.0, 150.0, 79.5, 59.5);
    let proxy = ProxyBox { centre: [0.0; 3], size: [0.1, 0.1, 0.1] };
    let pred = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.6));
    let gt = Pose::new(DMat3::IDENTITY, DVec3::new(0.01, 0.0, 0.6));
    let query = RgbImage::new(160, 120);
    let n = 32;
    let coords: Vec<f32> = (0..3 * n * n).map(|i| ((i % 7) as f32 / 3.0) - 1.0).collect();
    let conf: Vec<f32> = (0..n * n).map(|i| (i % n) as f32 / n as f32).collect();
    let ref_img = RgbImage::new(64, 64);
    let ref_k = Intrinsics::new(100.0, 100.0, 31.5, 31.5);
    let mut parts = EstimateParts::new(&query, k, proxy);
    parts.pred = Some(pred);
    parts.gt = Some(gt);
    parts.coords = Some(MapView { data: &coords, width: n, height: n });
    parts.conf = Some(MapView { data: &conf, width: n, height: n });
    parts.conf_threshold = 0.5;
    parts.refs = (0..5).map(|_| RefThumb { image: &ref_img, k: ref_k, pose: pred }).collect();
    let fig = viz::estimate_figure(&parts).unwrap();
    let top_w = 160 + PANEL_GAP + 120 + PANEL_GAP + 120;
    let thumb = 32; // max(120 / 4, 32)
    assert_eq!(fig.dimensions(), (top_w, 120 + PANEL_GAP + thumb));

    // The predicted box is drawn in green where its edges project.
    let c = proxy.corners().map(|c| k.project(pred.apply(c)).unwrap());
    let mid = ((c[0].0 + c[1].0) / 2.0, (c[0].1 + c[1].1) / 2.0);
    assert_eq!(fig.get_pixel(mid.0.round() as u32, mid.1.round() as u32).0, GREEN.0);

    // Coordinate panel: nearest-neighbour enlargement, masked where conf < 0.5.
    let x0 = 160 + PANEL_GAP;
    let map = viz::coords_to_rgb(&coords, n, n, Some(&viz::confidence_mask(&conf, 0.5))).unwrap();
    for (px, py) in [(10u32, 10u32), (100, 50), (119, 119)] {
        let (sx, sy) = (px * n as u32 / 120, py * n as u32 / 120);
        assert_eq!(fig.get_pixel(x0 + px, py).0, map.get_pixel(sx, sy).0, "at ({px}, {py})");
    }
    // Reference strip: the proxy box is drawn on the thumbnails.
    let strip_y = 120 + PANEL_GAP;
    let any_drawn = (0..thumb).any(|y| (0..thumb).any(|x| !is_black(fig.get_pixel(x, strip_y + y))));
    assert!(any_drawn);
}
