//! YAML plumbing shared by the config and session formats.
//!
//! **Reading** is one pass over the events of `saphyr-parser` (a pure-Rust
//! YAML 1.2 parser) straight into our types, without a generic value tree:
//! memory stays near what is kept, and every check happens where the value
//! is — duplicate keys, integer ranges, nesting depth and alias expansion
//! are refused with the key or field and its line. Plain scalars are
//! resolved with YAML's core schema, which covers what PyYAML writes for
//! cflib (ints, Python-`repr` floats, `null`, quoted strings).
//!
//! **Writing** is a small emitter of exactly the layout PyYAML's `yaml.dump`
//! produces (block style, indentless sequences inside mappings, `- - ` for
//! nested sequences, Python `repr` floats), so that cflib reads our files
//! unchanged.

use std::borrow::Cow;
use std::collections::HashMap;
use std::rc::Rc;

use saphyr_parser::{Event, Parser, ScalarStyle, StrInput, Tag};

use crate::error::{check_input_size, FormatError};
use crate::yaml_block::{may_be_block_subset, BlockScanner};

// ---------------------------------------------------------------- reading

/// Deepest nesting of lists and mappings accepted. Our formats need 6;
/// deeper input is none of them and is refused before it costs anything.
pub(crate) const MAX_DEPTH: usize = 64;

/// Events an alias may replay, beyond the file's own size in bytes. Aliases
/// let a small file stand for an exponentially large one ("billion
/// laughs"); cflib's files use none, so the bound only has to be generous
/// for hand-written ones.
const ALIAS_EVENTS_SLACK: usize = 10_000;

/// What a scalar is, under YAML's core schema for plain scalars; quoted and
/// block scalars (and `!!str`) are strings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Kind {
    Null,
    Bool(bool),
    /// An integer (decimal, `0x`, `0o` or `0b`); read from the text where
    /// needed, so that no width is assumed here.
    Int,
    Float(f64),
    Str,
}

/// One event of a node.
#[derive(Clone, Debug)]
pub(crate) enum Ev<'a> {
    Scalar { text: Cow<'a, str>, kind: Kind },
    SeqStart,
    SeqEnd,
    MapStart,
    MapEnd,
}

/// A node's tag: a local `!name` as written (the block scanner), or as the
/// parser gives it.
#[derive(Clone, Debug)]
pub(crate) enum NodeTag<'a> {
    Local(&'a str),
    Parsed(Cow<'a, Tag>),
}

impl NodeTag<'_> {
    fn is_local(&self, name: &str) -> bool {
        match self {
            NodeTag::Local(n) => *n == name,
            NodeTag::Parsed(t) => t.handle == "!" && t.suffix == name,
        }
    }
    /// Without the leading `!` of a local tag.
    fn name(&self) -> String {
        match self {
            NodeTag::Local(n) => n.to_string(),
            NodeTag::Parsed(t) if t.handle == "!" => t.suffix.clone(),
            NodeTag::Parsed(t) => format!("{}{}", t.handle, t.suffix),
        }
    }
    fn is_core_str(&self) -> bool {
        matches!(self, NodeTag::Parsed(t) if t.is_yaml_core_schema() && t.suffix == "str")
    }
}

/// An event with its tag and where it starts.
#[derive(Clone, Debug)]
pub(crate) struct Item<'a> {
    pub ev: Ev<'a>,
    pub tag: Option<NodeTag<'a>>,
    /// 1-based line.
    pub line: usize,
}

impl Item<'_> {
    pub(crate) fn is_null(&self) -> bool {
        matches!(self.ev, Ev::Scalar { kind: Kind::Null, .. })
    }
    pub(crate) fn is_map(&self) -> bool {
        matches!(self.ev, Ev::MapStart)
    }
    /// The text of a string scalar.
    pub(crate) fn as_str(&self) -> Option<&str> {
        match &self.ev {
            Ev::Scalar { text, kind: Kind::Str } => Some(text),
            _ => None,
        }
    }
    /// The tag, without the leading `!` of a local tag.
    pub(crate) fn tag_name(&self) -> Option<String> {
        self.tag.as_ref().map(NodeTag::name)
    }
    /// Whether the node has no tag or exactly the local tag `!name`.
    pub(crate) fn tag_is_absent_or(&self, name: &str) -> bool {
        self.tag.as_ref().is_none_or(|t| t.is_local(name))
    }
}

/// Errors after which the event stream cannot be read on: the parser's own,
/// and refusals of the input as a whole.
pub(crate) fn is_fatal(e: &FormatError) -> bool {
    matches!(e, FormatError::YamlSyntax { .. } | FormatError::DuplicateKey { .. } | FormatError::TooLarge { .. })
}

struct Recording<'a> {
    id: usize,
    /// Depth before the anchored node started: it is complete when the
    /// depth is back there.
    depth: usize,
    items: Vec<Item<'a>>,
}

/// Where events come from.
enum Source<'a> {
    /// The block layout PyYAML writes (crate::yaml_block), fast.
    Block(BlockScanner<'a>),
    /// Any YAML.
    Parser(Box<Parser<'a, StrInput<'a>>>),
}

/// Pull reader over the events of one YAML document, with aliases expanded.
pub(crate) struct Reader<'a> {
    source: Source<'a>,
    /// The block scanner gave up: the text must be read with the parser.
    gave_up: bool,
    /// Events of every anchored node seen, for its aliases.
    anchors: HashMap<usize, Rc<[Item<'a>]>>,
    /// Anchored nodes being read.
    recording: Vec<Recording<'a>>,
    /// Aliases being replayed: events and the next index.
    replay: Vec<(Rc<[Item<'a>]>, usize)>,
    replayed: usize,
    replay_limit: usize,
    depth: usize,
    documents: usize,
    root_started: bool,
}

fn syntax(line: usize, message: String) -> FormatError {
    FormatError::YamlSyntax { line: Some(line), column: None, message }
}

impl<'a> Reader<'a> {
    /// A reader of `text`'s events: from the block scanner (`block`, for
    /// texts that [`may_be_block_subset`] passes) or from the parser.
    pub(crate) fn new(text: &'a str, block: bool) -> Self {
        Reader {
            source: if block {
                Source::Block(BlockScanner::new(text))
            } else {
                Source::Parser(Box::new(Parser::new_from_str(text)))
            },
            gave_up: false,
            anchors: HashMap::new(),
            recording: Vec::new(),
            replay: Vec::new(),
            replayed: 0,
            replay_limit: text.len().saturating_add(ALIAS_EVENTS_SLACK),
            depth: 0,
            documents: 0,
            root_started: false,
        }
    }

    /// The next node event with its anchor id (0: none), or None at the end
    /// of the stream.
    fn pull(&mut self) -> Result<Option<(Item<'a>, usize)>, FormatError> {
        loop {
            if let Some((items, i)) = self.replay.last_mut() {
                if let Some(it) = items.get(*i) {
                    *i += 1;
                    self.replayed += 1;
                    if self.replayed > self.replay_limit {
                        return Err(FormatError::TooLarge {
                            what: "the YAML aliases' expansion",
                            found: self.replayed as u64,
                            limit: self.replay_limit as u64,
                            unit: "events",
                            why: "aliases may repeat at most as many events as the file has bytes (plus 10 000); \
                                  cflib writes none",
                        });
                    }
                    return Ok(Some((it.clone(), 0)));
                }
                self.replay.pop();
                continue;
            }
            let parser = match &mut self.source {
                Source::Parser(p) => p,
                Source::Block(b) => {
                    return match b.next_item() {
                        Ok(it) => Ok(it.map(|it| (it, 0))),
                        Err(_) => {
                            self.gave_up = true;
                            Err(syntax(0, "outside the block layout (read again with the YAML parser)".into()))
                        }
                    }
                }
            };
            let Some(next) = parser.next_event() else { return Ok(None) };
            let (ev, span) = next.map_err(|e| {
                let m = e.marker();
                let info = match e.info() {
                    // The scanner's own bound on flow nesting, met before ours.
                    "recursion limit exceeded" => format!("nesting deeper than {MAX_DEPTH} levels"),
                    info => info.to_string(),
                };
                FormatError::YamlSyntax {
                    line: Some(m.line()),
                    column: Some(m.col() + 1),
                    message: format!("{info} (column {})", m.col() + 1),
                }
            })?;
            let line = span.start.line();
            let (ev, anchor, tag) = match ev {
                Event::Nothing | Event::StreamStart | Event::DocumentEnd => continue,
                Event::StreamEnd => return Ok(None),
                Event::DocumentStart(_) => {
                    self.documents += 1;
                    if self.documents > 1 {
                        return Err(syntax(line, "a second YAML document; these files hold exactly one".into()));
                    }
                    continue;
                }
                Event::Alias(id) => {
                    let Some(items) = self.anchors.get(&id) else {
                        return Err(syntax(
                            line,
                            "an alias to a node that is not complete yet (recursive alias)".into(),
                        ));
                    };
                    self.replay.push((Rc::clone(items), 0));
                    continue;
                }
                Event::Scalar(text, style, anchor, tag) => {
                    let tag = tag.map(NodeTag::Parsed);
                    let kind = resolve(&text, style, tag.as_ref());
                    (Ev::Scalar { text, kind }, anchor, tag)
                }
                Event::SequenceStart(anchor, tag) => (Ev::SeqStart, anchor, tag.map(NodeTag::Parsed)),
                Event::SequenceEnd => (Ev::SeqEnd, 0, None),
                Event::MappingStart(anchor, tag) => (Ev::MapStart, anchor, tag.map(NodeTag::Parsed)),
                Event::MappingEnd => (Ev::MapEnd, 0, None),
            };
            return Ok(Some((Item { ev, tag, line }, anchor)));
        }
    }

    /// The next event of the document. An empty document reads as `null`.
    pub(crate) fn next(&mut self) -> Result<Item<'a>, FormatError> {
        let Some((item, anchor)) = self.pull()? else {
            if !self.root_started {
                self.root_started = true;
                return Ok(Item { ev: Ev::Scalar { text: Cow::Borrowed(""), kind: Kind::Null }, tag: None, line: 1 });
            }
            return Err(FormatError::YamlSyntax {
                line: None,
                column: None,
                message: "unexpected end of the YAML document".into(),
            });
        };
        self.root_started = true;
        if anchor != 0 {
            self.recording.push(Recording { id: anchor, depth: self.depth, items: Vec::new() });
        }
        match item.ev {
            Ev::SeqStart | Ev::MapStart => {
                self.depth += 1;
                if self.depth > MAX_DEPTH {
                    return Err(syntax(item.line, format!("nesting deeper than {MAX_DEPTH} levels")));
                }
            }
            Ev::SeqEnd | Ev::MapEnd => self.depth = self.depth.saturating_sub(1),
            Ev::Scalar { .. } => {}
        }
        if !self.recording.is_empty() {
            for r in &mut self.recording {
                r.items.push(item.clone());
            }
            while self.recording.last().is_some_and(|r| r.depth == self.depth) {
                if let Some(r) = self.recording.pop() {
                    self.anchors.insert(r.id, r.items.into());
                }
            }
        }
        Ok(item)
    }

    /// After a start event: skip to its end; the number of direct children.
    /// Mappings inside are still checked for duplicate keys (a skipped
    /// value is no excuse for an ambiguous file).
    pub(crate) fn skip_rest(&mut self, map: bool) -> Result<usize, FormatError> {
        let stop = self.depth - 1;
        let mut children = 0;
        // Per open collection (the skipped one first): the keys of a mapping
        // and whether a key comes next.
        let mut open: Vec<Option<(Keys<'a>, bool)>> = vec![map.then(|| (Keys::default(), true))];
        loop {
            let before = self.depth;
            let it = self.next()?;
            if self.depth == stop {
                return Ok(children);
            }
            if before == stop + 1 && !matches!(it.ev, Ev::SeqEnd | Ev::MapEnd) {
                children += 1;
            }
            if let Some(Some((keys, key_next))) = open.last_mut() {
                if !matches!(it.ev, Ev::MapEnd) {
                    if *key_next {
                        if let Some(id) = key_id(&it) {
                            if let Some(first) = keys.insert(id, it.line) {
                                return Err(FormatError::DuplicateKey {
                                    key: key_name(&it),
                                    field: "(a value not otherwise read)".into(),
                                    line: Some(it.line),
                                    first_line: Some(first),
                                });
                            }
                        }
                    }
                    *key_next = !*key_next;
                }
            }
            match it.ev {
                Ev::MapStart => open.push(Some((Keys::default(), true))),
                Ev::SeqStart => open.push(None),
                Ev::MapEnd | Ev::SeqEnd => {
                    open.pop();
                }
                Ev::Scalar { .. } => {}
            }
        }
    }

    /// Skip the rest of the node that `item` starts.
    pub(crate) fn skip(&mut self, item: &Item<'a>) -> Result<(), FormatError> {
        if matches!(item.ev, Ev::SeqStart | Ev::MapStart) {
            self.skip_rest(item.is_map())?;
        }
        Ok(())
    }

    /// Read on until the depth is back to `depth` (after an error inside a node).
    pub(crate) fn skip_to_depth(&mut self, depth: usize) -> Result<(), FormatError> {
        while self.depth > depth {
            self.next()?;
        }
        Ok(())
    }

    /// Short rendering of the node `item` starts, for messages (reads the rest of it).
    pub(crate) fn describe(&mut self, item: Item<'a>) -> Result<String, FormatError> {
        Ok(match item.ev {
            Ev::Scalar { text, kind } => describe_scalar(&text, kind),
            Ev::SeqStart => format!("a list of {} items", self.skip_rest(false)?),
            Ev::MapStart => format!("a mapping with {} keys", self.skip_rest(true)? / 2),
            Ev::SeqEnd | Ev::MapEnd => "nothing".into(),
        })
    }

    /// Read one value with `f` (given its first event); a field error in it
    /// is returned as the inner error after skipping the rest of the value,
    /// so that the caller can read on and report errors in a fixed order.
    pub(crate) fn value<T>(
        &mut self,
        f: impl FnOnce(&mut Self, Item<'a>) -> Result<T, FormatError>,
    ) -> Result<Result<T, FormatError>, FormatError> {
        let depth = self.depth;
        let item = self.next()?;
        match f(self, item) {
            Ok(v) => Ok(Ok(v)),
            Err(e) if is_fatal(&e) => Err(e),
            Err(e) => {
                self.skip_to_depth(depth)?;
                Ok(Err(e))
            }
        }
    }

    /// The next key of the mapping being read, None at its end. Keys must be
    /// scalars, each at most once (`field` names the mapping in messages).
    pub(crate) fn key(
        &mut self,
        keys: &mut Keys<'a>,
        field: &dyn Fn() -> String,
    ) -> Result<Option<Item<'a>>, FormatError> {
        let it = self.next()?;
        let text = match &it.ev {
            Ev::MapEnd => return Ok(None),
            Ev::Scalar { text, .. } => text.clone(),
            _ => {
                let line = it.line;
                let found = self.describe(it)?;
                return Err(FormatError::InvalidField {
                    field: field(),
                    expected: "plain keys (a number or a name)",
                    found: format!("{found} as a key"),
                    line: Some(line),
                });
            }
        };
        let id = key_id(&it).unwrap_or(KeyId::Null);
        if let Some(first) = keys.insert(id, it.line) {
            return Err(FormatError::DuplicateKey {
                key: text.into_owned(),
                field: field(),
                line: Some(it.line),
                first_line: Some(first),
            });
        }
        Ok(Some(it))
    }

    /// A list of exactly `N` elements read by `elem` (given each element's
    /// first event and index). As a reader of the whole value would: a list
    /// of another length is reported before a bad element.
    pub(crate) fn list_n<T: Copy + Default, const N: usize>(
        &mut self,
        first: Item<'a>,
        field: &dyn Fn() -> String,
        expected: &'static str,
        mut elem: impl FnMut(&mut Self, Item<'a>, usize) -> Result<T, FormatError>,
    ) -> Result<[T; N], FormatError> {
        if !matches!(first.ev, Ev::SeqStart) {
            return Err(FormatError::invalid(field(), "a list", self.describe(first)?));
        }
        let inner = self.depth;
        let mut out = [T::default(); N];
        let mut n = 0;
        let mut first_err = None;
        loop {
            let it = self.next()?;
            if matches!(it.ev, Ev::SeqEnd) {
                break;
            }
            if n < N && first_err.is_none() {
                match elem(self, it, n) {
                    Ok(v) => out[n] = v,
                    Err(e) if is_fatal(&e) => return Err(e),
                    Err(e) => {
                        first_err = Some(e);
                        self.skip_to_depth(inner)?;
                    }
                }
            } else {
                self.skip(&it)?;
            }
            n += 1;
        }
        if n != N {
            return Err(FormatError::invalid(field(), expected, format!("a list of {n} items")));
        }
        first_err.map_or(Ok(out), Err)
    }

    /// A finite number (integers accepted where floats are expected).
    pub(crate) fn number(&mut self, it: Item<'a>, field: &dyn Fn() -> String) -> Result<f64, FormatError> {
        if let Ev::Scalar { text, kind } = &it.ev {
            match kind {
                Kind::Float(x) if x.is_finite() => return Ok(*x),
                Kind::Float(_) => {
                    return Err(FormatError::invalid(field(), "a finite number", format!("number {text}")))
                }
                Kind::Int => {
                    if let Some(x) = int_as_f64(text) {
                        return Ok(x);
                    }
                }
                _ => {}
            }
        }
        Err(FormatError::invalid(field(), "a number", self.describe(it)?))
    }

    /// A non-negative integer that fits 64 bits.
    pub(crate) fn uint(&mut self, it: Item<'a>, field: &dyn Fn() -> String) -> Result<u64, FormatError> {
        if let Ev::Scalar { text, kind: Kind::Int | Kind::Float(_) } = &it.ev {
            return parse_int(text)
                .and_then(|i| u64::try_from(i).ok())
                .ok_or_else(|| FormatError::invalid(field(), "a non-negative integer", format!("number {text}")));
        }
        Err(FormatError::invalid(field(), "a non-negative integer", self.describe(it)?))
    }

    /// The block scanner gave up: the text must be read again with the parser.
    pub(crate) fn gave_up(&self) -> bool {
        self.gave_up
    }

    /// Collections open around the next event.
    pub(crate) fn depth(&self) -> usize {
        self.depth
    }

    /// The end of a document whose root node was read to `out`: unless
    /// `out` is a fatal error, the rest is read (a syntax error in it
    /// outranks a field error in `out`).
    pub(crate) fn end<T>(&mut self, out: Result<T, FormatError>) -> Result<T, FormatError> {
        if matches!(&out, Err(e) if is_fatal(e)) {
            return out;
        }
        self.skip_to_depth(0)?;
        self.finish()?;
        out
    }

    /// Read the rest of the document after its root node.
    fn finish(&mut self) -> Result<(), FormatError> {
        match self.pull()? {
            // Only a second document can bring more nodes, and `pull` refuses it.
            Some((it, _)) => Err(syntax(it.line, "content after the end of the YAML document".into())),
            None => Ok(()),
        }
    }
}

/// A scalar key by its value (None for a collection).
fn key_id<'a>(it: &Item<'a>) -> Option<KeyId<'a>> {
    let Ev::Scalar { text, kind } = &it.ev else { return None };
    Some(match kind {
        Kind::Null => KeyId::Null,
        Kind::Bool(b) => KeyId::Bool(*b),
        Kind::Int => parse_int(text).map_or(KeyId::Text(text.clone()), KeyId::Int),
        Kind::Float(x) => KeyId::Float(x.to_bits()),
        Kind::Str => KeyId::Text(text.clone()),
    })
}

/// Keys seen in one mapping (first line of each), for duplicates.
#[derive(Default)]
pub(crate) struct Keys<'a> {
    /// Linear search while small (the usual case: a handful of keys)…
    few: Vec<(KeyId<'a>, usize)>,
    /// …and a hash map beyond, so that a hostile mapping stays linear.
    many: Option<HashMap<KeyId<'a>, usize>>,
}

/// A key by its value: `0` and `00`, or `1.0` and `1.00`, are the same key.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) enum KeyId<'a> {
    Null,
    Bool(bool),
    Int(i128),
    Float(u64),
    Text(Cow<'a, str>),
}

impl<'a> Keys<'a> {
    /// Record a key; the line of its first occurrence if it was seen before.
    fn insert(&mut self, id: KeyId<'a>, line: usize) -> Option<usize> {
        const FEW: usize = 32;
        if let Some(m) = &mut self.many {
            if let Some(&first) = m.get(&id) {
                return Some(first);
            }
            m.insert(id, line);
            return None;
        }
        if let Some((_, first)) = self.few.iter().find(|(k, _)| *k == id) {
            return Some(*first);
        }
        self.few.push((id, line));
        if self.few.len() > FEW {
            self.many = Some(self.few.drain(..).collect());
        }
        None
    }
}

/// Read a YAML document: `f` reads the root node from its first event. A
/// syntax error anywhere in the text outranks a field error, as it would
/// with a reader of the whole text. Texts in PyYAML's block layout are read
/// by the fast scanner; if it gives up (at any point), `f` runs again on
/// the parser's events.
pub(crate) fn read<'a, T>(
    text: &'a str,
    mut f: impl FnMut(&mut Reader<'a>, Item<'a>) -> Result<T, FormatError>,
) -> Result<T, FormatError> {
    check_input_size(text.len())?;
    if may_be_block_subset(text) {
        let mut r = Reader::new(text, true);
        let out = run(&mut r, &mut f);
        if !r.gave_up {
            return out;
        }
    }
    run(&mut Reader::new(text, false), &mut f)
}

fn run<'a, T>(
    r: &mut Reader<'a>,
    f: &mut impl FnMut(&mut Reader<'a>, Item<'a>) -> Result<T, FormatError>,
) -> Result<T, FormatError> {
    let root = r.next()?;
    let out = f(r, root);
    r.end(out)
}

/// Core-schema resolution of a scalar.
pub(crate) fn resolve(text: &str, style: ScalarStyle, tag: Option<&NodeTag<'_>>) -> Kind {
    if style != ScalarStyle::Plain || tag.is_some_and(NodeTag::is_core_str) {
        return Kind::Str;
    }
    match text.as_bytes().first() {
        None => Kind::Null,
        Some(b'0'..=b'9' | b'-' | b'+' | b'.') => number_kind(text),
        _ => match text {
            "~" | "null" | "Null" | "NULL" => Kind::Null,
            "true" | "True" | "TRUE" => Kind::Bool(true),
            "false" | "False" | "FALSE" => Kind::Bool(false),
            _ => Kind::Str,
        },
    }
}

fn number_kind(t: &str) -> Kind {
    let (neg, u) = match t.as_bytes()[0] {
        b'-' => (true, &t[1..]),
        b'+' => (false, &t[1..]),
        _ => (false, t),
    };
    if is_digits(u) {
        // `017` is 15 to PyYAML (YAML 1.1 octal) and 17 under YAML 1.2: not
        // guessed, it stays a string (as serde_yaml read it before).
        return if u.len() > 1 && u.starts_with('0') { Kind::Str } else { Kind::Int };
    }
    if radix_digits(u).is_some() {
        return Kind::Int;
    }
    match u {
        ".inf" | ".Inf" | ".INF" => return Kind::Float(if neg { f64::NEG_INFINITY } else { f64::INFINITY }),
        ".nan" | ".NaN" | ".NAN" if u.len() == t.len() => return Kind::Float(f64::NAN),
        _ => {}
    }
    if is_float_syntax(u) {
        if let Ok(x) = t.parse::<f64>() {
            return Kind::Float(x);
        }
    }
    Kind::Str
}

fn is_digits(s: &str) -> bool {
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit())
}

/// `0x…`, `0o…`, `0b…`: the digits and their radix.
fn radix_digits(u: &str) -> Option<(&str, u32)> {
    let radix = match u.get(..2)? {
        "0x" => 16,
        "0o" => 8,
        "0b" => 2,
        _ => return None,
    };
    let d = &u[2..];
    (!d.is_empty() && d.chars().all(|c| c.is_digit(radix))).then_some((d, radix))
}

/// `(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?` (core schema, sign removed).
fn is_float_syntax(u: &str) -> bool {
    let b = u.as_bytes();
    let mut i = 0;
    let int_digits = b.iter().take_while(|c| c.is_ascii_digit()).count();
    i += int_digits;
    let mut frac_digits = 0;
    if b.get(i) == Some(&b'.') {
        i += 1;
        frac_digits = b[i..].iter().take_while(|c| c.is_ascii_digit()).count();
        i += frac_digits;
    }
    if int_digits + frac_digits == 0 {
        return false;
    }
    if matches!(b.get(i), Some(b'e' | b'E')) {
        i += 1;
        if matches!(b.get(i), Some(b'-' | b'+')) {
            i += 1;
        }
        let e = b[i..].iter().take_while(|c| c.is_ascii_digit()).count();
        if e == 0 {
            return false;
        }
        i += e;
    }
    i == b.len()
}

/// The value of an integer scalar, if it fits 128 bits (every width this
/// crate reads is checked against it, on every target).
pub(crate) fn parse_int(t: &str) -> Option<i128> {
    let (neg, u) = match t.as_bytes().first()? {
        b'-' => (true, &t[1..]),
        b'+' => (false, &t[1..]),
        _ => (false, t),
    };
    let (digits, radix) = radix_digits(u).unwrap_or((u, 10));
    if !digits.bytes().all(|b| b.is_ascii_alphanumeric()) {
        return None;
    }
    let v = i128::from_str_radix(digits, radix).ok()?;
    Some(if neg { -v } else { v })
}

/// An integer scalar as a float (decimal ones correctly rounded at any size).
fn int_as_f64(t: &str) -> Option<f64> {
    match radix_digits(t.trim_start_matches(['-', '+'])) {
        None => t.parse::<f64>().ok(),
        Some(_) => parse_int(t).map(|i| i as f64),
    }
}

fn describe_scalar(text: &str, kind: Kind) -> String {
    match kind {
        Kind::Null => "null".into(),
        Kind::Bool(b) => format!("boolean {b}"),
        Kind::Int | Kind::Float(_) => format!("number {text}"),
        Kind::Str => {
            let mut s: String = text.chars().take(40).collect();
            if s.len() >= 40 {
                s.push('…');
            }
            format!("string {s:?}")
        }
    }
}

/// A base-station id key: an integer 0..=15, compared as an integer of its
/// full width (never narrowed first).
pub(crate) fn bs_id(key: &Item<'_>, field: &dyn Fn() -> String) -> Result<lhgeo_geometry::BsId, FormatError> {
    const EXPECTED: &str = "a base-station id (integer 0..=15)";
    match &key.ev {
        Ev::Scalar { text, kind } => match (kind, parse_int(text)) {
            (Kind::Int, Some(id)) if (0..lhgeo_geometry::MAX_BASE_STATIONS as i128).contains(&id) => Ok(id as u8),
            (Kind::Int | Kind::Float(_), _) => Err(FormatError::InvalidField {
                field: field(),
                expected: EXPECTED,
                found: format!("number {text}"),
                line: Some(key.line),
            }),
            (k, _) => Err(FormatError::InvalidField {
                field: field(),
                expected: EXPECTED,
                found: describe_scalar(text, *k),
                line: Some(key.line),
            }),
        },
        _ => Err(FormatError::invalid(field(), EXPECTED, "a list or mapping")),
    }
}

/// Rendering of a mapping key for field paths.
pub(crate) fn key_name(k: &Item<'_>) -> String {
    match &k.ev {
        Ev::Scalar { text, .. } => text.to_string(),
        _ => "?".into(),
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

    /// Every event of a text from one source (None: the block scanner gave up;
    /// Some(Err): the parser found an error).
    fn events(text: &str, block: bool) -> Option<Result<Vec<String>, String>> {
        if block && !may_be_block_subset(text) {
            return None;
        }
        let mut r = Reader::new(text, block);
        let mut out = Vec::new();
        loop {
            match r.pull() {
                Ok(Some((it, _))) => {
                    let tag = it.tag_name().unwrap_or_default();
                    out.push(match it.ev {
                        Ev::Scalar { text, kind } => format!("scalar {text:?} {kind:?} !{tag} line {}", it.line),
                        ev => format!("{ev:?} !{tag}"),
                    });
                }
                Ok(None) => return Some(Ok(out)),
                Err(_) if r.gave_up => return None,
                Err(e) => return Some(Err(e.to_string())),
            }
        }
    }

    /// The block scanner, where it does not give up, sees what the parser sees.
    pub(crate) fn assert_same_events(text: &str) -> bool {
        let Some(block) = events(text, true) else { return false };
        let parser = events(text, false).unwrap();
        assert_eq!(block, parser, "{text}");
        true
    }

    const FIXTURES: [&str; 3] = [
        include_str!("../tests/fixtures/cflib_example_config.yaml"),
        include_str!("../tests/fixtures/cflib_test_system_config.yaml"),
        include_str!("../tests/fixtures/cflib_session.yaml"),
    ];

    #[test]
    fn block_scanner_reads_cflib_files_as_the_parser() {
        for f in FIXTURES {
            assert!(assert_same_events(f), "the block scanner gave up on a file in PyYAML's layout:\n{f}");
        }
        for text in
            ["a: 1\n", "- 1\n- - 2\n  - 3\n", "k:\n- x\nj: 'it''s'\n", "a:\n  b:\n  c: []\nd: {}\n", "x: !T\n  y: 1\n"]
        {
            assert!(assert_same_events(text), "{text}");
        }
        // What this crate writes, with non-finite numbers and an empty origin.
        let v = |x: f64| lhgeo_geometry::BsVectors([lhgeo_geometry::Lh1Angles { horizontal: x, vertical: -x }; 4]);
        let sample = |role, x| lhgeo_geometry::Sample::new(role, [(0, v(x)), (15, v(-x))].into(), None);
        use lhgeo_geometry::SampleRole::*;
        for origin in [true, false] {
            let mut samples = vec![sample(XAxis, f64::NAN), sample(Space, f64::INFINITY), sample(Space, 1e-300)];
            if origin {
                samples.insert(0, sample(Origin, -0.0));
            }
            let text =
                crate::write_session_yaml(&lhgeo_geometry::Session { deck: Default::default(), samples }).unwrap();
            assert!(assert_same_events(&text), "{text}");
        }
        // Look-alikes that are errors or mean something else in YAML: the
        // scanner gives up or agrees (the parser has the last word).
        for text in [
            "a: b: c\n",
            "a: !T b: c\n",
            "!T a: 1\n",
            "- !T a: 1\n",
            "a: !T - b\n",
            "a: - b\n",
            "- - a: b\n    c: d\n",
            "a:\n  b\n",
            "k: v\n  w\n",
            "a: 'x'\nb: ''\nc: 'it''s'\n",
            "a:\n- 1\n  - 2\n",
            "- a\nb: 1\n",
            "a: 1\n b: 2\n",
            "a:\n  - 1\n  b: 2\n",
            "0: x\n00: y\n",
            "a: -\n",
            "- -\n",
            "a: x:y\n",
        ] {
            assert_same_events(text);
        }
        for text in ["a: 1 # c\n", "a: &x 1\nb: *x\n", "a: \"q\"\n", "a: [1, 2]\n", "a:\n  b\n  c\n", "a:\r\n", ""] {
            assert!(!assert_same_events(text), "should give up: {text:?}");
        }
    }

    /// Lines deleted, duplicated, re-indented or with a character put in:
    /// wherever the block scanner reads on, it agrees with the parser (and
    /// it does read on for a good share of them, else this tests nothing).
    #[test]
    fn block_scanner_agrees_with_the_parser_on_mutations() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut rand = move |n: usize| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % n as u64) as usize
        };
        let chars = b" -:!'0a.[]{}\n";
        let (mut tried, mut read) = (0, 0);
        for round in 0..1500 {
            let mut lines: Vec<String> = FIXTURES[round % 3].lines().map(String::from).collect();
            for _ in 0..1 + rand(4) {
                let i = rand(lines.len());
                match rand(5) {
                    0 => {
                        lines.remove(i);
                    }
                    1 => lines.insert(i, lines[i].clone()),
                    2 => lines[i].insert(0, ' '),
                    3 => {
                        let at = rand(lines[i].len() + 1);
                        lines[i].insert(at, chars[rand(chars.len())] as char);
                    }
                    _ => {
                        if lines[i].starts_with(' ') {
                            lines[i].remove(0);
                        }
                    }
                }
                if lines.is_empty() {
                    break;
                }
            }
            let text = lines.join("\n") + "\n";
            tried += 1;
            read += usize::from(assert_same_events(&text));
        }
        assert!(read * 5 > tried, "the block scanner read only {read} of {tried} mutated files");
    }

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
            let text = format!("- {}\n", float(x));
            let got = read(&text, |r, list| {
                r.list_n::<f64, 1>(list, &|| "x".into(), "1", |r, v, _| r.number(v, &|| "x".into()))
            })
            .unwrap()[0];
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
