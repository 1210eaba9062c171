//! Every problem is reported where its value is written: for every key of every
//! set-up shipped under `config/`, and of the same files rewritten with inline
//! tables, dotted keys and quoted keys, the place `check-config` prints for the
//! key's field path is the place `toml_edit`, a parser of its own, puts the value.
//!
//! Not set-ups, and so not read here: `config/sweeps/*.toml` (sweep specs: a
//! `base` set-up and `[axes]` over it), the EDS profiles, the Foxglove layout and
//! the systemd unit.

#![cfg(feature = "emulator")]

use gateway::config::{ConfigError, Location, Setup};
use gateway::emulated::EmulatedSetup;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml_edit::{Document, Item, Value};

/// The TOML files under `config/`, subfolders too, with the sweep specs apart.
fn config_files() -> (Vec<PathBuf>, Vec<PathBuf>) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    let mut files = Vec::new();
    let mut dirs = vec![root];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                dirs.push(path);
            } else if path.extension().is_some_and(|e| e == "toml") {
                files.push(path);
            }
        }
    }
    files.sort();
    files.into_iter().partition(|p| !p.parent().is_some_and(|d| d.ends_with("sweeps")))
}

/// Each leaf value of `text` (a scalar, or an element of an array of scalars),
/// with its field path as the checks name fields (`drives[1].node`,
/// `control.gains.kv[0]`, `contour.points[3][1]`) and its span by `toml_edit`.
fn leaves(text: &str) -> Vec<(String, Range<usize>)> {
    let doc = Document::parse(text).unwrap();
    let mut out = Vec::new();
    table_leaves(doc.as_table(), "", &mut out);
    out
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

fn table_leaves(t: &dyn toml_edit::TableLike, prefix: &str, out: &mut Vec<(String, Range<usize>)>) {
    for (k, item) in t.iter() {
        let path = join(prefix, k);
        match item {
            Item::Table(t) => table_leaves(t, &path, out),
            Item::ArrayOfTables(a) => {
                for (i, t) in a.iter().enumerate() {
                    table_leaves(t, &format!("{path}[{i}]"), out);
                }
            }
            Item::Value(v) => value_leaves(v, &path, out),
            Item::None => {}
        }
    }
}

fn value_leaves(v: &Value, path: &str, out: &mut Vec<(String, Range<usize>)>) {
    match v {
        Value::InlineTable(t) => table_leaves(t, path, out),
        Value::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                value_leaves(e, &format!("{path}[{i}]"), out);
            }
        }
        _ => out.push((path.to_string(), v.span().expect("a parsed value has its span"))),
    }
}

/// Line and column (1-based, in characters) of byte `offset`, by scanning.
fn position(text: &str, offset: usize) -> (usize, usize) {
    let (mut line, mut column) = (1, 1);
    for (i, c) in text.char_indices() {
        if i >= offset {
            break;
        }
        if c == '\n' {
            (line, column) = (line + 1, 1);
        } else {
            column += 1;
        }
    }
    (line, column)
}

/// Whether the file has the emulator's sections (`check-config` then checks them too).
fn emulated(text: &str) -> bool {
    let t: toml::Table = toml::from_str(text).unwrap();
    ["plant", "sim", "faults"].iter().any(|k| t.contains_key(*k))
}

/// Every problem of `text`, as `check-config` finds them (empty when it passes).
fn check(text: &str, origin: &str) -> Result<(), ConfigError> {
    if emulated(text) {
        EmulatedSetup::parse(text, origin).map(|_| ())
    } else {
        Setup::parse(text, origin).map(|_| ())
    }
}

/// The same document with every table below the top level written inline in its
/// parent (`[control.gains]` → `gains = { … }` under `[control]`).
fn inline_tables(text: &str) -> String {
    let mut doc: toml_edit::DocumentMut = text.parse().unwrap();
    for (_, top) in doc.as_table_mut().iter_mut() {
        if let Some(t) = top.as_table_mut() {
            let keys: Vec<String> = t.iter().filter(|(_, i)| i.is_table()).map(|(k, _)| k.to_string()).collect();
            for k in keys {
                let sub = t.remove(&k).unwrap().into_table().unwrap();
                t.insert(&k, Item::Value(Value::InlineTable(sub.into_inline_table())));
            }
        }
    }
    doc.to_string()
}

/// The same document with every table below the top level written as dotted keys
/// in its parent (`[control.gains]` → `gains.kv = …` under `[control]`).
fn dotted_keys(text: &str) -> String {
    let mut doc: toml_edit::DocumentMut = text.parse().unwrap();
    for (_, top) in doc.as_table_mut().iter_mut() {
        if let Some(t) = top.as_table_mut() {
            for (_, sub) in t.iter_mut() {
                if let Some(sub) = sub.as_table_mut() {
                    sub.set_dotted(true);
                }
            }
        }
    }
    doc.to_string()
}

/// The same document with every bare key of a `key = value` line quoted.
fn quoted_keys(text: &str) -> String {
    let mut out = String::new();
    for line in text.split_inclusive('\n') {
        match line.split_once(" = ") {
            Some((k, rest)) if !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') => {
                out.push_str(&format!("\"{k}\" = {rest}"));
            }
            _ => out.push_str(line),
        }
    }
    out
}

/// The set-ups as shipped and rewritten (all of them, or only the default
/// set-up's), each with a name for messages.
fn variants(rewrite_all: bool) -> Vec<(String, String)> {
    let (setups, _) = config_files();
    assert!(setups.len() >= 8, "the set-ups under config/: {setups:?}");
    let mut out = Vec::new();
    for path in setups {
        let text = std::fs::read_to_string(&path).unwrap();
        let name = path.display().to_string();
        if !rewrite_all && !name.ends_with("/cicese-arm.toml") {
            out.push((name, text));
            continue;
        }
        out.push((format!("{name} (inline tables)"), inline_tables(&text)));
        out.push((format!("{name} (dotted keys)"), dotted_keys(&text)));
        out.push((format!("{name} (quoted keys)"), quoted_keys(&text)));
        out.push((name, text));
    }
    out
}

#[test]
fn the_files_not_read_as_set_ups_are_the_sweep_specs() {
    let (setups, sweeps) = config_files();
    assert!(!sweeps.is_empty());
    for s in &sweeps {
        let t: toml::Table = toml::from_str(&std::fs::read_to_string(s).unwrap()).unwrap();
        assert!(t.contains_key("base") && t.contains_key("axes"), "{}: not a sweep spec", s.display());
    }
    for s in &setups {
        let text = std::fs::read_to_string(s).unwrap();
        assert!(check(&text, &s.display().to_string()).is_ok(), "{}: a shipped set-up passes", s.display());
    }
}

#[test]
fn the_rewritten_files_differ_and_still_pass() {
    for (name, text) in variants(true) {
        if name.ends_with(')') {
            let tag = name.rsplit('(').next().unwrap();
            let shows = match tag {
                "inline tables)" => text.contains("= {"),
                "dotted keys)" => text.lines().any(|l| l.split(" = ").next().is_some_and(|k| k.contains('.'))),
                _ => text.contains("\" = "),
            };
            assert!(shows, "{name}: the rewrite did nothing:\n{text}");
        }
        check(&text, &name).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

/// Every leaf's field path is found at its value: the lookup every reported
/// problem goes through.
#[test]
fn every_key_of_every_set_up_is_found_where_its_value_is() {
    let mut n = 0;
    for (name, text) in variants(true) {
        let spans = setup::Spans::parse(&text).unwrap();
        for (field, span) in leaves(&text) {
            let want = position(&text, span.start);
            let got = spans.locate(&field).map(|l| (l.line, l.column));
            assert_eq!(got, Some(want), "{name}: {field}");
            n += 1;
        }
    }
    assert!(n > 1000, "only {n} keys");
}

/// Each value made wrong in turn (a number far out of any range, a string where a
/// number goes, a number where a string goes): the problem `check-config` reports
/// for it, by its field or as the parser's, is printed at the value. Every shipped
/// set-up, and the default one rewritten (each mutation is a whole check).
#[test]
fn a_wrong_value_is_reported_at_the_value_for_every_key() {
    let (mut located, mut total) = (0, 0);
    let (mut missed, mut wrong_place) = (Vec::new(), Vec::new());
    for (name, text) in variants(false) {
        for (field, span) in leaves(&text) {
            let raw = &text[span.clone()];
            // A float far out of range; for a string, an integer or a boolean,
            // a value of another type.
            let float = !raw.starts_with('"') && (raw.contains('.') || raw.contains('e'));
            let wrong = if float || raw.starts_with('"') { "1e300" } else { "\"x\"" };
            let mutated = format!("{}{wrong}{}", &text[..span.start], &text[span.end..]);
            total += 1;
            let Err(e) = check(&mutated, "m.toml") else {
                missed.push(format!("{name}: {field} = {wrong} passes"));
                continue;
            };
            let (line, column) = position(&mutated, span.start);
            let want = Location { line, column };
            let named = e.problems.iter().find(|p| p.field == field || p.field == "<syntax>");
            match named {
                Some(p) => {
                    let printed = format!("m.toml:{line}:{column}: {}: ", p.field);
                    if p.at != Some(want) || !e.to_string().contains(&printed) {
                        wrong_place.push(format!("{name}: {field} = {wrong}: expected at {want}: {e}"));
                    }
                    located += 1;
                }
                None => missed.push(format!("{name}: {field} = {wrong}: {e}")),
            }
        }
    }
    assert!(wrong_place.is_empty(), "{} misplaced:\n{}", wrong_place.len(), wrong_place.join("\n"));
    assert!(located * 10 >= total * 9, "{located} of {total} located; not named:\n{}", missed.join("\n"));
}

/// The issue's own case: `drives[0].counts_per_rev` in the default set-up was
/// reported at the second `[[drives]]` header.
#[test]
fn the_first_drive_is_reported_at_its_own_key() {
    let text = gateway::config::DEFAULT_TOML;
    let at = text.find("counts_per_rev = 1024000").unwrap();
    let mutated = text.replacen("counts_per_rev = 1024000", "counts_per_rev = 1", 1);
    let e = EmulatedSetup::parse(&mutated, "t.toml").unwrap_err();
    let p = e.problems.iter().find(|p| p.field == "drives[0].counts_per_rev").unwrap_or_else(|| panic!("{e}"));
    let (line, column) = position(text, at + "counts_per_rev = ".len());
    assert_eq!(p.at, Some(Location { line, column }), "{e}");
}
