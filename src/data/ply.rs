//! PLY meshes as BOP ships them: ASCII or binary (little- or big-endian)
//! vertices with optional normals and colours, and polygon faces.
//!
//! Values are kept in the file's units (BOP: millimetres); the BOP layer
//! scales. Faces with more than three corners are split into a fan.

use std::path::Path;

use super::error::{write_bytes, DataError, Result};

/// A triangle mesh in the file's units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlyMesh {
    pub vertices: Vec<[f64; 3]>,
    pub normals: Option<Vec<[f64; 3]>>,
    pub colors: Option<Vec<[u8; 3]>>,
    pub faces: Vec<[u32; 3]>,
}

/// Encoding used when writing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyFormat {
    Ascii,
    BinaryLittleEndian,
}

pub fn read_ply(path: impl AsRef<Path>) -> Result<PlyMesh> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_ply(&bytes, path)
}

pub fn write_ply(path: impl AsRef<Path>, mesh: &PlyMesh, format: PlyFormat) -> Result<()> {
    let path = path.as_ref();
    write_bytes(path, &encode_ply(mesh, format)?)
}

// ---------------------------------------------------------------- reading

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
}

#[derive(Debug)]
struct Property {
    name: String,
    /// `Some(count type)` for list properties.
    list: Option<Scalar>,
    ty: Scalar,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Encoding {
    Ascii,
    Le,
    Be,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Byte offset of the body and the 1-based line it starts on.
    body: usize,
    body_line: usize,
}

fn ply_err(path: &Path, at: String, msg: impl Into<String>) -> DataError {
    DataError::Ply { path: path.to_path_buf(), at, msg: msg.into() }
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<Header> {
    let mut pos = 0;
    let mut line_no = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let Some(len) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err(ply_err(path, format!("line {}", line_no + 1), "header has no end_header"));
        };
        line_no += 1;
        let at = format!("line {line_no}");
        let line = std::str::from_utf8(&bytes[pos..pos + len])
            .map_err(|_| ply_err(path, at.clone(), "header is not text"))?
            .trim_end_matches('\r');
        pos += len + 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        if line_no == 1 {
            if words != ["ply"] {
                return Err(ply_err(path, at, "not a PLY file (first line is not \"ply\")"));
            }
            continue;
        }
        match words.as_slice() {
            ["format", f, _version] => {
                encoding = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::Le,
                    "binary_big_endian" => Encoding::Be,
                    _ => return Err(ply_err(path, at, format!("unknown format {f:?}"))),
                })
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count = count.parse().map_err(|_| ply_err(path, at, format!("bad element count {count:?}")))?;
                elements.push(Element { name: name.to_string(), count, props: Vec::new() });
            }
            ["property", rest @ ..] => {
                let el = elements.last_mut().ok_or_else(|| ply_err(path, at.clone(), "property before any element"))?;
                el.props.push(
                    parse_property(rest).ok_or_else(|| ply_err(path, at, format!("bad property line {line:?}")))?,
                );
            }
            ["end_header"] => break,
            _ => return Err(ply_err(path, at, format!("unexpected header line {line:?}"))),
        }
    }
    let encoding = encoding.ok_or_else(|| ply_err(path, "header".into(), "no format line"))?;
    Ok(Header { encoding, elements, body: pos, body_line: line_no + 1 })
}

fn parse_property(words: &[&str]) -> Option<Property> {
    match words {
        ["list", count, ty, name] => {
            Some(Property { name: name.to_string(), list: Some(Scalar::parse(count)?), ty: Scalar::parse(ty)? })
        }
        [ty, name] => Some(Property { name: name.to_string(), list: None, ty: Scalar::parse(ty)? }),
        _ => None,
    }
}

/// Reads numbers from the body, ASCII or binary, with positions for errors.
trait Body {
    fn next(&mut self, ty: Scalar) -> std::result::Result<f64, String>;
    fn at(&self) -> String;
}

struct AsciiBody<'a> {
    text: &'a [u8],
    pos: usize,
    line: usize,
}

impl Body for AsciiBody<'_> {
    fn next(&mut self, ty: Scalar) -> std::result::Result<f64, String> {
        while let Some(&c) = self.text.get(self.pos) {
            if c == b'\n' {
                self.line += 1;
            } else if !c.is_ascii_whitespace() {
                break;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while self.text.get(self.pos).is_some_and(|c| !c.is_ascii_whitespace()) {
            self.pos += 1;
        }
        if start == self.pos {
            return Err("unexpected end of file".into());
        }
        let tok = std::str::from_utf8(&self.text[start..self.pos]).map_err(|_| "not text".to_string())?;
        let x = tok.parse::<f64>().map_err(|_| format!("not a number: {tok:?}"))?;
        // A `float` property holds a float32 whatever the text says, as in binary.
        Ok(if ty == Scalar::F32 { x as f32 as f64 } else { x })
    }

    fn at(&self) -> String {
        format!("line {}", self.line)
    }
}

struct BinBody<'a> {
    data: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl Body for BinBody<'_> {
    fn next(&mut self, ty: Scalar) -> std::result::Result<f64, String> {
        let n = ty.size();
        let Some(raw) = self.data.get(self.pos..self.pos + n) else {
            return Err("unexpected end of file".into());
        };
        self.pos += n;
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(raw);
        if self.big_endian {
            b[..n].reverse();
        }
        Ok(match ty {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(b),
        })
    }

    fn at(&self) -> String {
        format!("byte {}", self.pos)
    }
}

/// Parse a PLY file held in memory; `path` is used in messages.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<PlyMesh> {
    let h = parse_header(bytes, path)?;
    let data = &bytes[h.body..];
    match h.encoding {
        Encoding::Ascii => read_body(&h, &mut AsciiBody { text: data, pos: 0, line: h.body_line }, data.len(), path),
        Encoding::Le => read_body(&h, &mut BinBody { data, pos: 0, big_endian: false }, data.len(), path),
        Encoding::Be => read_body(&h, &mut BinBody { data, pos: 0, big_endian: true }, data.len(), path),
    }
}

fn read_body(h: &Header, body: &mut dyn Body, body_len: usize, path: &Path) -> Result<PlyMesh> {
    let mut mesh = PlyMesh::default();
    // Never trust a count in the header for an allocation size: an element
    // takes at least 3 bytes of body (x, y, z), so the file bounds it too.
    let cap = |n: usize| n.min(body_len / 3 + 1).min(1 << 20);
    for el in &h.elements {
        let idx = |n: &str| el.props.iter().position(|p| p.name == n);
        let xyz = [idx("x"), idx("y"), idx("z")];
        let nrm = [idx("nx"), idx("ny"), idx("nz")];
        let rgb = [idx("red"), idx("green"), idx("blue")];
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        if is_vertex {
            if xyz.iter().any(Option::is_none) {
                return Err(ply_err(path, "header".into(), "vertex element lacks x, y or z"));
            }
            mesh.vertices.reserve(cap(el.count));
        }
        let has_n = is_vertex && nrm.iter().all(Option::is_some);
        let has_c = is_vertex && rgb.iter().all(Option::is_some);
        let mut normals = Vec::with_capacity(if has_n { cap(el.count) } else { 0 });
        let mut colors = Vec::with_capacity(if has_c { cap(el.count) } else { 0 });
        let mut scalars = vec![0.0; el.props.len()];
        let mut list = Vec::new();
        for i in 0..el.count {
            let mut face_list: Option<Vec<f64>> = None;
            for (j, p) in el.props.iter().enumerate() {
                let at = body.at();
                let fail = |m: String| ply_err(path, at.clone(), format!("{} {i}, property {}: {m}", el.name, p.name));
                match p.list {
                    None => scalars[j] = body.next(p.ty).map_err(fail)?,
                    Some(ct) => {
                        let n = body.next(ct).map_err(&fail)?;
                        if !(0.0..=1e6).contains(&n) || n.fract() != 0.0 {
                            return Err(fail(format!("bad list length {n}")));
                        }
                        list.clear();
                        for _ in 0..n as usize {
                            list.push(body.next(p.ty).map_err(&fail)?);
                        }
                        if is_face && (p.name == "vertex_indices" || p.name == "vertex_index") {
                            face_list = Some(list.clone());
                        }
                    }
                }
            }
            if is_vertex {
                let g = |k: [Option<usize>; 3]| k.map(|j| j.map_or(0.0, |j| scalars[j]));
                mesh.vertices.push(g(xyz));
                if has_n {
                    normals.push(g(nrm));
                }
                if has_c {
                    colors.push(g(rgb).map(|c| c.clamp(0.0, 255.0) as u8));
                }
            }
            if let Some(f) = face_list {
                push_fan(&mut mesh, &f).map_err(|m| ply_err(path, body.at(), format!("face {i}: {m}")))?;
            }
        }
        if has_n {
            mesh.normals = Some(normals);
        }
        if has_c {
            mesh.colors = Some(colors);
        }
    }
    let n = mesh.vertices.len();
    if let Some(f) = mesh.faces.iter().position(|f| f.iter().any(|&v| v as usize >= n)) {
        return Err(ply_err(path, "faces".into(), format!("face {f} uses a vertex index >= {n} vertices")));
    }
    if let Some(v) = mesh.vertices.iter().position(|v| v.iter().any(|x| !x.is_finite())) {
        return Err(ply_err(path, "vertices".into(), format!("vertex {v} is not finite")));
    }
    Ok(mesh)
}

fn push_fan(mesh: &mut PlyMesh, idx: &[f64]) -> std::result::Result<(), String> {
    let as_index = |x: f64| {
        if x >= 0.0 && x.fract() == 0.0 && x <= u32::MAX as f64 {
            Ok(x as u32)
        } else {
            Err(format!("bad vertex index {x}"))
        }
    };
    if idx.len() < 3 {
        return Ok(()); // degenerate polygons carry no surface
    }
    let a = as_index(idx[0])?;
    for w in idx[1..].windows(2) {
        mesh.faces.push([a, as_index(w[0])?, as_index(w[1])?]);
    }
    Ok(())
}

// ---------------------------------------------------------------- writing

/// Encode a mesh; coordinates and normals are stored as 32-bit floats (as in
/// BOP), so ASCII and binary files hold the same values.
pub fn encode_ply(mesh: &PlyMesh, format: PlyFormat) -> Result<Vec<u8>> {
    let n = mesh.vertices.len();
    let check_len = |what: &str, len: usize| {
        if len == n {
            Ok(())
        } else {
            Err(DataError::invalid("PLY mesh", format!("{len} {what} for {n} vertices")))
        }
    };
    if let Some(v) = &mesh.normals {
        check_len("normals", v.len())?;
    }
    if let Some(v) = &mesh.colors {
        check_len("colours", v.len())?;
    }
    if let Some(f) = mesh.faces.iter().position(|f| f.iter().any(|&v| v as usize >= n)) {
        return Err(DataError::invalid("PLY mesh", format!("face {f} uses a vertex index >= {n}")));
    }
    let mut out = header(mesh, format).into_bytes();
    match format {
        PlyFormat::Ascii => write_ascii_body(mesh, &mut out),
        PlyFormat::BinaryLittleEndian => write_binary_body(mesh, &mut out),
    }
    Ok(out)
}

fn header(mesh: &PlyMesh, format: PlyFormat) -> String {
    let fmt = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
    };
    let mut h = format!("ply\nformat {fmt} 1.0\nelement vertex {}\n", mesh.vertices.len());
    h.push_str("property float x\nproperty float y\nproperty float z\n");
    if mesh.normals.is_some() {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if mesh.colors.is_some() {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    h.push_str(&format!("element face {}\nproperty list uchar int vertex_indices\nend_header\n", mesh.faces.len()));
    h
}

fn write_ascii_body(mesh: &PlyMesh, out: &mut Vec<u8>) {
    use std::fmt::Write;
    let mut s = String::new();
    for (i, v) in mesh.vertices.iter().enumerate() {
        let _ = write!(s, "{} {} {}", v[0] as f32, v[1] as f32, v[2] as f32);
        if let Some(n) = &mesh.normals {
            let _ = write!(s, " {} {} {}", n[i][0] as f32, n[i][1] as f32, n[i][2] as f32);
        }
        if let Some(c) = &mesh.colors {
            let _ = write!(s, " {} {} {}", c[i][0], c[i][1], c[i][2]);
        }
        s.push('\n');
    }
    for f in &mesh.faces {
        let _ = writeln!(s, "3 {} {} {}", f[0], f[1], f[2]);
    }
    out.extend_from_slice(s.as_bytes());
}

fn write_binary_body(mesh: &PlyMesh, out: &mut Vec<u8>) {
    let put3 = |out: &mut Vec<u8>, v: &[f64; 3]| {
        for x in v {
            out.extend_from_slice(&(*x as f32).to_le_bytes());
        }
    };
    for (i, v) in mesh.vertices.iter().enumerate() {
        put3(out, v);
        if let Some(n) = &mesh.normals {
            put3(out, &n[i]);
        }
        if let Some(c) = &mesh.colors {
            out.extend_from_slice(&c[i]);
        }
    }
    for f in &mesh.faces {
        out.push(3);
        for &i in f {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
}
