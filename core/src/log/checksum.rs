//! The `trial` metadata's own checksum.
//!
//! MCAP's CRCs cover chunks, and the data section as a whole only once the writer
//! finished; the metadata record lies outside every chunk, so the log of a killed
//! trial would carry its config (the bit rate, the arm, the contour) with nothing
//! to check it by. The writer adds one entry, `checksum` = `crc32:XXXXXXXX`: the
//! CRC-32 (IEEE, as MCAP's own) of every other entry in key order, each encoded as
//! MCAP encodes a map entry (u32 little-endian length and the bytes of the key,
//! then of the value). It guards against damage, not against someone editing the
//! file (who can recompute it).

use std::collections::BTreeMap;

/// The entry that holds the checksum.
pub const KEY: &str = "checksum";

fn crc(entries: &BTreeMap<String, String>) -> String {
    let mut h = crc32fast::Hasher::new();
    for (k, v) in entries.iter().filter(|(k, _)| k.as_str() != KEY) {
        for s in [k, v] {
            h.update(&(s.len() as u32).to_le_bytes());
            h.update(s.as_bytes());
        }
    }
    format!("crc32:{:08x}", h.finalize())
}

/// `entries` with their checksum added.
pub fn seal(entries: &BTreeMap<String, String>) -> BTreeMap<String, String> {
    let mut out = entries.clone();
    out.insert(KEY.into(), crc(entries));
    out
}

/// Whether `entries` carry a checksum, and whether it matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seal {
    /// It matches.
    Matches,
    /// It does not: the record is damaged.
    Mismatch,
    /// There is none (a log written before the checksum was added).
    Absent,
}

/// Check the checksum of `entries`.
pub fn check(entries: &BTreeMap<String, String>) -> Seal {
    match entries.get(KEY) {
        None => Seal::Absent,
        Some(c) if *c == crc(entries) => Seal::Matches,
        Some(_) => Seal::Mismatch,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn any_changed_byte_breaks_the_seal() {
        let mut m = BTreeMap::new();
        m.insert("bitrate".to_string(), "1000000".to_string());
        m.insert("config".to_string(), "[bus]\nbitrate = 1000000\n".to_string());
        let sealed = seal(&m);
        assert_eq!(check(&sealed), Seal::Matches);
        assert_eq!(check(&m), Seal::Absent);
        let mut bad = sealed.clone();
        bad.insert("bitrate".into(), "5000000".into());
        assert_eq!(check(&bad), Seal::Mismatch);
        // Moving a byte from a key to its value changes the encoding too.
        let mut moved = BTreeMap::new();
        moved.insert("bitrat".to_string(), "e1000000".to_string());
        moved.insert("config".to_string(), m["config"].clone());
        moved.insert(KEY.to_string(), sealed[KEY].clone());
        assert_eq!(check(&moved), Seal::Mismatch);
    }
}
