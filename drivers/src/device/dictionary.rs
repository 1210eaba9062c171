//! The object dictionary of a device as a data sheet describes it (CiA 301 §7.4,
//! read from a CiA 306 EDS/DCF): every object and sub-index the sheet lists, with
//! its data type, access type, PDO-mappable flag, value and limits, and nothing
//! else.
//!
//! This module knows only the generic rules every sub-index follows over SDO
//! (existence, access, length, limits; CiA 301 §7.2.4.3.17 abort codes). What an
//! object *means* (the power state machine behind 0x6040, PDO set-up rules, …) is
//! the device's business ([`super::objects`]).

use super::abort;
use crate::canopen::sdo::AbortCode;
use crate::eds::{Access, DataType, Eds, EdsError, Number, SubObject};

/// How a sub-index holds its value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Value {
    /// A number of `width` bytes, kept as its little-endian bit pattern.
    Num(u64),
    /// A string or domain (any length).
    Bytes(Vec<u8>),
}

/// One sub-index of the dictionary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// CiA 301 data type.
    pub data_type: DataType,
    /// Who may read and write it over SDO.
    pub access: Access,
    /// May a PDO carry it.
    pub pdo_mappable: bool,
    /// `LowLimit`, resolved for the node.
    pub low: Option<i128>,
    /// `HighLimit`, resolved for the node.
    pub high: Option<i128>,
    /// Current value.
    pub value: Value,
    /// The line of its section in the data sheet, for messages.
    pub line: usize,
}

impl Entry {
    /// Width in bytes of a numeric value (`None` for strings and domains).
    pub fn width(&self) -> Option<usize> {
        width_of(self.data_type)
    }

    /// The raw (little-endian bit pattern) value of a numeric entry; 0 for strings.
    pub fn raw(&self) -> u64 {
        match self.value {
            Value::Num(v) => v,
            Value::Bytes(_) => 0,
        }
    }

    /// The value as the bytes an SDO upload carries.
    pub fn bytes(&self) -> Vec<u8> {
        match (&self.value, self.width()) {
            (Value::Num(v), Some(w)) => v.to_le_bytes()[..w].to_vec(),
            (Value::Num(_), None) => Vec::new(),
            (Value::Bytes(b), _) => b.clone(),
        }
    }

    /// The value a number of this type has as an integer (sign-extended for the
    /// signed types).
    pub fn signed(&self, raw: u64) -> i128 {
        match self.data_type {
            DataType::Integer(bits) => {
                let shift = 64 - bits as u32;
                (((raw << shift) as i64) >> shift) as i128
            }
            _ => raw as i128,
        }
    }

    /// Check an SDO download of `data` against the type's length and the limits
    /// (CiA 301 Table 22: 0x06070012/13 too long/short, 0x06090031/32 too
    /// high/low), and give the value to store.
    pub fn check_write(&self, data: &[u8]) -> Result<Value, AbortCode> {
        let Some(w) = self.width() else {
            return Ok(Value::Bytes(data.to_vec()));
        };
        match data.len().cmp(&w) {
            std::cmp::Ordering::Greater => return Err(abort::TOO_LONG),
            std::cmp::Ordering::Less => return Err(abort::TOO_SHORT),
            std::cmp::Ordering::Equal => {}
        }
        let mut b = [0u8; 8];
        b[..w].copy_from_slice(data);
        let raw = u64::from_le_bytes(b);
        self.check_limits(raw)?;
        Ok(Value::Num(raw))
    }

    /// `LowLimit` ≤ value ≤ `HighLimit`, else 0x06090032 / 0x06090031.
    pub fn check_limits(&self, raw: u64) -> Result<(), AbortCode> {
        let v = self.signed(raw);
        if self.high.is_some_and(|h| v > h) {
            return Err(AbortCode::VALUE_TOO_HIGH);
        }
        if self.low.is_some_and(|l| v < l) {
            return Err(AbortCode::VALUE_TOO_LOW);
        }
        if self.data_type == DataType::Boolean && raw > 1 {
            return Err(AbortCode::VALUE_INVALID);
        }
        Ok(())
    }
}

/// Bytes of a numeric CiA 301 type as it travels over SDO.
fn width_of(t: DataType) -> Option<usize> {
    match t {
        DataType::Boolean => Some(1),
        DataType::Integer(b) | DataType::Unsigned(b) => Some(b.div_ceil(8) as usize),
        DataType::Real32 => Some(4),
        DataType::Real64 => Some(8),
        _ => None,
    }
}

/// The range of values a numeric type holds, as integers.
fn range_of(t: DataType) -> Option<(i128, i128)> {
    match t {
        DataType::Boolean => Some((0, 1)),
        DataType::Integer(b) => Some((-(1i128 << (b - 1)), (1i128 << (b - 1)) - 1)),
        DataType::Unsigned(b) => Some((0, (1i128 << b) - 1)),
        _ => None,
    }
}

/// Every sub-index of a device, sorted by (index, sub-index).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Dictionary {
    entries: Vec<Entry>,
    origin: String,
}

impl Dictionary {
    /// The dictionary `eds` describes for `node`: values from `ParameterValue`
    /// (a DCF's) or else `DefaultValue`, `$NODEID` resolved (CiA 306 §4.6), limits
    /// resolved the same way. A value that does not fit its type, or lies outside
    /// its own limits, is an error naming the file and line.
    pub fn from_eds(eds: &Eds, node: u8) -> Result<Dictionary, EdsError> {
        let mut entries = Vec::new();
        for (&index, object) in &eds.objects {
            for (&sub, s) in &object.subs {
                entries.push(entry_of(eds, index, sub, s, node)?);
            }
        }
        Ok(Dictionary { entries, origin: eds.origin.clone() })
    }

    /// The data sheet the dictionary came from.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// All entries, in order.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// True when the object exists (with any sub-index).
    pub fn has_object(&self, index: u16) -> bool {
        let i = self.entries.partition_point(|e| e.index < index);
        self.entries.get(i).is_some_and(|e| e.index == index)
    }

    /// The slot of `index:sub`, or the abort code an SDO access to it gets
    /// (0x06020000 no object, 0x06090011 no sub-index).
    pub fn slot(&self, index: u16, sub: u8) -> Result<usize, AbortCode> {
        match self.entries.binary_search_by(|e| (e.index, e.sub).cmp(&(index, sub))) {
            Ok(i) => Ok(i),
            Err(_) if self.has_object(index) => Err(AbortCode::NO_SUBINDEX),
            Err(_) => Err(AbortCode::NO_OBJECT),
        }
    }

    /// The slot of `index:sub`, if it exists.
    pub fn find(&self, index: u16, sub: u8) -> Option<usize> {
        self.slot(index, sub).ok()
    }

    /// The entry in `slot`.
    pub fn entry(&self, slot: usize) -> &Entry {
        &self.entries[slot]
    }

    /// The raw value of `index:sub`, if it exists.
    pub fn get(&self, index: u16, sub: u8) -> Option<u64> {
        self.find(index, sub).map(|s| self.entries[s].raw())
    }

    /// Set the value in `slot` (the caller checked it).
    pub fn set(&mut self, slot: usize, value: Value) {
        self.entries[slot].value = value;
    }

    /// Set a numeric `index:sub` if it exists (owner overrides, PDO mirrors).
    pub fn set_num(&mut self, index: u16, sub: u8, raw: u64) {
        if let Some(s) = self.find(index, sub) {
            self.entries[s].value = Value::Num(raw);
        }
    }

    /// Set a string `index:sub` if it exists.
    pub fn set_bytes(&mut self, index: u16, sub: u8, bytes: &[u8]) {
        if let Some(s) = self.find(index, sub) {
            self.entries[s].value = Value::Bytes(bytes.to_vec());
        }
    }

    /// Take the values of the objects in `range` from `other` (a reset of the
    /// communication area, CiA 301 §7.3.2.2.2, takes 0x1000..=0x1FFF from the
    /// power-on dictionary).
    pub fn restore(&mut self, other: &Dictionary, range: std::ops::RangeInclusive<u16>) {
        for (e, o) in self.entries.iter_mut().zip(&other.entries) {
            if range.contains(&e.index) {
                e.value = o.value.clone();
            }
        }
    }

    /// An error about `slot`'s line in the data sheet.
    pub fn error(&self, slot: usize, message: String) -> EdsError {
        EdsError { origin: self.origin.clone(), line: self.entries[slot].line, message }
    }
}

fn entry_of(eds: &Eds, index: u16, sub: u8, s: &SubObject, node: u8) -> Result<Entry, EdsError> {
    let at = |k: &str| format!("[{index:04X}sub{sub:X}] {k}");
    let err = |message: String| EdsError { origin: eds.origin.clone(), line: s.line, message };
    let resolve = |n: Option<Number>| n.map(|n| n.at(node));
    let (low, high) = (resolve(s.low), resolve(s.high));
    let value = match width_of(s.data_type) {
        None => Value::Bytes(Vec::new()),
        Some(w) => {
            let v = resolve(s.value.or(s.default)).unwrap_or(0);
            let raw = match range_of(s.data_type) {
                Some((lo, hi)) => {
                    // Unsigned values may be written as their bit pattern, signed
                    // ones too (0xFFFF for -1 in an INTEGER16).
                    let fits = (lo..=hi).contains(&v) || (lo < 0 && (0..=(hi - lo)).contains(&v));
                    if !fits {
                        return Err(err(format!("{} {v} does not fit {:?}", at("value"), s.data_type)));
                    }
                    (v as u64) & mask(w)
                }
                None => v as u64,
            };
            let e = Entry {
                index,
                sub,
                data_type: s.data_type,
                access: s.access,
                pdo_mappable: s.pdo_mappable,
                low,
                high,
                value: Value::Num(raw),
                line: s.line,
            };
            if let (Some(l), Some(h)) = (low, high) {
                if l > h {
                    return Err(err(format!("{} LowLimit {l} is above HighLimit {h}", at(""))));
                }
            }
            if e.check_limits(raw).is_err() {
                return Err(err(format!(
                    "{} {} lies outside LowLimit..HighLimit ({:?}..{:?})",
                    at("value"),
                    e.signed(raw),
                    low,
                    high
                )));
            }
            return Ok(e);
        }
    };
    Ok(Entry {
        index,
        sub,
        data_type: s.data_type,
        access: s.access,
        pdo_mappable: s.pdo_mappable,
        low,
        high,
        value,
        line: s.line,
    })
}

fn mask(width: usize) -> u64 {
    if width >= 8 {
        u64::MAX
    } else {
        (1u64 << (8 * width)) - 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHEET: &str = "\
[1017]
ParameterName=Producer heartbeat time
ObjectType=0x7
DataType=0x0006
AccessType=rw
DefaultValue=0
[1018]
ObjectType=0x9
[1018sub0]
DataType=0x0005
AccessType=ro
DefaultValue=4
[1800sub1]
DataType=0x0007
AccessType=rw
DefaultValue=$NODEID+0x180
ParameterValue=0x80000000+$NODEID
[1800]
ObjectType=0x9
[6071]
DataType=0x0003
AccessType=rww
DefaultValue=0xFFFF
LowLimit=-2000
HighLimit=2000
[1008]
DataType=0x0009
AccessType=const
";

    #[test]
    fn values_types_and_lookups() {
        let d = Dictionary::from_eds(&Eds::parse(SHEET, "t.eds").unwrap(), 3).unwrap();
        assert_eq!(d.slot(0x2000, 0), Err(AbortCode::NO_OBJECT));
        assert_eq!(d.slot(0x1018, 1), Err(AbortCode::NO_SUBINDEX));
        assert_eq!(d.get(0x1018, 0), Some(4));
        // A DCF's ParameterValue wins over the default; $NODEID is the node's.
        assert_eq!(d.get(0x1800, 1), Some(0x8000_0003));
        // 0xFFFF written for an INTEGER16 is −1.
        let tq = d.entry(d.find(0x6071, 0).unwrap());
        assert_eq!(tq.signed(tq.raw()), -1);
        assert_eq!(tq.bytes(), vec![0xFF, 0xFF]);
        assert_eq!(tq.check_write(&2001i16.to_le_bytes()), Err(AbortCode::VALUE_TOO_HIGH));
        assert_eq!(tq.check_write(&(-2001i16).to_le_bytes()), Err(AbortCode::VALUE_TOO_LOW));
        assert_eq!(tq.check_write(&[1]), Err(abort::TOO_SHORT));
        assert_eq!(tq.check_write(&[1, 0, 0]), Err(abort::TOO_LONG));
        assert_eq!(tq.check_write(&(-2000i16).to_le_bytes()), Ok(Value::Num(0xF830)));
        assert_eq!(d.entry(d.find(0x1008, 0).unwrap()).bytes(), Vec::<u8>::new());
    }

    #[test]
    fn a_value_that_does_not_fit_names_its_line() {
        let bad = SHEET.replace("DefaultValue=4", "DefaultValue=300");
        let e = Dictionary::from_eds(&Eds::parse(&bad, "t.eds").unwrap(), 1).unwrap_err();
        assert_eq!(e.line, bad.lines().position(|l| l == "[1018sub0]").unwrap() + 1);
        assert!(e.to_string().starts_with("t.eds:") && e.message.contains("300"), "{e}");
        let out = SHEET.replace("DefaultValue=0xFFFF", "DefaultValue=2500");
        let e = Dictionary::from_eds(&Eds::parse(&out, "t.eds").unwrap(), 1).unwrap_err();
        assert!(e.message.contains("[6071sub0]") && e.message.contains("LowLimit"), "{e}");
    }
}
