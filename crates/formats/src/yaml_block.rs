//! Fast events for the block layout PyYAML writes — what cflib's files are.
//!
//! The general YAML parser (saphyr-parser) reads about 10 MB/s; a session
//! of 16 base stations and tens of thousands of samples is tens of MB, and
//! reading it must not take longer than solving it. This scanner produces
//! the same events as the parser for a narrow subset of YAML, line by line:
//!
//! * block mappings with keys of letters, digits and `_`, block sequences
//!   (also PyYAML's indentless ones inside mappings, and compact `- - x` /
//!   `- key: x`), local tags `!Name`, empty `[]` / `{}`;
//! * plain scalars on one line, and single-quoted ones on one line;
//! * ASCII only, spaces for indentation, `\n` line ends.
//!
//! Anything else (comments, anchors, aliases, double quotes, flow
//! collections with content, block scalars, directives, tabs, `\r`, a
//! scalar over several lines, unexpected indentation …) makes it give up,
//! and the whole text is read again by the parser: the subset only decides
//! how fast a text is read, never what it means. A test checks that both
//! give the same events on every text the scanner accepts.

use std::borrow::Cow;

use saphyr_parser::ScalarStyle;

use crate::yaml::{resolve, Ev, Item, NodeTag};

/// The scanner gave up: read the text with the general parser.
#[derive(Debug)]
pub(crate) struct GiveUp;

/// Bytes that never occur in the subset (checked once over the whole text,
/// so that giving up late is rare).
fn outside_subset(b: u8) -> bool {
    !(b == b'\n' || (0x20..0x7f).contains(&b))
        || matches!(b, b'#' | b'"' | b'&' | b'*' | b'|' | b'>' | b'?' | b'%' | b'@' | b'`' | b'\\')
}

/// Whether the text may be in the subset (a quick look at its bytes).
pub(crate) fn may_be_block_subset(text: &str) -> bool {
    !text.is_empty() && !text.bytes().any(outside_subset)
}

#[derive(Clone, Copy)]
enum Frame {
    /// A block mapping whose keys are at this column.
    Map(usize),
    /// A block sequence whose dashes are at this column.
    Seq(usize),
}

#[derive(Clone, Copy)]
struct Line<'a> {
    /// Text after the indentation.
    content: &'a str,
    indent: usize,
    /// 1-based.
    number: usize,
}

/// The scanner: a stack of open collections and the events of the current line.
pub(crate) struct BlockScanner<'a> {
    text: &'a str,
    /// Byte offset of the next unread line.
    pos: usize,
    /// Number of the next unread line.
    line: usize,
    peeked: Option<Option<Line<'a>>>,
    stack: Vec<Frame>,
    /// Events of the line being read, in reverse order.
    pending: Vec<Item<'a>>,
    started: bool,
}

fn is_dash(s: &str) -> bool {
    s == "-" || s.starts_with("- ")
}

fn is_key_char(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_'
}

/// `key: rest` or `key:` → (key, rest); None when the line is not a key line.
fn split_key(s: &str) -> Result<Option<(&str, &str)>, GiveUp> {
    let b = s.as_bytes();
    for (i, &c) in b.iter().enumerate() {
        if c == b':' && (i + 1 == b.len() || b[i + 1] == b' ') {
            let key = &s[..i];
            if key.is_empty() || !key.bytes().all(is_key_char) {
                return Err(GiveUp);
            }
            return Ok(Some((key, &s[i + 1..])));
        }
    }
    Ok(None)
}

fn strip_spaces(s: &str) -> (&str, usize) {
    let t = s.trim_start_matches(' ');
    (t, s.len() - t.len())
}

impl<'a> BlockScanner<'a> {
    pub(crate) fn new(text: &'a str) -> Self {
        BlockScanner { text, pos: 0, line: 1, peeked: None, stack: Vec::new(), pending: Vec::new(), started: false }
    }

    /// The next non-blank line, not consumed.
    fn peek_line(&mut self) -> Result<Option<Line<'a>>, GiveUp> {
        if let Some(l) = self.peeked {
            return Ok(l);
        }
        let l = loop {
            if self.pos >= self.text.len() {
                break None;
            }
            let rest = &self.text[self.pos..];
            let end = rest.find('\n').unwrap_or(rest.len());
            let raw = &rest[..end];
            let number = self.line;
            self.pos += (end + 1).min(rest.len());
            self.line += 1;
            let (content, indent) = strip_spaces(raw);
            if content.is_empty() {
                continue;
            }
            if content.ends_with(' ') {
                return Err(GiveUp);
            }
            break Some(Line { content, indent, number });
        };
        self.peeked = Some(l);
        Ok(l)
    }

    fn consume_line(&mut self) {
        self.peeked = None;
    }

    fn emit(&mut self, ev: Ev<'a>, tag: Option<NodeTag<'a>>, line: usize) {
        self.pending.push(Item { ev, tag, line });
    }

    fn open(&mut self, frame: Frame) -> Result<(), GiveUp> {
        // Deeper input is refused by the reader; leave its message to the parser.
        if self.stack.len() >= crate::yaml::MAX_DEPTH {
            return Err(GiveUp);
        }
        self.stack.push(frame);
        Ok(())
    }

    /// The node whose text starts at column `col` of line `line` with `s`
    /// (empty: on the following lines). `parent` is the column of the dash
    /// or key it belongs to (a node on later lines must be indented
    /// further); `key` is set for the value of a key, which may also be a
    /// sequence at the key's own column. `after_key` (or after a tag on the
    /// same line): a block collection cannot start here — in YAML `a: b: c`
    /// is an error and in `!T a: 1` the tag is the key's.
    #[allow(clippy::too_many_arguments)]
    fn node(
        &mut self,
        s: &'a str,
        col: usize,
        line: usize,
        tag: Option<NodeTag<'a>>,
        parent: Option<usize>,
        key: Option<usize>,
        after_key: bool,
    ) -> Result<(), GiveUp> {
        if s.is_empty() {
            return match self.peek_line()? {
                Some(l) if parent.is_none_or(|p| l.indent > p) => {
                    self.consume_line();
                    self.node(l.content, l.indent, l.number, tag, parent, key, false)
                }
                Some(l) if key == Some(l.indent) && is_dash(l.content) => {
                    self.consume_line();
                    self.node(l.content, l.indent, l.number, tag, parent, key, false)
                }
                _ => {
                    let kind = resolve("", ScalarStyle::Plain, tag.as_ref());
                    self.emit(Ev::Scalar { text: Cow::Borrowed(""), kind }, tag, line);
                    Ok(())
                }
            };
        }
        if is_dash(s) {
            if after_key {
                return Err(GiveUp);
            }
            self.emit(Ev::SeqStart, tag, line);
            self.open(Frame::Seq(col))?;
            let (item, n) = strip_spaces(&s[1..]);
            return self.node(item, col + 1 + n, line, None, Some(col), None, false);
        }
        if let Some(t) = s.strip_prefix('!') {
            if tag.is_some() {
                return Err(GiveUp);
            }
            let name_len = t.bytes().take_while(|&b| is_key_char(b)).count();
            let (name, rest) = t.split_at(name_len);
            if name.is_empty() || !(rest.is_empty() || rest.starts_with(' ')) {
                return Err(GiveUp);
            }
            let (rest, n) = strip_spaces(rest);
            let tag = NodeTag::Local(name);
            let after_key = after_key || !rest.is_empty();
            return self.node(rest, col + 1 + name_len + n, line, Some(tag), parent, key, after_key);
        }
        if let Some((k, rest)) = split_key(s)? {
            if after_key {
                return Err(GiveUp);
            }
            self.emit(Ev::MapStart, tag, line);
            self.open(Frame::Map(col))?;
            return self.entry(k, rest, col, line);
        }
        match s {
            "[]" => {
                self.emit(Ev::SeqStart, tag, line);
                self.emit(Ev::SeqEnd, None, line);
                return Ok(());
            }
            "{}" => {
                self.emit(Ev::MapStart, tag, line);
                self.emit(Ev::MapEnd, None, line);
                return Ok(());
            }
            _ => {}
        }
        if let Some(q) = s.strip_prefix('\'') {
            // One line, ending with the closing quote; `''` is a quote.
            let inner = q.strip_suffix('\'').ok_or(GiveUp)?;
            if inner.replace("''", "").contains('\'') {
                return Err(GiveUp);
            }
            let text = if inner.contains("''") { Cow::Owned(inner.replace("''", "'")) } else { Cow::Borrowed(inner) };
            let kind = resolve(&text, ScalarStyle::SingleQuoted, tag.as_ref());
            self.emit(Ev::Scalar { text, kind }, tag, line);
            return Ok(());
        }
        let first = s.as_bytes()[0];
        if matches!(first, b'-' | b':' | b',' | b'\'' | b'!')
            && !(first == b'-' && s.len() > 1 && s.as_bytes()[1] != b' ')
            || s.bytes().any(|b| matches!(b, b'[' | b']' | b'{' | b'}'))
            || s.contains(": ")
        {
            return Err(GiveUp);
        }
        let kind = resolve(s, ScalarStyle::Plain, tag.as_ref());
        self.emit(Ev::Scalar { text: Cow::Borrowed(s), kind }, tag, line);
        Ok(())
    }

    /// A key at column `col` and the rest of its line.
    fn entry(&mut self, k: &'a str, rest: &'a str, col: usize, line: usize) -> Result<(), GiveUp> {
        let kind = resolve(k, ScalarStyle::Plain, None);
        self.emit(Ev::Scalar { text: Cow::Borrowed(k), kind }, None, line);
        let (value, n) = strip_spaces(rest);
        self.node(value, col + k.len() + 1 + n, line, None, Some(col), Some(col), true)
    }

    /// The next event; None after the root node.
    pub(crate) fn next_item(&mut self) -> Result<Option<Item<'a>>, GiveUp> {
        loop {
            if let Some(it) = self.pending.pop() {
                return Ok(Some(it));
            }
            if !self.started {
                self.started = true;
                let Some(l) = self.peek_line()? else { return Err(GiveUp) };
                if l.indent != 0 {
                    return Err(GiveUp);
                }
                self.consume_line();
                self.node(l.content, 0, l.number, None, None, None, false)?;
                self.pending.reverse();
                continue;
            }
            let next = self.peek_line()?;
            match self.stack.last().copied() {
                None => return if next.is_some() { Err(GiveUp) } else { Ok(None) },
                Some(Frame::Map(col)) => match next {
                    Some(l) if l.indent == col => {
                        self.consume_line();
                        let (k, rest) = split_key(l.content)?.ok_or(GiveUp)?;
                        self.entry(k, rest, col, l.number)?;
                    }
                    Some(l) if l.indent > col => return Err(GiveUp),
                    _ => {
                        self.stack.pop();
                        let line = next.map_or(self.line, |l| l.number);
                        self.emit(Ev::MapEnd, None, line);
                    }
                },
                Some(Frame::Seq(col)) => match next {
                    Some(l) if l.indent == col && is_dash(l.content) => {
                        self.consume_line();
                        let (item, n) = strip_spaces(&l.content[1..]);
                        self.node(item, col + 1 + n, l.number, None, Some(col), None, false)?;
                    }
                    Some(l) if l.indent > col => return Err(GiveUp),
                    _ => {
                        self.stack.pop();
                        let line = next.map_or(self.line, |l| l.number);
                        self.emit(Ev::SeqEnd, None, line);
                    }
                },
            }
            self.pending.reverse();
        }
    }
}
