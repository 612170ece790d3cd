//! Long runs and concurrency (tiny config, lavapipe): one `Estimator` shared
//! by 4 threads estimating 500 queries gives the single-threaded results bit
//! for bit; the buffer pool does not grow over a long run; re-encoding a
//! reference set 100 times does not grow device memory. Figures printed.

mod common;

use mfos::data::{load_rgb, BopDataset, RefSet};
use mfos::estimator::eval::object_views;
use mfos::estimator::{Estimate, Estimator, EstimatorOptions, Query};
use mfos::geometry::RansacOptions;
use mfos::model::{Checkpoint, Mfos};

const QUERIES: usize = 500;
const THREADS: usize = 4;
/// Queries per `estimate` call (each call packs them through the decoder).
const CALL: usize = 5;

fn mib(b: u64) -> f64 {
    b as f64 / (1u64 << 20) as f64
}

/// A comparable fingerprint of an estimate: pose bits (or the reason) and the maps' bits.
fn fingerprint(e: &Estimate) -> (String, Vec<u32>) {
    let pose = match &e.result {
        Ok(p) => format!(
            "{:?} {:?} {}",
            p.pose.r.to_cols_array().map(f64::to_bits),
            p.pose.t.to_array().map(f64::to_bits),
            p.inliers
        ),
        Err(why) => why.to_string(),
    };
    let maps =
        e.maps.as_ref().map(|m| m.coords.iter().chain(&m.conf).map(|v| v.to_bits()).collect()).unwrap_or_default();
    (pose, maps)
}

#[test]
fn shared_estimator_long_run_is_deterministic_and_does_not_grow() {
    let dir = common::synth_dataset("long_run", &common::small_synth(21, 1, 14, 6));
    let gpu = common::gpu();
    let ckpt = Checkpoint::from_file(&common::golden_dir().join("tiny.safetensors")).unwrap();
    let est = Estimator::new(
        Mfos::load(gpu, &ckpt).unwrap(),
        // A short RANSAC: the tiny random network's maps have no consensus, so
        // the default 1000 iterations would dominate a CI-sized run.
        EstimatorOptions {
            num_refs: 4,
            query_batch: CALL,
            max_points: 64,
            ransac: RansacOptions { max_iterations: 40, ..RansacOptions::default() },
            ..EstimatorOptions::default()
        },
    )
    .unwrap();
    let set = RefSet::load(dir.join("refsets/obj_000001.json")).unwrap();
    let refs = est.references_from_refset(&set).unwrap();

    // 500 queries: the test images, each box shifted by a few pixels per round.
    let ds = BopDataset::open(&dir).unwrap();
    let views = object_views(&ds, "test", 1).unwrap();
    let images: Vec<_> = views.iter().map(|v| load_rgb(&v.rgb_path).unwrap()).collect();
    let queries: Vec<Query<'_>> = (0..QUERIES)
        .map(|i| {
            let v = i % views.len();
            let [x, y, w, h] = views[v].bbox_obj.unwrap();
            let s = ((i / views.len()) % 7) as f64 - 3.0;
            Query { image: &images[v], k: views[v].k, bbox: [x + s, y - s, w, h] }
        })
        .collect();

    // Single thread, in calls of CALL queries; the pool's figures after 50 and after 500.
    gpu.reset_peak_memory();
    let t0 = std::time::Instant::now();
    let mut single = Vec::with_capacity(QUERIES);
    let mut after_50 = (0, 0);
    for (c, call) in queries.chunks(CALL).enumerate() {
        single.extend(pollster::block_on(est.estimate(&refs, call)).unwrap());
        if (c + 1) * CALL == 50 {
            after_50 = gpu.memory_usage();
        }
    }
    let single_s = t0.elapsed().as_secs_f64();
    let after_500 = gpu.memory_usage();
    let poses = single.iter().filter(|e| e.result.is_ok()).count();
    eprintln!(
        "single thread: {QUERIES} queries in {single_s:.1} s ({poses} poses); GPU memory live/peak after 50: \
         {:.2}/{:.2} MiB, after {QUERIES}: {:.2}/{:.2} MiB",
        mib(after_50.0),
        mib(after_50.1),
        mib(after_500.0),
        mib(after_500.1)
    );
    assert_eq!(after_500, after_50, "the buffer pool grew between query 50 and query {QUERIES}");

    // Four threads share the estimator and the reference set; call c goes to thread c % 4.
    let t0 = std::time::Instant::now();
    let calls: Vec<&[Query<'_>]> = queries.chunks(CALL).collect();
    let mut threaded: Vec<Option<Estimate>> = vec![None; QUERIES];
    let results: Vec<Vec<(usize, Vec<Estimate>)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..THREADS)
            .map(|t| {
                let (est, refs, calls) = (&est, &refs, &calls);
                s.spawn(move || {
                    (t..calls.len())
                        .step_by(THREADS)
                        .map(|c| (c, pollster::block_on(est.estimate(refs, calls[c])).unwrap()))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (c, out) in results.into_iter().flatten() {
        for (j, e) in out.into_iter().enumerate() {
            threaded[c * CALL + j] = Some(e);
        }
    }
    let threaded_s = t0.elapsed().as_secs_f64();
    let after_threads = gpu.memory_usage();
    let mismatches =
        (0..QUERIES).filter(|&i| threaded[i].as_ref().map(fingerprint) != Some(fingerprint(&single[i]))).count();
    eprintln!(
        "{THREADS} threads: {QUERIES} queries in {threaded_s:.1} s, {mismatches} differ from the single-threaded run; \
         GPU memory live/peak {:.2}/{:.2} MiB",
        mib(after_threads.0),
        mib(after_threads.1)
    );
    assert_eq!(mismatches, 0, "results depend on threading");

    // Drop and re-encode the reference set 100 times.
    drop(refs);
    let mut live = Vec::new();
    for _ in 0..100 {
        let r = est.references_from_refset(&set).unwrap();
        drop(r);
        live.push(gpu.memory_usage().0);
    }
    eprintln!(
        "reference set re-encoded 100 times: live GPU memory {:.2} MiB after the 1st, {:.2} MiB after the 100th",
        mib(live[0]),
        mib(live[99])
    );
    assert_eq!(live[99], live[0], "re-encoding grew device memory");
    let _ = std::fs::remove_dir_all(&dir);
}
