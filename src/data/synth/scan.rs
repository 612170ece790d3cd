//! Scanned objects ([`SynthStyle::Scan`]): textured OBJ meshes (the YCB
//! scans of the shared data: real geometry with a photo texture atlas),
//! rendered with their UV-mapped texture.
//!
//! The OBJ reader takes what such scans use: `v`, `vt`, `f` (any polygon, fan
//! triangulated; `v`, `v/vt` or `v/vt/vn`, negative indices relative), `mtllib`
//! with a `map_Kd` texture. Each distinct (position, UV) pair becomes a
//! vertex (seams split); normals are the area-weighted face normals summed
//! per *position*, so shading is smooth across UV seams.

use std::collections::HashMap;

use super::*;

/// A scanned mesh in metres with per-vertex UVs and its texture.
#[derive(Clone, PartialEq)]
pub struct ScanMesh {
    pub name: String,
    pub vertices: Vec<DVec3>,
    pub normals: Vec<DVec3>,
    /// OBJ convention: `(u, v)` with `v` up (row `(1 - v) * H` of the texture).
    pub uvs: Vec<[f64; 2]>,
    pub triangles: Vec<[u32; 3]>,
    pub texture: RgbImage,
}

impl std::fmt::Debug for ScanMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ScanMesh {{ {}: {} vertices, {} triangles, {}x{} texture }}",
            self.name,
            self.vertices.len(),
            self.triangles.len(),
            self.texture.width(),
            self.texture.height()
        )
    }
}

fn obj_err(path: &Path, line: usize, msg: impl Into<String>) -> DataError {
    DataError::Format { path: path.to_path_buf(), at: format!("line {line}"), msg: msg.into() }
}

/// A 1-based (or negative, relative) OBJ index into a list of `len` items.
fn obj_index(tok: &str, len: usize, path: &Path, line: usize, what: &str) -> Result<usize> {
    let i: i64 = tok.parse().map_err(|_| obj_err(path, line, format!("{what} index {tok:?} is not an integer")))?;
    let j = if i < 0 { len as i64 + i } else { i - 1 };
    if j < 0 || j >= len as i64 {
        return Err(obj_err(path, line, format!("{what} index {i} out of range (1..={len})")));
    }
    Ok(j as usize)
}

fn floats<const N: usize>(rest: &[&str], path: &Path, line: usize) -> Result<[f64; N]> {
    let mut out = [0.0; N];
    for (k, o) in out.iter_mut().enumerate() {
        let t = rest.get(k).ok_or_else(|| obj_err(path, line, format!("expected {N} numbers")))?;
        *o = t
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite())
            .ok_or_else(|| obj_err(path, line, format!("bad number {t:?}")))?;
    }
    Ok(out)
}

/// The `map_Kd` of the first material of an MTL file, relative to it.
fn mtl_texture(mtl: &Path) -> Result<Option<PathBuf>> {
    let text = std::fs::read_to_string(mtl).map_err(|e| DataError::io(mtl, e))?;
    Ok(text.lines().find_map(|l| {
        let l = l.trim();
        l.strip_prefix("map_Kd").map(|f| mtl.parent().unwrap_or(Path::new(".")).join(f.trim()))
    }))
}

/// Read a textured OBJ (see the module docs). Errors name the file and line.
pub fn load_obj(path: &Path) -> Result<ScanMesh> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let (mut pos, mut tex) = (Vec::<DVec3>::new(), Vec::<[f64; 2]>::new());
    let mut mtllib = None;
    let mut corners: Vec<Vec<(usize, usize)>> = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let toks: Vec<&str> = raw.split('#').next().unwrap_or("").split_whitespace().collect();
        let Some((&kw, rest)) = toks.split_first() else { continue };
        match kw {
            "v" => pos.push(DVec3::from_array(floats::<3>(rest, path, line)?)),
            "vt" => tex.push(floats::<2>(rest, path, line)?),
            "mtllib" if mtllib.is_none() => mtllib = rest.first().map(|f| path.with_file_name(f)),
            "f" => {
                if rest.len() < 3 {
                    return Err(obj_err(path, line, "a face needs at least 3 corners"));
                }
                let mut face = Vec::with_capacity(rest.len());
                for c in rest {
                    let mut parts = c.split('/');
                    let v = obj_index(parts.next().unwrap_or(""), pos.len(), path, line, "vertex")?;
                    let t = match parts.next() {
                        Some(t) if !t.is_empty() => obj_index(t, tex.len(), path, line, "texture coordinate")?,
                        _ => return Err(obj_err(path, line, "a scan face corner needs a texture coordinate (v/vt)")),
                    };
                    face.push((v, t));
                }
                corners.push(face);
            }
            _ => {}
        }
    }
    if corners.is_empty() {
        return Err(obj_err(path, text.lines().count(), "no faces"));
    }
    let mtl = mtllib.ok_or_else(|| obj_err(path, 1, "no mtllib: a scan needs its texture"))?;
    let tex_path =
        mtl_texture(&mtl)?.ok_or_else(|| DataError::invalid(mtl.display().to_string(), "no map_Kd texture"))?;
    let texture = crate::data::load_rgb(&tex_path)?;

    // Unique (position, uv) pairs become vertices; normals accumulate per position.
    let mut index: HashMap<(usize, usize), u32> = HashMap::new();
    let (mut vertices, mut uvs, mut of_pos) = (Vec::new(), Vec::new(), Vec::new());
    let mut pos_normal = vec![DVec3::ZERO; pos.len()];
    let mut triangles = Vec::new();
    for face in &corners {
        let ids: Vec<u32> = face
            .iter()
            .map(|&(v, t)| {
                *index.entry((v, t)).or_insert_with(|| {
                    vertices.push(pos[v]);
                    uvs.push(tex[t]);
                    of_pos.push(v);
                    (vertices.len() - 1) as u32
                })
            })
            .collect();
        for k in 1..face.len() - 1 {
            let (a, b, c) = (face[0].0, face[k].0, face[k + 1].0);
            // Cross product = twice the area times the normal: area weighting for free.
            let n = (pos[b] - pos[a]).cross(pos[c] - pos[a]);
            for p in [a, b, c] {
                pos_normal[p] += n;
            }
            triangles.push([ids[0], ids[k], ids[k + 1]]);
        }
    }
    let normals = of_pos.iter().map(|&p| pos_normal[p].normalize_or_zero()).collect();
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(ScanMesh { name, vertices, normals, uvs, triangles, texture })
}

/// Every `*.obj` of a folder (name order), loaded.
pub fn load_scans(dir: &Path) -> Result<Vec<ScanMesh>> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut paths = Vec::new();
    for e in rd {
        let p = e.map_err(|e| DataError::io(dir, e))?.path();
        if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("obj")) {
            paths.push(p);
        }
    }
    paths.sort();
    paths.iter().map(|p| load_obj(p)).collect()
}

/// The texture colour at UV `(u, v)` (bilinear, wrapped), in `[0, 1]`.
pub(super) fn sample_uv(img: &RgbImage, uv: [f64; 2]) -> [f64; 3] {
    sample_wrapped(img, uv[0], 1.0 - uv[1])
}
