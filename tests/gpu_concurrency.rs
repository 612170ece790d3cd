//! Several threads recording on one device at once: pooled temporaries dropped
//! before a submit must not be handed to another thread's recorder (pool.rs).

mod common;

use mfos::gpu::ops;
use mfos::gpu::{Act, Recorder};

#[test]
fn concurrent_recorders_never_share_live_temporaries() {
    let g = common::gpu();
    let (m, k, n) = (33usize, 16usize, 24usize);
    std::thread::scope(|s| {
        for t in 0..4u32 {
            s.spawn(move || {
                for it in 0..25u32 {
                    let seed = (t * 1000 + it) as f32;
                    let x: Vec<f32> = (0..m * k).map(|i| ((i as f32 * 0.37 + seed) % 7.0) - 3.0).collect();
                    let w: Vec<f32> = (0..n * k).map(|i| ((i as f32 * 0.11 + seed) % 5.0) - 2.0).collect();
                    let b = vec![0.25f32; n];
                    let (tx, tw, tb) = (
                        g.upload("x", &[m, k], &x).unwrap(),
                        g.upload("w", &[n, k], &w).unwrap(),
                        g.upload("b", &[n], &b).unwrap(),
                    );
                    let mut rec = Recorder::new(g);
                    // y and its sum are temporaries dropped before the submit.
                    let out = {
                        let y = ops::linear(&mut rec, &tx, &tw, &tb, Act::None, None).unwrap();
                        let y2 = ops::add(&mut rec, &y, &y).unwrap();
                        ops::add(&mut rec, &y2, &y).unwrap()
                    };
                    std::thread::yield_now();
                    rec.submit().unwrap();
                    let got = out.read_blocking(g).unwrap();
                    for r in 0..m {
                        for c in 0..n {
                            let want: f32 = 3.0 * ((0..k).map(|i| x[r * k + i] * w[c * k + i]).sum::<f32>() + 0.25);
                            let d = (got[r * n + c] - want).abs();
                            assert!(
                                d <= 1e-3 + 1e-4 * want.abs(),
                                "thread {t} iter {it} ({r},{c}): {} vs {want}",
                                got[r * n + c]
                            );
                        }
                    }
                }
            });
        }
    });
}
