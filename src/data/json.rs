//! A small JSON reader that remembers where every value starts.
//!
//! serde_json reports line/column for syntax errors only; once a document is
//! parsed into `serde_json::Value` the positions are gone, so a bad rotation in
//! `views[3]` could not be located. This parser keeps the line of each value so
//! that every error can say `file:line: views[3].R: ...`. Writing still goes
//! through serde_json.

use std::path::Path;

use super::error::{DataError, Result};

/// Nesting deeper than this is refused instead of overflowing the stack.
const MAX_DEPTH: usize = 256;

#[derive(Debug, Clone)]
pub(crate) enum Kind {
    Null,
    /// The value itself is never needed by our formats, only its type.
    Bool,
    Num(f64),
    Str(String),
    Arr(Vec<Value>),
    Obj(Vec<(String, Value)>),
}

/// A JSON value and the 1-based line where it starts.
#[derive(Debug, Clone)]
pub(crate) struct Value {
    pub kind: Kind,
    pub line: usize,
}

/// Parse a whole document; `path` is only used in error messages.
pub(crate) fn parse(text: &str, path: &Path) -> Result<Value> {
    let mut p = Parser { s: text.as_bytes(), pos: 0, line: 1, line_start: 0, path };
    p.skip_ws();
    let v = p.value(0)?;
    p.skip_ws();
    if p.pos < p.s.len() {
        return Err(p.syntax("trailing characters after the JSON value"));
    }
    Ok(v)
}

struct Parser<'a> {
    s: &'a [u8],
    pos: usize,
    line: usize,
    line_start: usize,
    path: &'a Path,
}

impl Parser<'_> {
    fn syntax(&self, msg: &str) -> DataError {
        DataError::JsonSyntax {
            path: self.path.to_path_buf(),
            line: self.line,
            column: self.pos - self.line_start + 1,
            msg: msg.to_string(),
        }
    }

    fn peek(&self) -> Option<u8> {
        self.s.get(self.pos).copied()
    }

    // Raw newlines can only occur in whitespace, so only this counts lines.
    fn skip_ws(&mut self) {
        while let Some(c) = self.peek() {
            match c {
                b'\n' => {
                    self.pos += 1;
                    self.line += 1;
                    self.line_start = self.pos;
                }
                b' ' | b'\t' | b'\r' => self.pos += 1,
                _ => break,
            }
        }
    }

    fn value(&mut self, depth: usize) -> Result<Value> {
        if depth > MAX_DEPTH {
            return Err(self.syntax("nested too deeply"));
        }
        let line = self.line;
        let kind = match self.peek() {
            None => return Err(self.syntax("unexpected end of file")),
            Some(b'{') => self.object(depth)?,
            Some(b'[') => self.array(depth)?,
            Some(b'"') => Kind::Str(self.string()?),
            Some(b't') => self.literal("true", Kind::Bool)?,
            Some(b'f') => self.literal("false", Kind::Bool)?,
            Some(b'n') => self.literal("null", Kind::Null)?,
            Some(c) if c == b'-' || c.is_ascii_digit() => Kind::Num(self.number()?),
            Some(_) => return Err(self.syntax("expected a value")),
        };
        Ok(Value { kind, line })
    }

    fn literal(&mut self, word: &str, kind: Kind) -> Result<Kind> {
        if self.s[self.pos..].starts_with(word.as_bytes()) {
            self.pos += word.len();
            Ok(kind)
        } else {
            Err(self.syntax("expected a value"))
        }
    }

    fn object(&mut self, depth: usize) -> Result<Kind> {
        self.pos += 1; // '{'
        let mut fields = Vec::new();
        self.skip_ws();
        if self.peek() == Some(b'}') {
            self.pos += 1;
            return Ok(Kind::Obj(fields));
        }
        loop {
            self.skip_ws();
            if self.peek() != Some(b'"') {
                return Err(self.syntax("expected a string key"));
            }
            let key = self.string()?;
            self.skip_ws();
            if self.peek() != Some(b':') {
                return Err(self.syntax("expected ':' after the key"));
            }
            self.pos += 1;
            self.skip_ws();
            let v = self.value(depth + 1)?;
            fields.push((key, v));
            self.skip_ws();
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(b'}') => {
                    self.pos += 1;
                    return Ok(Kind::Obj(fields));
                }
                _ => return Err(self.syntax("expected ',' or '}'")),
            }
        }
    }

    fn array(&mut self, depth: usize) -> Result<Kind> {
        self.pos += 1; // '['
        let mut items = Vec::new();
        self.skip_ws();
        if self.peek() == Some(b']') {
            self.pos += 1;
            return Ok(Kind::Arr(items));
        }
        loop {
            self.skip_ws();
            items.push(self.value(depth + 1)?);
            self.skip_ws();
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(b']') => {
                    self.pos += 1;
                    return Ok(Kind::Arr(items));
                }
                _ => return Err(self.syntax("expected ',' or ']'")),
            }
        }
    }

    fn number(&mut self) -> Result<f64> {
        let start = self.pos;
        if self.peek() == Some(b'-') {
            self.pos += 1;
        }
        match self.peek() {
            Some(b'0') => self.pos += 1,
            Some(c) if c.is_ascii_digit() => self.digits(),
            _ => return Err(self.syntax("invalid number")),
        }
        if self.peek() == Some(b'.') {
            self.pos += 1;
            if !self.peek().is_some_and(|c| c.is_ascii_digit()) {
                return Err(self.syntax("invalid number: digit expected after '.'"));
            }
            self.digits();
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            self.pos += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.pos += 1;
            }
            if !self.peek().is_some_and(|c| c.is_ascii_digit()) {
                return Err(self.syntax("invalid number: digit expected in exponent"));
            }
            self.digits();
        }
        // The token matched the JSON grammar, which Rust's float parser accepts;
        // out-of-range values become +-inf and are caught as "not finite" later.
        let text = std::str::from_utf8(&self.s[start..self.pos]).unwrap_or("");
        text.parse::<f64>().map_err(|_| self.syntax("invalid number"))
    }

    fn digits(&mut self) {
        while self.peek().is_some_and(|c| c.is_ascii_digit()) {
            self.pos += 1;
        }
    }

    fn string(&mut self) -> Result<String> {
        self.pos += 1; // opening quote
        let mut out = Vec::new();
        loop {
            let Some(c) = self.peek() else {
                return Err(self.syntax("unterminated string"));
            };
            self.pos += 1;
            match c {
                b'"' => break,
                b'\\' => self.escape(&mut out)?,
                c if c < 0x20 => {
                    self.pos -= 1;
                    return Err(self.syntax("control character in string"));
                }
                c => out.push(c),
            }
        }
        // Input is &str and escapes encode valid chars, so this cannot fail.
        String::from_utf8(out).map_err(|_| self.syntax("invalid UTF-8 in string"))
    }

    fn escape(&mut self, out: &mut Vec<u8>) -> Result<()> {
        let Some(c) = self.peek() else {
            return Err(self.syntax("unterminated string"));
        };
        self.pos += 1;
        let ch = match c {
            b'"' => '"',
            b'\\' => '\\',
            b'/' => '/',
            b'b' => '\u{8}',
            b'f' => '\u{c}',
            b'n' => '\n',
            b'r' => '\r',
            b't' => '\t',
            b'u' => self.unicode_escape()?,
            _ => return Err(self.syntax("invalid escape in string")),
        };
        let mut buf = [0u8; 4];
        out.extend_from_slice(ch.encode_utf8(&mut buf).as_bytes());
        Ok(())
    }

    fn hex4(&mut self) -> Result<u32> {
        let digits = self.s.get(self.pos..self.pos + 4).ok_or_else(|| self.syntax("short \\u escape"))?;
        let text = std::str::from_utf8(digits).map_err(|_| self.syntax("invalid \\u escape"))?;
        let v = u32::from_str_radix(text, 16).map_err(|_| self.syntax("invalid \\u escape"))?;
        self.pos += 4;
        Ok(v)
    }

    fn unicode_escape(&mut self) -> Result<char> {
        let hi = self.hex4()?;
        let code = if (0xD800..0xDC00).contains(&hi) {
            // A high surrogate must be followed by an escaped low surrogate.
            if !self.s[self.pos..].starts_with(b"\\u") {
                return Err(self.syntax("unpaired surrogate in \\u escape"));
            }
            self.pos += 2;
            let lo = self.hex4()?;
            if !(0xDC00..0xE000).contains(&lo) {
                return Err(self.syntax("unpaired surrogate in \\u escape"));
            }
            0x10000 + ((hi - 0xD800) << 10) + (lo - 0xDC00)
        } else {
            hi
        };
        char::from_u32(code).ok_or_else(|| self.syntax("invalid \\u escape"))
    }
}

/// A value together with its path in the document, for error messages.
#[derive(Clone, Copy)]
pub(crate) struct Node<'a> {
    pub v: &'a Value,
    pub path: &'a Path,
    field: FieldPath<'a>,
}

/// The path from the root to a value, as a linked list to avoid allocating
/// a string for every node visited; rendered only when an error is made.
#[derive(Clone, Copy)]
enum FieldPath<'a> {
    Root,
    Key(&'a FieldPath<'a>, &'a str),
    Index(&'a FieldPath<'a>, usize),
}

impl FieldPath<'_> {
    fn render(&self, out: &mut String) {
        match self {
            FieldPath::Root => {}
            FieldPath::Key(parent, key) => {
                parent.render(out);
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(key);
            }
            FieldPath::Index(parent, i) => {
                parent.render(out);
                out.push_str(&format!("[{i}]"));
            }
        }
    }
}

impl<'a> Node<'a> {
    pub fn root(v: &'a Value, path: &'a Path) -> Self {
        Node { v, path, field: FieldPath::Root }
    }

    /// The field path, e.g. `views[3].K`, or `(root)`.
    pub fn field_name(&self) -> String {
        let mut s = String::new();
        self.field.render(&mut s);
        if s.is_empty() {
            s.push_str("(root)");
        }
        s
    }

    /// An error about this value, located at its line.
    pub fn err(&self, msg: impl Into<String>) -> DataError {
        DataError::Field { path: self.path.to_path_buf(), line: self.v.line, field: self.field_name(), msg: msg.into() }
    }

    fn type_name(&self) -> &'static str {
        match self.v.kind {
            Kind::Null => "null",
            Kind::Bool => "a boolean",
            Kind::Num(_) => "a number",
            Kind::Str(_) => "a string",
            Kind::Arr(_) => "an array",
            Kind::Obj(_) => "an object",
        }
    }

    fn expected(&self, what: &str) -> DataError {
        self.err(format!("expected {what}, got {}", self.type_name()))
    }

    pub fn fields(&self) -> Result<&'a [(String, Value)]> {
        match &self.v.kind {
            Kind::Obj(f) => Ok(f),
            _ => Err(self.expected("an object")),
        }
    }

    /// Visit the entries of an object with their child nodes.
    pub fn for_each_entry(&self, mut f: impl FnMut(&str, Node<'_>) -> Result<()>) -> Result<()> {
        for (k, v) in self.fields()? {
            let field = FieldPath::Key(&self.field, k);
            f(k, Node { v, path: self.path, field })?;
        }
        Ok(())
    }

    /// Visit the items of an array.
    pub fn for_each_item(&self, mut f: impl FnMut(usize, Node<'_>) -> Result<()>) -> Result<()> {
        let Kind::Arr(items) = &self.v.kind else {
            return Err(self.expected("an array"));
        };
        for (i, v) in items.iter().enumerate() {
            let field = FieldPath::Index(&self.field, i);
            f(i, Node { v, path: self.path, field })?;
        }
        Ok(())
    }

    /// A child of an object that may be absent (or `null`).
    pub fn opt<R>(&self, key: &str, f: impl FnOnce(Node<'_>) -> Result<R>) -> Result<Option<R>> {
        let fields = self.fields()?;
        match fields.iter().find(|(k, _)| k == key) {
            None => Ok(None),
            Some((_, v)) if matches!(v.kind, Kind::Null) => Ok(None),
            Some((k, v)) => {
                let field = FieldPath::Key(&self.field, k);
                f(Node { v, path: self.path, field }).map(Some)
            }
        }
    }

    /// A required child of an object; a missing key is reported at the line of
    /// the enclosing object, under the child's path.
    pub fn get<R>(&self, key: &str, f: impl FnOnce(Node<'_>) -> Result<R>) -> Result<R> {
        match self.opt(key, f)? {
            Some(r) => Ok(r),
            None => {
                let field = FieldPath::Key(&self.field, key);
                let missing = Node { v: self.v, path: self.path, field };
                Err(missing.err("missing field"))
            }
        }
    }

    pub fn f64(&self) -> Result<f64> {
        match self.v.kind {
            Kind::Num(x) if x.is_finite() => Ok(x),
            Kind::Num(_) => Err(self.err("not a finite number")),
            _ => Err(self.expected("a number")),
        }
    }

    pub fn u64(&self) -> Result<u64> {
        let x = self.f64()?;
        if x < 0.0 || x.fract() != 0.0 || x > 9.007e15 {
            return Err(self.err(format!("expected a non-negative integer, got {x}")));
        }
        Ok(x as u64)
    }

    pub fn u32(&self) -> Result<u32> {
        let x = self.u64()?;
        u32::try_from(x).map_err(|_| self.err(format!("{x} is too large")))
    }

    pub fn str(&self) -> Result<&'a str> {
        match &self.v.kind {
            Kind::Str(s) => Ok(s),
            _ => Err(self.expected("a string")),
        }
    }

    /// A fixed-length array of finite numbers: `expected 9 numbers, got 6`.
    pub fn nums<const N: usize>(&self) -> Result<[f64; N]> {
        let Kind::Arr(items) = &self.v.kind else {
            return Err(self.expected(&format!("an array of {N} numbers")));
        };
        if items.len() != N {
            return Err(self.err(format!("expected {N} numbers, got {}", items.len())));
        }
        let mut out = [0.0; N];
        self.for_each_item(|i, n| {
            out[i] = n.f64()?;
            Ok(())
        })?;
        Ok(out)
    }
}

/// Parse `text` and hand the root node to `f` (the node borrows the tree).
pub(crate) fn with_root<R>(text: &str, path: &Path, f: impl FnOnce(Node<'_>) -> Result<R>) -> Result<R> {
    let tree = parse(text, path)?;
    f(Node::root(&tree, path))
}

/// Render `{"id": value, ...}` with ids in numeric order, one entry per line,
/// as BOP files are usually laid out (serde_json's map would sort "10" < "2").
pub(crate) fn keyed_object(entries: impl IntoIterator<Item = (u64, serde_json::Value)>) -> String {
    let mut out = String::from("{");
    let mut first = true;
    for (id, v) in entries {
        out.push_str(if first { "\n  \"" } else { ",\n  \"" });
        first = false;
        out.push_str(&id.to_string());
        out.push_str("\": ");
        out.push_str(&v.to_string());
    }
    out.push_str(if first { "}\n" } else { "\n}\n" });
    out
}

/// A JSON number from an `f64`, or an error naming `what` when it is not finite
/// (serde_json would silently write `null`).
pub(crate) fn finite(x: f64, what: &str) -> Result<serde_json::Value> {
    serde_json::Number::from_f64(x)
        .map(serde_json::Value::Number)
        .ok_or_else(|| DataError::invalid(what, format!("not a finite number: {x}")))
}

/// `[a, b, c]` with a space after each comma (serde_json writes `[a,b,c]`).
pub(crate) fn number_list(xs: &[f64], what: &str) -> Result<String> {
    let items = xs.iter().map(|&x| finite(x, what).map(|v| v.to_string())).collect::<Result<Vec<_>>>()?;
    Ok(format!("[{}]", items.join(", ")))
}

pub(crate) fn finite_array(xs: &[f64], what: &str) -> Result<serde_json::Value> {
    xs.iter().map(|&x| finite(x, what)).collect::<Result<Vec<_>>>().map(serde_json::Value::Array)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_and_paths() {
        let text = "{\n  \"a\": [1, 2],\n  \"b\": {\"c\": \"x\\u00e9\\ud83d\\ude00\"}\n}";
        let p = Path::new("t.json");
        with_root(text, p, |root| {
            let e = root.get("a", |a| a.nums::<3>()).unwrap_err().to_string();
            assert_eq!(e, "t.json:2: a: expected 3 numbers, got 2");
            let s = root.get("b", |b| b.get("c", |c| c.str().map(str::to_string)))?;
            assert_eq!(s, "xé😀");
            let e = root.get("b", |b| b.get("d", |d| d.f64())).unwrap_err().to_string();
            assert_eq!(e, "t.json:3: b.d: missing field");
            Ok(())
        })
        .unwrap();
    }

    #[test]
    fn syntax_errors_have_line_and_column() {
        let e = parse("{\n  \"a\": [1 2]\n}", Path::new("f.json")).unwrap_err().to_string();
        assert_eq!(e, "f.json:2:11: invalid JSON: expected ',' or ']'");
        assert!(parse("[1e999]", Path::new("f")).is_ok());
        assert!(parse("[01]", Path::new("f")).is_err());
        assert!(parse(&"[".repeat(10000), Path::new("f")).is_err());
    }
}
