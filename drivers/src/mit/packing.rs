//! The bytes of MIT mode: the linear maps of each field onto 16 or 12 bits, the
//! command, the reply and the three special frames, and the simulation-only
//! exact wire.
//!
//! The command is big-endian bit packing of five values,
//! `[p15..8][p7..0][v11..4][v3..0|kp11..8][kp7..0][kd11..4][kd3..0|t11..8][t7..0]`;
//! the reply `[id][p15..8][p7..0][v11..4][v3..0|t11..8][t7..0]` (6 bytes,
//! mini-cheetah) and, from CubeMars drives, temperature (raw − 40 °C) and an error
//! code in bytes 6 and 7 (8 bytes). Each value maps linearly from `[min, max]` of
//! its model onto `0..=2^bits − 1` (protocols.md, "The MIT mode protocol").

use crate::Frame;
use serde::{Deserialize, Serialize};

/// The ranges a drive model maps its five fields over, `[min, max]` each
/// (`[protocol.mit.models.<name>]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelRanges {
    /// Position, rad (±12.5 on every CubeMars model).
    pub p: [f64; 2],
    /// Velocity, rad/s.
    pub v: [f64; 2],
    /// Position gain, N·m/rad (0..500).
    pub kp: [f64; 2],
    /// Velocity gain, N·m·s/rad (0..5).
    pub kd: [f64; 2],
    /// Torque, N·m (feed-forward in the command, actual in the reply).
    pub t: [f64; 2],
}

/// One of the five packed fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Field {
    /// Position, 16 bits.
    P,
    /// Velocity, 12 bits.
    V,
    /// Position gain, 12 bits.
    Kp,
    /// Velocity gain, 12 bits.
    Kd,
    /// Torque, 12 bits.
    T,
}

impl Field {
    /// Every field, in packing order.
    pub const ALL: [Field; 5] = [Field::P, Field::V, Field::Kp, Field::Kd, Field::T];

    /// Bits the field is packed into.
    pub const fn bits(self) -> u32 {
        match self {
            Field::P => 16,
            _ => 12,
        }
    }

    /// The largest packed value, `2^bits − 1`.
    pub const fn max_uint(self) -> u16 {
        ((1u32 << self.bits()) - 1) as u16
    }

    /// The field's name in the config.
    pub const fn name(self) -> &'static str {
        match self {
            Field::P => "p",
            Field::V => "v",
            Field::Kp => "kp",
            Field::Kd => "kd",
            Field::T => "t",
        }
    }
}

impl ModelRanges {
    /// The ranges of a CubeMars AK-series model by name (protocols.md's table):
    /// position ±12.5 rad, kp 0..500, kd 0..5 throughout, velocity and torque per
    /// model.
    pub fn cubemars(model: &str) -> Option<ModelRanges> {
        let (v, t) = match model {
            "AK80-9" => (50.0, 18.0),
            "AK60-6" => (50.0, 15.0),
            "AK70-10" => (50.0, 25.0),
            "AK10-9" => (50.0, 65.0),
            "AK80-6" => (76.0, 12.0),
            "AK80-64" => (8.0, 144.0),
            _ => return None,
        };
        Some(ModelRanges { p: [-12.5, 12.5], v: [-v, v], kp: [0.0, 500.0], kd: [0.0, 5.0], t: [-t, t] })
    }

    /// The names of the models [`ModelRanges::cubemars`] knows.
    pub const CUBEMARS: [&'static str; 6] = ["AK80-9", "AK60-6", "AK70-10", "AK10-9", "AK80-6", "AK80-64"];

    /// The `[min, max]` of `field`.
    pub fn range(&self, field: Field) -> [f64; 2] {
        match field {
            Field::P => self.p,
            Field::V => self.v,
            Field::Kp => self.kp,
            Field::Kd => self.kd,
            Field::T => self.t,
        }
    }

    /// One step of `field` on the wire: `(max − min) / (2^bits − 1)`. Packing
    /// truncates, so a value comes back at most this far below itself.
    pub fn quantum(&self, field: Field) -> f64 {
        let [lo, hi] = self.range(field);
        (hi - lo) / field.max_uint() as f64
    }

    /// `x` on the wire as `field` (see [`float_to_uint`]).
    pub fn to_uint(&self, field: Field, x: f64) -> u16 {
        float_to_uint(x, self.range(field), field.bits())
    }

    /// `u` off the wire as `field` (see [`uint_to_float`]).
    pub fn to_float(&self, field: Field, u: u16) -> f64 {
        uint_to_float(u, self.range(field), field.bits())
    }

    /// Every field whose range cannot be packed, by name.
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        for f in Field::ALL {
            let [lo, hi] = self.range(f);
            if !(lo.is_finite() && hi.is_finite()) {
                out.push((f.name(), format!("[{lo}, {hi}]: both ends must be finite")));
            } else if lo >= hi {
                out.push((f.name(), format!("[{lo}, {hi}]: min must be below max")));
            }
        }
        out
    }
}

/// The reference firmware's `float_to_uint`: `x` clamped to `[min, max]`, then
/// `(x − min) · (2^bits − 1) / (max − min)` truncated toward zero. NaN packs as
/// `min` (the C cast of NaN is undefined; Rust's saturates to 0).
pub fn float_to_uint(x: f64, [lo, hi]: [f64; 2], bits: u32) -> u16 {
    let top = ((1u32 << bits) - 1) as f64;
    let x = x.clamp(lo, hi);
    // Multiply first, then divide, in the firmware's order; `as` truncates toward
    // zero and saturates, and the final `min` keeps rounding inside the field.
    (((x - lo) * top / (hi - lo)) as u32).min(top as u32) as u16
}

/// The reference firmware's `uint_to_float`: `u · (max − min) / (2^bits − 1) + min`.
/// The firmware computes in f32; f64 here differs from it by less than 10⁻⁶ of the
/// range, far below one quantum.
pub fn uint_to_float(u: u16, [lo, hi]: [f64; 2], bits: u32) -> f64 {
    let top = ((1u32 << bits) - 1) as f64;
    u as f64 * (hi - lo) / top + lo
}

/// Why bytes are not an MIT-mode frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    /// The frame's length is not the message's.
    #[error("{got} data bytes where {expected} were expected")]
    Length {
        /// Bytes present.
        got: usize,
        /// Bytes the message has.
        expected: &'static str,
    },
    /// An exact-wire value that is not a finite number.
    #[error("not a finite number")]
    NotFinite,
}

/// A command to a drive in motor mode: the drive applies
/// `t = kp·(p − p_actual) + kd·(v − v_actual) + t_ff` (protocols.md). `kp = kd = 0`
/// is a pure torque command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Position set-point, rad.
    pub p: f64,
    /// Velocity set-point, rad/s.
    pub v: f64,
    /// Position gain, N·m/rad.
    pub kp: f64,
    /// Velocity gain, N·m·s/rad.
    pub kd: f64,
    /// Feed-forward torque, N·m.
    pub t: f64,
}

impl Command {
    /// A pure torque command: `kp = kd = 0`.
    pub const fn torque(t: f64) -> Command {
        Command { p: 0.0, v: 0.0, kp: 0.0, kd: 0.0, t }
    }

    /// The 8 command bytes, each field saturated to its range.
    pub fn pack(&self, r: &ModelRanges) -> [u8; 8] {
        let p = r.to_uint(Field::P, self.p);
        let v = r.to_uint(Field::V, self.v);
        let kp = r.to_uint(Field::Kp, self.kp);
        let kd = r.to_uint(Field::Kd, self.kd);
        let t = r.to_uint(Field::T, self.t);
        [
            (p >> 8) as u8,
            p as u8,
            (v >> 4) as u8,
            ((v & 0xF) << 4) as u8 | (kp >> 8) as u8,
            kp as u8,
            (kd >> 4) as u8,
            ((kd & 0xF) << 4) as u8 | (t >> 8) as u8,
            t as u8,
        ]
    }

    /// The command 8 bytes say, as the drive reads it.
    pub fn unpack(b: &[u8; 8], r: &ModelRanges) -> Command {
        let p = u16::from_be_bytes([b[0], b[1]]);
        let v = (b[2] as u16) << 4 | (b[3] >> 4) as u16;
        let kp = ((b[3] & 0xF) as u16) << 8 | b[4] as u16;
        let kd = (b[5] as u16) << 4 | (b[6] >> 4) as u16;
        let t = ((b[6] & 0xF) as u16) << 8 | b[7] as u16;
        Command {
            p: r.to_float(Field::P, p),
            v: r.to_float(Field::V, v),
            kp: r.to_float(Field::Kp, kp),
            kd: r.to_float(Field::Kd, kd),
            t: r.to_float(Field::T, t),
        }
    }
}

/// A drive's reply: its id, position, velocity and torque, and on CubeMars drives
/// temperature and error code.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reply {
    /// The drive's id (byte 0).
    pub id: u8,
    /// Position, rad.
    pub p: f64,
    /// Velocity, rad/s.
    pub v: f64,
    /// Torque, N·m (the mini-cheetah firmware sends the current times its torque
    /// constant).
    pub t: f64,
    /// Temperature, °C (byte 6: raw − 40), CubeMars only.
    pub temperature_c: Option<i16>,
    /// Error code (byte 7), CubeMars only; see [`error_name`].
    pub error: Option<u8>,
}

/// What a CubeMars error code (reply byte 7) means.
pub fn error_name(code: u8) -> &'static str {
    match code {
        0 => "no error",
        1 => "motor over-temperature",
        2 => "over-current",
        3 => "over-voltage",
        4 => "under-voltage",
        5 => "encoder fault",
        6 => "MOSFET over-temperature",
        7 => "motor stall",
        _ => "unknown error code",
    }
}

impl Reply {
    /// The reply bytes and their number: 8 when either CubeMars byte is present
    /// (a missing one as 0), 6 otherwise. Values saturate to their ranges; the
    /// temperature to −40..=215 °C.
    pub fn pack(&self, r: &ModelRanges) -> ([u8; 8], usize) {
        let p = r.to_uint(Field::P, self.p);
        let v = r.to_uint(Field::V, self.v);
        let t = r.to_uint(Field::T, self.t);
        let mut b =
            [self.id, (p >> 8) as u8, p as u8, (v >> 4) as u8, ((v & 0xF) << 4) as u8 | (t >> 8) as u8, t as u8, 0, 0];
        if self.temperature_c.is_none() && self.error.is_none() {
            return (b, 6);
        }
        b[6] = (self.temperature_c.unwrap_or(0) + 40).clamp(0, 255) as u8;
        b[7] = self.error.unwrap_or(0);
        (b, 8)
    }

    /// The reply in `data` (6 or 8 bytes).
    pub fn unpack(data: &[u8], r: &ModelRanges) -> Result<Reply, CodecError> {
        if data.len() != 6 && data.len() != 8 {
            return Err(CodecError::Length { got: data.len(), expected: "6 or 8" });
        }
        let p = u16::from_be_bytes([data[1], data[2]]);
        let v = (data[3] as u16) << 4 | (data[4] >> 4) as u16;
        let t = ((data[4] & 0xF) as u16) << 8 | data[5] as u16;
        let (temperature_c, error) =
            if data.len() == 8 { (Some(data[6] as i16 - 40), Some(data[7])) } else { (None, None) };
        Ok(Reply {
            id: data[0],
            p: r.to_float(Field::P, p),
            v: r.to_float(Field::V, v),
            t: r.to_float(Field::T, t),
            temperature_c,
            error,
        })
    }
}

/// The three special frames: seven 0xFF bytes, then the code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Special {
    /// 0xFC: enter motor mode (the drive follows commands from now on).
    Enter,
    /// 0xFD: exit motor mode (torque off).
    Exit,
    /// 0xFE: the current position becomes zero.
    Zero,
}

impl Special {
    /// The 8 bytes.
    pub const fn bytes(self) -> [u8; 8] {
        let code = match self {
            Special::Enter => 0xFC,
            Special::Exit => 0xFD,
            Special::Zero => 0xFE,
        };
        [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, code]
    }

    /// The special frame `data` is, if it is one.
    pub fn decode(data: &[u8]) -> Option<Special> {
        match data {
            [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, code] => match code {
                0xFC => Some(Special::Enter),
                0xFD => Some(Special::Exit),
                0xFE => Some(Special::Zero),
                _ => None,
            },
            _ => None,
        }
    }

    /// The frame to drive `node`.
    pub fn frame(self, node: u8) -> Frame {
        Frame::from_parts(node as u16, 8, self.bytes())
    }
}

/// A packed command to drive `node`.
pub fn command_frame(node: u8, c: &Command, r: &ModelRanges) -> Frame {
    Frame::from_parts(node as u16, 8, c.pack(r))
}

/// A packed reply from `reply.id` to the master.
pub fn reply_frame(master_id: u8, reply: &Reply, r: &ModelRanges) -> Frame {
    let (b, n) = reply.pack(r);
    Frame::from_parts(master_id as u16, n as u8, b)
}

/// The simulation-only exact wire (never on a real drive): what the controller
/// would do if the bus cost nothing in resolution. A command is 8 bytes of f64
/// little-endian torque on the drive id (`kp = kd = 0`); the special frames are
/// as in MIT mode. As little-endian f64 their bytes are about −1.3·10²⁹⁴ N·m
/// (finite; they are NaN only read big-endian), far outside every torque range, so
/// no saturated torque is ever mistaken for one. A reply is two 29-bit frames,
/// f64 little-endian each: position on [`exact::POSITION`]` | master << 8 | drive`,
/// velocity on [`exact::VELOCITY`]` | master << 8 | drive`; the torque reported is
/// the one commanded.
pub mod exact {
    use super::CodecError;
    use crate::Frame;

    /// Id base of the position frame.
    pub const POSITION: u32 = 0x1000_0000;
    /// Id base of the velocity frame.
    pub const VELOCITY: u32 = 0x1100_0000;

    /// Which half of a reply a frame is.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub enum Part {
        /// Position, rad.
        Position(f64),
        /// Velocity, rad/s.
        Velocity(f64),
    }

    /// A torque command to `node`.
    pub fn command_frame(node: u8, t: f64) -> Frame {
        Frame::from_parts(node as u16, 8, t.to_le_bytes())
    }

    /// The torque in a command's data (8 bytes, finite).
    pub fn decode_command(data: &[u8]) -> Result<f64, CodecError> {
        let b: [u8; 8] = data.try_into().map_err(|_| CodecError::Length { got: data.len(), expected: "8" })?;
        let t = f64::from_le_bytes(b);
        if t.is_finite() {
            Ok(t)
        } else {
            Err(CodecError::NotFinite)
        }
    }

    /// The two frames of drive `node`'s reply to `master_id`.
    pub fn reply_frames(master_id: u8, node: u8, p: f64, v: f64) -> [Frame; 2] {
        let id = (master_id as u32) << 8 | node as u32;
        // Both ids are below 2^29: the constructor cannot refuse them.
        let f = |base: u32, x: f64| Frame::new_extended(base | id, &x.to_le_bytes()).unwrap_or_default();
        [f(POSITION, p), f(VELOCITY, v)]
    }

    /// `(master_id, drive, part)` of an exact-wire reply frame; `None` for an id
    /// that is not one, `Some(Err)` for one whose data is not a finite f64.
    pub fn decode_reply(f: &Frame) -> Option<(u8, u8, Result<Part, CodecError>)> {
        if !f.is_extended() || f.is_remote() {
            return None;
        }
        let id = f.raw_id();
        let base = id & 0xFFFF_0000;
        if base != POSITION && base != VELOCITY {
            return None;
        }
        let (master, node) = ((id >> 8) as u8, id as u8);
        let x = decode_command(f.data());
        let part = x.map(|x| if base == POSITION { Part::Position(x) } else { Part::Velocity(x) });
        Some((master, node, part))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ak80_9() -> ModelRanges {
        ModelRanges::cubemars("AK80-9").unwrap()
    }

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02X}")).collect::<Vec<_>>().join(" ")
    }

    // Worked by hand from (x − min)·(2^bits − 1)/(max − min), truncated:
    // p = 0: 12.5·65535/25 = 32767.5 → 0x7FFF; v = 0: 50·4095/100 = 2047.5 → 0x7FF;
    // t = 0: 18·4095/36 = 2047.5 → 0x7FF; kp = kd = 0 → 0.
    #[test]
    fn golden_zero_command() {
        assert_eq!(hex(&Command::torque(0.0).pack(&ak80_9())), "7F FF 7F F0 00 00 07 FF");
    }

    // t = +18: 36·4095/36 = 4095 → 0xFFF; t = −18: 0.
    #[test]
    fn golden_torque_extremes() {
        assert_eq!(hex(&Command::torque(18.0).pack(&ak80_9())), "7F FF 7F F0 00 00 0F FF");
        assert_eq!(hex(&Command::torque(-18.0).pack(&ak80_9())), "7F FF 7F F0 00 00 00 00");
        // Beyond the range saturates to the same bytes.
        assert_eq!(hex(&Command::torque(1e9).pack(&ak80_9())), "7F FF 7F F0 00 00 0F FF");
        assert_eq!(hex(&Command::torque(f64::NEG_INFINITY).pack(&ak80_9())), "7F FF 7F F0 00 00 00 00");
    }

    // p = 12.5 → 0xFFFF; v = −50 → 0; kp = 500 → 0xFFF; kd = 5 → 0xFFF; t = 0 → 0x7FF:
    // [FF][FF][00][0|F][FF][FF][F|7][FF].
    #[test]
    fn golden_ends_of_every_range() {
        let c = Command { p: 12.5, v: -50.0, kp: 500.0, kd: 5.0, t: 0.0 };
        assert_eq!(hex(&c.pack(&ak80_9())), "FF FF 00 0F FF FF F7 FF");
    }

    // p = 1: 13.5·65535/25 = 35388.9 → 0x8A3C; v = 10: 60·4095/100 = 2457 → 0x999;
    // kp = 100: 100·4095/500 = 819 → 0x333; kd = 1: 4095/5 = 819 → 0x333;
    // t = 1: 19·4095/36 = 2161.25 → 0x871: [8A][3C][99][9|3][33][33][3|8][71].
    #[test]
    fn golden_mixed_command() {
        let c = Command { p: 1.0, v: 10.0, kp: 100.0, kd: 1.0, t: 1.0 };
        let b = c.pack(&ak80_9());
        assert_eq!(hex(&b), "8A 3C 99 93 33 33 38 71");
        let back = Command::unpack(&b, &ak80_9());
        assert!((back.p - (35388.0 * 25.0 / 65535.0 - 12.5)).abs() < 1e-12);
        assert!((back.v - 10.0).abs() < 1e-12 && (back.kp - 100.0).abs() < 1e-12);
        assert!((back.t - (2161.0 * 36.0 / 4095.0 - 18.0)).abs() < 1e-12);
    }

    // AK80-64, t = 144 N·m over ±144: 4095 → 0xFFF; v = 8 → 0xFFF.
    #[test]
    fn golden_other_model() {
        let r = ModelRanges::cubemars("AK80-64").unwrap();
        let c = Command { p: 0.0, v: 8.0, kp: 0.0, kd: 0.0, t: 144.0 };
        assert_eq!(hex(&c.pack(&r)), "7F FF FF F0 00 00 0F FF");
    }

    // Drive 1, p raw 0x8000, v raw 0x800, t raw 0x800, 25 °C (raw 65), no error.
    #[test]
    fn golden_reply() {
        let r = ak80_9();
        let data = [0x01, 0x80, 0x00, 0x80, 0x08, 0x00, 0x41, 0x00];
        let rep = Reply::unpack(&data, &r).unwrap();
        assert_eq!((rep.id, rep.temperature_c, rep.error), (1, Some(25), Some(0)));
        assert!((rep.p - (32768.0 * 25.0 / 65535.0 - 12.5)).abs() < 1e-12);
        assert!((rep.t - (2048.0 * 36.0 / 4095.0 - 18.0)).abs() < 1e-12);
        assert_eq!(rep.pack(&r), (data, 8));
        let mini = Reply { temperature_c: None, error: None, ..rep };
        assert_eq!(Reply::unpack(&data[..6], &r).unwrap(), mini);
        assert_eq!(mini.pack(&r).1, 6);
        assert!(Reply::unpack(&data[..7], &r).is_err());
        assert_eq!(error_name(5), "encoder fault");
    }

    #[test]
    fn golden_special_frames() {
        assert_eq!(hex(&Special::Enter.bytes()), "FF FF FF FF FF FF FF FC");
        assert_eq!(hex(&Special::Exit.bytes()), "FF FF FF FF FF FF FF FD");
        assert_eq!(hex(&Special::Zero.bytes()), "FF FF FF FF FF FF FF FE");
        for s in [Special::Enter, Special::Exit, Special::Zero] {
            assert_eq!(Special::decode(&s.bytes()), Some(s));
            assert_eq!(Special::frame(s, 3).to_string(), format!("003#{}", hex(&s.bytes()).replace(' ', "")));
        }
        assert_eq!(Special::decode(&[0xFF; 8]), None);
        assert_eq!(Special::decode(&[0xFF; 7]), None);
    }

    #[test]
    fn quanta() {
        let r = ak80_9();
        assert!((r.quantum(Field::T) - 36.0 / 4095.0).abs() < 1e-15); // 8.8 mN·m
        assert!((r.quantum(Field::P) - 25.0 / 65535.0).abs() < 1e-15); // 0.38 mrad
    }

    #[test]
    fn range_problems_name_the_field() {
        let bad = ModelRanges { t: [1.0, -1.0], kd: [0.0, f64::NAN], ..ak80_9() };
        let p = bad.problems();
        assert_eq!(p.iter().map(|x| x.0).collect::<Vec<_>>(), ["kd", "t"]);
        assert!(ak80_9().problems().is_empty());
    }

    #[test]
    fn exact_wire_frames() {
        let f = exact::command_frame(2, -3.25);
        assert_eq!(exact::decode_command(f.data()), Ok(-3.25));
        // The special frames read as little-endian f64 are far beyond any torque.
        let enter = f64::from_le_bytes(Special::Enter.bytes());
        assert!(enter.is_finite() && enter < -1e290);
        let [p, v] = exact::reply_frames(0, 2, 1.5, -0.5);
        assert_eq!(p.raw_id(), 0x1000_0002);
        assert_eq!(v.raw_id(), 0x1100_0002);
        assert_eq!(exact::decode_reply(&p), Some((0, 2, Ok(exact::Part::Position(1.5)))));
        assert_eq!(exact::decode_reply(&v), Some((0, 2, Ok(exact::Part::Velocity(-0.5)))));
        let [p, _] = exact::reply_frames(7, 9, 0.0, 0.0);
        assert_eq!(p.raw_id(), 0x1000_0709);
        let nan = Frame::new_extended(0x1000_0002, &f64::NAN.to_le_bytes()).unwrap();
        assert_eq!(exact::decode_reply(&nan), Some((0, 2, Err(CodecError::NotFinite))));
        assert_eq!(exact::decode_reply(&Frame::new_extended(0x1200_0002, &[0; 8]).unwrap()), None);
    }

    fn models() -> impl Strategy<Value = ModelRanges> {
        proptest::sample::select(ModelRanges::CUBEMARS.to_vec()).prop_map(|m| ModelRanges::cubemars(m).unwrap())
    }

    proptest! {
        /// Within its range every field comes back within one quantum, and never
        /// above itself (truncation); beyond it, saturated to the end.
        #[test]
        fn command_round_trip(r in models(), a in 0.0..=1.0f64, b in 0.0..=1.0f64, c in 0.0..=1.0f64,
                              d in 0.0..=1.0f64, e in 0.0..=1.0f64, out in -1.0..=2.0f64) {
            let at = |f: Field, s: f64| { let [lo, hi] = r.range(f); lo + s * (hi - lo) };
            let cmd = Command { p: at(Field::P, a), v: at(Field::V, b), kp: at(Field::Kp, c), kd: at(Field::Kd, d), t: at(Field::T, e) };
            let back = Command::unpack(&cmd.pack(&r), &r);
            for (f, x, y) in [(Field::P, cmd.p, back.p), (Field::V, cmd.v, back.v), (Field::Kp, cmd.kp, back.kp),
                              (Field::Kd, cmd.kd, back.kd), (Field::T, cmd.t, back.t)] {
                let q = r.quantum(f);
                prop_assert!((x - y).abs() <= q * (1.0 + 1e-9), "{f:?}: {x} → {y}, quantum {q}");
                prop_assert!(y <= x + q * 1e-9, "{f:?}: {x} → {y} rounds up");
            }
            // Saturation: anything beyond the range packs as the end.
            let t = at(Field::T, out);
            let sat = Command::unpack(&Command::torque(t).pack(&r), &r).t;
            let [lo, hi] = r.t;
            if t >= hi { prop_assert_eq!(sat, hi); }
            if t <= lo { prop_assert_eq!(sat, lo); }
        }

        /// Each field alone, over its range and a half-range beyond it.
        #[test]
        fn field_round_trip(r in models(), f in proptest::sample::select(Field::ALL.to_vec()), s in -0.5..=1.5f64) {
            let [lo, hi] = r.range(f);
            let x = lo + s * (hi - lo);
            let y = r.to_float(f, r.to_uint(f, x));
            let q = r.quantum(f);
            prop_assert!((x.clamp(lo, hi) - y).abs() <= q * (1.0 + 1e-9));
            prop_assert!(y >= lo && y <= hi + q * 1e-9);
        }

        /// Replies round-trip to the quantum too, in both formats.
        #[test]
        fn reply_round_trip(r in models(), id: u8, a in 0.0..=1.0f64, b in 0.0..=1.0f64, c in 0.0..=1.0f64,
                            temp in -40i16..=215, err: u8, cubemars: bool) {
            let at = |f: Field, s: f64| { let [lo, hi] = r.range(f); lo + s * (hi - lo) };
            let rep = Reply { id, p: at(Field::P, a), v: at(Field::V, b), t: at(Field::T, c),
                              temperature_c: cubemars.then_some(temp), error: cubemars.then_some(err) };
            let (bytes, n) = rep.pack(&r);
            let back = Reply::unpack(&bytes[..n], &r).unwrap();
            prop_assert_eq!((back.id, back.temperature_c, back.error), (id, rep.temperature_c, rep.error));
            prop_assert!((rep.p - back.p).abs() <= r.quantum(Field::P) * (1.0 + 1e-9));
            prop_assert!((rep.v - back.v).abs() <= r.quantum(Field::V) * (1.0 + 1e-9));
            prop_assert!((rep.t - back.t).abs() <= r.quantum(Field::T) * (1.0 + 1e-9));
        }

        /// No bytes of any length make a decoder panic.
        #[test]
        fn decoding_never_panics(r in models(), data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let _ = Reply::unpack(&data, &r);
            let _ = Special::decode(&data);
            let _ = exact::decode_command(&data);
            if let Ok(b) = <[u8; 8]>::try_from(data.as_slice()) {
                let c = Command::unpack(&b, &r);
                prop_assert!(c.t >= r.t[0] && c.t <= r.t[1]);
            }
            if let Ok(f) = Frame::new_extended(0x1000_0001, &data) {
                let _ = exact::decode_reply(&f);
            }
        }
    }
}
