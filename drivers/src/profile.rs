//! A drive profile: what one product's object dictionary holds, as its CiA 306
//! EDS/DCF says, in the terms the master's set-up asks about.
//!
//! The master never assumes an object: it asks the profile whether the drive has
//! it, whether it may be written, whether it may be mapped into a PDO and within
//! which limits, and plans its set-up from the answers ([`crate::master::plan`]).
//! A drive without a data sheet of its own uses the built-in generic profile: the
//! dictionary of a CiA 402 cyclic-synchronous-torque drive as the emulator serves it.

use crate::eds::{Access, DataType, Eds, EdsError, SubObject};
use std::path::Path;

/// The built-in generic CiA 402 CST profile (`profile = "generic"`).
pub const GENERIC_NAME: &str = "generic";

/// One drive's profile.
#[derive(Clone, PartialEq)]
pub struct Profile {
    /// Where it came from (a file path, or `generic`), for messages.
    pub origin: String,
    eds: Eds,
}

impl std::fmt::Debug for Profile {
    /// The origin and the size: a whole dictionary in a debug print helps nobody.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Profile({}, {} objects)", self.origin, self.eds.objects.len())
    }
}

impl Profile {
    /// The profile a data sheet describes.
    pub fn from_eds(eds: Eds) -> Profile {
        Profile { origin: eds.origin.clone(), eds }
    }

    /// Read an EDS or DCF file.
    pub fn load(path: &Path) -> Result<Profile, EdsError> {
        Eds::load(path).map(Profile::from_eds)
    }

    /// The built-in generic profile.
    pub fn generic() -> Profile {
        // The text is part of this crate and read by its tests; a failure here is a
        // build defect, not input from outside.
        let eds = Eds::parse(crate::device::profile::GENERIC_EDS, GENERIC_NAME).unwrap_or_default();
        Profile { origin: GENERIC_NAME.into(), eds }
    }

    /// The data sheet itself.
    pub fn eds(&self) -> &Eds {
        &self.eds
    }

    /// The sub-index, if the drive has it.
    pub fn sub(&self, index: u16, sub: u8) -> Option<&SubObject> {
        self.eds.sub(index, sub)
    }

    /// True when the drive has the object at all.
    pub fn has(&self, index: u16) -> bool {
        self.eds.has(index)
    }

    /// True when the master may read `index:sub` by SDO.
    pub fn readable(&self, index: u16, sub: u8) -> bool {
        self.sub(index, sub).is_some_and(|s| s.access.readable())
    }

    /// True when the master may write `index:sub` by SDO.
    pub fn writable(&self, index: u16, sub: u8) -> bool {
        self.sub(index, sub).is_some_and(|s| s.access.writable())
    }

    /// Why `index:sub` cannot be mapped into a PDO of `bits` bits, if it cannot.
    pub fn unmappable(&self, index: u16, sub: u8, bits: u8) -> Option<String> {
        let Some(s) = self.sub(index, sub) else {
            return Some(format!("0x{index:04X}:{sub:02X} absent"));
        };
        if !s.pdo_mappable {
            return Some(format!("0x{index:04X}:{sub:02X} ({}) is not PDO-mappable", s.name));
        }
        match s.data_type.bits() {
            Some(b) if b == bits => None,
            Some(b) => Some(format!("0x{index:04X}:{sub:02X} ({}) is {b} bits, the mapping says {bits}", s.name)),
            None => Some(format!("0x{index:04X}:{sub:02X} ({}) has no fixed size", s.name)),
        }
    }

    /// How many entries the mapping object `index` (0x1600+n, 0x1A00+n) takes: the
    /// HighLimit of its sub 0 where given, else its highest entry sub-index.
    pub fn mapping_capacity(&self, index: u16) -> u8 {
        let Some(o) = self.eds.objects.get(&index) else { return 0 };
        let declared = o.subs.get(&0).and_then(|s| s.high).map(|h| h.at(0));
        let present = o.subs.keys().copied().filter(|&s| s > 0).max().unwrap_or(0);
        match declared {
            Some(h) => u8::try_from(h).unwrap_or(u8::MAX).min(present),
            None => present,
        }
    }

    /// The value range of `index:sub` for a drive at `node`: its Low/HighLimit,
    /// else the range of its data type.
    pub fn range(&self, index: u16, sub: u8, node: u8) -> Option<(i128, i128)> {
        let s = self.sub(index, sub)?;
        let (lo, hi) = match s.data_type {
            DataType::Integer(b) if b <= 64 => (-(1i128 << (b - 1)), (1i128 << (b - 1)) - 1),
            DataType::Unsigned(b) if b <= 64 => (0, (1i128 << b) - 1),
            DataType::Boolean => (0, 1),
            _ => return None,
        };
        let lo = s.low.map_or(lo, |l| l.at(node).max(lo));
        let hi = s.high.map_or(hi, |h| h.at(node).min(hi));
        Some((lo, hi))
    }

    /// The value a DCF commissions for `index:sub`, else its default, for `node`.
    pub fn value(&self, index: u16, sub: u8, node: u8) -> Option<i128> {
        let s = self.sub(index, sub)?;
        s.value.or(s.default).map(|v| v.at(node))
    }

    /// True when `index:sub` is a constant the master cannot change.
    pub fn is_const(&self, index: u16, sub: u8) -> bool {
        self.sub(index, sub).is_some_and(|s| s.access == Access::Const)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPOS4ISH: &str = "\
[1005]
ParameterName=COB-ID SYNC
ObjectType=0x7
DataType=0x0007
AccessType=const
DefaultValue=0x80
PDOMapping=0

[1600]
ParameterName=RPDO1 mapping
ObjectType=0x8
SubNumber=4

[1600sub0]
ParameterName=Number of mapped objects
DataType=0x0005
AccessType=rw
DefaultValue=2
LowLimit=0
HighLimit=3

[1600sub1]
ParameterName=1st
DataType=0x0007
AccessType=rw
DefaultValue=0x60400010

[1600sub2]
ParameterName=2nd
DataType=0x0007
AccessType=rw

[1600sub3]
ParameterName=3rd
DataType=0x0007
AccessType=rw

[6071]
ParameterName=Target torque
ObjectType=0x7
DataType=0x0003
AccessType=rww
LowLimit=-2000
HighLimit=2000
PDOMapping=1

[6076]
ParameterName=Motor rated torque
ObjectType=0x7
DataType=0x0007
AccessType=rw
PDOMapping=0
";

    fn p() -> Profile {
        Profile::from_eds(Eds::parse(EPOS4ISH, "t.eds").unwrap())
    }

    #[test]
    fn answers_from_the_data_sheet() {
        let p = p();
        assert!(p.has(0x1005) && !p.has(0x1006));
        assert!(p.readable(0x1005, 0) && !p.writable(0x1005, 0) && p.is_const(0x1005, 0));
        assert_eq!(p.range(0x6071, 0, 1), Some((-2000, 2000)));
        assert_eq!(p.range(0x6076, 0, 1), Some((0, u32::MAX as i128)));
        assert_eq!(p.value(0x1005, 0, 3), Some(0x80));
        assert_eq!(p.mapping_capacity(0x1600), 3);
        assert_eq!(p.mapping_capacity(0x1A00), 0);
        assert_eq!(p.unmappable(0x6071, 0, 16), None);
        assert!(p.unmappable(0x6071, 0, 32).unwrap().contains("16 bits"));
        assert!(p.unmappable(0x6076, 0, 32).unwrap().contains("not PDO-mappable"));
        assert!(p.unmappable(0x6040, 0, 16).unwrap().contains("absent"));
    }

    #[test]
    fn the_generic_profile_reads() {
        let g = Profile::generic();
        assert!(g.has(0x6071) && g.has(0x1016) && g.has(0x6502), "{:?}", g.eds().objects.keys());
    }
}
