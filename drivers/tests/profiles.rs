//! The drive profiles in `config/drives/`: each data sheet reads with
//! [`Eds::parse`], declares what its product's public object list says, object
//! by object, and agrees with itself (CiA 306 §4: the object lists against the
//! object sections, sub-index 0 of arrays and records, `[DeviceInfo]` against
//! the dictionary, PDO mappings against the mapped objects).
//!
//! `generic.eds` is checked for consistency when it is there (another room writes it).

use drivers::eds::{Access, DataType, Eds, SubObject};
use std::collections::{BTreeMap, BTreeSet};

/// Node id the `$NODEID` defaults are evaluated at.
const NODE: u8 = 5;

fn dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/drives")
}

/// A profile: its dictionary and its text (for what [`Eds`] does not keep: the
/// object lists and `SubNumber`).
struct Profile {
    name: &'static str,
    eds: Eds,
    ini: BTreeMap<String, BTreeMap<String, String>>,
}

fn load(name: &'static str) -> Profile {
    let path = dir().join(name);
    let eds = Eds::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let text = std::fs::read_to_string(&path).unwrap();
    Profile { name, eds, ini: sections(&text) }
}

/// The file's sections and keys, lowercased, comments dropped.
fn sections(text: &str) -> BTreeMap<String, BTreeMap<String, String>> {
    let mut out: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let mut current = String::new();
    for raw in text.lines() {
        let l = raw.split(';').next().unwrap_or("").trim();
        if let Some(name) = l.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = name.trim().to_ascii_lowercase();
            out.entry(current.clone()).or_default();
        } else if let Some((k, v)) = l.split_once('=') {
            out.entry(current.clone()).or_default().insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
        }
    }
    out
}

fn number(s: &str) -> i128 {
    drivers::eds::parse_number(s).unwrap_or_else(|e| panic!("{e}")).at(NODE)
}

impl Profile {
    fn sub(&self, index: u16, sub: u8) -> &SubObject {
        self.eds.sub(index, sub).unwrap_or_else(|| panic!("{}: no {index:04X}sub{sub}", self.name))
    }

    fn default(&self, index: u16, sub: u8) -> i128 {
        let s = self.sub(index, sub);
        s.default.unwrap_or_else(|| panic!("{}: {index:04X}sub{sub} has no DefaultValue", self.name)).at(NODE)
    }

    fn subs(&self, index: u16) -> Vec<u8> {
        let o = self.eds.objects.get(&index).unwrap_or_else(|| panic!("{}: no object {index:04X}", self.name));
        o.subs.keys().copied().collect()
    }

    fn object_type(&self, index: u16) -> u8 {
        self.eds.objects[&index].object_type
    }

    /// Check one sub-index's data type, access and PDO-mappable flag.
    fn expect(&self, index: u16, sub: u8, data_type: DataType, access: Access, pdo: bool) {
        let s = self.sub(index, sub);
        assert_eq!(
            (s.data_type, s.access, s.pdo_mappable),
            (data_type, access, pdo),
            "{}: {index:04X}sub{sub} ({})",
            self.name,
            s.name
        );
    }

    /// `[MandatoryObjects]` etc.: the indices listed, with `SupportedObjects` checked.
    fn list(&self, section: &str) -> Vec<u16> {
        let Some(keys) = self.ini.get(&section.to_ascii_lowercase()) else {
            return Vec::new();
        };
        let n = number(keys.get("supportedobjects").unwrap_or_else(|| panic!("{}: [{section}] count", self.name)));
        assert_eq!(
            keys.len() as i128,
            n + 1,
            "{}: [{section}] has SupportedObjects={n} and {} keys",
            self.name,
            keys.len()
        );
        (1..=n)
            .map(|k| {
                let v = keys.get(&k.to_string()).unwrap_or_else(|| panic!("{}: [{section}] lacks {k}=", self.name));
                u16::try_from(number(v)).unwrap()
            })
            .collect()
    }

    fn device_info(&self, key: &str) -> i128 {
        let v = self.eds.device_info.get(&key.to_ascii_lowercase());
        number(v.unwrap_or_else(|| panic!("{}: [DeviceInfo] lacks {key}", self.name)))
    }
}

use Access::{Const, Ro, Rw};
use DataType::{Integer as I, Unsigned as U};

fn is_mapping(index: u16) -> bool {
    matches!(index, 0x1600..=0x17FF | 0x1A00..=0x1BFF)
}

/// What CiA 306 asks of any data sheet, and what follows from CiA 301 for the
/// PDOs: every test here runs on every profile.
fn consistent(p: &Profile) {
    let (m, o, x) = (p.list("MandatoryObjects"), p.list("OptionalObjects"), p.list("ManufacturerObjects"));
    let listed: Vec<u16> = m.iter().chain(&o).chain(&x).copied().collect();
    let unique: BTreeSet<u16> = listed.iter().copied().collect();
    assert_eq!(unique.len(), listed.len(), "{}: an object listed twice (or SupportedObjects short)", p.name);
    let sections: BTreeSet<u16> = p.eds.objects.keys().copied().collect();
    assert_eq!(
        unique.difference(&sections).collect::<Vec<_>>(),
        Vec::<&u16>::new(),
        "{}: listed without a section",
        p.name
    );
    assert_eq!(sections.difference(&unique).collect::<Vec<_>>(), Vec::<&u16>::new(), "{}: section not listed", p.name);
    // CiA 301: device type, error register and identity are mandatory; the
    // manufacturer-specific segment is 0x2000..0x5FFF.
    for i in [0x1000, 0x1001, 0x1018] {
        assert!(m.contains(&i), "{}: {i:04X} is mandatory", p.name);
    }
    assert!(x.iter().all(|i| (0x2000..=0x5FFF).contains(i)), "{}: {x:04X?}", p.name);
    assert!(!m.iter().chain(&o).any(|i| (0x2000..=0x5FFF).contains(i)), "{}", p.name);

    for (&index, object) in &p.eds.objects {
        let subs = p.subs(index);
        match object.object_type {
            7 => assert_eq!(subs, vec![0], "{}: VAR {index:04X} is its own sub-index 0", p.name),
            8 | 9 => {
                let sub0 = p.sub(index, 0);
                assert_eq!(sub0.data_type, U(8), "{}: {index:04X}sub0", p.name);
                let highest = *subs.last().unwrap() as i128;
                if is_mapping(index) {
                    // A mapping's sub-index 0 is the number of entries in use
                    // (CiA 301 7.5.2), at most the entries it has.
                    let n = p.default(index, 0);
                    assert!((0..=highest).contains(&n), "{}: {index:04X} maps {n} of {highest}", p.name);
                } else {
                    assert_eq!(p.default(index, 0), highest, "{}: {index:04X}sub0 is the highest sub-index", p.name);
                    assert!(!sub0.access.writable(), "{}: {index:04X}sub0 is not writable", p.name);
                }
                if object.object_type == 8 {
                    let types: BTreeSet<_> =
                        subs[1..].iter().map(|s| format!("{:?}", p.sub(index, *s).data_type)).collect();
                    assert_eq!(types.len(), 1, "{}: ARRAY {index:04X} has one entry type", p.name);
                }
                let key = format!("{index:04x}");
                if let Some(n) = p.ini.get(&key).and_then(|k| k.get("subnumber")) {
                    assert_eq!(number(n), subs.len() as i128, "{}: [{index:04X}] SubNumber", p.name);
                }
            }
            t => panic!("{}: {index:04X} has object type {t}", p.name),
        }
    }

    // [DeviceInfo] against the dictionary.
    for (key, base) in [("NrOfRXPDO", 0x1400u16), ("NrOfTXPDO", 0x1800)] {
        let comm = (0..0x200).filter(|n| p.eds.has(base + n)).count();
        let map = (0..0x200).filter(|n| p.eds.has(base + 0x200 + n)).count();
        assert_eq!((p.device_info(key), comm, map), (4, 4, 4), "{}: {key}", p.name);
    }
    for (key, sub) in [("VendorNumber", 1), ("ProductNumber", 2), ("RevisionNumber", 3)] {
        assert_eq!(p.device_info(key), p.default(0x1018, sub), "{}: {key} against 1018sub{sub}", p.name);
    }
    assert_eq!(p.device_info("BaudRate_1000"), 1, "{}: the arm's bus runs at 1 Mbit/s", p.name);

    // The PDOs: CiA 301 predefined connection set COB-IDs, and mappings of
    // objects that exist, may be mapped, fit, and go the PDO's way.
    for n in 0..4u16 {
        for (comm, base) in [(0x1400 + n, 0x200 + 0x100 * n), (0x1800 + n, 0x180 + 0x100 * n)] {
            let cob = p.default(comm, 1);
            assert_eq!(cob & 0x7FF, (base + NODE as u16) as i128, "{}: {comm:04X}sub1", p.name);
            p.expect(comm, 1, U(32), Rw, false);
            p.expect(comm, 2, U(8), Rw, false);
        }
        for (mapping, receive) in [(0x1600 + n, true), (0x1A00 + n, false)] {
            assert_eq!(p.subs(mapping), (0..=8).collect::<Vec<u8>>(), "{}: {mapping:04X} takes 8 entries", p.name);
            p.expect(mapping, 0, U(8), Rw, false);
            let mut bits = 0;
            for e in 1..=p.default(mapping, 0) as u8 {
                p.expect(mapping, e, U(32), Rw, false);
                let v = p.default(mapping, e) as u32;
                let (index, sub, len) = ((v >> 16) as u16, (v >> 8) as u8, v as u8);
                let target = p.eds.sub(index, sub).unwrap_or_else(|| panic!("{}: {mapping:04X} maps {v:08X}", p.name));
                assert!(target.pdo_mappable, "{}: {mapping:04X} maps {index:04X}, not mappable", p.name);
                assert_eq!(target.data_type.bits(), Some(len), "{}: {mapping:04X} entry {v:08X}", p.name);
                let way = if receive { target.access.writable() } else { target.access.readable() };
                assert!(way, "{}: {mapping:04X} maps {index:04X} against its access", p.name);
                bits += len as u32;
            }
            assert!(bits <= 64, "{}: {mapping:04X} maps {bits} bits", p.name);
        }
    }
}

/// The objects the CiA 402 cyclic-synchronous-torque set-up reads and writes,
/// with their CiA 301 / CiA 402 types, on every CST profile.
fn cst_objects(p: &Profile) {
    p.expect(0x1000, 0, U(32), Ro, false);
    assert_eq!(p.default(0x1000, 0), 0x0002_0192, "{}: CiA 402 servo drive", p.name);
    p.expect(0x1001, 0, U(8), Ro, p.sub(0x1001, 0).pdo_mappable);
    p.expect(0x1008, 0, DataType::VisibleString, Const, false);
    p.expect(0x1014, 0, U(32), Rw, false);
    assert_eq!(p.default(0x1014, 0), 0x80 + NODE as i128);
    assert_eq!(p.object_type(0x1016), 8, "{}: 0x1016 is an ARRAY", p.name);
    for s in 1..=p.default(0x1016, 0) as u8 {
        p.expect(0x1016, s, U(32), Rw, false);
        assert_eq!(p.default(0x1016, s), 0, "{}: no heartbeat consumed by default", p.name);
    }
    p.expect(0x1017, 0, U(16), Rw, false);
    assert_eq!(p.default(0x1017, 0), 0, "{}: no heartbeat produced by default", p.name);
    assert_eq!((p.object_type(0x1018), p.subs(0x1018)), (9, vec![0, 1, 2, 3, 4]), "{}", p.name);
    for s in 1..=4 {
        p.expect(0x1018, s, U(32), Ro, false);
    }
    p.expect(0x6007, 0, I(16), Rw, false);
    p.expect(0x603F, 0, U(16), Ro, p.sub(0x603F, 0).pdo_mappable);
    p.expect(0x6040, 0, U(16), Rw, true);
    p.expect(0x6041, 0, U(16), Ro, true);
    p.expect(0x6060, 0, I(8), Rw, true);
    p.expect(0x6061, 0, I(8), Ro, true);
    p.expect(0x6064, 0, I(32), Ro, true);
    p.expect(0x606C, 0, I(32), Ro, true);
    p.expect(0x6071, 0, I(16), Rw, true);
    p.expect(0x6072, 0, U(16), Rw, true);
    p.expect(0x6076, 0, U(32), Rw, false);
    p.expect(0x6077, 0, I(16), Ro, true);
    assert_eq!(p.subs(0x60C2), vec![0, 1, 2], "{}", p.name);
    p.expect(0x60C2, 1, U(8), Rw, false);
    p.expect(0x60C2, 2, I(8), Rw, false);
    assert_eq!(p.default(0x60C2, 2), -3, "{}: 0x60C2 in ms", p.name);
    p.expect(0x6502, 0, U(32), Ro, false);
    assert_ne!(p.default(0x6502, 0) & 1 << 9, 0, "{}: 0x6502 bit 9, cyclic synchronous torque", p.name);
}

#[test]
fn epos4_like_declares_the_public_facts() {
    let p = load("epos4-like.eds");
    consistent(&p);
    cst_objects(&p);
    assert_eq!(p.default(0x1018, 1), 0xFB, "maxon's vendor-ID");
    // 0x1005 is const 0x80, and there is neither 0x1006 nor 0x1019: writing
    // 0x1006 gets abort 0x06020000 on this drive.
    p.expect(0x1005, 0, U(32), Const, false);
    assert_eq!(p.default(0x1005, 0), 0x80);
    assert!(!p.eds.has(0x1006) && !p.eds.has(0x1019) && !p.eds.has(0x1007));
    assert_eq!(p.default(0x1016, 0), 2, "two consumer heartbeat entries");
    assert_eq!(p.subs(0x1029), vec![0, 1]);
    p.expect(0x1029, 1, U(8), Rw, false);
    for n in 0..4 {
        assert_eq!(p.subs(0x1400 + n), vec![0, 1, 2], "RPDO{} has no event timer", n + 1);
        assert_eq!(p.subs(0x1800 + n), vec![0, 1, 2, 3, 5], "TPDO{}", n + 1);
        p.expect(0x1800 + n, 3, U(16), Rw, false);
    }
    assert_eq!(p.default(0x1800, 1), 0x180 + NODE as i128, "TPDO1 valid");
    for n in 1..4 {
        let cob = p.default(0x1800 + n, 1);
        assert_eq!(cob, 0x8000_0180 + 0x100 * n as i128 + NODE as i128, "TPDO{} disabled (bit 31)", n + 1);
        assert!(p.default(0x1800 + n, 3) > 0, "TPDO{} carries an inhibit time", n + 1);
    }
    let tq = p.sub(0x6071, 0);
    assert_eq!((tq.low.map(|n| n.at(0)), tq.high.map(|n| n.at(0))), (Some(-2000), Some(2000)));
    assert_eq!(p.default(0x6502, 0), 0x3A5, "pp, pv, hm, csp, csv, cst");
    assert_eq!(p.sub(0x1005, 0).name, "COB-ID SYNC");
    assert!(p.list("ManufacturerObjects").contains(&0x3001));
}

#[test]
fn elmo_like_declares_the_public_facts() {
    let p = load("elmo-like.eds");
    consistent(&p);
    cst_objects(&p);
    assert_eq!(p.default(0x1018, 1), 0x9A, "Elmo's vendor-ID");
    assert_eq!(p.default(0x1018, 3), 0x0001_03E8, "revision major << 16 | minor");
    p.expect(0x1005, 0, U(32), Rw, false);
    assert_eq!(p.default(0x1005, 0), 0x80);
    p.expect(0x1006, 0, U(32), Rw, false);
    assert_eq!(p.default(0x1006, 0), 0);
    assert_eq!(p.default(0x1016, 0), 1, "one consumer heartbeat entry");
    assert!(!p.eds.has(0x1029));
    for n in 0..4 {
        assert_eq!(p.subs(0x1400 + n), vec![0, 1, 2], "RPDO{}: no event timer in the list", n + 1);
        assert_eq!(p.subs(0x1800 + n), vec![0, 1, 2, 3], "TPDO{}", n + 1);
    }
    // RPDO2 and TPDO2 carry the 64-bit binary interpreter, event-driven, no RTR.
    assert_eq!(p.default(0x1401, 1), 0x4000_0300 + NODE as i128);
    assert_eq!(p.default(0x1401, 2), 254);
    assert_eq!(p.default(0x1601, 1), 0x2012_0040);
    assert_eq!(p.default(0x1A01, 1), 0x2013_0040);
    p.expect(0x2012, 0, U(64), Rw, true);
    p.expect(0x2013, 0, U(64), Ro, true);
    assert!(!p.sub(0x603F, 0).pdo_mappable);
    assert_eq!(p.default(0x6502, 0), 0x3ED, "pp, pv, tq, hm, ip, csp, csv, cst");
    assert_eq!(p.list("ManufacturerObjects"), vec![0x2012, 0x2013]);
}

#[test]
fn the_two_profiles_differ_where_the_products_do() {
    let (epos, elmo) = (load("epos4-like.eds"), load("elmo-like.eds"));
    assert_ne!(epos.default(0x1018, 1), elmo.default(0x1018, 1));
    assert_ne!(epos.sub(0x1005, 0).access, elmo.sub(0x1005, 0).access);
    assert_ne!(epos.eds.has(0x1006), elmo.eds.has(0x1006));
    assert_ne!(epos.default(0x1016, 0), elmo.default(0x1016, 0));
    assert_ne!(epos.default(0x6502, 0), elmo.default(0x6502, 0));
}

#[test]
fn generic_profile_is_consistent_when_present() {
    let path = dir().join("generic.eds");
    if !path.exists() {
        eprintln!("{}: absent, skipped", path.display());
        return;
    }
    let p = load("generic.eds");
    consistent(&p);
}

#[test]
fn a_listed_object_without_a_section_is_caught() {
    // The consistency check itself: an object listed but missing, and a
    // section not listed, each fail it.
    let text = std::fs::read_to_string(dir().join("elmo-like.eds")).unwrap();
    for broken in [
        text.replace("SupportedObjects=2\n1=0x2012\n2=0x2013", "SupportedObjects=3\n1=0x2012\n2=0x2013\n3=0x2014"),
        text.replace("SupportedObjects=2\n1=0x2012\n2=0x2013", "SupportedObjects=1\n1=0x2012"),
        text.replace("[1016sub0]\nParameterName=Highest sub-index supported\nObjectType=0x7\nDataType=0x0005\nAccessType=ro\nDefaultValue=1",
            "[1016sub0]\nParameterName=Highest sub-index supported\nObjectType=0x7\nDataType=0x0005\nAccessType=ro\nDefaultValue=2"),
    ] {
        assert_ne!(broken, text, "the edit applies");
        let p = Profile { name: "broken", eds: Eds::parse(&broken, "broken.eds").unwrap(), ini: sections(&broken) };
        assert!(std::panic::catch_unwind(|| consistent(&p)).is_err());
    }
}
