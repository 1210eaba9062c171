//! Where each value of a set-up file is, from the TOML parser's own spans.
//!
//! A check names what it refuses by its field path (`drives[1].counts_per_rev`,
//! `control.gains.kv[0]`, `protocol.mit.wire`); the path is walked through the
//! document the parser built, which knows where every key's value sits however it
//! was written: under a `[table]` header, an `[[array]]` entry, an inline table,
//! a dotted key (`gains.kv = …`) or a quoted one (`"kv" = …`).

use crate::problem::{ConfigError, Location, Problem};
use serde::de::DeserializeOwned;
use std::ops::Range;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

/// The parsed document's spans, with the text they index.
#[derive(Debug, Clone)]
pub struct Spans {
    text: String,
    root: Node,
}

/// The document's shape as the parser saw it: each value's span, and for a table
/// each key's span too (a table opened by a header has no span of its own; its
/// key, in the header, is where it is written). Only the places are kept.
#[derive(Debug, Clone)]
enum Node {
    Table(Vec<(String, Range<usize>, Spanned<Node>)>),
    Array(Vec<Spanned<Node>>),
    Leaf,
}

impl Node {
    fn of(v: &DeValue<'_>) -> Node {
        match v {
            DeValue::Table(t) => Node::table(t),
            DeValue::Array(a) => Node::Array(a.iter().map(|e| Spanned::new(e.span(), Node::of(e.get_ref()))).collect()),
            _ => Node::Leaf,
        }
    }

    fn table(t: &DeTable<'_>) -> Node {
        Node::Table(
            t.iter()
                .map(|(k, v)| (k.get_ref().to_string(), k.span(), Spanned::new(v.span(), Node::of(v.get_ref()))))
                .collect(),
        )
    }
}

/// One step of a field path: a key of a table or an element of an array.
#[derive(Debug, Clone, PartialEq)]
enum Step<'f> {
    Key(&'f str),
    Index(usize),
}

/// `a.b[1].c` as its steps; `None` for what is no path (`<syntax>`, `<file>`).
fn steps(field: &str) -> Option<Vec<Step<'_>>> {
    let mut out = Vec::new();
    for part in field.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty() || key.starts_with('<') {
            return None;
        }
        out.push(Step::Key(key));
        while let Some(r) = rest.strip_prefix('[') {
            let (n, after) = r.split_once(']')?;
            out.push(Step::Index(n.parse().ok()?));
            rest = after;
        }
    }
    Some(out)
}

impl Spans {
    /// Parse `text`; a syntax error comes back as the parser's, with its span.
    pub fn parse(text: &str) -> Result<Spans, toml::de::Error> {
        let root = DeTable::parse(text)?;
        Ok(Spans { text: text.to_string(), root: Node::table(root.get_ref()) })
    }

    /// The span of `field`'s value, or, when it is not written, of the nearest
    /// table around it that is (a missing key is its table's problem). `None`
    /// when not even the first key is in the file.
    pub fn span(&self, field: &str) -> Option<Range<usize>> {
        let mut node = &self.root;
        let mut found: Option<Range<usize>> = None;
        for step in steps(field)? {
            let next = match (step, node) {
                (Step::Key(k), Node::Table(t)) => {
                    t.iter().find(|(key, _, _)| key == k).map(|(_, ks, v)| (ks.clone(), v))
                }
                (Step::Index(i), Node::Array(a)) => a.get(i).map(|v| (v.span(), v)),
                _ => None,
            };
            let Some((key, v)) = next else { break };
            found = Some(if v.span().is_empty() { key } else { v.span() });
            node = v.get_ref();
        }
        found
    }

    /// The keys written in the table at `field` (`bus`), in the file's order;
    /// empty when it is no table of the file.
    pub fn keys(&self, field: &str) -> Vec<String> {
        let mut node = &self.root;
        for step in steps(field).unwrap_or_default() {
            let next = match (step, node) {
                (Step::Key(k), Node::Table(t)) => t.iter().find(|(key, _, _)| key == k).map(|(_, _, v)| v.get_ref()),
                (Step::Index(i), Node::Array(a)) => a.get(i).map(|v| v.get_ref()),
                _ => None,
            };
            match next {
                Some(n) => node = n,
                None => return Vec::new(),
            }
        }
        let mut keys: Vec<(usize, String)> = match node {
            Node::Table(t) => t.iter().map(|(k, span, _)| (span.start, k.clone())).collect(),
            _ => Vec::new(),
        };
        keys.sort();
        keys.into_iter().map(|(_, k)| k).collect()
    }

    /// Where `field` is written ([`Spans::span`]), as line and column.
    pub fn locate(&self, field: &str) -> Option<Location> {
        self.span(field).map(|s| location(&self.text, s.start))
    }

    /// `Ok` when there are no problems; otherwise all of them, each at its
    /// field's place in the file (a problem that knows its place keeps it).
    pub fn refuse(&self, origin: &str, mut problems: Vec<Problem>) -> Result<(), ConfigError> {
        if problems.is_empty() {
            return Ok(());
        }
        for p in &mut problems {
            if p.at.is_none() {
                p.at = self.locate(&p.field);
            }
        }
        Err(ConfigError { origin: origin.to_string(), problems })
    }

    /// The text parsed once: as `T`, and its spans. A syntax or type error (an
    /// unknown or missing key, a value of the wrong type) is one problem at the
    /// parser's span.
    pub fn read<T: DeserializeOwned>(text: &str, origin: &str) -> Result<(T, Spans), ConfigError> {
        let root = DeTable::parse(text).map_err(|e| syntax_error(text, origin, &e))?;
        let spans = Spans { text: text.to_string(), root: Node::table(root.get_ref()) };
        let value = T::deserialize(toml::de::Deserializer::from(root)).map_err(|e| syntax_error(text, origin, &e))?;
        Ok((value, spans))
    }

    /// The text parsed once and read by two owners: as `A` (say, the gateway's
    /// sections) and as `B` (the emulator's), each error at the parser's span.
    pub fn read_pair<A: DeserializeOwned, B: DeserializeOwned>(
        text: &str,
        origin: &str,
    ) -> Result<(A, B, Spans), ConfigError> {
        let root = DeTable::parse(text).map_err(|e| syntax_error(text, origin, &e))?;
        let spans = Spans { text: text.to_string(), root: Node::table(root.get_ref()) };
        let a =
            A::deserialize(toml::de::Deserializer::from(root.clone())).map_err(|e| syntax_error(text, origin, &e))?;
        let b = B::deserialize(toml::de::Deserializer::from(root)).map_err(|e| syntax_error(text, origin, &e))?;
        Ok((a, b, spans))
    }

    /// The text as `T`; a syntax or type error (an unknown or missing key, a value
    /// of the wrong type) is one problem at the parser's span.
    pub fn parse_as<T: DeserializeOwned>(text: &str, origin: &str) -> Result<T, ConfigError> {
        toml::from_str(text).map_err(|e| syntax_error(text, origin, &e))
    }
}

/// A parse or deserialisation error as a problem at its span.
pub fn syntax_error(text: &str, origin: &str, e: &toml::de::Error) -> ConfigError {
    let at = e.span().map(|s| location(text, s.start));
    ConfigError::one(origin, Problem { field: "<syntax>".into(), at, message: e.message().trim().to_string() })
}

/// The line and column (1-based, in characters) of byte `offset` of `text`.
pub fn location(text: &str, offset: usize) -> Location {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    Location { line: before.matches('\n').count() + 1, column: before[line_start..].chars().count() + 1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(text: &str, field: &str) -> Option<(usize, usize)> {
        Spans::parse(text).unwrap().locate(field).map(|l| (l.line, l.column))
    }

    #[test]
    fn every_way_of_writing_a_key_is_found_at_its_value() {
        let text = "period = 0.001\n\
                    [control]\n\
                    gains.kv = [3, 4]\n\
                    \"quoted\" = 1\n\
                    inline = { a = 1, b = [5, 6] }\n\
                    [[drives]]\n\
                    node = 1\n\
                    [[drives]]\n\
                    node = 2\n\
                    counts = 7\n";
        assert_eq!(at(text, "period"), Some((1, 10)));
        assert_eq!(at(text, "control.gains.kv[1]"), Some((3, 16)));
        assert_eq!(at(text, "control.quoted"), Some((4, 12)));
        assert_eq!(at(text, "control.inline.b[0]"), Some((5, 24)));
        assert_eq!(at(text, "drives[0].node"), Some((7, 8)));
        assert_eq!(at(text, "drives[1].counts"), Some((10, 10)));
        // Not written: the nearest table that is.
        assert_eq!(at(text, "control.gains.k").map(|a| a.0), Some(3));
        assert_eq!(at(text, "nosuch.key"), None);
        assert_eq!(at(text, "<syntax>"), None);
        let spans = Spans::parse(text).unwrap();
        assert_eq!(spans.keys("control"), ["gains", "quoted", "inline"]);
        assert_eq!(spans.keys("drives[1]"), ["node", "counts"]);
        assert!(spans.keys("period").is_empty() && spans.keys("nosuch").is_empty());
    }

    #[test]
    fn a_field_of_an_array_of_tables_is_found_in_its_own_table() {
        let text = "[sim]\nseed = 1\n\n[[disturbances]]\nkind = \"hold_tip\"\nat_s = 1.0\n\n[[ disturbances ]]  # the second\n\
                    kind = \"tip_force\"\nat_s = 2.0\nforce_random = { magnitude = 3.0 }\n\n[runtime]\nat_s = 9\n";
        let line = |f: &str| at(text, f).map(|a| a.0);
        assert_eq!(line("disturbances[0].at_s"), Some(6));
        assert_eq!(line("disturbances[1].at_s"), Some(10));
        assert_eq!(line("disturbances[1].force_random.magnitude"), Some(11));
        assert_eq!(line("disturbances[1].duration_s"), Some(8), "not written: its table");
        assert_eq!(line("disturbances[2].at_s"), Some(4), "no such entry: the array's first header");
        assert_eq!(line("plant.q0_deg[0]"), None);
    }

    #[test]
    fn columns_count_characters() {
        assert_eq!(location("a = \"°\"\nb = 1", 9), Location { line: 2, column: 1 });
        assert_eq!(location("x = \"°·\", y", 11), Location { line: 1, column: 10 });
    }
}
