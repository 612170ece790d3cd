//! HDR environments (equirectangular Radiance `.hdr`, `backgrounds/hdri`) as
//! the surroundings of the photo and scan styles: the background is the
//! perspective view of the environment along each camera ray, and the object
//! is lit by a light that matches it (the environment's brightest region as
//! the directional key light, its mean colour as the ambient term).
//!
//! The environment is fixed in the object frame, as the room of a real
//! capture is: its up axis is the object's +z (the styles' cameras are upright
//! about +z), turned about it by a per-object angle. So every view of an
//! object sees the same room from its own side, lit from the same side.

use std::io::BufReader;

use super::*;

/// One equirectangular environment: linear radiance, row 0 the zenith, and the
/// light it casts (computed once at load).
#[derive(Clone, PartialEq)]
pub struct EnvMap {
    pub name: String,
    pub width: usize,
    pub height: usize,
    /// Row-major linear RGB radiance.
    pub radiance: Vec<[f32; 3]>,
    /// Unit direction (environment frame, z up) of the brightest 1 % of the sphere.
    pub key_dir: DVec3,
    /// Colour of that key light and of the whole sphere (luminance 1 each,
    /// channels clamped to 0.5-1.5 so an orange sunset tints, not paints).
    pub key_rgb: [f64; 3],
    pub ambient_rgb: [f64; 3],
    /// Share of the shading that is ambient: 1 minus the key's share of the
    /// sphere's energy, clamped to 0.3-0.8 (a sunny sky shades hard, a room softly).
    pub ambient: f64,
    /// Scale that maps the log-average luminance to middle grey (0.18).
    pub exposure: f64,
}

impl std::fmt::Debug for EnvMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "EnvMap {{ {} {}x{}, key {:.2?} ambient {:.2} exposure {:.3} }}",
            self.name, self.width, self.height, self.key_dir, self.ambient, self.exposure
        )
    }
}

fn luminance(c: [f64; 3]) -> f64 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

impl EnvMap {
    /// Read a Radiance `.hdr` file.
    pub fn load(path: &Path) -> Result<EnvMap> {
        let img = |source| DataError::Image { path: path.to_path_buf(), source };
        let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
        let dec = image::codecs::hdr::HdrDecoder::new(BufReader::new(file)).map_err(img)?;
        let rgb = image::DynamicImage::from_decoder(dec).map_err(img)?.into_rgb32f();
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        EnvMap::from_radiance(name, w, h, rgb.pixels().map(|p| p.0).collect())
            .map_err(|msg| DataError::invalid(format!("HDR environment {}", path.display()), msg))
    }

    /// An environment from linear radiance (`w x h`, row 0 the zenith); refuses
    /// a map that is not 2:1, or holds negative / non-finite values, or is black.
    pub fn from_radiance(
        name: String,
        w: usize,
        h: usize,
        radiance: Vec<[f32; 3]>,
    ) -> std::result::Result<EnvMap, String> {
        if w < 8 || w != 2 * h || radiance.len() != w * h {
            return Err(format!("{w} x {h} with {} pixels is not an equirectangular (2:1) map", radiance.len()));
        }
        if radiance.iter().flatten().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err("negative or non-finite radiance".into());
        }
        let mut env = EnvMap {
            name,
            width: w,
            height: h,
            radiance,
            key_dir: DVec3::Z,
            key_rgb: [1.0; 3],
            ambient_rgb: [1.0; 3],
            ambient: 0.5,
            exposure: 1.0,
        };
        // Pixels with their solid angle (cos latitude), brightest first.
        let mut px: Vec<(f64, f64, usize)> = (0..w * h)
            .map(|i| {
                let c = env.radiance[i].map(f64::from);
                (luminance(c), env.solid_angle(i / w), i)
            })
            .collect();
        let total_area: f64 = px.iter().map(|p| p.1).sum();
        let total_energy: f64 = px.iter().map(|p| p.0 * p.1).sum();
        if total_energy <= 0.0 {
            return Err("the map is black".into());
        }
        px.sort_by(|a, b| b.0.total_cmp(&a.0));
        let (mut area, mut key_energy, mut dir, mut key_c) = (0.0, 0.0, DVec3::ZERO, [0.0; 3]);
        for &(l, a, i) in px.iter().take_while(|p| p.1 > 0.0) {
            if area >= 0.01 * total_area {
                break;
            }
            area += a;
            key_energy += l * a;
            dir += env.pixel_dir(i) * (l * a);
            let c = env.radiance[i];
            key_c = [0, 1, 2].map(|k| key_c[k] + c[k] as f64 * a);
        }
        let mut mean_c = [0.0; 3];
        let mut log_sum = 0.0;
        for &(l, a, i) in &px {
            let c = env.radiance[i];
            mean_c = [0, 1, 2].map(|k| mean_c[k] + c[k] as f64 * a);
            log_sum += (l + 1e-4).ln() * a;
        }
        let unit = |c: [f64; 3]| {
            let l = luminance(c).max(1e-12);
            c.map(|v| (v / l).clamp(0.5, 1.5))
        };
        env.key_dir = dir.try_normalize().unwrap_or(DVec3::Z);
        env.key_rgb = unit(key_c);
        env.ambient_rgb = unit(mean_c);
        env.ambient = (1.0 - key_energy / total_energy).clamp(0.3, 0.8);
        env.exposure = 0.18 / (log_sum / total_area).exp();
        Ok(env)
    }

    /// Relative solid angle of a pixel of row `row` (cos of its latitude).
    fn solid_angle(&self, row: usize) -> f64 {
        (PI * ((row as f64 + 0.5) / self.height as f64 - 0.5)).cos()
    }

    fn pixel_dir(&self, i: usize) -> DVec3 {
        let (x, y) = ((i % self.width) as f64 + 0.5, (i / self.width) as f64 + 0.5);
        let (az, el) = (TAU * x / self.width as f64, PI * (0.5 - y / self.height as f64));
        DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
    }

    /// Bilinear radiance along direction `d` (environment frame, z up).
    pub fn sample(&self, d: DVec3) -> [f64; 3] {
        let d = d.normalize_or_zero();
        let az = d.y.atan2(d.x).rem_euclid(TAU);
        let el = d.z.clamp(-1.0, 1.0).asin();
        let x = az / TAU * self.width as f64 - 0.5;
        let y = ((0.5 - el / PI) * self.height as f64 - 0.5).clamp(0.0, self.height as f64 - 1.0);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |xi: f64, yi: f64| {
            let xi = (xi as i64).rem_euclid(self.width as i64) as usize;
            let yi = (yi as usize).min(self.height - 1);
            self.radiance[yi * self.width + xi].map(f64::from)
        };
        let (a, b, c, e) = (at(x0, y0), at(x0 + 1.0, y0), at(x0, y0 + 1.0), at(x0 + 1.0, y0 + 1.0));
        [0, 1, 2].map(|k| (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + e[k] * fx) * fy)
    }

    /// The view of the environment from a camera with intrinsics `k` and
    /// object-to-camera rotation `r`, the environment turned by `yaw` about
    /// the object's z, exposed by `self.exposure * gain` and tone-mapped
    /// (soft shoulder, gamma 2.2) to 8 bits.
    pub fn background(&self, k: &Intrinsics, r: DMat3, yaw: f64, gain: f64, w: u32, h: u32) -> RgbImage {
        let to_env = DMat3::from_rotation_z(yaw) * r.transpose();
        let scale = self.exposure * gain;
        RgbImage::from_fn(w, h, |u, v| {
            let ray = DVec3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
            let c = self.sample(to_env * ray);
            Rgb(c.map(|x| {
                let x = x * scale;
                to_u8((x / (1.0 + x / 6.0)).powf(1.0 / 2.2))
            }))
        })
    }
}

/// Every `.hdr` file of `dir`, in name order (none if the folder is absent).
pub fn load_envs(dir: &Path) -> Result<Vec<EnvMap>> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let mut paths = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let p = e.map_err(|e| DataError::io(dir, e))?.path();
        if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("hdr")) {
            paths.push(p);
        }
    }
    paths.sort();
    paths.iter().map(|p| EnvMap::load(p)).collect()
}
