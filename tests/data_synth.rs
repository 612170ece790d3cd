//! Synthetic scenes: byte-identical output for a seed, and annotations that
//! agree with the geometry (projected model vertices inside bbox_obj, masks
//! matching bbox_visib, reference sets matching scene_gt).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mfos::data::synth::{generate, Shape, SynthConfig, SynthObject};
use mfos::data::{load_rgb, BopDataset, PlyFormat, RefSet};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mfos_data_synth_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small(seed: u64) -> SynthConfig {
    SynthConfig { seed, objects: 3, views: 6, refs: 2, width: 96, height: 80, focal: 100.0, ..SynthConfig::default() }
}

/// Every file under `root`, by relative path, with its bytes.
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(root).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_identical_files() {
    let (a, b, c) = (tmp_dir("det_a"), tmp_dir("det_b"), tmp_dir("det_c"));
    generate(&a, &small(7), |_, _| {}).unwrap();
    generate(&b, &small(7), |_, _| {}).unwrap();
    generate(&c, &small(8), |_, _| {}).unwrap();
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (path, bytes) in &fa {
        assert!(bytes == &fb[path], "{} differs between two runs with the same seed", path.display());
    }
    assert!(fa.len() > 40, "{} files", fa.len());
    assert_ne!(fa[Path::new("models/models_info.json")], fc[Path::new("models/models_info.json")]);

    // Objects draw from their own streams: more objects leave the first ones alone.
    let d = tmp_dir("det_d");
    generate(&d, &SynthConfig { objects: 4, ..small(7) }, |_, _| {}).unwrap();
    let fd = files(&d);
    for path in ["models/obj_000002.ply", "test/000003/rgb/000003.png", "refsets/obj_000001.json"] {
        assert!(fa[Path::new(path)] == fd[Path::new(path)], "{path}");
    }
}

#[test]
fn annotations_agree_with_the_geometry() {
    let root = tmp_dir("gt");
    let cfg = SynthConfig { ply_format: PlyFormat::Ascii, ..small(3) };
    let mut calls = 0;
    let summary = generate(&root, &cfg, |done, total| {
        calls += 1;
        assert_eq!((done, total), (calls, 18));
    })
    .unwrap();
    assert_eq!(summary.images, 18);

    let ds = BopDataset::open(&root).unwrap();
    assert_eq!(ds.object_ids(), vec![1, 2, 3]);
    let cam = ds.camera().unwrap();
    assert_eq!((cam.width, cam.height), (96, 80));
    let scenes = ds.scenes().unwrap();
    assert_eq!(scenes.len(), 6); // train + test per object
    let mut images = 0;
    for sid in &scenes {
        let obj = sid.scene_id;
        let verts = ds.load_model_vertices(obj).unwrap();
        let proxy = ds.proxy_box(obj).unwrap();
        // The proxy box holds the model.
        for v in &verts {
            let n = proxy.normalize(*v);
            assert!(n.abs().max_element() <= 1.0 + 1e-5, "{v:?} outside the proxy box");
        }
        let d = ds.diameter(obj).unwrap();
        let far = verts.iter().flat_map(|a| verts.iter().map(move |b| a.distance(*b))).fold(0.0, f64::max);
        assert!((far - d).abs() < 1e-5, "diameter {d} vs {far}");

        let scene = ds.open_scene(&sid.split, sid.scene_id).unwrap();
        for entry in scene.images() {
            images += 1;
            assert_eq!(entry.objects.len(), 1);
            let a = &entry.objects[0];
            assert_eq!(a.obj_id, obj);
            let b = a.bbox_obj.expect("bbox_obj");
            for v in &verts {
                let (u, w) = entry.camera.k.project(a.pose.apply(*v)).expect("in front of the camera");
                assert!(
                    u >= b[0] && u <= b[0] + b[2] - 1.0 && w >= b[1] && w <= b[1] + b[3] - 1.0,
                    "({u}, {w}) outside bbox_obj {b:?}"
                );
            }
            // The mask is non-empty, its box is bbox_visib, inside bbox_obj.
            let mask = load_rgb(scene.dir.join("mask_visib").join(format!("{:06}_000000.png", entry.im_id))).unwrap();
            let on: Vec<(u32, u32)> = mask.enumerate_pixels().filter(|p| p.2 .0[0] > 0).map(|p| (p.0, p.1)).collect();
            assert!(!on.is_empty());
            assert_eq!(a.px_count_visib, Some(on.len() as u64));
            let bv = a.bbox_visib.expect("bbox_visib");
            let (x0, x1) = (on.iter().map(|p| p.0).min().unwrap(), on.iter().map(|p| p.0).max().unwrap());
            let (y0, y1) = (on.iter().map(|p| p.1).min().unwrap(), on.iter().map(|p| p.1).max().unwrap());
            assert_eq!(bv, [x0 as f64, y0 as f64, (x1 - x0 + 1) as f64, (y1 - y0 + 1) as f64]);
            assert!(bv[0] >= b[0] && bv[1] >= b[1] && bv[0] + bv[2] <= b[0] + b[2] && bv[1] + bv[3] <= b[1] + b[3]);
            let f = a.visib_fract.unwrap();
            assert!(f > 0.0 && f <= 1.0);
            // Masked pixels differ from the image around them only through
            // the render; at least the image loads with the camera's size.
            assert_eq!(entry.load_rgb().unwrap().dimensions(), (96, 80));
        }
    }
    assert_eq!(images, 18);

    // Reference sets list the train views with the same poses as scene_gt.
    for (i, path) in summary.refsets.iter().enumerate() {
        let obj = i as u32 + 1;
        let set = RefSet::load(path).unwrap();
        assert_eq!(set.views.len(), 2);
        let proxy = ds.proxy_box(obj).unwrap();
        for j in 0..3 {
            assert!(
                (set.proxy.centre[j] - proxy.centre[j]).abs() < 1e-9
                    && (set.proxy.size[j] - proxy.size[j]).abs() < 1e-9
            );
        }
        let train = ds.open_scene("train", obj).unwrap();
        for (im, v) in set.views.iter().enumerate() {
            let e = train.image(im as u32).unwrap();
            assert_eq!(std::fs::canonicalize(&v.image).unwrap(), std::fs::canonicalize(&e.rgb_path).unwrap());
            assert!((v.pose.t - e.objects[0].pose.t).abs().max_element() < 1e-9);
            assert!((v.pose.r - e.objects[0].pose.r).to_cols_array().iter().all(|x| x.abs() < 1e-12));
            assert_eq!(v.k, e.camera.k);
        }
    }
}

#[test]
fn every_shape_is_closed_and_has_outward_normals() {
    let mut seen = Vec::new();
    for id in 0..40 {
        let mut rng = ChaCha8Rng::seed_from_u64(id);
        let o = SynthObject::random(1, &mut rng);
        if !seen.contains(&o.shape) {
            seen.push(o.shape);
        }
        let (min, max) = o.bounds();
        let c = (min + max) / 2.0;
        // Outward: the normal points away from the box centre (all shapes are
        // star-shaped about it except the L, checked against its corner).
        for (v, n) in o.vertices.iter().zip(&o.normals) {
            assert!((n.length() - 1.0).abs() < 1e-9);
            if o.shape != Shape::LShape {
                assert!((*v - c).dot(*n) > -1e-12, "{:?}: inward normal at {v:?}", o.shape);
            }
        }
        // Divergence theorem: a closed surface with outward normals has a
        // positive volume sum(n . x) * area / 3.
        let mut vol = 0.0;
        for t in &o.triangles {
            let [a, b, cc] = t.map(|i| o.vertices[i as usize]);
            let n = o.normals[t[0] as usize] + o.normals[t[1] as usize] + o.normals[t[2] as usize];
            let cross = (b - a).cross(cc - a);
            let signed = if cross.dot(n) >= 0.0 { a.dot(cross) } else { -a.dot(cross) };
            vol += signed / 6.0;
        }
        let boxvol = (max - min).x * (max - min).y * (max - min).z;
        assert!(vol > 0.1 * boxvol && vol <= boxvol * 1.0001, "{:?}: volume {vol} vs box {boxvol}", o.shape);
    }
    assert_eq!(seen.len(), 4, "{seen:?}");
}

#[test]
fn bad_configs_are_refused() {
    let root = tmp_dir("bad");
    for cfg in [
        SynthConfig { refs: 7, views: 6, ..small(1) },
        SynthConfig { width: 0, ..small(1) },
        SynthConfig { focal: f64::NAN, ..small(1) },
        SynthConfig { fill: (0.8, 0.2), ..small(1) },
        SynthConfig { hdri: 1.5, ..small(1) },
    ] {
        let e = generate(&root, &cfg, |_, _| {}).unwrap_err().to_string();
        assert!(e.starts_with("invalid synth config"), "{e}");
    }
}

#[test]
fn npy_images_are_the_png_images() {
    use mfos::data::synth::{NpyImages, SynthStyle};
    let cfg = SynthConfig { style: SynthStyle::Rich, ..small(11) };
    let (png, npy) = (tmp_dir("npy_png"), tmp_dir("npy_npy"));
    generate(&png, &cfg, |_, _| {}).unwrap();
    generate(&npy, &SynthConfig { npy: NpyImages::Only, ..cfg.clone() }, |_, _| {}).unwrap();
    for (split, count) in [("train", cfg.refs), ("test", cfg.views - cfg.refs)] {
        let bytes = std::fs::read(npy.join(split).join("000001").join("rgb.npy")).unwrap();
        assert_eq!(&bytes[..6], b"\x93NUMPY");
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        let header = std::str::from_utf8(&bytes[10..10 + hlen]).unwrap();
        let shape = format!("({count}, {}, {}, 3)", cfg.height, cfg.width);
        assert!(header.contains(&shape) && header.contains("'|u1'"), "{header}");
        assert_eq!((10 + hlen) % 64, 0);
        let data = &bytes[10 + hlen..];
        let plane = (cfg.width * cfg.height * 3) as usize;
        assert_eq!(data.len(), count as usize * plane);
        for im in 0..count as usize {
            let img = load_rgb(png.join(split).join("000001/rgb").join(format!("{im:06}.png"))).unwrap();
            assert!(img.as_raw()[..] == data[im * plane..(im + 1) * plane], "{split} image {im}");
        }
        assert!(!npy.join(split).join("000001/rgb").exists(), "npy mode writes no PNGs");
    }
}

#[test]
fn photo_style_draws_real_photos_deterministically() {
    use mfos::data::synth::{generate_with, PhotoAssets, SynthStyle};
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    let cfg = SynthConfig { style: SynthStyle::Photo, objects: 3, views: 4, refs: 2, ..small(12) };
    // Without the photographs the style refuses to run.
    let e = generate(&tmp_dir("photo_none"), &cfg, |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("photo assets"), "{e}");
    if !shared.join("backgrounds/bsds500").is_dir() {
        assert!(std::env::var_os("CI").is_none(), "../shared/data missing (CI is set: nothing may be skipped)");
        return;
    }
    let assets = PhotoAssets::from_shared(&shared).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("photo assets: {assets:?}");
    assert!(assets.textures.len() >= 300 && assets.backgrounds.len() == 500, "{assets:?}");
    let (a, b) = (tmp_dir("photo_a"), tmp_dir("photo_b"));
    generate_with(&a, &cfg, Some(&assets), |_, _| {}).unwrap();
    generate_with(&b, &cfg, Some(&assets), |_, _| {}).unwrap();
    let ds = BopDataset::open(&a).unwrap();
    let mut distinct_backgrounds = std::collections::HashSet::new();
    for obj in ds.object_ids() {
        for split in ["train", "test"] {
            let scene = ds.open_scene(split, obj).unwrap();
            for e in scene.images() {
                let img = load_rgb(&e.rgb_path).unwrap();
                let other = load_rgb(b.join(e.rgb_path.strip_prefix(&a).unwrap())).unwrap();
                assert!(img == other, "same seed, same image: {}", e.rgb_path.display());
                // The corner pixel is background: a photo, so it varies from view to view.
                distinct_backgrounds.insert(img.get_pixel(0, 0).0);
            }
        }
    }
    assert!(distinct_backgrounds.len() >= 8, "backgrounds: {distinct_backgrounds:?}");
}

/// The OBJ reader of the scan style: fan triangulation, one vertex per
/// (position, UV) pair, area-weighted normals shared across a UV seam,
/// negative indices, and errors that name the file and line.
#[test]
fn obj_scans_are_read_with_uvs_and_smooth_normals() {
    use mfos::data::synth::load_obj;
    let d = tmp_dir("obj");
    std::fs::create_dir_all(&d).unwrap();
    image::RgbImage::from_pixel(4, 4, image::Rgb([200, 10, 10])).save(d.join("tex.png")).unwrap();
    std::fs::write(d.join("m.mtl"), "newmtl m\nmap_Kd tex.png\n").unwrap();
    // A unit square (a quad: two triangles) and a second quad folded up along
    // x = 1, sharing the edge's positions but not its UVs (a seam).
    let obj = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 1 0 1\nv 1 1 1\n\
               vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0\nvt 0.5 1\nvt 1 0.5\nvt 1 0.75\n\
               f 1/1 2/2 3/3 4/4\nf 2/5 -1/8 3/6\nf 2/5 5/7 -1/8\n";
    std::fs::write(d.join("m.obj"), obj).unwrap();
    let m = load_obj(&d.join("m.obj")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.triangles.len(), 4);
    assert_eq!(m.vertices.len(), 4 + 4, "the seam's positions 2 and 3 are split by their UVs");
    assert_eq!((m.texture.width(), *m.texture.get_pixel(1, 1)), (4, image::Rgb([200, 10, 10])));
    // Positions 2 (1,0,0) appear twice (two UVs) with the same, averaged normal.
    let at = |p: glam::DVec3| (0..m.vertices.len()).filter(|&i| m.vertices[i] == p).collect::<Vec<_>>();
    let seam = at(glam::DVec3::new(1.0, 0.0, 0.0));
    assert_eq!(seam.len(), 2);
    assert_eq!(m.normals[seam[0]], m.normals[seam[1]]);
    let n = m.normals[seam[0]];
    assert!((n.length() - 1.0).abs() < 1e-12 && n.z.abs() > 0.1 && n.x.abs() > 0.1, "between the faces: {n}");
    // Errors name the line.
    std::fs::write(d.join("bad.obj"), "mtllib m.mtl\nv 0 0 0\nvt 0 0\nf 1/1 2/1 1/1\n").unwrap();
    let e = load_obj(&d.join("bad.obj")).unwrap_err().to_string();
    assert!(e.contains("bad.obj") && e.contains("line 4") && e.contains("vertex index 2"), "{e}");
    std::fs::write(d.join("nouv.obj"), "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = load_obj(&d.join("nouv.obj")).unwrap_err().to_string();
    assert!(e.contains("line 5") && e.contains("texture coordinate"), "{e}");
}

/// The scan style: the YCB scans of ../shared/data rendered with their
/// atlases; object i is scan (i - 1) % 10, the object's pixels carry the
/// atlas's colours (not the procedural noise), and a seed gives the same bytes.
#[test]
fn scan_style_renders_the_ycb_scans() {
    use mfos::data::synth::{generate_with, PhotoAssets, SynthStyle};
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    let cfg = SynthConfig { style: SynthStyle::Scan, objects: 2, views: 3, refs: 2, ..small(13) };
    let e = generate(&tmp_dir("scan_none"), &cfg, |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("scan style"), "{e}");
    if !shared.join("objects/ycb").is_dir() {
        assert!(std::env::var_os("CI").is_none(), "../shared/data missing (CI is set: nothing may be skipped)");
        return;
    }
    let assets = PhotoAssets::from_shared(&shared).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(assets.scans.len(), 10, "{assets:?}");
    let (a, b) = (tmp_dir("scan_a"), tmp_dir("scan_b"));
    let s = generate_with(&a, &cfg, Some(&assets), |_, _| {}).unwrap();
    generate_with(&b, &cfg, Some(&assets), |_, _| {}).unwrap();
    assert!(s.objects.iter().all(|o| o.1 == Shape::Scan), "{:?}", s.objects);
    let ds = BopDataset::open(&a).unwrap();
    for obj in ds.object_ids() {
        // The model is the scan: its box is the mesh's (metres).
        let m = &assets.scans[(obj as usize - 1) % 10];
        let (lo, hi) = m
            .vertices
            .iter()
            .fold((glam::DVec3::splat(1e9), glam::DVec3::splat(-1e9)), |(l, h), v| (l.min(*v), h.max(*v)));
        let info = ds.model_info(obj).unwrap();
        let ext = hi - lo;
        assert!((info.size[0] - ext.x).abs() < 1e-5 && (info.size[2] - ext.z).abs() < 1e-5, "{obj}: {info:?} vs {ext}");
        for split in ["train", "test"] {
            for e in ds.open_scene(split, obj).unwrap().images() {
                let img = load_rgb(&e.rgb_path).unwrap();
                assert!(
                    img == load_rgb(b.join(e.rgb_path.strip_prefix(&a).unwrap())).unwrap(),
                    "same seed, same image"
                );
                let mask = image::open(
                    e.rgb_path.to_string_lossy().replace("/rgb/", "/mask_visib/").replace(".png", "_000000.png"),
                )
                .unwrap()
                .to_luma8();
                let on: Vec<_> = img.pixels().zip(mask.pixels()).filter(|(_, m)| m[0] > 0).map(|(p, _)| p.0).collect();
                assert!(on.len() > 200, "{}: {} object pixels", e.rgb_path.display(), on.len());
                // An atlas has colour structure: many distinct colours on the object.
                let distinct: std::collections::HashSet<_> = on.iter().map(|p| p.map(|c| c / 16)).collect();
                assert!(distinct.len() > 20, "{}: {} distinct colours", e.rgb_path.display(), distinct.len());
            }
        }
    }
}

/// An HDR environment's light: the key direction is the bright patch's, the
/// ambient share falls when the patch holds more of the energy, the exposure
/// maps the log-average to middle grey, and malformed maps are refused.
#[test]
fn hdr_environments_give_a_matching_light() {
    use mfos::data::synth::EnvMap;
    let (w, h) = (64, 32);
    // Grey 0.1 everywhere, a bright patch around azimuth 90 deg, elevation 45 deg.
    let map = |bright: f32| {
        let mut r = vec![[0.1f32; 3]; w * h];
        for y in 6..10 {
            for x in 14..18 {
                r[y * w + x] = [bright, bright * 0.8, bright * 0.6];
            }
        }
        EnvMap::from_radiance("t".into(), w, h, r).unwrap()
    };
    let (dim, sun) = (map(2.0), map(200.0));
    let want = glam::DVec3::new(0.0, 1.0, 1.0).normalize();
    for e in [&dim, &sun] {
        let angle = e.key_dir.angle_between(want).to_degrees();
        assert!(angle < 8.0, "{e:?}: key {angle:.1} deg from the patch");
        assert!(e.key_rgb[0] > e.key_rgb[2], "warm patch, warm key: {:?}", e.key_rgb);
        assert!(e.sample(e.key_dir)[0] > 1.0, "the key direction samples the patch");
    }
    assert!(sun.ambient < dim.ambient && sun.ambient >= 0.3 && dim.ambient <= 0.8, "{dim:?} {sun:?}");
    assert!((0.1 * dim.exposure - 0.18).abs() < 0.1, "mostly 0.1 grey: exposure {}", dim.exposure);
    for (bad, what) in [
        (EnvMap::from_radiance("b".into(), 9, 3, vec![[1.0; 3]; 27]), "equirectangular"),
        (EnvMap::from_radiance("b".into(), 16, 8, vec![[-1.0; 3]; 128]), "negative"),
        (EnvMap::from_radiance("b".into(), 16, 8, vec![[0.0; 3]; 128]), "black"),
    ] {
        let e = bad.unwrap_err();
        assert!(e.contains(what), "{e}");
    }
}

/// `hdri = 1`: every object of the scan style sits in one of the shared HDR
/// environments: same bytes for a seed, backgrounds that differ from the photo
/// backgrounds of `hdri = 0`, and the same geometry.
#[test]
fn hdri_places_objects_in_environments() {
    use mfos::data::synth::{generate_with, PhotoAssets, SynthStyle};
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if !shared.join("backgrounds/hdri").is_dir() {
        assert!(std::env::var_os("CI").is_none(), "../shared/data missing (CI is set: nothing may be skipped)");
        return;
    }
    let assets = PhotoAssets::from_shared(&shared).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(assets.envs.len(), 12, "{assets:?}");
    for e in &assets.envs {
        assert!((e.key_dir.length() - 1.0).abs() < 1e-9 && e.exposure.is_finite() && e.exposure > 0.0, "{e:?}");
    }
    let cfg = SynthConfig { style: SynthStyle::Scan, objects: 2, views: 3, refs: 2, ..small(14) };
    let (plain, a, b) = (tmp_dir("hdri_0"), tmp_dir("hdri_a"), tmp_dir("hdri_b"));
    generate_with(&plain, &cfg, Some(&assets), |_, _| {}).unwrap();
    let env_cfg = SynthConfig { hdri: 1.0, ..cfg.clone() };
    generate_with(&a, &env_cfg, Some(&assets), |_, _| {}).unwrap();
    generate_with(&b, &env_cfg, Some(&assets), |_, _| {}).unwrap();
    assert!(files(&a) == files(&b), "same seed, same bytes");
    let (fa, fp) = (files(&a), files(&plain));
    let pngs: Vec<_> = fa.keys().filter(|p| p.to_string_lossy().contains("/rgb/")).collect();
    assert_eq!(pngs.len(), 6);
    let differ = pngs.iter().filter(|p| fa[**p] != fp[**p]).count();
    assert_eq!(differ, 6, "every image has an environment instead of a photo");
    // An object's first view has the same pose (drawn before any background),
    // so the same mask: the surroundings do not move the geometry.
    let firsts: Vec<_> = fa
        .keys()
        .filter(|p| {
            p.to_string_lossy().ends_with("train/000001/mask_visib/000000_000000.png")
                || p.to_string_lossy().ends_with("train/000002/mask_visib/000000_000000.png")
        })
        .collect();
    assert_eq!(firsts.len(), 2);
    for p in firsts {
        assert!(fa[p] == fp[p], "{}: same mask", p.display());
    }
}

/// `scatter`: the queries put the object anywhere in the image (boxes spread
/// over it, centres inside it), the references stay byte for byte the same.
#[test]
fn scattered_queries_put_the_object_anywhere() {
    use mfos::data::synth::SynthStyle;
    use mfos::estimator::eval::object_views;
    let base = SynthConfig {
        style: SynthStyle::Rich,
        objects: 2,
        views: 14,
        refs: 2,
        width: 128,
        height: 96,
        focal: 120.0,
        fill: (0.2, 0.3),
        ..small(15)
    };
    let (a, b) = (tmp_dir("scatter_no"), tmp_dir("scatter"));
    generate(&a, &base, |_, _| {}).unwrap();
    generate(&b, &SynthConfig { scatter: true, ..base.clone() }, |_, _| {}).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    let refs: Vec<_> = fa.keys().filter(|p| p.starts_with("train")).collect();
    assert!(refs.len() >= 4);
    for p in refs {
        assert!(fa[p] == fb[p], "{}: references unchanged", p.display());
    }
    // Mean and largest horizontal offset of the query box centres from the image centre.
    let spread = |root: &Path| {
        let ds = BopDataset::open(root).unwrap();
        let mut dx = Vec::new();
        for obj in ds.object_ids() {
            for v in object_views(&ds, "test", obj).unwrap() {
                let [x, y, w, h] = v.bbox_obj.unwrap();
                let (cx, cy) = (x + 0.5 * w, y + 0.5 * h);
                assert!((0.0..128.0).contains(&cx) && (0.0..96.0).contains(&cy), "centre ({cx}, {cy}) off the image");
                dx.push((cx - 64.0).abs());
            }
        }
        (dx.iter().sum::<f64>() / dx.len() as f64, dx.iter().cloned().fold(0.0, f64::max))
    };
    let ((mean0, _), (mean1, max1)) = (spread(&a), spread(&b));
    assert!(max1 > 0.25 * 128.0 && mean1 > 2.0 * mean0, "centred {mean0:.1} px, scattered {mean1:.1} / {max1:.1} px");
}
