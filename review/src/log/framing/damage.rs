//! What a damaged log lost, said so that a reader of the report can weigh it.

use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;

/// One damaged place in a log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Damage {
    /// The kind of record (or stretch) that is damaged: "chunk", "metadata", …
    pub record: &'static str,
    /// Its byte offset in the file.
    pub at: u64,
    /// What is wrong with it.
    pub what: String,
    /// What it cost.
    pub lost: Lost,
    /// Trial time a damaged chunk covered, s, as its (unverified) header says.
    pub span: Option<(f64, f64)>,
}

/// Messages a damaged place cost.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Lost {
    /// None: the damage is in bytes the reader does not use, or was worked around.
    Nothing,
    /// Some, but the file does not say how many.
    Unknown,
    /// This many per topic (from the message indexes that follow a chunk).
    Messages(BTreeMap<String, u64>),
}

impl Lost {
    /// Add `n` messages of `topic`.
    pub fn add(&mut self, topic: &str, n: u64) {
        if !matches!(self, Lost::Messages(_)) {
            *self = Lost::Messages(BTreeMap::new());
        }
        if let Lost::Messages(m) = self {
            *m.entry(topic.to_string()).or_default() += n;
        }
    }
}

/// `n` with thousands separators: 1,000.
pub fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::with_capacity(s.len() + s.len() / 3);
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// "1,000 records (/can 500, /control 250, /timing 250)".
pub fn counts(m: &BTreeMap<String, u64>) -> String {
    let total: u64 = m.values().sum();
    let each: Vec<String> = m.iter().map(|(t, n)| format!("{t} {}", thousands(*n))).collect();
    format!("{} records ({})", thousands(total), each.join(", "))
}

impl fmt::Display for Lost {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Lost::Nothing => write!(f, "no records lost"),
            Lost::Unknown => write!(f, "an unknown number of records lost"),
            Lost::Messages(m) => write!(f, "{} lost", counts(m)),
        }
    }
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} at byte {}", self.record, thousands(self.at))?;
        if let Some((a, b)) = self.span {
            write!(f, " (t {a:.3}–{b:.3} s)")?;
        }
        write!(f, ": {}; {}", self.what, self.lost)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damage_reads_as_a_sentence() {
        let mut lost = Lost::Unknown;
        lost.add("/control", 250);
        lost.add("/can", 750);
        let d = Damage { record: "chunk", at: 59448, what: "CRC mismatch".into(), lost, span: Some((1.02, 1.262)) };
        assert_eq!(
            d.to_string(),
            "chunk at byte 59,448 (t 1.020–1.262 s): CRC mismatch; 1,000 records (/can 750, /control 250) lost"
        );
        assert_eq!(thousands(1_234_567), "1,234,567");
        assert_eq!(thousands(999), "999");
    }
}
