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
//! File `<dir>/<key>.kp`, little-endian: the magic `MFOSKP`, the format
//! version (u16), the count `n` (u32), `n` x (x, y, angle) as f64, then
//! `n` x 128 descriptor bytes.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use glam::DVec2;
use sha2::{Digest, Sha256};

use super::keypoints::{Keypoints, SiftRegion};

/// Bumped whenever the extraction's code changes what it returns for the
/// same input (the crate's version, the coordinate mapping), which retires
/// every older entry.
pub const FORMAT_VERSION: u16 = 1;
const MAGIC: &[u8; 6] = b"MFOSKP";
const HEADER: usize = 6 + 2 + 4;
const PER_POINT: usize = 3 * 8 + 128;

/// Where reference keypoints are kept between runs (see the module docs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KeypointCache {
    dir: PathBuf,
}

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
        KeypointCache { dir: dir.into() }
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

    pub fn dir(&self) -> &Path {
        &self.dir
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

    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.kp"))
    }

    /// The entry under `key`; `None` when it is missing or does not parse.
    pub(crate) fn load(&self, key: &str) -> Option<Keypoints> {
        decode(&std::fs::read(self.path(key)).ok()?)
    }

    /// Write `kp` under `key` (to a temporary file first, then renamed, so a
    /// reader never sees half an entry).
    pub(crate) fn store(&self, key: &str, kp: &Keypoints) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        // Unique per process and write: two views with the same key (a
        // duplicated photo) may be written at once by two threads.
        static WRITES: AtomicU64 = AtomicU64::new(0);
        let n = WRITES.fetch_add(1, Ordering::Relaxed);
        let tmp = self.dir.join(format!("{key}.{}-{n}.tmp", std::process::id()));
        std::fs::write(&tmp, encode(kp))?;
        std::fs::rename(&tmp, self.path(key)).inspect_err(|_| {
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
        let write_error = self.store(&key, &kp).err().map(|e| format!("{}: {e}", self.dir.display()));
        (kp, Lookup::Miss { write_error })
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
    fn the_cache_folder_follows_the_command_line() {
        assert_eq!(KeypointCache::from_arg(Some("off")), None);
        assert_eq!(KeypointCache::from_arg(Some("/tmp/kp")), Some(KeypointCache::new("/tmp/kp")));
        if let Some(c) = KeypointCache::from_arg(None) {
            assert!(c.dir().ends_with("mfos/keypoints"), "{}", c.dir().display());
        }
    }
}
