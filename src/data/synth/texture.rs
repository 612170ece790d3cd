//! Procedural textures in object coordinates (no UVs: the same from every
//! view), photo textures mapped triplanarly, and the procedural backgrounds.

use super::*;

/// A procedural surface colouring in object coordinates (metres), so that it
/// needs no UVs and is the same from every view.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub pattern: Pattern,
    pub colors: [[f64; 3]; 3],
    /// Feature size, metres.
    pub scale: f64,
    pub dir: DVec3,
    pub noise_seed: u32,
    /// Coloured balls `(centre, radius, colour)` that break symmetries.
    pub spots: Vec<(DVec3, f64, [f64; 3])>,
    /// A photo texture instead of the pattern ([`SynthStyle::Photo`]).
    pub photo: Option<PhotoMap>,
}

/// A photo texture mapped triplanarly: the image spans `scale` metres (at
/// least the object's longest side, so no face repeats it), with its own
/// offset on each of the six axis directions (opposite faces differ, as on
/// real objects).
#[derive(Clone, Debug, PartialEq)]
pub struct PhotoMap {
    /// Index into [`PhotoAssets::textures`].
    pub texture: usize,
    pub scale: f64,
    /// `[+x, +y, +z, -x, -y, -z]` offsets in texture units.
    pub offsets: [[f64; 2]; 6],
    /// Per-channel gain (white balance of the texture's photo).
    pub gain: [f64; 3],
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pattern {
    Checker,
    Stripes,
    Noise,
    /// Three independent multi-scale value-noise fields, one per colour
    /// channel, contrast-stretched: smooth, colourful and never periodic.
    ColorNoise,
}

impl Texture {
    /// A random texture for an object whose box has this centre and largest side.
    pub(super) fn random(rng: &mut ChaCha8Rng, centre: DVec3, extent: f64) -> Self {
        let pattern = [Pattern::Checker, Pattern::Stripes, Pattern::Noise][rng.random_range(0..3)];
        let colors = [random_color(rng), random_color(rng), random_color(rng)];
        let scale = extent * rng.random_range(0.08..0.2);
        let dir = random_unit(rng);
        let spots = (0..rng.random_range(3..8))
            .map(|_| {
                (centre + random_unit(rng) * extent * 0.5, extent * rng.random_range(0.05..0.15), random_color(rng))
            })
            .collect();
        Texture { pattern, colors, scale, dir, noise_seed: rng.random(), spots, photo: None }
    }

    /// A [`SynthStyle::Rich`] texture: coloured noise (mostly) with a few spots.
    pub(super) fn random_rich(rng: &mut ChaCha8Rng, centre: DVec3, extent: f64) -> Self {
        let mut t = Self::random(rng, centre, extent);
        if rng.random_bool(0.85) {
            t.pattern = Pattern::ColorNoise;
            // Coarsest feature: a third to a whole object side.
            t.scale = extent * rng.random_range(0.25..0.7);
        }
        t.spots.truncate(rng.random_range(0..4));
        t
    }

    /// Albedo at object point `x` with object normal `n`: the photo texture
    /// when there is one (blended over the three axis planes by `n^4`), else
    /// [`Texture::albedo`].
    pub fn albedo_with(&self, x: DVec3, n: DVec3, assets: Option<&PhotoAssets>) -> [f64; 3] {
        let (Some(m), Some(a)) = (&self.photo, assets) else { return self.albedo(x) };
        let Some(img) = a.textures.get(m.texture) else { return self.albedo(x) };
        for (c, r, col) in &self.spots {
            if x.distance_squared(*c) < r * r {
                return *col;
            }
        }
        let w = n.abs().powf(4.0);
        let w = w / (w.x + w.y + w.z).max(1e-12);
        let planes = [(x.y, x.z), (x.x, x.z), (x.x, x.y)];
        let mut out = [0.0; 3];
        for (i, (u, v)) in planes.into_iter().enumerate() {
            if w[i] < 1e-3 {
                continue;
            }
            let o = m.offsets[if n[i] >= 0.0 { i } else { i + 3 }];
            let c = sample_wrapped(img, u / m.scale + o[0], v / m.scale + o[1]);
            for ch in 0..3 {
                out[ch] += w[i] * c[ch] * m.gain[ch];
            }
        }
        out.map(|c| c.clamp(0.0, 1.0))
    }

    /// Albedo in `[0, 1]` at object point `x`.
    pub fn albedo(&self, x: DVec3) -> [f64; 3] {
        for (c, r, col) in &self.spots {
            if x.distance_squared(*c) < r * r {
                return *col;
            }
        }
        let [a, b, c] = self.colors;
        match self.pattern {
            Pattern::Checker => {
                let q = (x / self.scale).floor();
                let parity = (q.x + q.y + q.z).rem_euclid(2.0);
                if parity < 1.0 {
                    a
                } else {
                    b
                }
            }
            Pattern::Stripes => {
                let s = (x.dot(self.dir) / self.scale * TAU).sin();
                let fine = (x.dot(self.dir.any_orthonormal_vector()) / self.scale * 3.0 * TAU).sin();
                if s > 0.0 {
                    a
                } else if fine > 0.3 {
                    c
                } else {
                    b
                }
            }
            Pattern::Noise => {
                let p = x / self.scale;
                let n = 0.6 * value_noise3(p, self.noise_seed) + 0.4 * value_noise3(p * 2.7, self.noise_seed ^ 0x9e37);
                mix3(a, b, c, n)
            }
            Pattern::ColorNoise => {
                let p = x / self.scale;
                [0u32, 1, 2].map(|ch| {
                    let seed = self.noise_seed ^ ch.wrapping_mul(0x632b_e5ab);
                    // Octaves at 1, 1/2.3, 1/5.1 of the scale, weights 1, 0.55, 0.3.
                    let n = value_noise3(p, seed)
                        + 0.55 * value_noise3(p * 2.3 + DVec3::splat(17.0), seed ^ 0x51ed)
                        + 0.3 * value_noise3(p * 5.1 + DVec3::splat(41.0), seed ^ 0xa3c9);
                    let n = n / 1.85;
                    (0.5 + (n - 0.5) * 2.6).clamp(0.03, 1.0)
                })
            }
        }
    }
}

pub(super) fn random_color(rng: &mut ChaCha8Rng) -> [f64; 3] {
    [rng.random_range(0.05..1.0), rng.random_range(0.05..1.0), rng.random_range(0.05..1.0)]
}

pub(super) fn random_unit(rng: &mut ChaCha8Rng) -> DVec3 {
    let z: f64 = rng.random_range(-1.0..=1.0);
    let a: f64 = rng.random_range(0.0..TAU);
    let s = (1.0 - z * z).max(0.0).sqrt();
    DVec3::new(s * a.cos(), s * a.sin(), z)
}

pub(super) fn to_u8(x: f64) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Blend three colours along `t` in `[0, 1]`.
pub(super) fn mix3(a: [f64; 3], b: [f64; 3], c: [f64; 3], t: f64) -> [f64; 3] {
    let t = t.clamp(0.0, 1.0) * 2.0;
    let (p, q, f) = if t < 1.0 { (a, b, t) } else { (b, c, t - 1.0) };
    [0, 1, 2].map(|i| p[i] + (q[i] - p[i]) * f)
}

/// An integer hash (xorshift-multiply rounds) to `[0, 1)`.
pub(super) fn hash(mut h: u32) -> f64 {
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h as f64 / 4_294_967_296.0
}

pub(super) fn lattice(ix: i64, iy: i64, iz: i64, seed: u32) -> f64 {
    let h = (ix as u32).wrapping_mul(0x8da6_b343)
        ^ (iy as u32).wrapping_mul(0xd816_3841)
        ^ (iz as u32).wrapping_mul(0xcb1a_b31f);
    hash(h ^ seed)
}

/// Smoothly interpolated lattice noise in `[0, 1]`.
pub(super) fn value_noise3(p: DVec3, seed: u32) -> f64 {
    let f = p.floor();
    let (ix, iy, iz) = (f.x as i64, f.y as i64, f.z as i64);
    let t = p - f;
    let s = t * t * (DVec3::splat(3.0) - 2.0 * t);
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let corner = |dx, dy, dz| lattice(ix + dx, iy + dy, iz + dz, seed);
    let x00 = lerp(corner(0, 0, 0), corner(1, 0, 0), s.x);
    let x10 = lerp(corner(0, 1, 0), corner(1, 1, 0), s.x);
    let x01 = lerp(corner(0, 0, 1), corner(1, 0, 1), s.x);
    let x11 = lerp(corner(0, 1, 1), corner(1, 1, 1), s.x);
    lerp(lerp(x00, x10, s.y), lerp(x01, x11, s.y), s.z)
}

/// Two-colour lattice noise, then a handful of flat colour blocks.
pub(super) fn background(rng: &mut ChaCha8Rng, w: u32, h: u32) -> RgbImage {
    let (a, b, c) = (random_color(rng), random_color(rng), random_color(rng));
    let cell = rng.random_range(6.0..40.0);
    let seed: u32 = rng.random();
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let p = DVec3::new(x as f64 / cell, y as f64 / cell, 0.5);
        let n = 0.65 * value_noise3(p, seed) + 0.35 * value_noise3(p * 3.1, seed ^ 0x5bd1);
        Rgb(mix3(a, b, c, n).map(to_u8))
    });
    for _ in 0..rng.random_range(4..12) {
        let color = Rgb(random_color(rng).map(to_u8));
        let (bw, bh) = (rng.random_range(4..=(w / 3).max(4)), rng.random_range(4..=(h / 3).max(4)));
        let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
        for y in y0..(y0 + bh).min(h) {
            for x in x0..(x0 + bw).min(w) {
                img.put_pixel(x, y, color);
            }
        }
    }
    img
}

/// A [`SynthStyle::Rich`] background: coloured noise at a random scale with
/// distractors (rectangles and discs filled with their own coloured noise), so
/// the object's colours are not the only structured thing in the image.
pub(super) fn rich_background(rng: &mut ChaCha8Rng, w: u32, h: u32) -> RgbImage {
    let noise = |rng: &mut ChaCha8Rng| {
        let tex = Texture {
            pattern: Pattern::ColorNoise,
            colors: [[0.0; 3]; 3],
            scale: rng.random_range(12.0..60.0),
            dir: DVec3::Z,
            noise_seed: rng.random(),
            spots: Vec::new(),
            photo: None,
        };
        let dim = rng.random_range(0.3..0.9);
        (tex, dim)
    };
    // Half-desaturated: clutter with colour, but less than the objects have.
    let muted = |c: [f64; 3], dim: f64| {
        let g = (c[0] + c[1] + c[2]) / 3.0;
        c.map(|x| to_u8((0.5 * x + 0.5 * g) * dim))
    };
    let (bg, dim) = noise(rng);
    let mut img = RgbImage::from_fn(w, h, |x, y| Rgb(muted(bg.albedo(DVec3::new(x as f64, y as f64, 0.5)), dim)));
    for _ in 0..rng.random_range(2..8) {
        let (tex, dim) = noise(rng);
        let (cx, cy) = (rng.random_range(0.0..w as f64), rng.random_range(0.0..h as f64));
        let (rx, ry) =
            (rng.random_range(3.0..(w as f64 / 4.0).max(4.0)), rng.random_range(3.0..(h as f64 / 4.0).max(4.0)));
        let disc = rng.random_bool(0.5);
        let (x0, x1) = ((cx - rx).max(0.0) as u32, ((cx + rx) as u32).min(w));
        let (y0, y1) = ((cy - ry).max(0.0) as u32, ((cy + ry) as u32).min(h));
        for y in y0..y1 {
            for x in x0..x1 {
                let (dx, dy) = ((x as f64 + 0.5 - cx) / rx, (y as f64 + 0.5 - cy) / ry);
                if !disc || dx * dx + dy * dy <= 1.0 {
                    img.put_pixel(x, y, Rgb(muted(tex.albedo(DVec3::new(x as f64, y as f64, 3.5)), dim)));
                }
            }
        }
    }
    img
}

/// Bilinear sample of `img` at texture coordinates `(u, v)` (one image per
/// unit, wrapped), in `[0, 1]`.
pub(super) fn sample_wrapped(img: &RgbImage, u: f64, v: f64) -> [f64; 3] {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let (x, y) = (u.rem_euclid(1.0) * w - 0.5, v.rem_euclid(1.0) * h - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let px = |a: f64, b: f64| {
        let p = img.get_pixel(a.rem_euclid(w) as u32, b.rem_euclid(h) as u32);
        [p[0] as f64, p[1] as f64, p[2] as f64]
    };
    let (a, b, c, d) = (px(x0, y0), px(x0 + 1.0, y0), px(x0, y0 + 1.0), px(x0 + 1.0, y0 + 1.0));
    [0, 1, 2].map(|i| ((a[i] * (1.0 - fx) + b[i] * fx) * (1.0 - fy) + (c[i] * (1.0 - fx) + d[i] * fx) * fy) / 255.0)
}
