//! Reference-set JSON: round trip, relative paths, and one test per kind of
//! malformed input (the message must name the file, the line and the field).

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use mfos::data::{DataError, RefSet, RefView};
use mfos::geometry::{Intrinsics, Pose, ProxyBox, ProxyKind};

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mfos_data_refset_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sample(dir: &Path) -> RefSet {
    let r = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
    RefSet {
        proxy: ProxyBox { centre: [0.01, -0.02, 0.03], size: [0.1, 0.2, 0.05] },
        kind: ProxyKind::Ellipsoid,
        views: vec![
            RefView {
                image: dir.join("rgb").join("000000.png"),
                k: Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899),
                pose: Pose::new(r, DVec3::new(0.1, -0.05, 0.8)),
                bbox: Some([100.0, 120.5, 64.0, 80.0]),
            },
            RefView {
                image: PathBuf::from("/abs/elsewhere/img.jpg"),
                k: Intrinsics::new(600.0, 600.0, 320.0, 240.0),
                pose: Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.5)),
                bbox: None,
            },
        ],
    }
}

#[test]
fn round_trip_is_exact_and_paths_are_relative_to_the_file() {
    let dir = tmp_dir("roundtrip");
    let set = sample(&dir);
    let path = dir.join("refs.json");
    set.save(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"image\": \"rgb/000000.png\""), "{text}");
    assert!(text.contains("\"image\": \"/abs/elsewhere/img.jpg\""), "{text}");
    assert!(text.contains("\"kind\": \"ellipsoid\""));
    assert!(!text.contains("\"box\": null"));
    let back = RefSet::load(&path).unwrap();
    assert_eq!(back, set);
}

#[test]
fn relative_paths_climb_out_of_the_json_folder() {
    let dir = tmp_dir("climb");
    let mut set = sample(&dir);
    set.views[0].image = dir.join("scene").join("rgb").join("000003.png");
    let path = dir.join("refsets").join("obj_000001.json");
    set.save(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"image\": \"../scene/rgb/000003.png\""), "{text}");
    let back = RefSet::load(&path).unwrap();
    // The loaded path is the folder joined with the relative path.
    assert_eq!(back.views[0].image, dir.join("refsets").join("../scene/rgb/000003.png"));
    assert_eq!(back.views[0].pose, set.views[0].pose);
}

#[test]
fn kind_defaults_to_cuboid_and_box_is_optional() {
    let text = r#"{"proxy": {"centre": [0, 0, 0], "size": [1, 1, 1]},
        "views": [{"image": "a.png", "K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "R": [1, 0, 0, 0, 1, 0, 0, 0, 1], "t": [0, 0, 1]}]}"#;
    let set = RefSet::from_json(text, Path::new("dir/x.json")).unwrap();
    assert_eq!(set.kind, ProxyKind::Cuboid);
    assert_eq!(set.views[0].bbox, None);
    assert_eq!(set.views[0].image, Path::new("dir/a.png"));
}

const ID: &str = "[1, 0, 0, 0, 1, 0, 0, 0, 1]";
const K: &str = "[500, 0, 320, 0, 500, 240, 0, 0, 1]";

fn view(image: &str, k: &str, r: &str, t: &str, extra: &str) -> String {
    format!(r#"    {{"image": {image}, "K": {k}, "R": {r}, "t": {t}{extra}}}"#)
}

fn good_view() -> String {
    view("\"a.png\"", K, ID, "[0, 0, 1]", "")
}

/// A file with the proxy on line 2 and view `i` on line `4 + i`.
fn doc(proxy: &str, views: &[String]) -> String {
    format!("{{\n  \"proxy\": {proxy},\n  \"views\": [\n{}\n  ]\n}}\n", views.join(",\n"))
}

const PROXY: &str = r#"{"centre": [0, 0, 0], "size": [0.1, 0.1, 0.1], "kind": "cuboid"}"#;

fn error_of(text: &str) -> String {
    match RefSet::from_json(text, Path::new("bad.json")) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn short_k_names_field_and_line() {
    let views = [good_view(), view("\"b.png\"", "[1, 0, 0, 0, 1, 0]", ID, "[0, 0, 1]", "")];
    assert_eq!(error_of(&doc(PROXY, &views)), "bad.json:5: views[1].K: expected 9 numbers, got 6");
}

#[test]
fn missing_field() {
    let views = [
        good_view(),
        good_view(),
        r#"    {"image": "a.png", "K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "R": [1, 0, 0, 0, 1, 0, 0, 0, 1]}"#.to_string(),
    ];
    assert_eq!(error_of(&doc(PROXY, &views)), "bad.json:6: views[2].t: missing field");
    assert_eq!(error_of("{\"views\": []}"), "bad.json:1: proxy: missing field");
}

#[test]
fn rotation_not_orthonormal_names_the_view() {
    let views =
        [good_view(), good_view(), good_view(), view("\"d.png\"", K, "[1, 0.2, 0, 0, 1, 0, 0, 0, 1]", "[0, 0, 1]", "")];
    let e = error_of(&doc(PROXY, &views));
    assert!(e.starts_with("bad.json:7: views[3].R: not a rotation: max |R^T R - I| = "), "{e}");
}

#[test]
fn reflection_is_not_a_rotation() {
    let views = [view("\"a.png\"", K, "[-1, 0, 0, 0, 1, 0, 0, 0, 1]", "[0, 0, 1]", "")];
    let e = error_of(&doc(PROXY, &views));
    assert!(e.starts_with("bad.json:4: views[0].R: not a rotation: determinant"), "{e}");
}

#[test]
fn non_positive_size() {
    let proxy = r#"{"centre": [0, 0, 0], "size": [0.1, 0, 0.1]}"#;
    let e = error_of(&doc(proxy, &[good_view()]));
    assert!(e.starts_with("bad.json:2: proxy.size: sizes must be positive"), "{e}");
}

#[test]
fn singular_k() {
    let views = [view("\"a.png\"", "[0, 0, 320, 0, 500, 240, 0, 0, 1]", ID, "[0, 0, 1]", "")];
    let e = error_of(&doc(PROXY, &views));
    assert!(e.starts_with("bad.json:4: views[0].K: not invertible"), "{e}");
    let views = [view("\"a.png\"", "[500, 0, 320, 0, 500, 240, 0, 0, 2]", ID, "[0, 0, 1]", "")];
    let e = error_of(&doc(PROXY, &views));
    assert!(e.starts_with("bad.json:4: views[0].K: not a pinhole matrix"), "{e}");
}

#[test]
fn non_finite_number() {
    let views = [good_view(), view("\"a.png\"", K, ID, "[0, 0, 1e999]", "")];
    assert_eq!(error_of(&doc(PROXY, &views)), "bad.json:5: views[1].t[2]: not a finite number");
}

#[test]
fn wrong_types() {
    let views = [view("5", K, ID, "[0, 0, 1]", "")];
    assert_eq!(error_of(&doc(PROXY, &views)), "bad.json:4: views[0].image: expected a string, got a number");
    let views = [view("\"a.png\"", K, ID, "[0, \"x\", 1]", "")];
    assert_eq!(error_of(&doc(PROXY, &views)), "bad.json:4: views[0].t[1]: expected a number, got a string");
    assert_eq!(
        error_of(&doc(PROXY, &[]).replace("\"views\": [\n\n  ]", "\"views\": {}")),
        "bad.json:3: views: expected an array, got an object"
    );
}

#[test]
fn bad_box_and_kind() {
    let views = [view("\"a.png\"", K, ID, "[0, 0, 1]", r#", "box": [0, 0, 0, 10]"#)];
    let e = error_of(&doc(PROXY, &views));
    assert!(e.starts_with("bad.json:4: views[0].box: width and height must be positive"), "{e}");
    let proxy = r#"{"centre": [0, 0, 0], "size": [1, 1, 1], "kind": "sphere"}"#;
    let e = error_of(&doc(proxy, &[good_view()]));
    assert_eq!(e, "bad.json:2: proxy.kind: unknown proxy kind \"sphere\" (cuboid or ellipsoid)");
}

#[test]
fn syntax_error_has_line_and_column() {
    let text = doc(PROXY, &[good_view()]).replace("\"views\": [", "\"views\" [");
    assert_eq!(error_of(&text), "bad.json:3:11: invalid JSON: expected ':' after the key");
    let e = error_of("{\"proxy\": ");
    assert!(e.starts_with("bad.json:1:11: invalid JSON: unexpected end of file"), "{e}");
}

#[test]
fn missing_file_names_it() {
    let e = RefSet::load("/nonexistent/dir/refs.json").unwrap_err();
    assert!(matches!(e, DataError::Io { .. }));
    assert!(e.to_string().starts_with("/nonexistent/dir/refs.json: "), "{e}");
}

#[test]
fn save_refuses_invalid_sets() {
    let dir = tmp_dir("invalid");
    let mut set = sample(&dir);
    set.views[1].pose.r = DMat3::from_diagonal(DVec3::new(1.0, 1.0, 2.0));
    let e = set.save(dir.join("x.json")).unwrap_err().to_string();
    assert!(e.contains("views[1].R") && e.contains("not a rotation"), "{e}");
    assert!(!dir.join("x.json").exists());
}
