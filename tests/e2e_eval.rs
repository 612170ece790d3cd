//! The evaluation (the code behind `examples/evaluate.rs`) end to end on a
//! small synthetic dataset:
//! * shards merged = the unsharded evaluation (records and tables);
//! * every-n-th-image split and detection boxes select what they should;
//! * its numbers equal those computed independently in Python
//!   (`weights_convert/eval_check.py`: numpy ADD/ADD-S, cv2.projectPoints
//!   Proj2D) to 1e-6 relative, on the oracle's near-exact poses and on the
//!   tiny network's wrong ones, with one object flagged symmetric (ADD-S).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use mfos::estimator::eval::{
    evaluate, evaluate_journaled, merge_reports, BoxSource, EvalConfig, EvalReport, Journal, Method, QueryRecord,
    Shard, SplitMode,
};
use mfos::estimator::{Estimator, EstimatorOptions};
use mfos::model::{Checkpoint, Mfos};

fn dataset(name: &str) -> PathBuf {
    let dir = common::synth_dataset(name, &common::small_synth(11, 3, 11, 5));
    mark_symmetric(&dir, 2);
    dir
}

/// Give object `obj` a continuous symmetry in models_info.json so that it is scored with ADD-S.
fn mark_symmetric(root: &Path, obj: u32) {
    let path = root.join("models/models_info.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut info: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    info[obj.to_string()]["symmetries_continuous"] = serde_json::json!([{"axis": [0, 0, 1], "offset": [0, 0, 0]}]);
    std::fs::write(&path, info.to_string()).unwrap_or_else(|e| panic!("{e}"));
}

fn config(root: &Path, method: &str) -> EvalConfig {
    let split = SplitMode::Splits { references: "train".into(), queries: "test".into() };
    EvalConfig::new(root, split, method, EstimatorOptions { num_refs: 4, ..Default::default() }, 48)
}

fn run(cfg: &EvalConfig, est: Option<&Estimator>, shard: Option<Shard>) -> EvalReport {
    pollster::block_on(evaluate(cfg, est, shard, |_, _| {})).unwrap_or_else(|e| panic!("{e}"))
}

/// A record without its wall times (they differ run to run).
fn untimed(r: &QueryRecord) -> QueryRecord {
    QueryRecord { crop_ms: 0.0, network_ms: 0.0, pnp_ms: 0.0, total_ms: 0.0, ..r.clone() }
}

fn untimed_summary(r: &EvalReport) -> String {
    let mut s = r.summary.clone();
    for row in s.objects.iter_mut().chain(std::iter::once(&mut s.mean)) {
        (row.mean_time_ms, row.mean_network_ms, row.mean_pnp_ms) = (0.0, 0.0, 0.0);
    }
    format!("{s:?}")
}

#[test]
fn merged_shards_equal_the_unsharded_evaluation() {
    let root = dataset("e2e_eval_shards");
    let cfg = config(&root, "oracle");
    let full = run(&cfg, None, None);
    assert_eq!(full.records.len(), 18);
    assert_eq!(full.summary.mean.add_01d, 100.0, "{}", mfos::estimator::eval::markdown(&full.summary));
    assert_eq!(full.summary.objects[1].metric, "ADD-S");

    let dir = root.join("shards");
    let mut parts = Vec::new();
    for i in [2, 0, 1] {
        let r = run(&cfg, None, Some(Shard { index: i, count: 3 }));
        assert_eq!(r.records.len(), 6, "shard {i}");
        let path = dir.join(format!("shard{i}.json"));
        r.save(&path).unwrap_or_else(|e| panic!("{e}"));
        parts.push(EvalReport::load(&path).unwrap_or_else(|e| panic!("{e}")));
    }
    let merged = merge_reports(parts.clone()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        merged.records.iter().map(untimed).collect::<Vec<_>>(),
        full.records.iter().map(untimed).collect::<Vec<_>>()
    );
    assert_eq!(untimed_summary(&merged), untimed_summary(&full));
    // A missing or repeated shard is refused.
    assert!(merge_reports(parts[..2].to_vec()).is_err());
    assert!(merge_reports(vec![parts[0].clone(), parts[0].clone(), parts[1].clone()]).is_err());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn an_interrupted_evaluation_resumes_to_the_same_report() {
    let root = dataset("e2e_eval_resume");
    let cfg = config(&root, "oracle");
    let full = run(&cfg, None, None);
    let path = Journal::path_for(&root.join("eval.json"));

    // A crash after 7 of the 18 queries (the progress callback panics mid-run,
    // leaving the journal as a kill would), then a torn line from a write cut short.
    let mut journal = Journal::create(&path, &cfg, None).unwrap();
    let crashed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        pollster::block_on(evaluate_journaled(&cfg, Method::Oracle, None, Some(&mut journal), |done, _| {
            assert!(done < 7, "simulated crash");
        }))
    }));
    assert!(crashed.is_err());
    drop(journal);
    let text = std::fs::read_to_string(&path).unwrap();
    let last = text.lines().last().unwrap().to_string();
    std::fs::write(&path, format!("{text}{}", &last[..last.len() / 2])).unwrap();

    let mut other = cfg.clone();
    other.options.tau_min += 0.5;
    let e = Journal::resume(&path, &other, None).unwrap_err().to_string();
    assert!(e.contains("another configuration"), "{e}");

    let mut journal = Journal::resume(&path, &cfg, None).unwrap();
    assert_eq!(journal.done().len(), 7, "the torn line is dropped, the 7 whole records kept");
    let mut evaluated = 0;
    let resumed = pollster::block_on(evaluate_journaled(&cfg, Method::Oracle, None, Some(&mut journal), |done, _| {
        evaluated = done;
    }))
    .unwrap();
    assert_eq!(evaluated, 18);
    assert_eq!(journal.done().len(), 18);
    journal.finish().unwrap();
    assert!(!path.exists());
    assert_eq!(
        resumed.records.iter().map(untimed).collect::<Vec<_>>(),
        full.records.iter().map(untimed).collect::<Vec<_>>()
    );
    assert_eq!(untimed_summary(&resumed), untimed_summary(&full));
    eprintln!("resumed after 7 of 18 queries: records and tables equal the uninterrupted run's");

    // The report is written atomically: no temporary file is left beside it.
    let report = root.join("eval.json");
    resumed.save(&report).unwrap();
    assert_eq!(EvalReport::load(&report).unwrap().records.len(), 18);
    let leftovers: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn every_nth_split_and_detection_boxes() {
    let root = dataset("e2e_eval_every");
    let mut cfg = config(&root, "oracle");
    cfg.split = SplitMode::Every { split: "test".into(), n: 3 };
    let r = run(&cfg, None, None);
    // 6 test images per object, indices 0 and 3 are references: 4 queries each.
    assert_eq!(r.records.len(), 12);
    assert!(r.records.iter().all(|q| q.im_id % 3 != 0));
    // Each record names the intrinsics it used: its image's scene_camera.json.
    let ds = mfos::data::bop::BopDataset::open(&root).unwrap();
    for q in &r.records {
        let scene = ds.open_scene(&q.split, q.scene_id).unwrap();
        assert_eq!(q.k, scene.image(q.im_id).unwrap().camera.k, "query {}", q.index);
        // ... and the crop it was cut to: the crop rule around its box.
        let c = mfos::geometry::CropBox::from_bbox(q.bbox.unwrap(), mfos::geometry::DEFAULT_CROP_SCALE).unwrap();
        assert_eq!(q.crop, Some([c.x0, c.y0, c.side]), "query {}", q.index);
    }

    // Detections for object 1 only (one decoy with a lower score): the others fail with "no_box".
    let dets: Vec<serde_json::Value> = r
        .records
        .iter()
        .filter(|q| q.obj_id == 1)
        .flat_map(|q| {
            let b = q.bbox.unwrap_or_default();
            [
                serde_json::json!({"scene_id": q.scene_id, "image_id": q.im_id, "category_id": 1, "bbox": b, "score": 0.9}),
                serde_json::json!({"scene_id": q.scene_id, "image_id": q.im_id, "category_id": 1, "bbox": [0, 0, 3, 3], "score": 0.1}),
            ]
        })
        .collect();
    let det_path = root.join("detections.json");
    std::fs::write(&det_path, serde_json::Value::Array(dets).to_string()).unwrap_or_else(|e| panic!("{e}"));
    cfg.boxes = BoxSource::Detections(det_path);
    let d = run(&cfg, None, None);
    for q in &d.records {
        if q.obj_id == 1 {
            assert!(q.pose.is_some(), "object 1 query {}: {:?}", q.index, q.reason);
        } else {
            assert_eq!(q.failure.as_deref(), Some("no_box"));
            assert_eq!(q.crop, None, "query {}: no box, no crop", q.index);
        }
    }
    assert_eq!(d.summary.objects[0].add_01d, 100.0);
    assert_eq!(d.summary.objects[1].add_01d, 0.0);
    let _ = std::fs::remove_dir_all(&root);
}

fn python() -> Option<PathBuf> {
    let p = std::env::var_os("MFOS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| "/root/.cache/mfos/venv/bin/python".into());
    if p.is_file() {
        return Some(p);
    }
    let msg = format!("python for weights_convert/eval_check.py not found at {} (set MFOS_PYTHON)", p.display());
    common::absent(&msg);
    None
}

fn python_check(py: &Path, report: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights_convert/eval_check.py");
    let out =
        Command::new(py).arg(&script).arg(report).output().unwrap_or_else(|e| panic!("running {}: {e}", py.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "eval_check.py disagrees with the Rust evaluation on {}", report.display());
    assert!(stdout.contains("OK:"));
}

#[test]
fn evaluation_numbers_match_python() {
    let Some(py) = python() else { return };
    let root = dataset("e2e_eval_python");
    // Oracle: near-exact poses.
    let oracle = run(&config(&root, "oracle"), None, None);
    let path = root.join("oracle.json");
    oracle.save(&path).unwrap_or_else(|e| panic!("{e}"));
    python_check(&py, &path);

    // Tiny random network: wrong poses, i.e. errors of every size.
    let ckpt = Checkpoint::from_file(&common::golden_dir().join("tiny.safetensors")).unwrap_or_else(|e| panic!("{e}"));
    let model = Mfos::load(common::gpu(), &ckpt).unwrap_or_else(|e| panic!("{e}"));
    let est =
        Estimator::new(model, EstimatorOptions { num_refs: 4, ..Default::default() }).unwrap_or_else(|e| panic!("{e}"));
    let mut cfg = config(&root, "tests/golden/tiny.safetensors");
    cfg.img_size = est.img_size();
    let net = run(&cfg, Some(&est), None);
    assert_eq!(net.records.len(), 18);
    assert!(net.records.iter().any(|r| r.pose.is_some()), "the tiny network should give some (wrong) poses");
    let path = root.join("network.json");
    net.save(&path).unwrap_or_else(|e| panic!("{e}"));
    python_check(&py, &path);
    let _ = std::fs::remove_dir_all(&root);
}
