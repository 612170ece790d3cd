//! Geometry benchmarks: crop, 224x224 proxy pointmaps, SQPnP and RANSAC, with
//! OpenCV timed on the exact same PnP data in the same run.
//!
//! ```text
//! cargo run --release --example bench_geometry [-- --problems 20 --points 1024 --outliers 0.3 --vertices 10000]
//! ```
//!
//! OpenCV is run by a small Python script (written to a temp dir together with
//! the problems) using the interpreter in `MFOS_PYTHON` (default
//! `/root/.cache/mfos/venv/bin/python`, which needs numpy + opencv-python).
//! Without it the OpenCV columns are skipped and the reason is printed.

use std::time::Instant;

use glam::{DMat3, DQuat, DVec2, DVec3};
use image::RgbImage;
use mfos::geometry::{
    crop_image, proxy_pointmap, rotation_error, solve_pnp, solve_pnp_ransac, CropBox, Intrinsics, ModelIndex, Pose,
    ProxyBox, ProxyKind, RansacOptions,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OPENCV_SCRIPT: &str = r#"
import json, sys, time
import numpy as np
import cv2
data = json.load(open(sys.argv[1]))
reps = int(sys.argv[3])
out = {"opencv": cv2.__version__, "threads": cv2.getNumThreads(), "ransac": [], "sqpnp": []}
for i, p in enumerate(data["problems"]):
    k = np.array(p["k"], np.float64).reshape(3, 3)
    obj = np.array(p["obj"], np.float64).reshape(-1, 3)
    img = np.array(p["img"], np.float64).reshape(-1, 2)
    times = []
    for r in range(reps):
        cv2.setRNGSeed(1000 + i)
        t0 = time.perf_counter()
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, k, None, iterationsCount=1000, reprojectionError=5.0,
                                                 flags=cv2.SOLVEPNP_SQPNP)
        times.append(time.perf_counter() - t0)
    rm, _ = cv2.Rodrigues(rvec) if ok else (np.eye(3), None)
    out["ransac"].append({"ok": bool(ok), "r": rm.reshape(9).tolist(), "t": np.asarray(tvec).reshape(3).tolist() if ok else [0, 0, 1e6],
                          "inliers": 0 if inl is None else int(len(inl)), "time": float(np.median(times))})
    clean = np.array(p["inlier_mask"], bool)
    times = []
    for r in range(reps):
        t0 = time.perf_counter()
        ok, rvec, tvec = cv2.solvePnP(obj[clean], img[clean], k, None, flags=cv2.SOLVEPNP_SQPNP)
        times.append(time.perf_counter() - t0)
    rm, _ = cv2.Rodrigues(rvec)
    out["sqpnp"].append({"r": rm.reshape(9).tolist(), "t": np.asarray(tvec).reshape(3).tolist(), "time": float(np.median(times))})
json.dump(out, open(sys.argv[2], "w"))
"#;

#[derive(clap::Parser, Debug)]
#[command(about = "Geometry benchmarks: crops, proxy pointmaps, SQPnP/RANSAC against OpenCV, ADD-S")]
struct Args {
    /// PnP problems.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..))]
    problems: u32,
    /// Correspondences per problem.
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(4..))]
    points: u32,
    /// Share of outliers, 0..1.
    #[arg(long, default_value_t = 0.3, value_parser = unit_interval)]
    outliers: f64,
    /// Gaussian pixel noise on the inliers.
    #[arg(long, default_value_t = 1.0)]
    noise: f64,
    /// Timed repetitions per problem.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    reps: u32,
    /// Model vertices of the ADD-S benchmark.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u32).range(1..))]
    vertices: u32,
}

fn unit_interval(s: &str) -> Result<f64, String> {
    let x: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if (0.0..1.0).contains(&x) {
        Ok(x)
    } else {
        Err(format!("{x} is not in [0, 1)"))
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn time_it<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    f(); // warm-up
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    median(&mut t)
}

fn gauss(r: &mut ChaCha8Rng) -> f64 {
    r.sample(rand_distr::StandardNormal)
}

fn random_rotation(r: &mut ChaCha8Rng) -> DMat3 {
    let q = DQuat::from_xyzw(gauss(r), gauss(r), gauss(r), gauss(r)).normalize();
    DMat3::from_quat(q)
}

struct Problem {
    k: Intrinsics,
    gt: Pose,
    obj: Vec<DVec3>,
    img: Vec<DVec2>,
    inlier: Vec<bool>,
}

/// A MFOS-like problem: points on a ~20 cm object at ~0.5-1 m, 224-px crop camera.
fn problem(r: &mut ChaCha8Rng, n: usize, outlier_ratio: f64, noise: f64) -> Problem {
    let k = Intrinsics::new(r.random_range(400.0..700.0), r.random_range(400.0..700.0), 111.5, 111.5);
    let gt = Pose::new(
        random_rotation(r),
        DVec3::new(r.random_range(-0.02..0.02), r.random_range(-0.02..0.02), r.random_range(0.6..1.0)),
    );
    let half = DVec3::new(r.random_range(0.04..0.1), r.random_range(0.04..0.1), r.random_range(0.04..0.1));
    let mut obj = Vec::with_capacity(n);
    let mut img = Vec::with_capacity(n);
    let mut inlier = Vec::with_capacity(n);
    while obj.len() < n {
        let x = DVec3::new(r.random_range(-1.0..1.0), r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)) * half;
        let Some((u, v)) = k.project(gt.apply(x)) else { continue };
        obj.push(x);
        if r.random::<f64>() < outlier_ratio {
            img.push(DVec2::new(r.random_range(0.0..224.0), r.random_range(0.0..224.0)));
            inlier.push(false);
        } else {
            img.push(DVec2::new(u + noise * gauss(r), v + noise * gauss(r)));
            inlier.push(true);
        }
    }
    Problem { k, gt, obj, img, inlier }
}

fn stats(v: &[f64]) -> String {
    let mut s = v.to_vec();
    let mean = s.iter().sum::<f64>() / s.len() as f64;
    s.sort_by(|a, b| a.total_cmp(b));
    format!(
        "mean {:.4}  median {:.4}  p90 {:.4}  max {:.4}",
        mean,
        s[s.len() / 2],
        s[((s.len() - 1) as f64 * 0.9) as usize],
        s[s.len() - 1]
    )
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    println!("== mfos geometry benchmark (single thread, release build) ==");
    add_s_benchmark(args.vertices as usize);
    // ---------------------------------------------------------------- crops
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let img = RgbImage::from_fn(640, 480, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, ((x + y) % 256) as u8]));
    let crop = CropBox::from_bbox([200.3, 150.7, 180.0, 140.0], 1.2).unwrap();
    let t_crop = time_it(200, || {
        std::hint::black_box(crop_image(&img, &crop, 224).unwrap());
    });
    println!("crop 640x480 -> 224x224 (bilinear): {:.3} ms", t_crop * 1e3);

    // ------------------------------------------------------------ pointmaps
    let proxy = ProxyBox { centre: [0.0, 0.01, -0.02], size: [0.12, 0.18, 0.09] };
    let k = Intrinsics::new(480.0, 480.0, 111.5, 111.5);
    for kind in [ProxyKind::Cuboid, ProxyKind::Ellipsoid] {
        let poses: Vec<Pose> = (0..16)
            .map(|_| Pose::new(random_rotation(&mut rng), DVec3::new(0.0, 0.0, rng.random_range(0.5..0.8))))
            .collect();
        let mut i = 0;
        let mut valid = 0;
        let t = time_it(200, || {
            let pm = proxy_pointmap(&proxy, kind, &k, &poses[i % poses.len()], 224).unwrap();
            valid += pm.valid_count();
            i += 1;
            std::hint::black_box(pm);
        });
        println!("proxy pointmap 224x224 {kind:?}: {:.3} ms (median of 200, ~{} valid px)", t * 1e3, valid / i.max(1));
    }

    // ------------------------------------------------------------------ PnP
    let n_problems = args.problems as usize;
    let n_points = args.points as usize;
    let outliers = args.outliers;
    let noise = args.noise;
    let reps = args.reps as usize;
    println!(
        "\nPnP: {n_problems} problems, {n_points} correspondences, {:.0}% outliers, {noise} px noise, 224-px crop camera",
        outliers * 100.0
    );
    let problems: Vec<Problem> = (0..n_problems).map(|_| problem(&mut rng, n_points, outliers, noise)).collect();

    let opts = RansacOptions::default();
    let mut ours_t = Vec::new();
    let mut ours_err = Vec::new();
    let mut ours_terr = Vec::new();
    let mut ours_it = Vec::new();
    let mut ours_lm_err = Vec::new();
    let mut ours_lm_t = Vec::new();
    let mut sq_t = Vec::new();
    let mut sq_err = Vec::new();
    for (i, p) in problems.iter().enumerate() {
        let o = RansacOptions { seed: i as u64, ..opts };
        let res = solve_pnp_ransac(&p.obj, &p.img, &p.k, None, &o).unwrap();
        ours_t.push(time_it(reps, || {
            std::hint::black_box(solve_pnp_ransac(&p.obj, &p.img, &p.k, None, &o).unwrap());
        }));
        ours_err.push(rotation_error(&p.gt, &res.pose).to_degrees());
        ours_terr.push((res.pose.t - p.gt.t).length() * 1e3);
        ours_it.push(res.iterations as f64);
        let olm = RansacOptions { refine_lm: true, ..o };
        let lm = solve_pnp_ransac(&p.obj, &p.img, &p.k, None, &olm).unwrap();
        ours_lm_err.push(rotation_error(&p.gt, &lm.pose).to_degrees());
        ours_lm_t.push(time_it(reps, || {
            std::hint::black_box(solve_pnp_ransac(&p.obj, &p.img, &p.k, None, &olm).unwrap());
        }));
        let clean_o: Vec<DVec3> = p.obj.iter().zip(&p.inlier).filter(|x| *x.1).map(|x| *x.0).collect();
        let clean_i: Vec<DVec2> = p.img.iter().zip(&p.inlier).filter(|x| *x.1).map(|x| *x.0).collect();
        let sp = solve_pnp(&clean_o, &clean_i, &p.k, None).unwrap();
        sq_err.push(rotation_error(&p.gt, &sp).to_degrees());
        sq_t.push(time_it(reps, || {
            std::hint::black_box(solve_pnp(&clean_o, &clean_i, &p.k, None).unwrap());
        }));
    }

    // OpenCV on the same data.
    let python = std::env::var("MFOS_PYTHON").unwrap_or_else(|_| "/root/.cache/mfos/venv/bin/python".into());
    let cv = run_opencv(&python, &problems, reps);

    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!("\nRANSAC (ours: SQPnP on 4-point samples, refit on inliers; max 1000 it, conf 0.999, 5 px)");
    println!("  ours time (ms):            {}", stats(&ours_t.iter().map(|t| t * 1e3).collect::<Vec<_>>()));
    println!("  ours iterations:           {}", stats(&ours_it));
    println!("  ours rot err (deg):        {}", stats(&ours_err));
    println!("  ours t err (mm):           {}", stats(&ours_terr));
    println!("  ours+LM time (ms):         {}", stats(&ours_lm_t.iter().map(|t| t * 1e3).collect::<Vec<_>>()));
    println!("  ours+LM rot err (deg):     {}", stats(&ours_lm_err));
    println!("SQPnP alone on the true inliers (~{} points)", (n_points as f64 * (1.0 - outliers)) as usize);
    println!("  ours time (ms):            {}", stats(&sq_t.iter().map(|t| t * 1e3).collect::<Vec<_>>()));
    println!("  ours rot err (deg):        {}", stats(&sq_err));
    match cv {
        Err(why) => println!("\nOpenCV comparison skipped: {why}"),
        Ok(cv) => {
            println!("\nOpenCV {} (cv2 threads {}), same data:", cv.version, cv.threads);
            let cv_err: Vec<f64> =
                problems.iter().zip(&cv.ransac).map(|(p, c)| rotation_error(&p.gt, &c.0).to_degrees()).collect();
            let cv_terr: Vec<f64> =
                problems.iter().zip(&cv.ransac).map(|(p, c)| (c.0.t - p.gt.t).length() * 1e3).collect();
            let cv_t: Vec<f64> = cv.ransac.iter().map(|c| c.1).collect();
            let cvs_err: Vec<f64> =
                problems.iter().zip(&cv.sqpnp).map(|(p, c)| rotation_error(&p.gt, &c.0).to_degrees()).collect();
            let cvs_t: Vec<f64> = cv.sqpnp.iter().map(|c| c.1).collect();
            println!("  solvePnPRansac time (ms):  {}", stats(&cv_t.iter().map(|t| t * 1e3).collect::<Vec<_>>()));
            println!("  solvePnPRansac rot (deg):  {}", stats(&cv_err));
            println!("  solvePnPRansac t (mm):     {}", stats(&cv_terr));
            println!("  solvePnP SQPNP time (ms):  {}", stats(&cvs_t.iter().map(|t| t * 1e3).collect::<Vec<_>>()));
            println!("  solvePnP SQPNP rot (deg):  {}", stats(&cvs_err));
            let no_worse = ours_err.iter().zip(&cv_err).filter(|(a, b)| **a <= **b + 1e-6).count();
            println!("\nRatios (ours / OpenCV; < 1 is better for us):");
            println!("  RANSAC time (mean of per-problem medians): {:.3}", mean(&ours_t) / mean(&cv_t));
            println!(
                "  RANSAC time (median):                      {:.3}",
                median(&mut ours_t.clone()) / median(&mut cv_t.clone())
            );
            println!("  RANSAC mean rotation error:                {:.3}", mean(&ours_err) / mean(&cv_err));
            println!("  RANSAC mean translation error:             {:.3}", mean(&ours_terr) / mean(&cv_terr));
            println!("  RANSAC+LM time:                            {:.3}", mean(&ours_lm_t) / mean(&cv_t));
            println!("  RANSAC+LM mean rotation error:             {:.3}", mean(&ours_lm_err) / mean(&cv_err));
            println!("  SQPnP time:                                {:.3}", mean(&sq_t) / mean(&cvs_t));
            println!("  SQPnP mean rotation error:                 {:.3}", mean(&sq_err) / mean(&cvs_err));
            println!("  RANSAC per-problem rotation error no worse than OpenCV: {no_worse}/{}", problems.len());
        }
    }
}

/// ADD-S through the k-d tree of `ModelIndex` against brute-force nearest
/// neighbours on the same model and poses (brute force on a subset of the
/// query points, scaled to all of them).
fn add_s_benchmark(n: usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let model: Vec<DVec3> = (0..n)
        .map(|_| DVec3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.05..0.05), rng.random_range(-0.03..0.03)))
        .collect();
    let t_build = time_it(5, || {
        std::hint::black_box(ModelIndex::new(&model).unwrap());
    });
    let idx = ModelIndex::new(&model).unwrap();
    let gt = Pose::new(DMat3::from_rotation_y(0.2), DVec3::new(0.0, 0.0, 0.8));
    let est = Pose::new(DMat3::from_rotation_y(0.23) * DMat3::from_rotation_x(0.05), DVec3::new(0.004, -0.002, 0.81));
    let t_tree = time_it(5, || {
        std::hint::black_box(idx.add_s(&gt, &est).unwrap());
    });
    let subset = n.min(200);
    let t_brute = time_it(3, || {
        let s: f64 = model[..subset]
            .iter()
            .map(|x| {
                let p = gt.apply(*x);
                model.iter().map(|y| est.apply(*y).distance(p)).fold(f64::INFINITY, f64::min)
            })
            .sum();
        std::hint::black_box(s);
    }) * n as f64
        / subset as f64;
    println!(
        "ADD-S on {n} vertices: k-d tree {:.2} ms (+ {:.2} ms to build once per model), brute force {:.1} ms: {:.0}x faster",
        t_tree * 1e3,
        t_build * 1e3,
        t_brute * 1e3,
        t_brute / t_tree
    );
}

struct CvOut {
    version: String,
    threads: i64,
    ransac: Vec<(Pose, f64)>,
    sqpnp: Vec<(Pose, f64)>,
}

fn run_opencv(python: &str, problems: &[Problem], reps: usize) -> Result<CvOut, String> {
    if !std::path::Path::new(python).exists() && !python.contains('/') {
        // a bare command name: let the OS find it
    } else if !std::path::Path::new(python).exists() {
        return Err(format!(
            "python interpreter {python} not found (set MFOS_PYTHON to a python with numpy + opencv-python)"
        ));
    }
    let dir = std::env::temp_dir().join(format!("mfos_bench_geometry_{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let data = serde_json::json!({
        "problems": problems.iter().map(|p| serde_json::json!({
            "k": p.k.to_row_major(),
            "obj": p.obj.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<_>>(),
            "img": p.img.iter().flat_map(|x| [x.x, x.y]).collect::<Vec<_>>(),
            "inlier_mask": p.inlier,
        })).collect::<Vec<_>>()
    });
    let input = dir.join("problems.json");
    let output = dir.join("opencv.json");
    let script = dir.join("bench_opencv.py");
    std::fs::write(&input, data.to_string()).map_err(|e| e.to_string())?;
    std::fs::write(&script, OPENCV_SCRIPT).map_err(|e| e.to_string())?;
    let st = std::process::Command::new(python)
        .arg(&script)
        .arg(&input)
        .arg(&output)
        .arg(reps.to_string())
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if !st.status.success() {
        return Err(format!("{python} failed: {}", String::from_utf8_lossy(&st.stderr).trim()));
    }
    let text = std::fs::read_to_string(&output).map_err(|e| e.to_string())?;
    let _ = std::fs::remove_dir_all(&dir);
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let pose = |e: &serde_json::Value| -> Pose {
        let r: Vec<f64> = e["r"].as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default();
        let t: Vec<f64> = e["t"].as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default();
        if r.len() == 9 && t.len() == 3 {
            Pose::from_row_major(&r.try_into().unwrap_or([0.0; 9]), [t[0], t[1], t[2]])
        } else {
            Pose::IDENTITY
        }
    };
    let list = |key: &str| -> Vec<(Pose, f64)> {
        v[key]
            .as_array()
            .map(|a| a.iter().map(|e| (pose(e), e["time"].as_f64().unwrap_or(f64::NAN))).collect())
            .unwrap_or_default()
    };
    let out = CvOut {
        version: v["opencv"].as_str().unwrap_or("?").to_string(),
        threads: v["threads"].as_i64().unwrap_or(0),
        ransac: list("ransac"),
        sqpnp: list("sqpnp"),
    };
    if out.ransac.len() != problems.len() || out.sqpnp.len() != problems.len() {
        return Err("OpenCV script returned an unexpected number of results".into());
    }
    Ok(out)
}
