//! YAML plumbing shared by the config and session formats: reading through
//! `serde_yaml_ng::Value` with field-path errors, and a small emitter that
//! writes exactly the layout PyYAML's `yaml.dump` produces (block style,
//! indentless sequences inside mappings, `- - ` for nested sequences, Python
//! `repr` floats), so that cflib reads our files unchanged.

use serde_yaml_ng::{Mapping, Value};

use crate::error::FormatError;

// ---------------------------------------------------------------- reading

/// Deepest flow-collection nesting (`[`/`{`) accepted. Our formats need 2;
/// the YAML parser is quadratic in flow depth, so hostile input is cut here.
const MAX_FLOW_DEPTH: usize = 64;

/// Reject flow nesting deeper than [`MAX_FLOW_DEPTH`] (quotes and comments
/// are skipped roughly; a false alarm needs > 64 brackets inside strings).
fn check_flow_depth(text: &str) -> Result<(), FormatError> {
    let mut depth = 0usize;
    for (i, line) in text.lines().enumerate() {
        let mut quote: Option<char> = None;
        for c in line.chars() {
            match (quote, c) {
                (Some(q), c) if c == q => quote = None,
                (Some(_), _) => {}
                (None, '\'' | '"') => quote = Some(c),
                (None, '#') => break,
                (None, '[' | '{') => {
                    depth += 1;
                    if depth > MAX_FLOW_DEPTH {
                        return Err(FormatError::YamlSyntax {
                            line: Some(i + 1),
                            column: None,
                            message: format!("nesting deeper than {MAX_FLOW_DEPTH} levels"),
                        });
                    }
                }
                (None, ']' | '}') => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
    }
    Ok(())
}

/// Parse YAML text into a value tree (anchors resolved, tags kept).
pub(crate) fn parse(text: &str) -> Result<Value, FormatError> {
    check_flow_depth(text)?;
    serde_yaml_ng::from_str::<Value>(text).map_err(|e| {
        let loc = e.location();
        FormatError::YamlSyntax {
            line: loc.as_ref().map(|l| l.line()),
            column: loc.as_ref().map(|l| l.column()),
            message: e.to_string(),
        }
    })
}

/// The value without any tags (`!Foo x` → `x`).
pub(crate) fn untag(mut v: &Value) -> &Value {
    while let Value::Tagged(t) = v {
        v = &t.value;
    }
    v
}

/// The tag of a value, without the leading `!`, if it has one.
pub(crate) fn tag_of(v: &Value) -> Option<String> {
    match v {
        Value::Tagged(t) => Some(t.tag.to_string().trim_start_matches('!').to_string()),
        _ => None,
    }
}

/// Short human rendering of a value for error messages.
pub(crate) fn describe(v: &Value) -> String {
    match untag(v) {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("boolean {b}"),
        Value::Number(n) => format!("number {n}"),
        Value::String(s) => {
            let mut s: String = s.chars().take(40).collect();
            if s.len() >= 40 {
                s.push('…');
            }
            format!("string {s:?}")
        }
        Value::Sequence(s) => format!("a list of {} items", s.len()),
        Value::Mapping(m) => format!("a mapping with {} keys", m.len()),
        Value::Tagged(_) => "a tagged value".into(),
    }
}

pub(crate) fn as_map<'a>(v: &'a Value, field: &str) -> Result<&'a Mapping, FormatError> {
    match untag(v) {
        Value::Mapping(m) => Ok(m),
        other => Err(FormatError::invalid(field, "a mapping", describe(other))),
    }
}

pub(crate) fn as_seq<'a>(v: &'a Value, field: &str) -> Result<&'a [Value], FormatError> {
    match untag(v) {
        Value::Sequence(s) => Ok(s),
        other => Err(FormatError::invalid(field, "a list", describe(other))),
    }
}

/// A list of exactly `n` items.
pub(crate) fn as_seq_n<'a>(
    v: &'a Value,
    n: usize,
    field: &str,
    expected: &'static str,
) -> Result<&'a [Value], FormatError> {
    let s = as_seq(v, field)?;
    if s.len() != n {
        return Err(FormatError::invalid(field, expected, describe(v)));
    }
    Ok(s)
}

/// A finite number (integers accepted where floats are expected).
pub(crate) fn as_f64(v: &Value, field: &str) -> Result<f64, FormatError> {
    match untag(v) {
        Value::Number(n) => match n.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(FormatError::invalid(field, "a finite number", format!("number {n}"))),
        },
        other => Err(FormatError::invalid(field, "a number", describe(other))),
    }
}

pub(crate) fn as_u64(v: &Value, field: &str) -> Result<u64, FormatError> {
    match untag(v) {
        Value::Number(n) => {
            n.as_u64().ok_or_else(|| FormatError::invalid(field, "a non-negative integer", format!("number {n}")))
        }
        other => Err(FormatError::invalid(field, "a non-negative integer", describe(other))),
    }
}

/// A base-station id key: an integer 0..=15.
pub(crate) fn as_bs_id(key: &Value, field: &str) -> Result<lhgeo_geometry::BsId, FormatError> {
    match untag(key) {
        Value::Number(n) => match n.as_u64() {
            Some(id) if (id as usize) < lhgeo_geometry::MAX_BASE_STATIONS => Ok(id as u8),
            _ => Err(FormatError::invalid(field, "a base-station id (integer 0..=15)", format!("number {n}"))),
        },
        other => Err(FormatError::invalid(field, "a base-station id (integer 0..=15)", describe(other))),
    }
}

pub(crate) fn get<'a>(m: &'a Mapping, key: &str) -> Option<&'a Value> {
    m.get(key)
}

/// Rendering of a mapping key for field paths.
pub(crate) fn key_name(k: &Value) -> String {
    match untag(k) {
        Value::String(s) => s.clone(),
        Value::Number(n) => n.to_string(),
        other => describe(other),
    }
}

// ---------------------------------------------------------------- writing

/// A YAML node to emit.
#[derive(Debug, Clone)]
pub(crate) enum Node {
    /// A scalar, already rendered (see [`float`], [`int`], [`quoted`]).
    Scalar(String),
    /// A block sequence.
    Seq(Vec<Node>),
    /// A block mapping; keys are emitted in the given order (callers sort).
    Map(Vec<(String, Node)>),
    /// A local tag (`!Name`, given without the `!`) on a node.
    Tagged(&'static str, Box<Node>),
}

impl Node {
    pub(crate) fn float(x: f64) -> Node {
        Node::Scalar(float(x))
    }
    pub(crate) fn floats(xs: &[f64]) -> Node {
        Node::Seq(xs.iter().map(|&x| Node::float(x)).collect())
    }
}

/// A float as Python's `repr` renders it (what PyYAML writes): the shortest
/// digits that round-trip, fixed notation for 1e-4 ≤ |x| < 1e16, else
/// `d.ddde±XX`; always with a `.` so that YAML 1.1 readers see a float.
pub(crate) fn float(x: f64) -> String {
    if x.is_nan() {
        return ".nan".into();
    }
    if x.is_infinite() {
        return if x > 0.0 { ".inf".into() } else { "-.inf".into() };
    }
    let sci = format!("{x:e}");
    let (mant, exp) = sci.split_once('e').unwrap_or((sci.as_str(), "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    if x == 0.0 || (-4..16).contains(&exp) {
        let mut s = format!("{x}");
        if !s.contains('.') {
            s.push_str(".0");
        }
        s
    } else {
        let mut m = mant.to_string();
        if !m.contains('.') {
            m.push_str(".0");
        }
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{m}e{sign}{:02}", exp.unsigned_abs())
    }
}

/// Render a document (a top-level mapping) as PyYAML would.
pub(crate) fn emit(entries: &[(String, Node)]) -> String {
    let mut out = String::new();
    for (k, v) in entries {
        emit_entry(&mut out, k, v, 0);
    }
    out
}

fn pad(out: &mut String, n: usize) {
    out.extend(std::iter::repeat_n(' ', n));
}

fn emit_entry(out: &mut String, key: &str, v: &Node, indent: usize) {
    pad(out, indent);
    out.push_str(key);
    out.push(':');
    after_key(out, v, indent);
}

/// Value after `key:` at `indent`.
fn after_key(out: &mut String, v: &Node, indent: usize) {
    match v {
        Node::Scalar(s) => {
            out.push(' ');
            out.push_str(s);
            out.push('\n');
        }
        Node::Seq(items) if items.is_empty() => out.push_str(" []\n"),
        Node::Map(entries) if entries.is_empty() => out.push_str(" {}\n"),
        Node::Seq(items) => {
            out.push('\n');
            // PyYAML writes sequences inside mappings indentless.
            for it in items {
                seq_item(out, it, indent);
            }
        }
        Node::Map(entries) => {
            out.push('\n');
            for (k, v) in entries {
                emit_entry(out, k, v, indent + 2);
            }
        }
        Node::Tagged(tag, inner) => {
            out.push_str(" !");
            out.push_str(tag);
            after_key(out, inner, indent);
        }
    }
}

/// One `- item` at `indent`.
fn seq_item(out: &mut String, v: &Node, indent: usize) {
    pad(out, indent);
    out.push_str("- ");
    after_dash(out, v, indent + 2);
}

/// Value after `- `, whose content column is `col`.
fn after_dash(out: &mut String, v: &Node, col: usize) {
    match v {
        Node::Scalar(s) => {
            out.push_str(s);
            out.push('\n');
        }
        Node::Seq(items) if items.is_empty() => out.push_str("[]\n"),
        Node::Map(entries) if entries.is_empty() => out.push_str("{}\n"),
        Node::Seq(items) => {
            out.push_str("- ");
            after_dash(out, &items[0], col + 2);
            for it in &items[1..] {
                seq_item(out, it, col);
            }
        }
        Node::Map(entries) => {
            let (k0, v0) = &entries[0];
            out.push_str(k0);
            out.push(':');
            after_key(out, v0, col);
            for (k, v) in &entries[1..] {
                emit_entry(out, k, v, col);
            }
        }
        Node::Tagged(tag, inner) => {
            out.push('!');
            out.push_str(tag);
            match &**inner {
                Node::Scalar(_) => after_key(out, inner, col),
                Node::Seq(items) if items.is_empty() => out.push_str(" []\n"),
                Node::Map(entries) if entries.is_empty() => out.push_str(" {}\n"),
                Node::Seq(items) => {
                    out.push('\n');
                    for it in items {
                        seq_item(out, it, col);
                    }
                }
                Node::Map(entries) => {
                    out.push('\n');
                    for (k, v) in entries {
                        emit_entry(out, k, v, col);
                    }
                }
                Node::Tagged(..) => after_dash(out, inner, col),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_like_python_repr() {
        for (x, s) in [
            (0.0, "0.0"),
            (-0.0, "-0.0"),
            (1.0, "1.0"),
            (2.75, "2.75"),
            (1e-5, "1.0e-05"),
            (1.5e20, "1.5e+20"),
            (1e16, "1.0e+16"),
            (12345678901234567.0, "1.2345678901234568e+16"),
            (0.0001, "0.0001"),
            (0.0001234, "0.0001234"),
            (-0.005336761474609375, "-0.005336761474609375"),
            (f64::INFINITY, ".inf"),
            (f64::NEG_INFINITY, "-.inf"),
            (f64::NAN, ".nan"),
        ] {
            assert_eq!(float(x), s, "{x:e}");
        }
    }

    #[test]
    fn floats_round_trip_through_the_parser() {
        for x in [0.1, 1.0 / 3.0, -2.5e-300, 5e-324, f64::MAX, 3.415756070034937, -0.02403117307543961] {
            let v = parse(&format!("x: {}\n", float(x))).unwrap();
            let got = as_f64(v.get("x").unwrap(), "x").unwrap();
            assert_eq!(got.to_bits(), x.to_bits(), "{x:e}");
        }
    }

    #[test]
    fn emits_pyyaml_layout() {
        let doc = vec![
            ("a".to_string(), Node::Map(vec![])),
            (
                "m".to_string(),
                Node::Map(vec![(
                    "0".into(),
                    Node::Tagged("T", Box::new(Node::Seq(vec![Node::floats(&[1.0, 2.0]), Node::floats(&[3.0, 4.0])]))),
                )]),
            ),
            (
                "s".to_string(),
                Node::Seq(vec![Node::Map(vec![("k".into(), Node::float(1.0)), ("l".into(), Node::float(2.0))])]),
            ),
            (
                "t".to_string(),
                Node::Seq(vec![Node::Tagged("S", Box::new(Node::Map(vec![("x".into(), Node::float(1.0))])))]),
            ),
        ];
        let expected = "a: {}\nm:\n  0: !T\n  - - 1.0\n    - 2.0\n  - - 3.0\n    - 4.0\ns:\n- k: 1.0\n  l: 2.0\nt:\n- !S\n  x: 1.0\n";
        assert_eq!(emit(&doc), expected);
    }
}
