//! WGSL kernel generation: the unrolled kernels are expanded from one readable
//! template per family (`shaders/templates/*.wgsl.in`), with the unroll factors
//! and the head dim as parameters, and shared pieces (`shaders/common/`) are
//! included from one source. Kernels are generated when a pipeline is built, so
//! any parameter the launchers pick works (wasm included: templates are
//! embedded). The files in `shaders/` generated from templates are this
//! module's output at their default parameters, kept for reading and for
//! validation; `tests/kernelgen.rs` fails when one differs from the generator
//! (`MFOS_BLESS=1` rewrites them).
//!
//! Template language (directives are whole lines, indentation ignored):
//! - `//#include NAME`: the text of `shaders/common/NAME`;
//! - `//#for VAR in A..B` ... `//#end`: the lines between, once per integer
//!   `A <= VAR < B` (A and B are expressions);
//! - `//#if EXPR` [`//#else`] `//#end`: lines kept when EXPR is non-zero;
//!   EXPR may compare two expressions with `<`, `>`, `==`, `!=`, `<=`, `>=`;
//! - `${EXPR}` anywhere on other lines: the value of EXPR.
//!
//! Expressions are integers and names (parameters, loop variables) joined by
//! `+`, `-`, `*`, `/` with the usual precedence, no parentheses.

use std::collections::HashMap;

use super::error::{GpuError, Result};

/// A kernel template: its file name and text.
#[derive(Clone, Copy, Debug)]
pub struct Template {
    /// `shaders/templates/<name>.in` holds it; `shaders/<name>` holds its default output.
    pub name: &'static str,
    pub text: &'static str,
    /// Parameters and their defaults (the committed `shaders/<name>`).
    pub defaults: &'static [(&'static str, i64)],
}

pub const LINEAR: Template = Template {
    name: "linear.wgsl",
    text: include_str!("../../shaders/templates/linear.wgsl.in"),
    defaults: &[("WF16", 0), ("TK", 8)],
};

pub const LINEAR_SG: Template = Template {
    name: "linear_sg.wgsl",
    text: include_str!("../../shaders/templates/linear_sg.wgsl.in"),
    defaults: &[("SG", 8), ("XG", 8), ("RA", 4), ("WF16", 0)],
};

pub const ATTENTION: Template = Template {
    name: "attention.wgsl",
    text: include_str!("../../shaders/templates/attention.wgsl.in"),
    defaults: &[("HD", 64)],
};

pub const ATTENTION_SG: Template = Template {
    name: "attention_sg.wgsl",
    text: include_str!("../../shaders/templates/attention_sg.wgsl.in"),
    defaults: &[("HD", 64), ("SG", 8), ("QPL", 2)],
};

/// The arithmetic ceiling microkernel of `bench_kernels`.
pub const PEAK: Template = Template {
    name: "peak.wgsl",
    text: include_str!("../../shaders/templates/peak.wgsl.in"),
    defaults: &[("CHAINS", 8)],
};

/// Every template, with its committed default output checked by tests/kernelgen.rs.
pub const TEMPLATES: &[Template] = &[LINEAR, LINEAR_SG, ATTENTION, ATTENTION_SG, PEAK];

/// Shared pieces `//#include` can name.
const COMMON: &[(&str, &str)] = &[
    ("gelu.wgsl", include_str!("../../shaders/common/gelu.wgsl")),
    ("linear_io.wgsl", include_str!("../../shaders/common/linear_io.wgsl")),
    ("attention_io.wgsl", include_str!("../../shaders/common/attention_io.wgsl")),
];

fn err(t: &Template, line: usize, message: impl Into<String>) -> GpuError {
    GpuError::Shader { kernel: format!("{}.in:{}", t.name, line + 1), message: message.into() }
}

/// Expand `t` with `params` (missing ones take the template's defaults).
pub fn generate(t: &Template, params: &[(&str, i64)]) -> Result<String> {
    let mut vars: HashMap<String, i64> = t.defaults.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    for (k, v) in params {
        if !t.defaults.iter().any(|(d, _)| d == k) {
            return Err(err(t, 0, format!("unknown template parameter `{k}`")));
        }
        vars.insert(k.to_string(), *v);
    }
    let header = format!(
        "// GENERATED from shaders/templates/{}.in by src/gpu/kernelgen.rs ({}); edit the template.\n",
        t.name,
        t.defaults.iter().map(|(k, _)| format!("{k}={}", vars[*k])).collect::<Vec<_>>().join(", ")
    );
    // Includes first (a shared piece may include another), then the line program.
    let mut lines: Vec<(usize, String)> = Vec::new();
    inline(t, t.text, None, 0, &mut lines)?;
    let mut out = header;
    let mut pos = 0;
    expand(t, &lines, &mut pos, &mut vars, &mut out, true)?;
    if pos < lines.len() {
        return Err(err(t, lines[pos].0, "`//#end` or `//#else` without an opening directive"));
    }
    Ok(out)
}

/// Append `text`'s lines with its `//#include`s replaced; lines of an included
/// piece carry the template line that included it (`at`), for errors.
fn inline(t: &Template, text: &str, at: Option<usize>, depth: usize, out: &mut Vec<(usize, String)>) -> Result<()> {
    for (i, line) in text.lines().enumerate() {
        let ln = at.unwrap_or(i);
        match line.trim().strip_prefix("//#include ") {
            Some(name) => {
                if depth > 4 {
                    return Err(err(t, ln, format!("`{name}` included too deeply (a cycle?)")));
                }
                let piece = COMMON
                    .iter()
                    .find(|(n, _)| *n == name.trim())
                    .ok_or_else(|| err(t, ln, format!("no shared piece `{name}` in shaders/common")))?
                    .1;
                inline(t, piece, Some(ln), depth + 1, out)?;
            }
            None => out.push((ln, line.to_string())),
        }
    }
    Ok(())
}

/// Expand lines from `*pos` up to the `//#end` / `//#else` closing the current
/// block (left at `*pos`), writing them when `emit`.
fn expand(
    t: &Template,
    lines: &[(usize, String)],
    pos: &mut usize,
    vars: &mut HashMap<String, i64>,
    out: &mut String,
    emit: bool,
) -> Result<()> {
    while *pos < lines.len() {
        let (ln, line) = (&lines[*pos].0, lines[*pos].1.as_str());
        let d = line.trim();
        if d == "//#end" || d == "//#else" {
            return Ok(());
        }
        *pos += 1;
        if let Some(rest) = d.strip_prefix("//#for ") {
            let (var, range) = rest.split_once(" in ").ok_or_else(|| err(t, *ln, "expected `//#for VAR in A..B`"))?;
            let (a, b) = range.split_once("..").ok_or_else(|| err(t, *ln, "expected a range `A..B`"))?;
            // Not evaluated in a skipped block: its loop variables may be unset.
            let (a, b) = if emit { (eval(t, *ln, a, vars)?, eval(t, *ln, b, vars)?) } else { (0, 0) };
            let start = *pos;
            let var = var.trim().to_string();
            let saved = vars.get(&var).copied();
            if a >= b || !emit {
                // Skipped, but still walked to find its `//#end`.
                expand(t, lines, pos, vars, out, false)?;
            }
            for i in a..b {
                if !emit {
                    break;
                }
                *pos = start;
                vars.insert(var.clone(), i);
                expand(t, lines, pos, vars, out, true)?;
            }
            match saved {
                Some(v) => vars.insert(var, v),
                None => vars.remove(&var),
            };
            close(t, lines, pos, *ln, false)?;
        } else if let Some(cond) = d.strip_prefix("//#if ") {
            let c = emit && eval_cond(t, *ln, cond, vars)?;
            expand(t, lines, pos, vars, out, c)?;
            if close(t, lines, pos, *ln, true)? {
                expand(t, lines, pos, vars, out, emit && !c)?;
                close(t, lines, pos, *ln, false)?;
            }
        } else if d.starts_with("//#") {
            return Err(err(t, *ln, format!("unknown directive `{d}`")));
        } else if emit {
            out.push_str(&substitute(t, *ln, line, vars)?);
            out.push('\n');
        }
    }
    Ok(())
}

/// Consume the `//#end` (or, when allowed, `//#else`: returns true) closing a block opened at `open`.
fn close(t: &Template, lines: &[(usize, String)], pos: &mut usize, open: usize, else_ok: bool) -> Result<bool> {
    match lines.get(*pos).map(|(_, l)| l.trim()) {
        Some("//#end") => {
            *pos += 1;
            Ok(false)
        }
        Some("//#else") if else_ok => {
            *pos += 1;
            Ok(true)
        }
        _ => Err(err(t, open, "directive not closed by `//#end`")),
    }
}

fn substitute(t: &Template, ln: usize, line: &str, vars: &HashMap<String, i64>) -> Result<String> {
    let mut out = String::with_capacity(line.len());
    let mut rest = line;
    while let Some(i) = rest.find("${") {
        out.push_str(&rest[..i]);
        let end = rest[i..].find('}').ok_or_else(|| err(t, ln, "`${` without `}`"))? + i;
        out.push_str(&eval(t, ln, &rest[i + 2..end], vars)?.to_string());
        rest = &rest[end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

fn eval_cond(t: &Template, ln: usize, s: &str, vars: &HashMap<String, i64>) -> Result<bool> {
    for op in ["<=", ">=", "==", "!=", "<", ">"] {
        if let Some((a, b)) = s.split_once(op) {
            let (a, b) = (eval(t, ln, a, vars)?, eval(t, ln, b, vars)?);
            return Ok(match op {
                "<=" => a <= b,
                ">=" => a >= b,
                "==" => a == b,
                "!=" => a != b,
                "<" => a < b,
                _ => a > b,
            });
        }
    }
    Ok(eval(t, ln, s, vars)? != 0)
}

/// Sum of products of integers and names, e.g. `g*8 + r`.
fn eval(t: &Template, ln: usize, s: &str, vars: &HashMap<String, i64>) -> Result<i64> {
    let mut total = 0i64;
    let mut sign = 1i64;
    let mut term = String::new();
    let flush = |term: &str, sign: i64, total: &mut i64| -> Result<()> {
        // A term is factors joined by * and /, evaluated left to right.
        let mut value: Option<i64> = None;
        let mut op = '*';
        let mut factor = String::new();
        for c in term.chars().chain(std::iter::once('*')) {
            if c == '*' || c == '/' {
                let f = factor.trim();
                let v = match f.parse::<i64>() {
                    Ok(v) => v,
                    Err(_) => *vars.get(f).ok_or_else(|| err(t, ln, format!("unknown name `{f}` in `{s}`")))?,
                };
                value = Some(match (value, op) {
                    (None, _) => v,
                    (Some(a), '*') => a * v,
                    (Some(_), _) if v == 0 => return Err(err(t, ln, format!("division by zero in `{s}`"))),
                    (Some(a), _) => a / v,
                });
                op = c;
                factor.clear();
            } else {
                factor.push(c);
            }
        }
        *total += sign * value.unwrap_or(0);
        Ok(())
    };
    for c in s.chars() {
        if (c == '+' || c == '-') && !term.trim().is_empty() {
            flush(&term, sign, &mut total)?;
            term.clear();
            sign = if c == '+' { 1 } else { -1 };
        } else if c == '-' {
            sign = -sign;
        } else {
            term.push(c);
        }
    }
    if term.trim().is_empty() {
        return Err(err(t, ln, format!("empty expression `{s}`")));
    }
    flush(&term, sign, &mut total)?;
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Template = Template {
        name: "t.wgsl",
        text: "a\n//#for i in 0..N\n//#if i == 1\nx${i*2+1}\n//#else\ny${N-i}\n//#end\n//#end\nb",
        defaults: &[("N", 3)],
    };

    #[test]
    fn loops_conditions_and_expressions() {
        let out = generate(&T, &[]).unwrap();
        assert_eq!(out.lines().skip(1).collect::<Vec<_>>(), ["a", "y3", "x3", "y1", "b"]);
        let out = generate(&T, &[("N", 0)]).unwrap();
        assert_eq!(out.lines().skip(1).collect::<Vec<_>>(), ["a", "b"]);
        assert!(generate(&T, &[("M", 1)]).unwrap_err().to_string().contains("unknown template parameter"));
    }

    #[test]
    fn errors_name_the_line() {
        let bad = Template { name: "b.wgsl", text: "//#for i in 0..Q\nx\n//#end", defaults: &[] };
        assert!(generate(&bad, &[]).unwrap_err().to_string().contains("unknown name `Q`"));
        let open = Template { name: "o.wgsl", text: "//#if 1\nx", defaults: &[] };
        assert!(generate(&open, &[]).unwrap_err().to_string().contains("o.wgsl.in:1"));
    }
}
