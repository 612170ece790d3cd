//! NumPy `.npy` arrays of `float64` / `float32` (format versions 1-3): enough
//! for LLFF's `poses_bounds.npy`. The header is a Python dict literal; only
//! `descr`, `fortran_order` and `shape` are read.

use std::path::Path;

use crate::data::error::{DataError, Result};

/// A 2-D array in row-major order.
#[derive(Clone, Debug, PartialEq)]
pub struct Array2 {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

impl Array2 {
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }
}

fn err(path: &Path, at: impl Into<String>, msg: impl Into<String>) -> DataError {
    DataError::Format { path: path.to_path_buf(), at: at.into(), msg: msg.into() }
}

/// Parse the bytes of a `.npy` file holding a 2-D float array.
pub fn parse_array2(b: &[u8], path: &Path) -> Result<Array2> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err(err(path, "byte 0", "not a .npy file (no \\x93NUMPY magic)"));
    }
    let (header_len, start) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10usize),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        v => return Err(err(path, "byte 6", format!("unsupported .npy format version {v}"))),
    };
    let header = b
        .get(start..start.saturating_add(header_len))
        .ok_or_else(|| err(path, format!("byte {start}"), "file ends inside the header (truncated?)"))?;
    let header = std::str::from_utf8(header).map_err(|_| err(path, "header", "not text"))?;
    let value = |key: &str| -> Result<&str> {
        let k = header
            .find(&format!("'{key}'"))
            .ok_or_else(|| err(path, "header", format!("no '{key}' in {}", header.trim())))?;
        let rest = &header[k + key.len() + 2..];
        let colon = rest.find(':').ok_or_else(|| err(path, "header", format!("'{key}' without a value")))?;
        Ok(rest[colon + 1..].trim_start())
    };
    let descr = value("descr")?;
    let dtype = descr.get(..5).unwrap_or(descr);
    let (size, f32) = match dtype {
        "'<f8'" | "'f8'," => (8, false),
        "'<f4'" => (4, true),
        _ => {
            let shown: String = descr.chars().take(8).collect();
            return Err(err(path, "header", format!("dtype {shown}: only little-endian float64 / float32 are read")));
        }
    };
    let fortran = value("fortran_order")?.starts_with("True");
    let shape_text = value("shape")?;
    let close = shape_text.find(')').ok_or_else(|| err(path, "header", "shape without ')'"))?;
    let dims: Vec<usize> = shape_text[1.min(close)..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| err(path, "header", format!("shape entry {s:?} is not a size"))))
        .collect::<Result<_>>()?;
    let (rows, cols) = match dims[..] {
        [r, c] => (r, c),
        _ => return Err(err(path, "header", format!("shape {dims:?}: expected a 2-D array"))),
    };
    let body = &b[start + header_len..];
    let n = rows.checked_mul(cols).filter(|n| n.checked_mul(size) == Some(body.len())).ok_or_else(|| {
        err(
            path,
            format!("byte {}", start + header_len),
            format!(
                "shape ({rows}, {cols}) needs {} bytes of data, the file has {}",
                rows.saturating_mul(cols).saturating_mul(size),
                body.len()
            ),
        )
    })?;
    let mut data: Vec<f64> = if f32 {
        body.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64).collect()
    } else {
        body.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
    };
    debug_assert_eq!(data.len(), n);
    if fortran {
        let col_major = data;
        data = (0..n).map(|i| col_major[(i % cols) * rows + i / cols]).collect();
    }
    Ok(Array2 { rows, cols, data })
}

/// Read a `.npy` file holding a 2-D float array.
pub fn read_array2(path: &Path) -> Result<Array2> {
    let b = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_array2(&b, path)
}
