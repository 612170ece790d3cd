//! Fuzzing of every reader of outside data, on stable Rust: a seeded mutation
//! loop (decisions drawn through `arbitrary::Unstructured`) over committed seed
//! files, each mutated input run under `catch_unwind`, a wall-clock watchdog
//! and an allocator that refuses any single request over 1 GiB (a header that
//! claims gigabytes must be refused before allocating, so such a request is a
//! failure). A panic, an abort, a hang or a slow input fails the test; the
//! input that caused it is kept under `target/fuzz/<target>/`.
//!
//! Then every file under `tests/fuzz/regressions/<target>/` (inputs that once
//! failed) is replayed.
//!
//! Longer runs: `MFOS_FUZZ_ITERATIONS=100000 MFOS_FUZZ_SEED=7 cargo test --release --test fuzz -- --nocapture`
//! (default 1200 iterations per target).

use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use arbitrary::Unstructured;
use mfos::data::capture::colmap;
use rand::{RngCore, SeedableRng};

// ---------------------------------------------------------------- allocator

/// Largest single allocation a reader may make on any input here.
const MAX_ALLOC: usize = 1 << 30;
/// What the readers may allocate at once on these seeds (at most ~640 KB
/// each) and their mutations: headers claiming more must be refused or capped.
const MAX_TARGET_ALLOC: usize = 16 << 20;

struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOC {
            // Null makes Rust abort with "memory allocation of N bytes failed";
            // the input is on disk (see `Failures::current`).
            return std::ptr::null_mut();
        }
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(live, Ordering::Relaxed);
            LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

// ---------------------------------------------------------------- targets

/// What a target does with one input: `Ok` (accepted) or `Err` (refused with
/// a message); anything else (panic, abort, hang) is a failure.
type Run = fn(&[u8], &Scratch) -> Result<(), String>;

struct Target {
    name: &'static str,
    /// Seed files, relative to the repository root.
    seeds: &'static [&'static str],
    run: Run,
}

const TARGETS: &[Target] = &[
    Target {
        name: "checkpoint",
        seeds: &["tests/golden/tiny.safetensors", "tests/fuzz/corpus/checkpoint/tiny_f16.safetensors"],
        run: |b, _| mfos::model::Checkpoint::from_bytes(b, "fuzz.safetensors").map(drop).map_err(|e| e.to_string()),
    },
    Target {
        name: "refset",
        seeds: &["demo/refsets/obj_000001.json", "tests/fuzz/corpus/refset/two_views.json"],
        run: |b, s| {
            let rs = mfos::data::RefSet::from_json(&String::from_utf8_lossy(b), &s.dir.join("refset.json"))
                .map_err(|e| e.to_string())?;
            rs.validate().map_err(|e| e.to_string())
        },
    },
    Target { name: "camera.json", seeds: &["demo/camera.json"], run: |b, s| s.bop("camera.json", b) },
    Target {
        name: "models_info.json",
        seeds: &["demo/models/models_info.json"],
        run: |b, s| s.bop("models/models_info.json", b),
    },
    Target {
        name: "scene_camera.json",
        seeds: &["demo/test/000001/scene_camera.json", "demo/train/000001/scene_camera.json"],
        run: |b, s| s.bop("test/000001/scene_camera.json", b),
    },
    Target {
        name: "scene_gt.json",
        seeds: &["demo/test/000001/scene_gt.json"],
        run: |b, s| s.bop("test/000001/scene_gt.json", b),
    },
    Target {
        name: "scene_gt_info.json",
        seeds: &["demo/test/000001/scene_gt_info.json"],
        run: |b, s| s.bop("test/000001/scene_gt_info.json", b),
    },
    Target {
        name: "detections",
        seeds: &["tests/fuzz/corpus/detections/dets.json"],
        run: |b, s| {
            let path = s.write("detections.json", b)?;
            mfos::data::bop::read_detections(&path).map(drop).map_err(|e| e.to_string())
        },
    },
    Target {
        name: "ply",
        seeds: &[
            "tests/fuzz/corpus/ply/cube_ascii.ply",
            "tests/fuzz/corpus/ply/triangle_be.ply",
            "demo/models/obj_000001.ply",
        ],
        run: |b, _| mfos::data::ply::parse_ply(b, Path::new("fuzz.ply")).map(drop).map_err(|e| e.to_string()),
    },
    Target {
        name: "colmap cameras.bin",
        seeds: &["tests/fuzz/corpus/capture/cameras.bin"],
        run: |b, _| {
            let p = Path::new("cameras.bin");
            for c in colmap::parse_cameras_bin(b, p).map_err(|e| e.to_string())? {
                let _ = colmap::camera_of(&c, p);
            }
            Ok(())
        },
    },
    Target {
        name: "colmap images.bin",
        seeds: &["tests/fuzz/corpus/capture/images.bin"],
        run: |b, _| {
            let p = Path::new("images.bin");
            for im in colmap::parse_images_bin(b, p).map_err(|e| e.to_string())? {
                let _ = colmap::pose_of(&im, p);
            }
            Ok(())
        },
    },
    Target {
        name: "colmap points3D.bin",
        seeds: &["tests/fuzz/corpus/capture/points3D.bin"],
        run: |b, _| colmap::parse_points_bin(b, Path::new("points3D.bin")).map(drop).map_err(|e| e.to_string()),
    },
    Target {
        name: "colmap text",
        seeds: &[
            "tests/fuzz/corpus/capture/cameras.txt",
            "tests/fuzz/corpus/capture/images.txt",
            "tests/fuzz/corpus/capture/points3D.txt",
        ],
        run: |b, _| {
            // Each text reader sees the input; a seed is valid for at least one.
            let t = String::from_utf8_lossy(b);
            let p = Path::new("model.txt");
            let c = colmap::parse_cameras_txt(&t, p).map(|cs| cs.iter().for_each(|c| drop(colmap::camera_of(c, p))));
            let i = colmap::parse_images_txt(&t, p).map(|is| is.iter().for_each(|i| drop(colmap::pose_of(i, p))));
            let q = colmap::parse_points_txt(&t, p).map(drop);
            c.or(i).or(q).map_err(|e| e.to_string())
        },
    },
    Target {
        name: "transforms.json",
        seeds: &["tests/fuzz/corpus/capture/transforms.json"],
        run: |b, s| {
            let path = s.capture("transforms.json", b)?;
            mfos::data::capture::Capture::open(path.parent().unwrap(), Some(mfos::data::capture::CaptureFormat::Nerf))
                .map(drop)
                .map_err(|e| e.to_string())
        },
    },
    Target {
        name: "poses_bounds.npy",
        seeds: &["tests/fuzz/corpus/capture/poses_bounds.npy"],
        run: |b, s| {
            let path = s.capture("poses_bounds.npy", b)?;
            mfos::data::capture::Capture::open(path.parent().unwrap(), Some(mfos::data::capture::CaptureFormat::Llff))
                .map(drop)
                .map_err(|e| e.to_string())
        },
    },
    Target {
        name: "image",
        seeds: &[
            "demo/test/000001/rgb/000000.png",
            "tests/fuzz/corpus/image/small_grey.png",
            "tests/fuzz/corpus/image/small.jpg",
        ],
        run: |b, s| {
            // The project's loader picks the decoder from the extension; try both.
            let png = s.write("image.png", b)?;
            let jpg = s.write("image.jpg", b)?;
            let a = mfos::data::load_rgb(&png).map(drop).map_err(|e| e.to_string());
            let b = mfos::data::load_rgb(&jpg).map(drop).map_err(|e| e.to_string());
            a.and(b)
        },
    },
];

/// A scratch folder holding a small valid BOP dataset (the demo's files) in
/// which a target replaces one file.
struct Scratch {
    dir: PathBuf,
    bop_files: Vec<(PathBuf, Vec<u8>)>,
}

const BOP_FILES: [&str; 5] = [
    "camera.json",
    "models/models_info.json",
    "test/000001/scene_camera.json",
    "test/000001/scene_gt.json",
    "test/000001/scene_gt_info.json",
];

impl Scratch {
    fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("mfos_fuzz_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("models")).unwrap();
        std::fs::create_dir_all(dir.join("test/000001")).unwrap();
        let bop_files =
            BOP_FILES.iter().map(|f| (PathBuf::from(f), std::fs::read(repo().join("demo").join(f)).unwrap())).collect();
        Scratch { dir, bop_files }
    }

    /// A capture folder with three small images (`a.png`, `b.png`, `c.png` in
    /// `images/`, and `a.png`, `test/b.png` beside the file) and `file` = `bytes`.
    fn capture(&self, file: &str, bytes: &[u8]) -> Result<PathBuf, String> {
        let dir = self.dir.join("capture");
        if !dir.join("images").is_dir() {
            let img = image::RgbImage::from_pixel(64, 48, image::Rgb([100, 110, 120]));
            for p in ["images/a.png", "images/b.png", "images/c.png", "a.png", "test/b.png"] {
                let p = dir.join(p);
                std::fs::create_dir_all(p.parent().unwrap()).map_err(|e| e.to_string())?;
                img.save(&p).map_err(|e| e.to_string())?;
            }
        }
        for f in ["transforms.json", "poses_bounds.npy"] {
            let _ = std::fs::remove_file(dir.join(f));
        }
        let path = dir.join(file);
        std::fs::write(&path, bytes).map_err(|e| format!("scratch write: {e}"))?;
        Ok(path)
    }

    fn write(&self, name: &str, bytes: &[u8]) -> Result<PathBuf, String> {
        let path = self.dir.join(name);
        std::fs::write(&path, bytes).map_err(|e| format!("scratch write: {e}"))?;
        Ok(path)
    }

    /// The demo dataset with `file` replaced by `bytes`, read the way the
    /// evaluation reads a dataset: every model, scene, image and annotation.
    fn bop(&self, file: &str, bytes: &[u8]) -> Result<(), String> {
        for (f, original) in &self.bop_files {
            let content = if f == Path::new(file) { bytes } else { original };
            std::fs::write(self.dir.join(f), content).map_err(|e| e.to_string())?;
        }
        let err = |e: mfos::data::DataError| e.to_string();
        let ds = mfos::data::BopDataset::open(&self.dir).map_err(err)?;
        for obj in ds.object_ids() {
            ds.proxy_box(obj).map_err(err)?;
            ds.diameter(obj).map_err(err)?;
        }
        for id in ds.scenes().map_err(err)? {
            let scene = ds.open_scene(&id.split, id.scene_id).map_err(err)?;
            for entry in scene.images() {
                for o in &entry.objects {
                    std::hint::black_box(o);
                }
            }
        }
        Ok(())
    }
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

// ---------------------------------------------------------------- mutation

/// Numbers that break parsers: zero, signs, limits of u32/u64/f64, NaN, huge exponents.
const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "-0",
    "1e309",
    "-1e309",
    "NaN",
    "nan",
    "inf",
    "1e-320",
    "4294967295",
    "4294967296",
    "18446744073709551616",
    "9223372036854775807",
    "99999999999999999999999",
    "0.5",
    "1.0e",
    "-",
    "[]",
    "{}",
    "null",
    "true",
    "\"\"",
];
const WORDS: &[u32] = &[0, 1, 0x7f, 0x80, 0xff, 0xffff, 0x7fff_ffff, 0x8000_0000, 0xffff_ffff];

/// One to four mutations of `input`; positions favour the first 2 KiB (headers).
fn mutate(input: &[u8], other: &[u8], u: &mut Unstructured) -> arbitrary::Result<Vec<u8>> {
    let mut b = input.to_vec();
    for _ in 0..u.int_in_range(1..=4)? {
        let pos = |u: &mut Unstructured, len: usize| -> arbitrary::Result<usize> {
            if len == 0 {
                return Ok(0);
            }
            let hot = len.min(2048);
            Ok(if u.ratio(1, 2)? { u.int_in_range(0..=hot - 1)? } else { u.int_in_range(0..=len - 1)? })
        };
        match u.int_in_range(0..=8)? {
            0 if !b.is_empty() => {
                let i = pos(u, b.len())?;
                b[i] ^= 1 << u.int_in_range(0..=7)?;
            }
            1 if !b.is_empty() => {
                let i = pos(u, b.len())?;
                b[i] =
                    *u.choose(&[0u8, 0xff, 0x7f, 0x80, b'"', b'{', b'}', b'[', b']', b',', b':', b'\n', b'-', b'9'])?;
            }
            2 => {
                let i = pos(u, b.len())?;
                let n = u.int_in_range(1..=16)?;
                let ins: Vec<u8> = (0..n).map(|_| u.arbitrary::<u8>()).collect::<arbitrary::Result<_>>()?;
                b.splice(i..i, ins);
            }
            3 if !b.is_empty() => {
                let i = pos(u, b.len())?;
                let n = u.int_in_range(1..=64)?.min(b.len() - i);
                b.drain(i..i + n);
            }
            4 if !b.is_empty() => {
                let i = pos(u, b.len())?;
                let n = u.int_in_range(1..=64)?.min(b.len() - i);
                let chunk = b[i..i + n].to_vec();
                let j = pos(u, b.len())?;
                b.splice(j..j, chunk);
            }
            5 => b.truncate(pos(u, b.len())?),
            6 => {
                // Replace a run of digits (a JSON / ASCII PLY number) with a hostile one.
                let starts: Vec<usize> =
                    (0..b.len()).filter(|&i| b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_digit())).collect();
                if !starts.is_empty() {
                    let s = starts[u.choose_index(starts.len())?];
                    let e = (s..b.len()).find(|&i| !(b[i].is_ascii_digit() || b[i] == b'.')).unwrap_or(b.len());
                    b.splice(s..e, u.choose(NUMBERS)?.bytes());
                }
            }
            7 if b.len() >= 4 => {
                let i = pos(u, b.len() - 3)?.min(b.len() - 4);
                let w = *u.choose(WORDS)?;
                let bytes = if u.arbitrary()? { w.to_le_bytes() } else { w.to_be_bytes() };
                b[i..i + 4].copy_from_slice(&bytes);
            }
            _ if !other.is_empty() => {
                // Splice: a head of this input, a tail of another seed.
                let i = pos(u, b.len())?;
                let j = u.int_in_range(0..=other.len() - 1)?;
                b.truncate(i);
                b.extend_from_slice(&other[j..]);
            }
            _ => {}
        }
    }
    Ok(b)
}

// ---------------------------------------------------------------- running

/// Wall-clock bound per input (a reader that takes longer is a failure); the
/// watchdog exits the process at `HANG` (a hang cannot be unwound).
const SLOW: Duration = Duration::from_secs(2);
const HANG: Duration = Duration::from_secs(30);

static STARTED_MS: AtomicU64 = AtomicU64::new(0);
/// The two tests share the watchdog and the panic record: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

thread_local! {
    static IN_RUN: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}
static PANIC_AT: Mutex<Option<String>> = Mutex::new(None);

fn now_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

fn start_watchdog() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::thread::spawn(|| loop {
            std::thread::sleep(Duration::from_millis(200));
            let t = STARTED_MS.load(Ordering::Relaxed);
            if t != 0 && now_ms().saturating_sub(t) > HANG.as_millis() as u64 {
                eprintln!("FUZZ HANG: an input ran over {HANG:?}; it is target/fuzz/<target>/current");
                std::process::exit(3);
            }
        });
        // Panics inside `run_one` are caught and counted: record where instead
        // of printing each. Others (a failing assertion) print as usual.
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !IN_RUN.with(|f| f.get()) {
                return default(info);
            }
            let at = info.location().map(|l| format!("{}:{}", l.file(), l.line())).unwrap_or_default();
            let msg = info
                .payload()
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| info.payload().downcast_ref::<String>().cloned());
            if let Ok(mut p) = PANIC_AT.lock() {
                *p = Some(format!("panic at {at}: {}", msg.unwrap_or_default()));
            }
        }));
    });
}

#[derive(Default)]
struct Stats {
    iterations: usize,
    accepted: usize,
    refused: usize,
    max_ms: f64,
    /// Distinct failures (panic location or "slow") -> saved input.
    failures: BTreeMap<String, PathBuf>,
}

/// Run one input; `Err` describes a failure (panic or too slow).
fn run_one(t: &Target, input: &[u8], scratch: &Scratch, stats: &mut Stats) -> Result<(), String> {
    STARTED_MS.store(now_ms(), Ordering::Relaxed);
    let t0 = Instant::now();
    IN_RUN.with(|f| f.set(true));
    let out = catch_unwind(AssertUnwindSafe(|| (t.run)(input, scratch)));
    IN_RUN.with(|f| f.set(false));
    let dt = t0.elapsed();
    STARTED_MS.store(0, Ordering::Relaxed);
    stats.iterations += 1;
    stats.max_ms = stats.max_ms.max(dt.as_secs_f64() * 1e3);
    match out {
        Ok(Ok(())) => stats.accepted += 1,
        Ok(Err(_)) => stats.refused += 1,
        Err(_) => return Err(PANIC_AT.lock().ok().and_then(|mut p| p.take()).unwrap_or_else(|| "panic".into())),
    }
    if dt > SLOW {
        return Err(format!("slow: {dt:?} > {SLOW:?}"));
    }
    Ok(())
}

fn fuzz_target(t: &Target, iterations: usize, seed: u64) -> Stats {
    let out_dir = repo().join("target/fuzz").join(t.name);
    std::fs::create_dir_all(&out_dir).unwrap();
    let scratch = Scratch::new(t.name);
    let seeds: Vec<Vec<u8>> =
        t.seeds.iter().map(|p| std::fs::read(repo().join(p)).unwrap_or_else(|e| panic!("seed {p}: {e}"))).collect();
    let mut stats = Stats::default();
    // The seeds themselves are valid inputs and must be accepted.
    for (s, p) in seeds.iter().zip(t.seeds) {
        let accepted = stats.accepted;
        run_one(t, s, &scratch, &mut stats).unwrap_or_else(|e| panic!("{}: seed {p}: {e}", t.name));
        if stats.accepted == accepted {
            // Run again only to name the refusal.
            panic!("{}: seed {p} refused: {:?}", t.name, (t.run)(s, &scratch));
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ fxhash(t.name));
    let mut entropy = vec![0u8; 4096];
    let current = out_dir.join("current");
    for i in 0..iterations {
        rng.fill_bytes(&mut entropy);
        let mut u = Unstructured::new(&entropy);
        let a = (i + u.arbitrary::<usize>().unwrap_or(0)) % seeds.len();
        let b = u.arbitrary::<usize>().unwrap_or(0) % seeds.len();
        let input = mutate(&seeds[a], &seeds[b], &mut u).unwrap_or_else(|_| seeds[a].clone());
        // On disk before running: an abort or a hang leaves it behind.
        std::fs::write(&current, &input).unwrap();
        if let Err(why) = run_one(t, &input, &scratch, &mut stats) {
            let key = why.lines().next().unwrap_or_default().to_string();
            let n = stats.failures.len();
            stats.failures.entry(key).or_insert_with(|| {
                let p = out_dir.join(format!("failure-{n}"));
                std::fs::write(&p, &input).unwrap();
                p
            });
        }
    }
    let _ = std::fs::remove_dir_all(&scratch.dir);
    stats
}

fn fxhash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

#[test]
fn fuzz_every_reader() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    start_watchdog();
    let iterations = env_or("MFOS_FUZZ_ITERATIONS", 1200) as usize;
    let seed = env_or("MFOS_FUZZ_SEED", 0);
    let mut report = Vec::new();
    let t_all = Instant::now();
    for t in TARGETS {
        PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
        LARGEST.store(0, Ordering::Relaxed);
        let t0 = Instant::now();
        let s = fuzz_target(t, iterations, seed);
        eprintln!(
            "fuzz {:<20} {:>6} inputs ({:>5} accepted, {:>5} refused), {} distinct failures, slowest {:.1} ms, \
             largest allocation {:.1} MiB, peak {:.1} MiB, {:.1} s",
            t.name,
            s.iterations,
            s.accepted,
            s.refused,
            s.failures.len(),
            s.max_ms,
            LARGEST.load(Ordering::Relaxed) as f64 / (1 << 20) as f64,
            PEAK.load(Ordering::Relaxed) as f64 / (1 << 20) as f64,
            t0.elapsed().as_secs_f64()
        );
        for (why, path) in &s.failures {
            eprintln!("  FAILURE {why}\n    input: {}", path.display());
        }
        let largest = LARGEST.load(Ordering::Relaxed);
        assert!(largest <= MAX_TARGET_ALLOC, "{}: an input made a {largest}-byte allocation", t.name);
        report.push((t.name, s));
    }
    eprintln!("fuzz: {} targets, seed {seed}, {:.1} s", TARGETS.len(), t_all.elapsed().as_secs_f64());
    let failed: Vec<_> = report.iter().filter(|(_, s)| !s.failures.is_empty()).map(|(n, _)| *n).collect();
    assert!(failed.is_empty(), "fuzz failures in {failed:?} (inputs under target/fuzz/)");
}

#[test]
fn fuzz_regressions_stay_fixed() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    start_watchdog();
    let mut n = 0;
    for t in TARGETS {
        let dir = repo().join("tests/fuzz/regressions").join(t.name);
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        let scratch = Scratch::new(&format!("regress_{}", t.name));
        let mut stats = Stats::default();
        for e in entries.flatten() {
            let input = std::fs::read(e.path()).unwrap();
            LARGEST.store(0, Ordering::Relaxed);
            let res = run_one(t, &input, &scratch, &mut stats);
            assert!(res.is_ok(), "{}: regression {} fails again: {res:?}", t.name, e.path().display());
            let largest = LARGEST.load(Ordering::Relaxed);
            assert!(largest <= MAX_TARGET_ALLOC, "{}: {largest}-byte allocation on {}", t.name, e.path().display());
            n += 1;
        }
        let _ = std::fs::remove_dir_all(&scratch.dir);
    }
    eprintln!("{n} regression inputs replayed");
}

#[test]
fn oversized_images_are_refused_before_decoding() {
    // A 50000 x 50000 header over a few bytes, and a decompression bomb
    // (15000 x 15000 zeros in 220 KB): named errors, no large allocation.
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for f in ["header_50000x50000.png", "bomb_15000x15000.png"] {
        LARGEST.store(0, Ordering::Relaxed);
        let e = mfos::data::load_rgb(repo().join("tests/fuzz/regressions/image").join(f)).unwrap_err();
        let largest = LARGEST.load(Ordering::Relaxed);
        eprintln!("{f}: {e} (largest allocation {:.2} MiB)", largest as f64 / (1 << 20) as f64);
        assert!(matches!(e, mfos::data::DataError::ImageTooLarge { .. }), "{e}");
        assert!(largest < 8 << 20, "{f}: {largest} bytes allocated before refusing");
    }
}
