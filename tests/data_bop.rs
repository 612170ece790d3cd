//! BOP: writer -> reader round trip (mm in files, metres in memory), located
//! errors, and PLY reading/writing (ASCII, binary LE/BE, odd layouts).

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use image::{Rgb, RgbImage};
use mfos::data::bop::{ContinuousSymmetry, SceneId};
use mfos::data::ply::{encode_ply, parse_ply, read_ply};
use mfos::data::{BopCamera, BopDataset, BopWriter, ModelInfo, ObjectAnnotation, PlyFormat, PlyMesh, SceneCamera};
use mfos::geometry::{Intrinsics, Pose};

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mfos_data_bop_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn cube_mesh_m() -> PlyMesh {
    let mut vertices = Vec::new();
    for i in 0..8 {
        vertices.push([
            if i & 1 != 0 { 0.03 } else { -0.01 },
            if i & 2 != 0 { 0.02 } else { -0.02 },
            if i & 4 != 0 { 0.05 } else { 0.0 },
        ]);
    }
    let faces = vec![
        [0, 1, 3],
        [0, 3, 2],
        [4, 6, 7],
        [4, 7, 5],
        [0, 4, 5],
        [0, 5, 1],
        [2, 3, 7],
        [2, 7, 6],
        [0, 2, 6],
        [0, 6, 4],
        [1, 5, 7],
        [1, 7, 3],
    ];
    PlyMesh { vertices, normals: None, colors: Some(vec![[10, 20, 30]; 8]), faces }
}

fn info(obj_id: u32) -> ModelInfo {
    ModelInfo {
        obj_id,
        min: [-0.01, -0.02, 0.0],
        size: [0.04, 0.04, 0.05],
        diameter: 0.0748,
        symmetries_discrete: if obj_id == 2 {
            vec![[-1.0, 0.0, 0.0, 0.01, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]]
        } else {
            vec![]
        },
        symmetries_continuous: if obj_id == 3 {
            vec![ContinuousSymmetry { axis: [0.0, 0.0, 1.0], offset: [0.0, 0.0, 0.002] }]
        } else {
            vec![]
        },
    }
}

fn pose(a: f64, t: [f64; 3]) -> Pose {
    Pose::new(DMat3::from_axis_angle(DVec3::new(0.3, -1.0, 0.5).normalize(), a), DVec3::from_array(t))
}

fn write_dataset(root: &Path) -> Vec<(u32, Vec<ObjectAnnotation>)> {
    let w = BopWriter::create(root).unwrap();
    let k = Intrinsics::new(572.4, 573.5, 325.2, 242.0);
    w.write_camera(&BopCamera { k, width: 640, height: 480, depth_scale: Some(1.0) }).unwrap();
    w.write_models_info(&[info(3), info(1), info(2)]).unwrap();
    w.write_model(1, &cube_mesh_m(), PlyFormat::Ascii).unwrap();
    w.write_model(2, &cube_mesh_m(), PlyFormat::BinaryLittleEndian).unwrap();
    let mut s = w.scene("test", 2);
    let mut images = Vec::new();
    for im in [0u32, 1, 10, 2] {
        let mut a = ObjectAnnotation::new(1, pose(0.1 * im as f64, [0.1, -0.05, 0.8 + 0.01 * im as f64]));
        a.bbox_obj = Some([100.0, 120.0, 50.0, 60.0]);
        a.bbox_visib = Some([101.0, 121.0, 40.0, 30.0]);
        a.px_count_visib = Some(900);
        a.visib_fract = Some(0.75);
        let mut objs = vec![a];
        if im == 10 {
            objs.push(ObjectAnnotation::new(2, pose(2.0, [-0.2, 0.1, 1.2]))); // no boxes: not visible
        }
        let rgb = RgbImage::from_pixel(8, 6, Rgb([im as u8, 2, 3]));
        s.add_image(im, SceneCamera { k, depth_scale: Some(0.1) }, Some(&rgb), objs.clone()).unwrap();
        images.push((im, objs));
    }
    s.finish().unwrap();
    images.sort_by_key(|e| e.0);
    images
}

fn close_pose(a: &Pose, b: &Pose) -> bool {
    (a.r - b.r).to_cols_array().iter().all(|x| x.abs() < 1e-12) && (a.t - b.t).abs().max_element() < 1e-12
}

#[test]
fn writer_then_reader_round_trip() {
    let root = tmp_dir("roundtrip");
    let expected = write_dataset(&root);
    let ds = BopDataset::open(&root).unwrap();
    assert_eq!(ds.object_ids(), vec![1, 2, 3]);
    let cam = ds.camera().unwrap();
    assert_eq!((cam.width, cam.height, cam.k.fx), (640, 480, 572.4));

    // models_info: mm in the file, metres in memory; proxy box = min + size / 2.
    let m1 = ds.model_info(1).unwrap();
    assert!((m1.diameter - 0.0748).abs() < 1e-12);
    let pb = ds.proxy_box(1).unwrap();
    for i in 0..3 {
        assert!((pb.centre[i] - [0.01, 0.0, 0.025][i]).abs() < 1e-12);
        assert!((pb.size[i] - [0.04, 0.04, 0.05][i]).abs() < 1e-12);
    }
    assert!(!m1.symmetric());
    assert!(ds.model_info(2).unwrap().symmetric());
    assert!((ds.model_info(2).unwrap().symmetries_discrete[0][3] - 0.01).abs() < 1e-12);
    assert!(ds.model_info(3).unwrap().symmetric());
    assert!((ds.diameter(3).unwrap() - 0.0748).abs() < 1e-12);
    let mi = std::fs::read_to_string(root.join("models/models_info.json")).unwrap();
    assert!(mi.contains("\"diameter\":74.8") && mi.contains("\"size_z\":50.0"), "{mi}");
    assert!(mi.find("\"1\"").unwrap() < mi.find("\"2\"").unwrap());

    // Model vertices: mm in the PLY, metres from the reader (ASCII and binary).
    for obj in [1, 2] {
        let v = ds.load_model_vertices(obj).unwrap();
        assert_eq!(v.len(), 8);
        assert!((v[7] - DVec3::new(0.03, 0.02, 0.05)).abs().max_element() < 1e-8);
        let raw = read_ply(ds.model_path(obj)).unwrap();
        assert!((raw.vertices[7][2] - 50.0).abs() < 1e-4);
    }

    // Scenes and images.
    assert_eq!(ds.scenes().unwrap(), vec![SceneId { split: "test".into(), scene_id: 2 }]);
    let scene = ds.open_scene("test", 2).unwrap();
    assert_eq!(scene.image_ids(), vec![0, 1, 2, 10]);
    let got: Vec<_> = scene.images().collect();
    assert_eq!(got.len(), 4);
    for (entry, (im, objs)) in got.iter().zip(&expected) {
        assert_eq!(entry.im_id, *im);
        assert_eq!(entry.camera.depth_scale, Some(0.1));
        assert_eq!(entry.objects.len(), objs.len());
        for (a, b) in entry.objects.iter().zip(objs) {
            assert_eq!(a.obj_id, b.obj_id);
            assert!(close_pose(&a.pose, &b.pose), "{a:?} vs {b:?}");
            assert_eq!(
                (a.bbox_obj, a.bbox_visib, a.px_count_visib, a.visib_fract),
                (b.bbox_obj, b.bbox_visib, b.px_count_visib, b.visib_fract)
            );
        }
        assert_eq!(entry.load_rgb().unwrap().get_pixel(0, 0).0[0], *im as u8);
    }
    let e10 = scene.image(10).unwrap();
    assert_eq!(e10.object(2).map(|(i, _)| i), Some(1));
    assert_eq!(scene.annotations_of(1).count(), 4);
    assert_eq!(scene.annotations_of(2).map(|(im, _)| im).collect::<Vec<_>>(), vec![10]);

    // Millimetres in scene_gt.json, integer boxes in bop_toolkit's convention
    // (w = xmax - xmin of the inclusive pixel indices: the in-memory edge-coordinate
    // width 50 is written as 49) and -1 for "not visible".
    let gt = std::fs::read_to_string(root.join("test/000002/scene_gt.json")).unwrap();
    assert!(gt.contains("\"cam_t_m2c\":[100.0,-50.0,800.0]"), "{gt}");
    let gi = std::fs::read_to_string(root.join("test/000002/scene_gt_info.json")).unwrap();
    assert!(gi.contains("\"bbox_obj\":[100,120,49,59]") && gi.contains("[-1,-1,-1,-1]"), "{gi}");

    assert!(matches!(scene.image(5), Err(mfos::data::DataError::NotFound { id: 5, .. })));
    let e = ds.model_info(9).unwrap_err().to_string();
    assert!(e.ends_with("models_info.json: no object 9"), "{e}");
}

#[test]
fn jpg_images_are_found() {
    let root = tmp_dir("jpg");
    write_dataset(&root);
    let dir = root.join("test/000002/rgb");
    std::fs::rename(dir.join("000001.png"), dir.join("000001.jpg")).unwrap();
    let scene = BopDataset::open(&root).unwrap().open_scene("test", 2).unwrap();
    assert_eq!(scene.image(1).unwrap().rgb_path, dir.join("000001.jpg"));
    assert_eq!(scene.image(0).unwrap().rgb_path, dir.join("000000.png"));
}

#[test]
fn boxes_follow_bop_toolkit_in_files_and_edge_coordinates_in_memory() {
    // bop_toolkit's calc_2d_bbox gives a one-pixel silhouette w = h = 0; in
    // memory that pixel is the edge-coordinate box [x, x + 1).
    let root = tmp_dir("toolkit_boxes");
    write_dataset(&root);
    let info = root.join("test/000002/scene_gt_info.json");
    replace_in(&info, "\"bbox_obj\":[100,120,49,59]", "\"bbox_obj\":[7,9,0,0]");
    let scene = BopDataset::open(&root).unwrap().open_scene("test", 2).unwrap();
    let first = scene.images().next().unwrap();
    assert_eq!(first.objects[0].bbox_obj, Some([7.0, 9.0, 1.0, 1.0]));
    let _ = std::fs::remove_dir_all(&root);
}

fn replace_in(path: &Path, from: &str, to: &str) {
    let s = std::fs::read_to_string(path).unwrap();
    assert!(s.contains(from), "{from} not in {s}");
    std::fs::write(path, s.replacen(from, to, 1)).unwrap();
}

#[test]
fn malformed_scene_gt_names_file_line_field_and_ids() {
    let root = tmp_dir("bad_gt");
    write_dataset(&root);
    let gt = root.join("test/000002/scene_gt.json");
    // Image 10 is on line 4 (ids are written in numeric order, one per line).
    replace_in(&gt, "\"cam_t_m2c\":[-200.0,100.0,1200.0]", "\"cam_t_m2c\":[-200.0,100.0]");
    let ds = BopDataset::open(&root).unwrap();
    let e = ds.open_scene("test", 2).unwrap_err().to_string();
    assert_eq!(e, format!("{}:5: 10[1].cam_t_m2c: expected 3 numbers, got 2 (image 10, object 2)", gt.display()));
}

#[test]
fn malformed_rotation_and_camera() {
    let root = tmp_dir("bad_rot");
    write_dataset(&root);
    let gt = root.join("test/000002/scene_gt.json");
    let text = std::fs::read_to_string(&gt).unwrap();
    let line0 = text.lines().nth(1).unwrap().to_string();
    let start = line0.find("\"cam_R_m2c\":").unwrap() + 12;
    let end = start + line0[start..].find("]").unwrap();
    let bad = format!("{}[1.0,0.5,0.0,0.0,1.0,0.0,0.0,0.0,1.0]{}", &line0[..start], &line0[end + 1..]);
    std::fs::write(&gt, text.replacen(&line0, &bad, 1)).unwrap();
    let ds = BopDataset::open(&root).unwrap();
    let e = ds.open_scene("test", 2).unwrap_err().to_string();
    assert!(e.starts_with(&format!("{}:2: 0[0].cam_R_m2c: not a rotation", gt.display())), "{e}");
    assert!(e.ends_with("(image 0, object 1)"), "{e}");

    let cam = root.join("test/000002/scene_camera.json");
    replace_in(&cam, "\"cam_K\":[572.4,0.0,325.2,0.0,573.5", "\"cam_K\":[572.4,0.0,325.2,0.0,0.0");
    let e = ds.open_scene("test", 2).unwrap_err().to_string();
    assert!(e.starts_with(&format!("{}:2: 0.cam_K: not invertible", cam.display())), "{e}");
    assert!(e.ends_with("(image 0)"), "{e}");
}

#[test]
fn malformed_models_info_and_gt_info() {
    let root = tmp_dir("bad_info");
    write_dataset(&root);
    let mi = root.join("models/models_info.json");
    replace_in(&mi, "\"diameter\":74.8,", "");
    let e = BopDataset::open(&root).unwrap_err().to_string();
    assert_eq!(e, format!("{}:2: 1.diameter: missing field", mi.display()));

    let root = tmp_dir("bad_info2");
    write_dataset(&root);
    let info = root.join("test/000002/scene_gt_info.json");
    replace_in(&info, "\"bbox_obj\":[100,120,49,59]", "\"bbox_obj\":[100,120,49]");
    let e = BopDataset::open(&root).unwrap().open_scene("test", 2).unwrap_err().to_string();
    assert_eq!(e, format!("{}:2: 0[0].bbox_obj: expected 4 numbers, got 3 (image 0, object 1)", info.display()));

    let gt = root.join("test/000002/scene_gt.json");
    std::fs::write(
        &gt,
        "{\n  \"0\": [{\"obj_id\": -1, \"cam_R_m2c\": [1,0,0,0,1,0,0,0,1], \"cam_t_m2c\": [0,0,1]}]\n}",
    )
    .unwrap();
    let e = BopDataset::open(&root).unwrap().open_scene("test", 2).unwrap_err().to_string();
    assert_eq!(e, format!("{}:2: 0[0].obj_id: expected a non-negative integer, got -1 (image 0)", gt.display()));
}

// ------------------------------------------------------------------- PLY

#[test]
fn ply_ascii_and_binary_round_trip() {
    let mut mesh = cube_mesh_m();
    mesh.normals = Some(vec![[0.0, 0.0, 1.0]; 8]);
    for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
        let bytes = encode_ply(&mesh, format).unwrap();
        let back = parse_ply(&bytes, Path::new("m.ply")).unwrap();
        assert_eq!(back.faces, mesh.faces);
        assert_eq!(back.colors, mesh.colors);
        assert_eq!(back.normals, mesh.normals);
        for (a, b) in back.vertices.iter().zip(&mesh.vertices) {
            for i in 0..3 {
                assert_eq!(a[i], b[i] as f32 as f64); // stored as float32
            }
        }
    }
    let a = parse_ply(&encode_ply(&mesh, PlyFormat::Ascii).unwrap(), Path::new("a")).unwrap();
    let b = parse_ply(&encode_ply(&mesh, PlyFormat::BinaryLittleEndian).unwrap(), Path::new("b")).unwrap();
    assert_eq!(a, b);
}

#[test]
fn ply_ascii_with_quads_comments_and_extra_properties() {
    let text = "ply\r\nformat ascii 1.0\r\ncomment made by hand\r\nelement vertex 4\r\nproperty float x\r\nproperty float y\r\n\
                property float z\r\nproperty float confidence\r\nelement face 1\r\nproperty list uchar uint vertex_index\r\n\
                element edge 1\r\nproperty int a\r\nproperty int b\r\nend_header\r\n\
                0 0 0 1\r\n1 0 0 1\r\n1 1 0 1\r\n0 1 0 1\r\n4 0 1 2 3\r\n0 1\r\n";
    let m = parse_ply(text.as_bytes(), Path::new("q.ply")).unwrap();
    assert_eq!(m.vertices.len(), 4);
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(m.normals, None);
    assert_eq!(m.colors, None);
}

fn binary_ply(big_endian: bool, truncate: usize) -> Vec<u8> {
    let fmt = if big_endian { "binary_big_endian" } else { "binary_little_endian" };
    let mut b = format!(
        "ply\nformat {fmt} 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n\
         property uchar flag\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    .into_bytes();
    for v in [[1.5f64, -2.0, 3.25], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]] {
        for x in v {
            b.extend_from_slice(&if big_endian { x.to_be_bytes() } else { x.to_le_bytes() });
        }
        b.push(7);
    }
    b.push(3);
    for i in [2i32, 1, 0] {
        b.extend_from_slice(&if big_endian { i.to_be_bytes() } else { i.to_le_bytes() });
    }
    b.truncate(b.len() - truncate);
    b
}

#[test]
fn ply_binary_doubles_both_endians() {
    for be in [false, true] {
        let m = parse_ply(&binary_ply(be, 0), Path::new("b.ply")).unwrap();
        assert_eq!(m.vertices[0], [1.5, -2.0, 3.25]);
        assert_eq!(m.faces, vec![[2, 1, 0]]);
    }
}

#[test]
fn ply_errors_name_file_and_position() {
    let e = parse_ply(&binary_ply(false, 2), Path::new("t.ply")).unwrap_err().to_string();
    assert!(
        e.starts_with("t.ply: byte ") && e.contains("face 0, property vertex_indices: unexpected end of file"),
        "{e}"
    );

    let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 zz 0\n";
    let e = parse_ply(text.as_bytes(), Path::new("a.ply")).unwrap_err().to_string();
    assert_eq!(e, "a.ply: line 9: vertex 1, property y: not a number: \"zz\"");

    let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
                element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n3 0 1 5\n";
    let e = parse_ply(text.as_bytes(), Path::new("a.ply")).unwrap_err().to_string();
    assert!(e.contains("face 0 uses a vertex index >= 1"), "{e}");

    let e = parse_ply(b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", Path::new("h.ply"))
        .unwrap_err()
        .to_string();
    assert_eq!(e, "h.ply: line 3: property before any element");
    let e = parse_ply(b"PNG....", Path::new("x.ply")).unwrap_err().to_string();
    assert!(e.starts_with("x.ply: line 1: "), "{e}");
}
