//! Edits of a set-up file that keep its comments and layout (`toml_edit`): the
//! `--set KEY=VALUE` overrides, and strings rewritten in place (profile paths
//! made absolute for a copy read from elsewhere).

use toml_edit::{DocumentMut, Item, Value};

/// `text` with each `KEY=VALUE` of `sets` applied: KEY a dotted path into the
/// tables (`protocol.mit.wire`), VALUE a TOML value (`"exact"`, `[1.0, 2.0]`, `5`;
/// a bare word is taken as a string). Every table on the path must exist; the
/// last key may be new. The rest of the file stays as written, comments too (the
/// trial logs this text), and a first line says what was set.
pub fn with_overrides(text: &str, sets: &[String]) -> Result<String, String> {
    if sets.is_empty() {
        return Ok(text.to_string());
    }
    let mut doc: DocumentMut =
        text.parse().map_err(|e: toml_edit::TomlError| format!("the config: {}", e.message()))?;
    for set in sets {
        let (key, value) = set.split_once('=').ok_or_else(|| format!("--set {set}: expected KEY=VALUE"))?;
        let (key, value) = (key.trim(), value.trim());
        let value: Value = value.parse().unwrap_or_else(|_| Value::from(value));
        let mut path: Vec<&str> = key.split('.').collect();
        let last = path.pop().filter(|k| !k.is_empty()).ok_or_else(|| format!("--set {set}: no key"))?;
        let mut table = doc.as_table_mut() as &mut dyn toml_edit::TableLike;
        for (depth, k) in path.iter().enumerate() {
            let here = path[..=depth].join(".");
            table = match table.get_mut(k) {
                Some(item) => {
                    item.as_table_like_mut().ok_or_else(|| format!("--set {set}: `{here}` is not a table"))?
                }
                None => return Err(format!("--set {set}: the config has no table `{here}`")),
            };
        }
        match table.get_mut(last) {
            Some(item) if item.is_table_like() => return Err(format!("--set {set}: `{key}` is a table, not a value")),
            Some(item) => replace_keeping_decor(item, value),
            None => {
                table.insert(last, Item::Value(value));
            }
        }
    }
    Ok(format!("# edited by --set {}\n{doc}", sets.join(" --set ")))
}

/// `text` with the string at each field path of `edits` (`drives[1].profile`)
/// replaced, where it is written as a string; the rest as written.
pub fn with_strings(text: &str, edits: &[(String, String)]) -> Result<String, String> {
    if edits.is_empty() {
        return Ok(text.to_string());
    }
    let mut doc: DocumentMut =
        text.parse().map_err(|e: toml_edit::TomlError| format!("the config: {}", e.message()))?;
    for (field, to) in edits {
        let steps: Vec<&str> = field.split(['.', '[', ']']).filter(|s| !s.is_empty()).collect();
        in_table(doc.as_table_mut(), &steps, to);
    }
    Ok(doc.to_string())
}

/// Replace the string at `steps` (keys, and indices as numbers) under `t`.
fn in_table(t: &mut dyn toml_edit::TableLike, steps: &[&str], to: &str) {
    let Some((key, rest)) = steps.split_first() else { return };
    if let Some(item) = t.get_mut(key) {
        in_item(item, rest, to);
    }
}

fn in_item(item: &mut Item, steps: &[&str], to: &str) {
    let Some((first, rest)) = steps.split_first() else {
        if item.as_str().is_some() {
            replace_keeping_decor(item, Value::from(to));
        }
        return;
    };
    match (first.parse::<usize>(), item) {
        (Ok(n), Item::ArrayOfTables(a)) => {
            if let Some(t) = a.get_mut(n) {
                in_table(t, rest, to);
            }
        }
        (Ok(n), Item::Value(Value::Array(a))) => {
            if let Some(v) = a.get_mut(n) {
                in_value(v, rest, to);
            }
        }
        (Err(_), item) => {
            if let Some(t) = item.as_table_like_mut() {
                in_table(t, steps, to);
            }
        }
        _ => {}
    }
}

fn in_value(v: &mut Value, steps: &[&str], to: &str) {
    match (steps.split_first(), v) {
        (None, v @ Value::String(_)) => {
            let decor = v.decor().clone();
            *v = Value::from(to);
            *v.decor_mut() = decor;
        }
        (Some(_), Value::InlineTable(t)) => in_table(t, steps, to),
        _ => {}
    }
}

/// Put `value` where `item` was, with the old value's surrounding whitespace and
/// trailing comment (`seconds = 2   # s`).
fn replace_keeping_decor(item: &mut Item, mut value: Value) {
    if let Some(old) = item.as_value() {
        *value.decor_mut() = old.decor().clone();
    }
    *item = Item::Value(value);
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# the set-up\nperiod = 0.001   # s\n\n[trial]\nseconds = 10.0   # trial length\n\n[[drives]]\nnode = 1\nprofile = \"a.eds\"  # the first\n[[drives]]\nnode = 2\nprofile = \"generic\"\n";

    fn sets(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn overrides_keep_comments_and_layout() {
        let out = with_overrides(TEXT, &sets(&["trial.seconds=2", "period=0.002"])).unwrap();
        assert_eq!(
            out,
            format!(
                "# edited by --set trial.seconds=2 --set period=0.002\n{}",
                TEXT.replace("seconds = 10.0", "seconds = 2").replace("period = 0.001", "period = 0.002")
            )
        );
    }

    #[test]
    fn overrides_refuse_what_is_not_there() {
        for (bad, says) in [
            ("nosuch.key=1", "no table `nosuch`"),
            ("period.x=1", "`period` is not a table"),
            ("trial=1", "is a table"),
            ("trial.seconds", "KEY=VALUE"),
        ] {
            let e = with_overrides(TEXT, &sets(&[bad])).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
        // A bare word is a string; a new key in an existing table is allowed.
        let out = with_overrides(TEXT, &sets(&["trial.iface=vcan7"])).unwrap();
        assert!(out.contains("iface = \"vcan7\""), "{out}");
    }

    #[test]
    fn strings_are_rewritten_in_place() {
        let out = with_strings(TEXT, &[("drives[0].profile".into(), "/abs/a.eds".into())]).unwrap();
        assert_eq!(out, TEXT.replace("\"a.eds\"", "\"/abs/a.eds\""));
        let inline = "drives = [{ node = 1, profile = \"a.eds\" }, { node = 2 }] # two\n";
        let out = with_strings(inline, &[("drives[0].profile".into(), "/x".into())]).unwrap();
        assert_eq!(out, inline.replace("\"a.eds\"", "\"/x\""));
    }
}
