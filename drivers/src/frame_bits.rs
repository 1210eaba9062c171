//! How many bits a classic CAN frame occupies on the wire, from its actual bits,
//! and the order in which frames win arbitration: pure functions, for a bus model
//! that takes a real bus's time.
//!
//! The frame format is ISO 11898-1's classical base (11-bit) and extended (29-bit)
//! data and remote frames:
//!
//! ```text
//! base:     SOF | ID[10:0] RTR | IDE r0 DLC[3:0] | data | CRC[14:0] | CRC-del | ACK ACK-del | EOF×7 | IFS×3
//! extended: SOF | ID[28:18] SRR IDE ID[17:0] RTR | r1 r0 DLC[3:0] | data | CRC[14:0] | …the same tail
//! ```
//!
//! SOF, IDE of a base frame, r0, r1 and a data frame's RTR are dominant (0);
//! SRR and an extended frame's IDE are recessive (1). The CRC is CRC-15 (generator
//! x¹⁵+x¹⁴+x¹⁰+x⁸+x⁷+x⁴+x³+1, 0x4599, register starting at 0) over the unstuffed
//! bits from SOF to the end of the data field. From SOF to the end of the CRC
//! sequence the transmitter inserts a bit of the opposite level after five equal
//! consecutive bits, and a stuff bit counts toward the next run (so runs of
//! dominant bits make a stuff bit every four bits after the first five). The CRC
//! delimiter, the ACK field, EOF and the three bits of intermission (the
//! interframe space the next frame must wait for) are fixed and never stuffed.
//!
//! Without stuffing a base frame is 47 + 8n bits and an extended one 67 + 8n,
//! n data bytes (intermission included); the stuffed span is 34 + 8n and 54 + 8n
//! bits, so stuffing adds at most ⌊(34 + 8n − 1)/4⌋ and ⌊(54 + 8n − 1)/4⌋ bits
//! ([`max_bits`]). [`crate::frame::worst_case_bits`] is that bound for base frames.

use crate::Frame;

/// The interframe space's intermission: three recessive bits after EOF before the
/// bus may carry the next SOF (ISO 11898-1).
pub const INTERMISSION_BITS: u32 = 3;

/// The fixed tail after the CRC sequence: CRC delimiter, ACK slot, ACK delimiter,
/// seven EOF bits and the intermission.
pub const TAIL_BITS: u32 = 1 + 2 + 7 + INTERMISSION_BITS;

/// One frame's bits on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameBits {
    /// The unstuffed bits from SOF to the end of the CRC sequence (34 + 8n base,
    /// 54 + 8n extended).
    pub stuffed_span: u32,
    /// Stuff bits the transmitter inserts in that span.
    pub stuff: u32,
    /// Everything: the span, its stuff bits and the fixed tail through the
    /// intermission ([`TAIL_BITS`]). The next frame's SOF can come this many bit
    /// times after this one's.
    pub total: u32,
    /// The frame's CRC-15.
    pub crc: u16,
}

impl FrameBits {
    /// Bit times from SOF to the end of EOF: when the frame is valid for its
    /// receivers (ISO 11898-1: at the end of EOF), before the intermission.
    pub fn to_end_of_frame(&self) -> u32 {
        self.total - INTERMISSION_BITS
    }
}

/// A bit sequence of up to 128 bits, most significant first (an extended frame's
/// stuffed span is at most 54 + 64 = 118 bits).
#[derive(Clone, Copy)]
struct Bits {
    v: u128,
    len: u32,
}

impl Bits {
    fn push(&mut self, value: u64, n: u32) {
        let mask = if n >= 64 { u64::MAX } else { (1u64 << n) - 1 };
        self.v = (self.v << n) | (value & mask) as u128;
        self.len += n;
    }

    /// Bit `i` from the first one pushed.
    fn get(&self, i: u32) -> bool {
        (self.v >> (self.len - 1 - i)) & 1 == 1
    }
}

/// CRC-15/CAN of the first `n` bits of `b`: the shift register of ISO 11898-1
/// (CRCNXT = bit XOR CRC_RG(14); shift left; XOR 0x4599 when CRCNXT).
fn crc15(b: &Bits, n: u32) -> u16 {
    let mut crc: u16 = 0;
    for i in 0..n {
        let next = b.get(i) ^ (crc & 0x4000 != 0);
        crc = (crc << 1) & 0x7FFF;
        if next {
            crc ^= 0x4599;
        }
    }
    crc
}

/// The unstuffed bits from SOF to the end of the data field.
fn head(f: &Frame) -> Bits {
    let mut b = Bits { v: 0, len: 0 };
    b.push(0, 1); // SOF
    let rtr = f.is_remote() as u64;
    let id = f.raw_id() as u64;
    if f.is_extended() {
        b.push(id >> 18, 11); // base id
        b.push(1, 1); // SRR, recessive
        b.push(1, 1); // IDE, recessive: extended
        b.push(id & 0x3_FFFF, 18); // id extension
        b.push(rtr, 1);
        b.push(0, 2); // r1, r0
    } else {
        b.push(id, 11);
        b.push(rtr, 1);
        b.push(0, 2); // IDE (dominant: base), r0
    }
    b.push(f.len().min(8) as u64, 4); // DLC: a remote frame's is the length asked for
    for &byte in f.data() {
        b.push(byte as u64, 8);
    }
    b
}

/// Stuff bits in the first `n` bits of `b`: one after every five equal bits, the
/// stuff bit itself starting the next run.
fn stuff_bits(b: &Bits, n: u32) -> u32 {
    let (mut stuff, mut run, mut last) = (0, 0u32, None);
    for i in 0..n {
        let bit = b.get(i);
        if Some(bit) == last {
            run += 1;
        } else {
            last = Some(bit);
            run = 1;
        }
        if run == 5 {
            stuff += 1;
            last = Some(!bit);
            run = 1;
        }
    }
    stuff
}

/// The bits `f` occupies on the wire, from its identifier, DLC, data and CRC.
pub fn frame_bits(f: &Frame) -> FrameBits {
    let mut b = head(f);
    let data_end = b.len;
    let crc = crc15(&b, data_end);
    b.push(crc as u64, 15);
    let stuff = stuff_bits(&b, b.len);
    FrameBits { stuffed_span: b.len, stuff, total: b.len + stuff + TAIL_BITS, crc }
}

/// [`frame_bits`]`(f).total`: bit times from this frame's SOF to the earliest
/// next SOF.
pub fn bits_on_wire(f: &Frame) -> u32 {
    frame_bits(f).total
}

/// The most bits a frame with `n` data bytes (at most 8) can take, stuffing at its
/// worst: 47 + 8n + ⌊(34 + 8n − 1)/4⌋ base, 67 + 8n + ⌊(54 + 8n − 1)/4⌋ extended.
pub const fn max_bits(n: usize, extended: bool) -> u32 {
    let n = if n > 8 { 8 } else { n } as u32;
    let (fixed, span) = if extended { (67, 54) } else { (47, 34) };
    fixed + 8 * n + (span + 8 * n - 1) / 4
}

/// The frame's arbitration bits as a number: of frames that start together the
/// one with the lowest key wins the bus. Arbitration compares, bit by bit from the
/// first identifier bit, what each transmitter sends until one sends recessive
/// (1) where another sends dominant (0): ID[28:18] or ID[10:0], then a base
/// frame's RTR against an extended frame's SRR (recessive), then IDE (dominant for
/// base), then an extended frame's ID[17:0] and RTR. Hence: lower identifiers
/// first; a base frame before an extended one with the same base identifier (also
/// a remote base frame: its RTR ties with SRR and its IDE wins); a data frame
/// before a remote one with the same identifier. Two frames with equal keys
/// (the same identifier and kind from two senders) is an error on a real bus; a
/// model breaks the tie itself.
///
/// Layout: bits 31..21 the (base) identifier, 20 RTR or SRR, 19 IDE, 18..1 the
/// identifier extension, 0 an extended frame's RTR.
pub fn arbitration_key(f: &Frame) -> u32 {
    let id = f.raw_id();
    let rtr = f.is_remote() as u32;
    if f.is_extended() {
        ((id >> 18) & 0x7FF) << 21 | 1 << 20 | 1 << 19 | (id & 0x3_FFFF) << 1 | rtr
    } else {
        (id & 0x7FF) << 21 | rtr << 20
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;
    use proptest::prelude::*;

    /// The frame's bits as characters, built field by field with `format!`, the
    /// CRC by polynomial long division of M(x)·x¹⁵ by the generator 0xC599 (x¹⁵
    /// included), then stuffed by scanning the string: an independent construction
    /// to check the shift-register implementation against.
    fn bit_string(f: &Frame) -> String {
        let mut s = String::from("0");
        let id = f.raw_id();
        let rtr = if f.is_remote() { "1" } else { "0" };
        if f.is_extended() {
            s += &format!("{:011b}11{:018b}{rtr}00", id >> 18, id & 0x3FFFF);
        } else {
            s += &format!("{id:011b}{rtr}00");
        }
        s += &format!("{:04b}", f.len());
        for b in f.data() {
            s += &format!("{b:08b}");
        }
        let mut m: Vec<u8> = s.bytes().map(|c| c - b'0').chain([0; 15]).collect();
        let g: Vec<u8> = format!("{:016b}", 0xC599).bytes().map(|c| c - b'0').collect();
        for i in 0..s.len() {
            if m[i] == 1 {
                for (j, gj) in g.iter().enumerate() {
                    m[i + j] ^= gj;
                }
            }
        }
        let crc: String = m[m.len() - 15..].iter().map(|b| (b'0' + b) as char).collect();
        s + &crc
    }

    fn stuffed(s: &str) -> String {
        let mut out = String::new();
        let (mut run, mut last) = (0, ' ');
        for c in s.chars() {
            out.push(c);
            if c == last {
                run += 1;
            } else {
                (last, run) = (c, 1);
            }
            if run == 5 {
                last = if c == '0' { '1' } else { '0' };
                out.push(last);
                run = 1;
            }
        }
        out
    }

    fn frame(s: &str) -> Frame {
        Frame::parse(s).unwrap()
    }

    /// Each kind of frame the project's protocols put on a bus, with its stuffed
    /// bit string from SOF to the end of the CRC (worked out separately, written
    /// here) and its total with the 13-bit tail: CRC delimiter, ACK slot and
    /// delimiter, EOF, intermission.
    const CASES: [(&str, &str, &str, u32); 10] = [
        // SYNC: 0 00010000000 0 0 0 0000 | CRC 001110000000101 — 34 bits, 4 stuffed.
        ("SYNC", "080#", "00001000001000001000001011100000100101", 51),
        // A CiA 402 TPDO1, statusword 0x0637, position 1000, torque 250 ‰.
        (
            "TPDO 181#",
            "181#3706E8030000FA00",
            "000110000010100010000011101110000011101110100000100001100000100000100000101111100100000100001110111110100011",
            121,
        ),
        // RPDO1: controlword 0x000F, target torque 1000 ‰.
        ("RPDO 201#", "201#0F00E803", "0010000010001000010000010111100000100011101000001000011011110101001000", 83),
        // An SDO upload request of 0x1000:00.
        (
            "SDO 601#",
            "601#4000100000000000",
            "011000001000100010000100000100000100000100100000100000100000100000100000100000100000100000100000101100100011010",
            124,
        ),
        // ODrive node 1 Set_Input_Torque (cmd 0x0E): id 0x02E, 1.5 f32 little-endian.
        (
            "ODrive 02E#",
            "02E#0000C03F",
            "0000010101110000011000001000001000001000110000010001111101101001011101000",
            86,
        ),
        // MIT-mode command to motor 1: p = v = 0, kp = 0, kd = 0, t = 0 (mid-range codes).
        (
            "MIT command",
            "001#7FFF7FF0000007FF",
            "00000100000101000100001111101111101111100111110111110100000100000100000100000100000111110111110111101111101001011",
            126,
        ),
        // MIT-mode reply to master id 0: motor 1, p, v, t at mid-range.
        (
            "MIT reply",
            "000#017FFF7FF800",
            "00000100000100000101100000100010111110111110111110011111011111011000001000001000001100000101101",
            108,
        ),
        // An extended frame: base 0x63F, SRR, IDE, extension 0x30001.
        ("extended", "18FF0001#0102", "0110001111101111100000100000100000101000001100000100010000010100110010000011110", 92),
        // A remote frame asking for 4 bytes: DLC 4, no data.
        ("RTR", "201#R4", "00100000100011000100111100100001101", 48),
        // All-zero data: a stuff bit every four bits through the data.
        (
            "zeros",
            "181#0000000000000000",
            "00011000001010001000001000001000001000001000001000001000001000001000001000001000001000001000001001001101000001110",
            126,
        ),
    ];

    #[test]
    fn each_kind_of_frame_has_its_hand_computed_bits() {
        for (name, text, bits, total) in CASES {
            let f = frame(text);
            let got = frame_bits(&f);
            let built = stuffed(&bit_string(&f));
            assert_eq!(built, bits, "{name}: the string construction");
            assert_eq!(got.stuffed_span + got.stuff, bits.len() as u32, "{name}: {got:?}");
            assert_eq!(got.total, total, "{name}: {got:?}");
            assert_eq!(got.total, bits.len() as u32 + TAIL_BITS, "{name}");
            assert_eq!(got.to_end_of_frame(), total - 3, "{name}");
            assert!(got.total <= max_bits(f.data().len(), f.is_extended()), "{name}");
        }
        // The SYNC's CRC written out: 001110000000101.
        assert_eq!(frame_bits(&frame("080#")).crc, 0b001110000000101);
    }

    #[test]
    fn the_worst_case_bounds_are_those_of_the_notes() {
        // 8 bytes: 135 bits base (135 µs at 1 Mbit/s), 160 extended.
        assert_eq!((max_bits(8, false), max_bits(8, true)), (135, 160));
        assert_eq!((max_bits(0, false), max_bits(0, true)), (55, 80));
        for n in 0..=8 {
            assert_eq!(max_bits(n, false), crate::frame::worst_case_bits(n), "{n} bytes");
        }
    }

    #[test]
    fn zeros_take_more_stuff_bits_than_alternating_bits() {
        let zeros = frame_bits(&frame("181#0000000000000000"));
        let alternating = frame_bits(&frame("181#5555555555555555"));
        let also = frame_bits(&frame("181#AAAAAAAAAAAAAAAA"));
        assert!(zeros.stuff > alternating.stuff && zeros.stuff > also.stuff, "{zeros:?} {alternating:?} {also:?}");
        assert_eq!(zeros.stuff, 15);
    }

    #[test]
    fn arbitration_follows_the_arbitration_bits() {
        let key = |s: &str| arbitration_key(&frame(s));
        assert!(key("080#") < key("181#00"), "lower id first");
        assert!(key("00000181#") < key("181#"), "extended 0x181 has base id 0");
        assert!(key("00000181#") < key("001#"), "extended base id 0 before base id 1");
        assert!(key("201#00") < key("201#R"), "data before remote");
        assert!(key("201#R") < key("08040000#"), "base remote before extended, same base id 0x201");
        assert!(key("201#00") < key("08040000#"), "base before extended, same base id");
        assert!(key("08040000#") < key("08040000#R"), "extended data before extended remote");
        assert_eq!(key("201#00"), key("201#0102"), "the data takes no part");
    }

    fn any_frame() -> impl Strategy<Value = Frame> {
        (any::<bool>(), any::<bool>(), 0u32..0x2000_0000, prop::collection::vec(any::<u8>(), 0..=8), 0u8..=8).prop_map(
            |(ext, rtr, id, data, dlc)| {
                let id = if ext { CanId::Extended(id) } else { CanId::Standard((id & 0x7FF) as u16) };
                if rtr {
                    Frame::remote(id, dlc).unwrap()
                } else {
                    match id {
                        CanId::Extended(i) => Frame::new_extended(i, &data).unwrap(),
                        CanId::Standard(i) => Frame::new(i, &data).unwrap(),
                    }
                }
            },
        )
    }

    /// The arbitration bits as characters: what a transmitter sends from the first
    /// identifier bit through IDE (base) or RTR (extended).
    fn arbitration_string(f: &Frame) -> String {
        let s = bit_string(f);
        s[1..if f.is_extended() { 33 } else { 14 }].to_string()
    }

    proptest! {
        #[test]
        fn every_frame_is_within_its_bounds_and_matches_the_string_construction(f in any_frame()) {
            let b = frame_bits(&f);
            let n = f.data().len();
            let (fixed, span) = if f.is_extended() { (67, 54) } else { (47, 34) };
            prop_assert_eq!(b.stuffed_span, span + 8 * n as u32);
            prop_assert!(b.total >= fixed + 8 * n as u32);
            prop_assert!(b.total <= max_bits(n, f.is_extended()), "{:?}: {:?}", f, b);
            prop_assert_eq!(b.total, stuffed(&bit_string(&f)).len() as u32 + TAIL_BITS);
        }

        /// The key's order is that of the arbitration bits compared as strings
        /// ('0', dominant, before '1'), down to the first bit where they differ.
        #[test]
        fn the_key_orders_as_the_arbitration_bits(a in any_frame(), b in any_frame()) {
            let (sa, sb) = (arbitration_string(&a), arbitration_string(&b));
            let common = sa.len().min(sb.len());
            let by_bits = sa[..common].cmp(&sb[..common]);
            if by_bits != std::cmp::Ordering::Equal {
                prop_assert_eq!(arbitration_key(&a).cmp(&arbitration_key(&b)), by_bits, "{} {}", sa, sb);
            } else if sa.len() == sb.len() {
                prop_assert_eq!(arbitration_key(&a), arbitration_key(&b));
            }
        }
    }
}
