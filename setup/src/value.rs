//! A section kept as a plain `toml::Value` (a protocol's `[protocol.<name>]`, a
//! `[[drives]]` table, a sink's `[sinks.<name>]`) read later as its owner's type,
//! with the key that did not read named, so its problem is reported at that key.

use serde::de::DeserializeOwned;

/// Why a section did not read as its owner's type: the key path below the section
/// (`counts_per_rev`, `models.AK80-9.kp_max`; empty: the section as a whole, as
/// for a missing key) and the parser's message.
#[derive(Debug, Clone, PartialEq)]
pub struct Unread {
    /// The key path below the section, dotted; empty for the section itself.
    pub key: String,
    /// What the parser said.
    pub message: String,
}

impl Unread {
    /// The field path of the key under the section at `section` (`drives[1]`).
    pub fn field(&self, section: &str) -> String {
        if self.key.is_empty() {
            section.to_string()
        } else {
            format!("{section}.{}", self.key)
        }
    }
}

/// `value` as `T`, or which key did not read and why.
///
/// A plain value has no spans, and serde's message does not say which key it is
/// about (`invalid type: string "x", expected u32`). The key is found by taking
/// keys out one at a time: serde stops at the first value that does not read
/// and checks for missing fields only after every key, so taking out a key that
/// reads leaves the message as it was (or names that key missing), and taking out the culprit changes it (to
/// success, or to its own absence). Only a failed read pays for the search.
pub fn read_as<T: DeserializeOwned>(value: &toml::Value) -> Result<T, Unread> {
    let message = match value.clone().try_into::<T>() {
        Ok(t) => return Ok(t),
        Err(e) => e.message().trim().to_string(),
    };
    let mut path = Vec::new();
    // A missing key is the section's to have: no key of it is at fault.
    if !message.starts_with("missing field") {
        culprit::<T>(value, &message, &mut path);
    }
    Err(Unread { key: path.join("."), message })
}

/// Extend `path` (keys from the top of `root`) by the key under it whose
/// removal changes the error `message`, as deep as that goes.
fn culprit<T: DeserializeOwned>(root: &toml::Value, message: &str, path: &mut Vec<String>) {
    let Some(table) = at(root, path).and_then(|v| v.as_table()) else { return };
    for key in table.keys() {
        let mut without = root.clone();
        if let Some(t) = at_mut(&mut without, path).and_then(|v| v.as_table_mut()) {
            t.remove(key);
        }
        // Taking out a key that reads can only add its own absence.
        let changed = match without.try_into::<T>() {
            Ok(_) => true,
            Err(e) => {
                let m = e.message().trim();
                m != message && (!m.starts_with("missing field") || m == format!("missing field `{key}`"))
            }
        };
        if changed {
            path.push(key.clone());
            culprit::<T>(root, message, path);
            return;
        }
    }
}

fn at<'v>(mut v: &'v toml::Value, path: &[String]) -> Option<&'v toml::Value> {
    for k in path {
        v = v.as_table()?.get(k)?;
    }
    Some(v)
}

fn at_mut<'v>(mut v: &'v mut toml::Value, path: &[String]) -> Option<&'v mut toml::Value> {
    for k in path {
        v = v.as_table_mut()?.get_mut(k)?;
    }
    Some(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Drive {
        node: u8,
        counts: u32,
        #[serde(default)]
        inner: Option<Inner>,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        a: f64,
        b: f64,
    }

    fn read(text: &str) -> Result<Drive, Unread> {
        read_as::<Drive>(&toml::Value::Table(toml::from_str(text).unwrap()))
    }

    #[test]
    fn the_key_that_did_not_read_is_named() {
        assert!(read("node = 1\ncounts = 4").is_ok());
        assert_eq!(read("node = 1\ncounts = \"x\"").unwrap_err().key, "counts");
        assert_eq!(read("node = 300\ncounts = 4").unwrap_err().key, "node");
        assert_eq!(read("node = 1\ncounts = 4\nextra = 1").unwrap_err().key, "extra");
        assert_eq!(read("node = 1\ncounts = 4\ninner = { a = 1.0, b = \"x\" }").unwrap_err().key, "inner.b");
        // A missing key is the section's.
        let e = read("node = 1").unwrap_err();
        assert_eq!((e.key.as_str(), e.message.contains("counts")), ("", true));
        assert_eq!(e.field("drives[1]"), "drives[1]");
    }
}
