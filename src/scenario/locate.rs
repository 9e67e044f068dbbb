//! Where a value is in a scenario file's text.
//!
//! ron reports positions for its own errors, but the deserialised values
//! carry none, so the checks that come after deserialising (unknown task,
//! delay out of range, empty grid, ...) could not say where the problem is.
//! This module reads the same text once more into a tree of spans (every
//! struct field, list element and tuple element with the byte range of its
//! value) and answers two questions: where is the value at a path such as
//! `delays[2].max`, and which path is at a given position (the context that
//! ron's own errors lack).
//!
//! The reader is tolerant: it never fails and never panics, whatever the
//! text. On text that ron accepted it finds every value; on broken text it
//! finds what it can, and the callers treat every answer as optional.

use std::fmt;

/// One step of a path into the file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Seg {
    /// A named field of a struct (or struct variant).
    Field(String),
    /// An element of a list, or of a tuple (or tuple variant: the `5` of
    /// `Constant(5)` is element 0 of `Constant(...)`).
    Index(usize),
}

/// A path from the top-level value, e.g. `train.env_steps` or `delays[1]`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Path(pub Vec<Seg>);

impl Path {
    pub fn root() -> Self {
        Path(Vec::new())
    }

    pub fn field(&self, name: &str) -> Self {
        let mut segs = self.0.clone();
        segs.push(Seg::Field(name.to_string()));
        Path(segs)
    }

    pub fn index(&self, i: usize) -> Self {
        let mut segs = self.0.clone();
        segs.push(Seg::Index(i));
        Path(segs)
    }

    pub fn is_root(&self) -> bool {
        self.0.is_empty()
    }

    /// The last field name on the path (`delays` for `delays[3][0]`).
    pub fn last_field(&self) -> Option<&str> {
        self.0.iter().rev().find_map(|s| match s {
            Seg::Field(name) => Some(name.as_str()),
            Seg::Index(_) => None,
        })
    }
}

impl fmt::Display for Path {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, seg) in self.0.iter().enumerate() {
            match seg {
                Seg::Field(name) if i == 0 => write!(f, "{name}")?,
                Seg::Field(name) => write!(f, ".{name}")?,
                Seg::Index(k) => write!(f, "[{k}]")?,
            }
        }
        Ok(())
    }
}

/// A value in the text: its byte range and what is inside.
#[derive(Clone, Debug)]
pub struct Node {
    pub start: usize,
    pub end: usize,
    body: Body,
}

#[derive(Clone, Debug)]
enum Body {
    /// A number, string, identifier, unit `()`, ... : nothing inside.
    Atom,
    /// `[a, b]`, `(a, b)`, `Name(a, b)`: elements by index.
    Items(Vec<Node>),
    /// `(x: a)`, `Name(x: a)`: fields by name.
    Fields(Vec<(String, Node)>),
    /// `{k: v}`: the values by index (maps are not used by scenarios).
    Map(Vec<Node>),
}

/// Nesting beyond this is read as flat text (ron itself stops at 128).
const MAX_DEPTH: usize = 256;

impl Node {
    /// Reads the text's top-level value (after `#![enable(...)]`
    /// attributes, whitespace and comments).
    pub fn parse(text: &str) -> Node {
        let mut reader = Reader {
            src: text.as_bytes(),
            at: 0,
        };
        reader.skip_trivia();
        while reader.peek() == Some(b'#') {
            reader.skip_attribute();
            reader.skip_trivia();
        }
        reader.value(0)
    }

    /// The node at `path`, if the text has it.
    pub fn find(&self, path: &Path) -> Option<&Node> {
        let mut node = self;
        for seg in &path.0 {
            node = match (seg, &node.body) {
                (Seg::Field(name), Body::Fields(fields)) => {
                    fields.iter().rev().find(|(n, _)| n == name).map(|(_, v)| v)?
                }
                (Seg::Index(i), Body::Items(items) | Body::Map(items)) => items.get(*i)?,
                _ => return None,
            };
        }
        Some(node)
    }

    /// The deepest path whose value contains byte `offset`.
    pub fn path_at(&self, offset: usize) -> Path {
        let mut path = Path::root();
        let mut node = self;
        loop {
            let inner = match &node.body {
                Body::Atom => None,
                Body::Items(items) | Body::Map(items) => items
                    .iter()
                    .enumerate()
                    .find(|(_, n)| n.contains(offset))
                    .map(|(i, n)| (Seg::Index(i), n)),
                Body::Fields(fields) => fields
                    .iter()
                    .find(|(_, n)| n.contains(offset))
                    .map(|(name, n)| (Seg::Field(name.clone()), n)),
            };
            match inner {
                Some((seg, next)) => {
                    path.0.push(seg);
                    node = next;
                }
                None => return path,
            }
        }
    }

    fn contains(&self, offset: usize) -> bool {
        self.start <= offset && offset < self.end.max(self.start + 1)
    }
}

struct Reader<'a> {
    src: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn peek(&self) -> Option<u8> {
        self.src.get(self.at).copied()
    }

    fn peek_at(&self, ahead: usize) -> Option<u8> {
        self.src.get(self.at + ahead).copied()
    }

    fn bump(&mut self) {
        self.at = (self.at + 1).min(self.src.len());
    }

    /// Skips whitespace, `//` line comments and (nested) `/* */` comments.
    fn skip_trivia(&mut self) {
        loop {
            match (self.peek(), self.peek_at(1)) {
                (Some(c), _) if c.is_ascii_whitespace() => self.bump(),
                (Some(b'/'), Some(b'/')) => {
                    while let Some(c) = self.peek() {
                        if c == b'\n' {
                            break;
                        }
                        self.bump();
                    }
                }
                (Some(b'/'), Some(b'*')) => {
                    self.at += 2;
                    let mut depth = 1usize;
                    while depth > 0 {
                        match (self.peek(), self.peek_at(1)) {
                            (None, _) => return,
                            (Some(b'*'), Some(b'/')) => {
                                self.at += 2;
                                depth -= 1;
                            }
                            (Some(b'/'), Some(b'*')) => {
                                self.at += 2;
                                depth += 1;
                            }
                            _ => self.bump(),
                        }
                    }
                }
                _ => return,
            }
        }
    }

    /// `#![enable(...)]`: up to the matching `]`.
    fn skip_attribute(&mut self) {
        let mut depth = 0usize;
        while let Some(c) = self.peek() {
            self.bump();
            match c {
                b'[' => depth += 1,
                b']' => {
                    depth = depth.saturating_sub(1);
                    if depth == 0 {
                        return;
                    }
                }
                _ => {}
            }
        }
    }

    fn is_ident_byte(c: u8) -> bool {
        c.is_ascii_alphanumeric() || c == b'_' || c >= 0x80
    }

    /// An identifier (or raw identifier `r#name`); returns its text.
    fn ident(&mut self) -> String {
        let start = self.at;
        if self.peek() == Some(b'r') && self.peek_at(1) == Some(b'#') {
            self.at += 2;
        }
        while self.peek().is_some_and(Self::is_ident_byte) {
            self.bump();
        }
        let text = String::from_utf8_lossy(&self.src[start..self.at]).into_owned();
        text.strip_prefix("r#").map(str::to_string).unwrap_or(text)
    }

    /// A string: `"..."` with escapes, or raw `r#"..."#`; the reader is at
    /// the opening quote or `r`.
    fn string(&mut self) {
        if self.peek() == Some(b'r') {
            self.bump();
            let mut hashes = 0;
            while self.peek() == Some(b'#') {
                hashes += 1;
                self.bump();
            }
            self.bump(); // the quote
            while let Some(c) = self.peek() {
                self.bump();
                if c == b'"' && (0..hashes).all(|k| self.peek_at(k) == Some(b'#')) {
                    self.at = (self.at + hashes).min(self.src.len());
                    return;
                }
            }
            return;
        }
        let quote = self.peek().unwrap_or(b'"');
        self.bump();
        while let Some(c) = self.peek() {
            self.bump();
            if c == b'\\' {
                self.bump();
            } else if c == quote {
                return;
            }
        }
    }

    /// Elements up to `close`, separated by commas; with `named`, each is
    /// `name: value`.
    fn sequence(&mut self, close: u8, depth: usize) -> Body {
        let mut items = Vec::new();
        let mut fields = Vec::new();
        let named = self.starts_field();
        loop {
            self.skip_trivia();
            match self.peek() {
                None => break,
                Some(c) if c == close => {
                    self.bump();
                    break;
                }
                Some(b',') => {
                    self.bump();
                    continue;
                }
                Some(b')' | b']' | b'}') => {
                    // A closing bracket of the wrong kind: broken text; stop here.
                    self.bump();
                    break;
                }
                _ => {}
            }
            let before = self.at;
            if named && self.starts_field() {
                let name = self.ident();
                self.skip_trivia();
                if self.peek() == Some(b':') {
                    self.bump();
                }
                self.skip_trivia();
                let value = self.value(depth + 1);
                fields.push((name, value));
            } else {
                let value = self.value(depth + 1);
                if close == b'}' {
                    // A map: `key: value`; keep the value.
                    self.skip_trivia();
                    if self.peek() == Some(b':') {
                        self.bump();
                        self.skip_trivia();
                        items.push(self.value(depth + 1));
                    } else {
                        items.push(value);
                    }
                } else {
                    items.push(value);
                }
            }
            if self.at == before {
                self.bump(); // always make progress on broken text
            }
        }
        if named {
            Body::Fields(fields)
        } else if close == b'}' {
            Body::Map(items)
        } else {
            Body::Items(items)
        }
    }

    /// Whether the text at the reader is `identifier :` (and not `::`).
    fn starts_field(&self) -> bool {
        let mut probe = Reader {
            src: self.src,
            at: self.at,
        };
        probe.skip_trivia();
        if !probe.peek().is_some_and(|c| c.is_ascii_alphabetic() || c == b'_') {
            return false;
        }
        probe.ident();
        probe.skip_trivia();
        probe.peek() == Some(b':') && probe.peek_at(1) != Some(b':')
    }

    fn value(&mut self, depth: usize) -> Node {
        self.skip_trivia();
        let start = self.at;
        let body = if depth > MAX_DEPTH {
            self.bump();
            Body::Atom
        } else {
            match self.peek() {
                None => Body::Atom,
                Some(b'[') => {
                    self.bump();
                    self.sequence(b']', depth)
                }
                Some(b'{') => {
                    self.bump();
                    self.sequence(b'}', depth)
                }
                Some(b'(') => {
                    self.bump();
                    self.sequence(b')', depth)
                }
                Some(b'"' | b'\'') => {
                    self.string();
                    Body::Atom
                }
                Some(b'r') if self.peek_at(1) == Some(b'"') || self.raw_string_ahead() => {
                    self.string();
                    Body::Atom
                }
                Some(b'b') if matches!(self.peek_at(1), Some(b'"' | b'\'')) => {
                    self.bump();
                    self.string();
                    Body::Atom
                }
                Some(b'b') if self.peek_at(1) == Some(b'r') && matches!(self.peek_at(2), Some(b'"' | b'#')) => {
                    self.bump();
                    self.string();
                    Body::Atom
                }
                Some(c) if c.is_ascii_alphabetic() || c == b'_' => {
                    self.ident();
                    let after_name = self.at;
                    self.skip_trivia();
                    if self.peek() == Some(b'(') {
                        self.bump();
                        self.sequence(b')', depth)
                    } else {
                        self.at = after_name;
                        Body::Atom
                    }
                }
                Some(c) if c.is_ascii_digit() || c == b'-' || c == b'+' || c == b'.' => {
                    self.bump();
                    while self
                        .peek()
                        .is_some_and(|c| c.is_ascii_alphanumeric() || matches!(c, b'_' | b'.' | b'+' | b'-'))
                    {
                        // `1e-5` keeps its sign; `1-2` is not RON anyway.
                        self.bump();
                    }
                    Body::Atom
                }
                Some(_) => {
                    // Anything else (stray punctuation, a non-ASCII byte):
                    // one character of broken text.
                    self.bump();
                    while self.peek().is_some_and(|c| (0x80..0xC0).contains(&c)) {
                        self.bump();
                    }
                    Body::Atom
                }
            }
        };
        Node {
            start,
            end: self.at.max(start),
            body,
        }
    }

    /// `r#"..."#` (as opposed to the raw identifier `r#name`).
    fn raw_string_ahead(&self) -> bool {
        if self.peek() != Some(b'r') {
            return false;
        }
        let mut k = 1;
        while self.peek_at(k) == Some(b'#') {
            k += 1;
        }
        k > 1 && self.peek_at(k) == Some(b'"')
    }
}

/// The offset of the first character at or after `offset` that is not
/// whitespace or inside a comment.
pub fn skip_trivia(text: &str, offset: usize) -> usize {
    let mut reader = Reader {
        src: text.as_bytes(),
        at: offset.min(text.len()),
    };
    reader.skip_trivia();
    reader.at
}

/// 1-based line and column (in characters, as ron counts them) of a byte
/// offset. Offsets past the end give the end.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut line = 1;
    let mut col = 1;
    for &b in text.as_bytes().iter().take(offset) {
        if b == b'\n' {
            line += 1;
            col = 1;
        } else if b & 0xC0 != 0x80 {
            col += 1;
        }
    }
    (line, col)
}

/// The byte offset of a 1-based line and column; past the end gives the end.
pub fn offset_of(text: &str, line: usize, col: usize) -> usize {
    let (mut l, mut c) = (1, 1);
    for (i, ch) in text.char_indices() {
        if l > line || (l == line && c >= col) {
            return i;
        }
        if ch == '\n' {
            l += 1;
            c = 1;
        } else {
            c += 1;
        }
    }
    text.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(text: &str, path: &Path) -> Option<(usize, usize)> {
        Node::parse(text).find(path).map(|n| line_col(text, n.start))
    }

    #[test]
    fn finds_fields_elements_and_variant_contents() {
        let text = "// c\n#![enable(implicit_some)]\nStudy(\n  tasks: [\"a\", \"b\"], /* x */\n  delays: [Constant(5), Uniform(min: 2, max: 8)],\n  train: (env_steps: 1_000),\n)";
        let root = Path::root();
        let place = |needle: &str| Some(line_col(text, text.find(needle).unwrap()));
        assert_eq!(at(text, &root), Some((3, 1)));
        assert_eq!(at(text, &root.field("tasks").index(1)), place("\"b\""));
        assert_eq!(at(text, &root.field("tasks").index(1)), Some((4, 16)));
        assert_eq!(at(text, &root.field("delays").index(0)), place("Constant"));
        assert_eq!(at(text, &root.field("delays").index(0).index(0)), place("5)"));
        assert_eq!(at(text, &root.field("delays").index(1).field("max")), place("8)"));
        assert_eq!(at(text, &root.field("train").field("env_steps")), place("1_000"));
        assert_eq!(at(text, &root.field("seeds")), None);
        assert_eq!(at(text, &root.field("tasks").index(2)), None);
    }

    #[test]
    fn path_at_a_position() {
        let text = "Study(tasks: [\"a\"], delays: [Uniform(min: 2, max: 8)], train: (env_steps: 5))";
        let node = Node::parse(text);
        let max = text.find("8)").unwrap();
        assert_eq!(node.path_at(max).to_string(), "delays[0].max");
        let steps = text.find("5))").unwrap();
        assert_eq!(node.path_at(steps).to_string(), "train.env_steps");
        assert!(node.path_at(0).is_root());
    }

    #[test]
    fn strings_with_brackets_and_raw_strings_are_atoms() {
        let text = r###"(a: "x]\"(", b: r#"q")"#, c: 'c', d: [1, 2])"###;
        let node = Node::parse(text);
        let d = node.find(&Path::root().field("d").index(1)).unwrap();
        assert_eq!(&text[d.start..d.end], "2");
    }

    #[test]
    fn positions_count_characters() {
        let text = "é\n  ab";
        assert_eq!(line_col(text, text.find('b').unwrap()), (2, 4));
        assert_eq!(offset_of(text, 2, 4), text.find('b').unwrap());
        assert_eq!(offset_of(text, 9, 9), text.len());
    }

    #[test]
    fn broken_text_does_not_stall() {
        for text in [
            "(",
            "[[[",
            "Study(a: [1, (2, ]",
            "\"abc",
            "/* open",
            "r#",
            "#![",
            "(a: b: c)",
            "]]]",
            "é(ü: [ß",
        ] {
            let node = Node::parse(text);
            let _ = node.path_at(text.len() / 2);
        }
    }
}
