//! A content-addressed cache of the reference views' SIFT keypoints on disk,
//! so that a reference set's keypoints are extracted once, not at every
//! `estimate` run (about 0.5 s per 512 px view on one core; SPEC 6.6e).
//!
//! A view's entry is keyed by the SHA-256 of exactly what its extraction
//! reads: the grey region SIFT runs on (after the crop and resize of
//! [`SiftRegion`], so the image, the box and the size options are all in
//! it), the region's scale and origin, `max_keypoints` and
//! [`FORMAT_VERSION`]. A changed photo, box or option is a new key, never a
//! stale entry. An entry that cannot be read or does not parse is a miss
//! (and is written again); the cache never fails an estimate.
//!
//! Entry (file `<dir>/<key>.kp`), little-endian: the magic `MFOSKP`, the
//! format version (u16), the count `n` (u32), `n` x (x, y, angle) as f64,
//! then `n` x 128 descriptor bytes.
//!
//! Where there is no file system (a web page), [`KeypointCache::in_memory`]
//! keeps the same entries in memory: the caller fills it from its own store
//! before a build ([`KeypointCache::insert_entry`]) and saves what the build
//! extracted afterwards ([`KeypointCache::take_written`]); the web crate does
//! so with IndexedDB.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use glam::DVec2;
use sha2::{Digest, Sha256};

use super::keypoints::{sift, Keypoints, SiftRegion};

/// Bumped whenever the extraction's code changes what it returns for the
/// same input (the crate's version, the coordinate mapping), which retires
/// every older entry.
pub const FORMAT_VERSION: u16 = 1;
const MAGIC: &[u8; 6] = b"MFOSKP";
const HEADER: usize = 6 + 2 + 4;
const PER_POINT: usize = 3 * 8 + 128;

/// Where reference keypoints are kept between runs (see the module docs).
/// Clones share one store.
#[derive(Clone, Debug)]
pub struct KeypointCache {
    store: Store,
}

#[derive(Clone, Debug)]
enum Store {
    Dir(PathBuf),
    Memory(Arc<Mutex<MemoryStore>>),
}

/// The entries of an in-memory cache, and what builds did with them since
/// the caller last asked.
#[derive(Debug, Default)]
struct MemoryStore {
    entries: HashMap<String, Arc<Vec<u8>>>,
    /// Keys written (extracted) since the last [`KeypointCache::take_written`].
    written: Vec<String>,
    /// Keys looked up since the last [`KeypointCache::take_looked_up`].
    looked_up: Vec<String>,
}

impl PartialEq for KeypointCache {
    /// The same folder, or the same in-memory store.
    fn eq(&self, other: &Self) -> bool {
        match (&self.store, &other.store) {
            (Store::Dir(a), Store::Dir(b)) => a == b,
            (Store::Memory(a), Store::Memory(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}

impl Eq for KeypointCache {}

/// What the cache did for one reference set.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct KeypointCacheStats {
    /// Views whose keypoints were read from the cache.
    pub hits: usize,
    /// Views extracted (and written, unless `write_error` says otherwise).
    pub misses: usize,
    /// The first failure to write an entry (the folder is not writable, the
    /// disk is full): those views were extracted but not kept.
    pub write_error: Option<String>,
}

impl KeypointCache {
    /// A cache in `dir` (created when the first entry is written).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        KeypointCache { store: Store::Dir(dir.into()) }
    }

    /// An empty cache held in memory (for a caller without a file system,
    /// which persists its entries itself; see the module docs).
    pub fn in_memory() -> Self {
        KeypointCache { store: Store::Memory(Arc::default()) }
    }

    /// The user's cache folder: `$XDG_CACHE_HOME/mfos/keypoints`, else
    /// `$HOME/.cache/mfos/keypoints`; `None` without either.
    pub fn user_default() -> Option<Self> {
        let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
        let base = var("XDG_CACHE_HOME").or_else(|| var("HOME").map(|h| h.join(".cache")))?;
        Some(Self::new(base.join("mfos").join("keypoints")))
    }

    /// A command line's choice: `None` (the flag not given) is
    /// [`Self::user_default`], `"off"` none, anything else that folder.
    pub fn from_arg(arg: Option<&str>) -> Option<Self> {
        match arg {
            None => Self::user_default(),
            Some("off") => None,
            Some(dir) => Some(Self::new(dir)),
        }
    }

    /// The folder (`None` for an in-memory cache).
    pub fn dir(&self) -> Option<&Path> {
        match &self.store {
            Store::Dir(d) => Some(d),
            Store::Memory(_) => None,
        }
    }

    /// What the progress line calls the cache's place.
    fn place(&self) -> String {
        match &self.store {
            Store::Dir(d) => d.display().to_string(),
            Store::Memory(_) => "memory".into(),
        }
    }

    fn memory(&self) -> Option<std::sync::MutexGuard<'_, MemoryStore>> {
        match &self.store {
            // A panic elsewhere cannot leave the map half-updated (each
            // change is one insert or push), so a poisoned lock is still usable.
            Store::Memory(m) => Some(m.lock().unwrap_or_else(|e| e.into_inner())),
            Store::Dir(_) => None,
        }
    }

    /// Whether an in-memory cache holds an entry under `key` (false for a folder cache).
    pub fn contains(&self, key: &str) -> bool {
        self.memory().is_some_and(|m| m.entries.contains_key(key))
    }

    /// Keep only the entries of an in-memory cache whose key `keep` accepts
    /// (a caller bounds its memory so; a folder cache is left as it is).
    pub fn retain(&self, keep: impl Fn(&str) -> bool) {
        if let Some(mut m) = self.memory() {
            m.entries.retain(|k, _| keep(k));
        }
    }

    /// Put an entry (as [`Self::take_written`] gave it) into an in-memory
    /// cache; a folder cache ignores it. An entry that does not parse is
    /// a miss when it is looked up, as on disk.
    pub fn insert_entry(&self, key: String, bytes: Vec<u8>) {
        if let Some(mut m) = self.memory() {
            m.entries.insert(key, Arc::new(bytes));
        }
    }

    /// The entries an in-memory cache gained by extraction since the last
    /// call, as (key, entry bytes), for the caller to persist (empty for a
    /// folder cache).
    pub fn take_written(&self) -> Vec<(String, Vec<u8>)> {
        let Some(mut m) = self.memory() else { return Vec::new() };
        let keys = std::mem::take(&mut m.written);
        keys.into_iter().filter_map(|k| Some((k.clone(), m.entries.get(&k)?.to_vec()))).collect()
    }

    /// The keys an in-memory cache was asked for since the last call, in
    /// order (empty for a folder cache): with them a caller can fetch a
    /// reference set's entries before its next build.
    pub fn take_looked_up(&self) -> Vec<String> {
        self.memory().map(|mut m| std::mem::take(&mut m.looked_up)).unwrap_or_default()
    }

    /// The key of `region`'s extraction with `max_keypoints` (hex SHA-256).
    pub(crate) fn key(region: &SiftRegion, max_keypoints: usize) -> String {
        let (gray, scale, origin) = region.parts();
        let mut h = Sha256::new();
        h.update(MAGIC);
        h.update(FORMAT_VERSION.to_le_bytes());
        h.update((max_keypoints as u64).to_le_bytes());
        for v in [scale, origin.x, origin.y] {
            h.update(v.to_bits().to_le_bytes());
        }
        h.update(gray.width().to_le_bytes());
        h.update(gray.height().to_le_bytes());
        h.update(gray.as_raw());
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The entry under `key`; `None` when it is missing or does not parse.
    pub(crate) fn load(&self, key: &str) -> Option<Keypoints> {
        match &self.store {
            Store::Dir(dir) => decode(&std::fs::read(dir.join(format!("{key}.kp"))).ok()?),
            Store::Memory(_) => {
                let bytes = {
                    let mut m = self.memory()?;
                    m.looked_up.push(key.to_string());
                    m.entries.get(key).cloned()
                }?;
                decode(&bytes)
            }
        }
    }

    /// Write `kp` under `key`. In a folder, to a temporary file first, then
    /// renamed, so a reader never sees half an entry.
    pub(crate) fn store(&self, key: &str, kp: &Keypoints) -> std::io::Result<()> {
        let dir = match &self.store {
            Store::Dir(dir) => dir,
            Store::Memory(_) => {
                let mut m = self.memory().expect("an in-memory store");
                m.entries.insert(key.to_string(), Arc::new(encode(kp)));
                m.written.push(key.to_string());
                return Ok(());
            }
        };
        std::fs::create_dir_all(dir)?;
        // Unique per process and write: two views with the same key (a
        // duplicated photo) may be written at once by two threads.
        static WRITES: AtomicU64 = AtomicU64::new(0);
        let n = WRITES.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!("{key}.{}-{n}.tmp", std::process::id()));
        std::fs::write(&tmp, encode(kp))?;
        std::fs::rename(&tmp, dir.join(format!("{key}.kp"))).inspect_err(|_| {
            let _ = std::fs::remove_file(&tmp);
        })
    }

    /// `region`'s keypoints from the cache, else from `extract` (then
    /// written), and which of the two it was.
    pub(crate) fn get_or_extract(
        &self,
        region: &SiftRegion,
        max_keypoints: usize,
        extract: impl FnOnce() -> Keypoints,
    ) -> (Keypoints, Lookup) {
        let key = Self::key(region, max_keypoints);
        if let Some(kp) = self.load(&key) {
            return (kp, Lookup::Hit);
        }
        let kp = extract();
        let write_error = self.store(&key, &kp).err().map(|e| format!("{}: {e}", self.place()));
        (kp, Lookup::Miss { write_error })
    }
}

/// One reference view's keypoint extraction as a build looks it up: its
/// cache key and the grey region SIFT runs on
/// ([`Estimator::keypoint_jobs`](super::Estimator::keypoint_jobs)). A caller
/// without threads (a web page) runs [`KeypointJob::entry`] elsewhere (a
/// worker, from [`KeypointJob::from_parts`]) and puts the entries into an
/// in-memory cache ([`KeypointCache::insert_entry`]); the build then reads
/// them instead of extracting them, with the same keypoints.
pub struct KeypointJob {
    key: String,
    region: SiftRegion,
    max_keypoints: usize,
}

impl KeypointJob {
    pub(crate) fn new(region: SiftRegion, max_keypoints: usize) -> Self {
        KeypointJob { key: KeypointCache::key(&region, max_keypoints), region, max_keypoints }
    }

    /// A job from the parts [`Self::parts`] gave (in another thread or worker).
    pub fn from_parts(gray: image::GrayImage, scale: f64, origin: [f64; 2], max_keypoints: usize) -> Self {
        Self::new(SiftRegion::from_parts(gray, scale, DVec2::from_array(origin)), max_keypoints)
    }

    /// The cache key the build looks the entry up under.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The grey region, its scale and origin (full-image pixels), and `max_keypoints`.
    pub fn parts(&self) -> (&image::GrayImage, f64, [f64; 2], usize) {
        let (gray, scale, origin) = self.region.parts();
        (gray, scale, origin.to_array(), self.max_keypoints)
    }

    /// Extract the keypoints (SIFT, on this thread) as a cache entry.
    pub fn entry(&self) -> Vec<u8> {
        encode(&sift(&self.region, self.max_keypoints))
    }
}

/// One view's way through [`KeypointCache::get_or_extract`].
pub(crate) enum Lookup {
    Hit,
    /// Extracted; the write error, where the entry could not be kept.
    Miss {
        write_error: Option<String>,
    },
}

impl KeypointCacheStats {
    /// Count one view's lookup (the first write error is kept).
    pub(crate) fn add(&mut self, lookup: Lookup) {
        match lookup {
            Lookup::Hit => self.hits += 1,
            Lookup::Miss { write_error } => {
                self.misses += 1;
                self.write_error = self.write_error.take().or(write_error);
            }
        }
    }
}

fn encode(kp: &Keypoints) -> Vec<u8> {
    let n = kp.len();
    let mut out = Vec::with_capacity(HEADER + n * PER_POINT);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(n as u32).to_le_bytes());
    for (p, a) in kp.points.iter().zip(&kp.angles) {
        for v in [p.x, p.y, *a] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    for d in kp.descriptor_bytes() {
        out.extend_from_slice(&d);
    }
    out
}

fn decode(bytes: &[u8]) -> Option<Keypoints> {
    let header = bytes.get(..HEADER)?;
    if &header[..6] != MAGIC || u16::from_le_bytes([header[6], header[7]]) != FORMAT_VERSION {
        return None;
    }
    let n = u32::from_le_bytes(header[8..12].try_into().ok()?) as usize;
    if bytes.len() != HEADER + n * PER_POINT {
        return None;
    }
    let f = |at: usize| f64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
    let (mut points, mut angles) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for i in 0..n {
        let at = HEADER + 24 * i;
        points.push(DVec2::new(f(at), f(at + 8)));
        angles.push(f(at + 16));
    }
    let descriptors: Vec<[u8; 128]> =
        bytes[HEADER + 24 * n..].chunks_exact(128).map(|c| c.try_into().expect("128 bytes")).collect();
    Some(Keypoints::from_parts(points, angles, &descriptors))
}

#[cfg(test)]
mod tests {
    use image::RgbImage;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::estimator::keypoints::{sift_each, KeypointOptions};

    /// A textured photo stand-in: blocky noise (SIFT finds corners on it).
    fn texture(seed: u64) -> RgbImage {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let cells: Vec<u8> = (0..40 * 30).map(|_| rng.random()).collect();
        RgbImage::from_fn(320, 240, |x, y| {
            let v = cells[(y / 8 * 40 + x / 8) as usize];
            image::Rgb([v, v / 2 + 60, 255 - v])
        })
    }

    fn same(a: &Keypoints, b: &Keypoints) -> bool {
        a.points == b.points && a.angles == b.angles && a.descriptor_bytes() == b.descriptor_bytes()
    }

    #[test]
    fn cached_keypoints_equal_extracted_ones_and_bad_entries_are_misses() {
        let dir = std::env::temp_dir().join(format!("mfos_keypoint_cache_test_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cache = KeypointCache::new(&dir);
        let opts = KeypointOptions::default();
        let region = |img: &RgbImage| SiftRegion::new(img, [20.0, 10.0, 260.0, 200.0], &opts);
        let img = texture(1);
        let regions = [region(&img), None];
        let (plain, none) = sift_each(&regions, 500, None);
        assert!(plain[0].len() > 50 && plain[1].is_empty() && none.is_none(), "{} keypoints", plain[0].len());

        let (first, s) = sift_each(&regions, 500, Some(&cache));
        assert_eq!(s, Some(KeypointCacheStats { hits: 0, misses: 1, write_error: None }));
        let (second, s) = sift_each(&regions, 500, Some(&cache));
        assert_eq!(s, Some(KeypointCacheStats { hits: 1, misses: 0, write_error: None }));
        assert!(same(&first[0], &plain[0]) && same(&second[0], &plain[0]));

        // Another option or another image is another key.
        let (_, s) = sift_each(&regions, 400, Some(&cache));
        assert_eq!(s.map(|s| s.misses), Some(1));
        let (other, s) = sift_each(&[region(&texture(2))], 500, Some(&cache));
        assert_eq!(s.map(|s| s.misses), Some(1));
        assert!(!same(&other[0], &plain[0]));

        // A truncated entry is a miss and is written again.
        let key = KeypointCache::key(regions[0].as_ref().unwrap(), 500);
        let path = dir.join(format!("{key}.kp"));
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 7]).unwrap();
        let (again, s) = sift_each(&regions, 500, Some(&cache));
        assert_eq!(s.map(|s| (s.hits, s.misses)), Some((0, 1)));
        assert!(same(&again[0], &plain[0]) && std::fs::read(&path).unwrap() == bytes);

        // A cache that cannot be written still gives the keypoints, and says why.
        let blocked = KeypointCache::new(path.join("under_a_file"));
        let (kp, s) = sift_each(&regions, 500, Some(&blocked));
        let s = s.unwrap();
        assert!(same(&kp[0], &plain[0]) && s.misses == 1 && s.write_error.is_some(), "{s:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_in_memory_cache_hands_its_entries_over_and_takes_them_back() {
        let opts = KeypointOptions::default();
        let regions = [SiftRegion::new(&texture(3), [0.0, 0.0, 320.0, 240.0], &opts), None];
        let (plain, _) = sift_each(&regions, 500, None);
        let key = KeypointCache::key(regions[0].as_ref().unwrap(), 500);

        let first = KeypointCache::in_memory();
        assert_eq!(first.dir(), None);
        let (kp, s) = sift_each(&regions, 500, Some(&first));
        assert_eq!(s, Some(KeypointCacheStats { hits: 0, misses: 1, write_error: None }));
        assert!(same(&kp[0], &plain[0]));
        let written = first.take_written();
        assert_eq!(written.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>(), [key.as_str()]);
        assert_eq!(first.take_looked_up(), std::slice::from_ref(&key));
        assert!(first.take_written().is_empty() && first.take_looked_up().is_empty(), "taken once");
        // The same store answers again without extracting.
        let (_, s) = sift_each(&regions, 500, Some(&first.clone()));
        assert_eq!(s.map(|s| (s.hits, s.misses)), Some((1, 0)));
        assert!(first.take_written().is_empty());

        // A new page: the persisted entry is put back, and is a hit.
        let second = KeypointCache::in_memory();
        assert_ne!(second, first);
        let (k, bytes) = written.into_iter().next().unwrap();
        second.insert_entry(k.clone(), bytes.clone());
        let (kp, s) = sift_each(&regions, 500, Some(&second));
        assert_eq!(s.map(|s| (s.hits, s.misses)), Some((1, 0)));
        assert!(same(&kp[0], &plain[0]) && second.take_written().is_empty());
        // A damaged entry is a miss, extracted and written again.
        second.insert_entry(k.clone(), bytes[..bytes.len() - 1].to_vec());
        let (kp, s) = sift_each(&regions, 500, Some(&second));
        assert_eq!(s.map(|s| (s.hits, s.misses)), Some((0, 1)));
        assert!(same(&kp[0], &plain[0]) && second.take_written() == [(k.clone(), bytes)]);
        // `retain` drops what it does not keep (a caller bounds its memory so).
        second.retain(|key| key != k);
        assert!(!second.contains(&k));
    }

    #[test]
    fn a_job_run_elsewhere_gives_the_entry_the_build_would_extract() {
        let opts = KeypointOptions::default();
        let region = SiftRegion::new(&texture(4), [10.0, 5.0, 300.0, 220.0], &opts).unwrap();
        let (plain, _) = sift_each(&[SiftRegion::new(&texture(4), [10.0, 5.0, 300.0, 220.0], &opts)], 500, None);
        let job = KeypointJob::new(region, 500);
        // Through its parts, as a worker gets them: the same key and entry.
        let (gray, scale, origin, max) = job.parts();
        let moved = KeypointJob::from_parts(gray.clone(), scale, origin, max);
        assert_eq!(moved.key(), job.key());
        let entry = moved.entry();
        assert!(same(&decode(&entry).unwrap(), &plain[0]) && entry == job.entry());
        // Put into an in-memory cache, the build reads it instead of extracting.
        let cache = KeypointCache::in_memory();
        assert!(!cache.contains(job.key()));
        cache.insert_entry(job.key().to_string(), entry);
        assert!(cache.contains(job.key()));
        let (kp, s) = sift_each(&[SiftRegion::new(&texture(4), [10.0, 5.0, 300.0, 220.0], &opts)], 500, Some(&cache));
        assert_eq!(s.map(|s| (s.hits, s.misses)), Some((1, 0)));
        assert!(same(&kp[0], &plain[0]));
    }

    #[test]
    fn the_cache_folder_follows_the_command_line() {
        assert_eq!(KeypointCache::from_arg(Some("off")), None);
        assert_eq!(KeypointCache::from_arg(Some("/tmp/kp")), Some(KeypointCache::new("/tmp/kp")));
        if let Some(c) = KeypointCache::from_arg(None) {
            let dir = c.dir().expect("a folder");
            assert!(dir.ends_with("mfos/keypoints"), "{}", dir.display());
        }
    }
}
