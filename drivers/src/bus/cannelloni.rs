//! cannelloni's UDP datagram format, version 2, as bytes: sans-IO, no socket.
//!
//! cannelloni (`mguentner/cannelloni`) tunnels SocketCAN frames over UDP. Its
//! datagram, all fields big-endian (read from the tool's own parser and encoder):
//!
//! ```text
//! u8 version = 2 | u8 op_code = 0 (DATA) | u8 seq_no | u16 count        5-byte header
//! then `count` frames:  u32 can_id | u8 len | [u8 flags] | data[len & 0x7F]
//! ```
//!
//! `can_id` is Linux's `canid_t` (`CAN_EFF_FLAG` 0x8000_0000, `CAN_RTR_FLAG`
//! 0x4000_0000, `CAN_ERR_FLAG` 0x2000_0000, then the 11- or 29-bit id). Bit 0x80 of
//! `len` marks a CAN FD frame, and only then a `flags` byte follows. A remote
//! (RTR) frame carries no data bytes whatever its `len`. A datagram holds at most
//! MTU − 28 bytes (IPv4; MTU − 48 on IPv6): [`MAX_DATAGRAM`] = 1472 with the usual
//! MTU of 1500, which is 112 classical frames of 8 bytes.
//!
//! [`Encoder`] builds datagrams in a buffer it owns (fixed size, nothing allocated
//! per frame); [`decode`] checks a whole datagram before it gives a single frame
//! ([`Frames`]); [`SeqTracker`] counts the datagrams the peer's sequence numbers
//! say are missing. The socket is [`super::udp`]'s.

use super::can_frame::{CAN_EFF_FLAG, CAN_EFF_MASK, CAN_ERR_FLAG, CAN_RTR_FLAG, CAN_SFF_MASK};
use crate::frame::CanId;
use crate::Frame;

/// The format version this module speaks.
pub const VERSION: u8 = 2;
/// Op code of a datagram that carries frames (ACK = 1 and NACK = 2 exist in
/// cannelloni's header file and are never sent).
pub const OP_DATA: u8 = 0;
/// Bytes of the datagram header: version, op code, seq_no, count.
pub const HEADER_LEN: usize = 5;
/// Bytes of a frame's `can_id` and `len`.
pub const FRAME_HEADER_LEN: usize = 5;
/// Bytes of the largest classical frame: `can_id`, `len`, 8 data bytes.
pub const MAX_FRAME_LEN: usize = FRAME_HEADER_LEN + 8;
/// The largest datagram sent: an Ethernet MTU of 1500 less the IPv4 and UDP
/// headers (28 bytes). cannelloni's receive buffer is one MTU and it cuts a longer
/// datagram without notice, so a burst that does not fit goes out as several.
pub const MAX_DATAGRAM: usize = 1500 - 28;
/// The largest datagram sent to an IPv6 peer: the MTU less 48 header bytes.
pub const MAX_DATAGRAM_IPV6: usize = 1500 - 48;
/// Bit of `len` that marks a CAN FD frame (a `flags` byte follows `len`).
pub const LEN_FD_FLAG: u8 = 0x80;

/// Why a datagram was rejected. Every kind rejects the whole datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Under [`HEADER_LEN`] bytes.
    #[error("datagram of {0} bytes is shorter than the 5-byte header")]
    Short(usize),
    /// A version other than [`VERSION`].
    #[error("version {0}, not 2")]
    Version(u8),
    /// An op code other than [`OP_DATA`].
    #[error("op code {0}, not DATA (0)")]
    OpCode(u8),
    /// A header that announces no frame.
    #[error("count is 0")]
    Empty,
    /// Frame `index` runs past the end of the datagram.
    #[error("frame {index} runs past the end of the datagram")]
    Truncated {
        /// Position of the frame in the datagram, from 0.
        index: u16,
    },
    /// Frame `index` is classical with a `len` above 8.
    #[error("frame {index}: classical frame with len {len}")]
    TooLong {
        /// Position of the frame in the datagram, from 0.
        index: u16,
        /// The `len` byte.
        len: u8,
    },
    /// Frame `index` has `CAN_ERR_FLAG` set (cannelloni never forwards error
    /// frames; one here did not come from it).
    #[error("frame {index}: error frame (CAN_ERR_FLAG)")]
    ErrorFrame {
        /// Position of the frame in the datagram, from 0.
        index: u16,
    },
    /// Frame `index` is CAN FD, which [`Frame`] cannot carry.
    #[error("frame {index}: CAN FD frame (len bit 0x80)")]
    CanFd {
        /// Position of the frame in the datagram, from 0.
        index: u16,
    },
    /// Frame `index` is standard (no `CAN_EFF_FLAG`) but has id bits above 11.
    #[error("frame {index}: standard frame with id bits above 0x7FF (can_id 0x{can_id:08X})")]
    BadId {
        /// Position of the frame in the datagram, from 0.
        index: u16,
        /// The `can_id` field.
        can_id: u32,
    },
    /// Bytes left after the `count` frames.
    #[error("{0} bytes after the last frame")]
    Trailing(usize),
}

/// A datagram's header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// The sender's sequence number.
    pub seq: u8,
    /// Frames announced.
    pub count: u16,
}

/// Read and check the 5-byte header (version 2, op DATA, count above 0) without
/// looking at the frames: the sequence number of a datagram whose frames are
/// then rejected still says the datagram arrived.
pub fn header(datagram: &[u8]) -> Result<Header, DecodeError> {
    let [version, op, seq, c0, c1, ..] = *datagram else {
        return Err(DecodeError::Short(datagram.len()));
    };
    if version != VERSION {
        return Err(DecodeError::Version(version));
    }
    if op != OP_DATA {
        return Err(DecodeError::OpCode(op));
    }
    let count = u16::from_be_bytes([c0, c1]);
    if count == 0 {
        return Err(DecodeError::Empty);
    }
    Ok(Header { seq, count })
}

/// Check a whole datagram and give its frames, in order.
///
/// Stricter than cannelloni on purpose: cannelloni delivers the frames before a
/// bad one and ignores bytes after `count` frames, but a datagram that is wrong
/// anywhere comes from a sender that does not write this format as we read it (a
/// newer version, CAN FD flags read differently, a cut or corrupted datagram), and
/// then the frames it seems to hold may not be the frames sent: a wrong id or
/// payload on a motion bus is worse than a lost cycle, which the caller already
/// notices by missing replies. So nothing is taken from a datagram unless all of
/// it parses: a header that is short, of another version or op code, or with
/// count 0; a frame that runs past the end; a classical `len` above 8; an error
/// frame; a CAN FD frame (its `flags` byte is read, but [`Frame`] cannot carry
/// FD); a standard id above 0x7FF; bytes left after `count` frames (the length
/// and the count disagree, so one of them is wrong). Never panics, on any bytes.
pub fn decode(datagram: &[u8]) -> Result<Frames<'_>, DecodeError> {
    let h = header(datagram)?;
    let mut pos = HEADER_LEN;
    for index in 0..h.count {
        let (_, next) = parse_frame(datagram, pos, index)?;
        pos = next;
    }
    if pos != datagram.len() {
        return Err(DecodeError::Trailing(datagram.len() - pos));
    }
    Ok(Frames { bytes: datagram, pos: HEADER_LEN, left: h.count, seq: h.seq })
}

/// One frame at `pos`: the frame and where the next one starts.
fn parse_frame(b: &[u8], pos: usize, index: u16) -> Result<(Frame, usize), DecodeError> {
    let truncated = DecodeError::Truncated { index };
    let head = b.get(pos..pos + FRAME_HEADER_LEN).ok_or(truncated)?;
    let can_id = u32::from_be_bytes([head[0], head[1], head[2], head[3]]);
    let len = head[4];
    if can_id & CAN_ERR_FLAG != 0 {
        return Err(DecodeError::ErrorFrame { index });
    }
    if len & LEN_FD_FLAG != 0 {
        // The flags byte (FDF 0x04 from the kernel) and up to 64 data bytes
        // would follow: well-formed, but not a frame this project can carry.
        return Err(DecodeError::CanFd { index });
    }
    if len > 8 {
        return Err(DecodeError::TooLong { index, len });
    }
    let remote = can_id & CAN_RTR_FLAG != 0;
    let id = if can_id & CAN_EFF_FLAG != 0 {
        CanId::Extended(can_id & CAN_EFF_MASK)
    } else if can_id & CAN_EFF_MASK & !CAN_SFF_MASK == 0 {
        CanId::Standard((can_id & CAN_SFF_MASK) as u16)
    } else {
        return Err(DecodeError::BadId { index, can_id });
    };
    let start = pos + FRAME_HEADER_LEN;
    let n = if remote { 0 } else { len as usize };
    let data = b.get(start..start + n).ok_or(truncated)?;
    // Cannot fail after the checks above; mapped rather than unwrapped all the same.
    let frame = if remote {
        Frame::remote(id, len)
    } else {
        match id {
            CanId::Standard(i) => Frame::new(i, data),
            CanId::Extended(i) => Frame::new_extended(i, data),
        }
    }
    .map_err(|_| DecodeError::TooLong { index, len })?;
    Ok((frame, start + n))
}

/// The frames of a datagram [`decode`] has checked, in order; allocates nothing.
#[derive(Debug, Clone)]
pub struct Frames<'a> {
    bytes: &'a [u8],
    pos: usize,
    left: u16,
    seq: u8,
}

impl Frames<'_> {
    /// The datagram's sequence number.
    pub fn seq(&self) -> u8 {
        self.seq
    }
}

impl Iterator for Frames<'_> {
    type Item = Frame;

    fn next(&mut self) -> Option<Frame> {
        if self.left == 0 {
            return None;
        }
        // `decode` checked every frame; an error here cannot happen, and would end
        // the iteration rather than panic.
        match parse_frame(self.bytes, self.pos, 0) {
            Ok((f, next)) => {
                self.pos = next;
                self.left -= 1;
                Some(f)
            }
            Err(_) => {
                self.left = 0;
                None
            }
        }
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.left as usize, Some(self.left as usize))
    }
}

impl ExactSizeIterator for Frames<'_> {}

/// Bytes `f` takes in a datagram: `can_id`, `len`, and its data (none for RTR).
pub fn encoded_len(f: &Frame) -> usize {
    FRAME_HEADER_LEN + f.data().len()
}

/// Write `f` at the start of `out` (at least [`encoded_len`] bytes): the bytes
/// written, or None when `out` is too short.
pub fn encode_frame(f: &Frame, out: &mut [u8]) -> Option<usize> {
    let n = encoded_len(f);
    let out = out.get_mut(..n)?;
    let id = match f.can_id() {
        CanId::Standard(i) => i as u32,
        CanId::Extended(i) => i | CAN_EFF_FLAG,
    } | if f.is_remote() { CAN_RTR_FLAG } else { 0 };
    out[..4].copy_from_slice(&id.to_be_bytes());
    // A remote frame's DLC is the length it asks for; it carries no data.
    out[4] = f.len() as u8;
    out[FRAME_HEADER_LEN..].copy_from_slice(f.data());
    Some(n)
}

/// Encode the leading `frames` that fit into one datagram in `out` (at most
/// [`MAX_DATAGRAM`] bytes of it are used) with sequence number `seq`: the bytes
/// written and the frames taken. A caller with more frames calls again with the
/// rest and the next `seq`. Writes nothing, (0, 0), when no frame is given or
/// none fits: a datagram of count 0 is never sent (cannelloni ignores one).
pub fn encode(frames: &[Frame], seq: u8, out: &mut [u8]) -> (usize, usize) {
    let limit = out.len().min(MAX_DATAGRAM);
    let out = &mut out[..limit];
    let mut pos = HEADER_LEN;
    let mut taken = 0usize;
    for f in frames.iter().take(u16::MAX as usize) {
        match out.get_mut(pos..).and_then(|rest| encode_frame(f, rest)) {
            Some(n) => {
                pos += n;
                taken += 1;
            }
            None => break,
        }
    }
    if taken == 0 {
        return (0, 0);
    }
    write_header(out, seq, taken as u16);
    (pos, taken)
}

fn write_header(out: &mut [u8], seq: u8, count: u16) {
    let c = count.to_be_bytes();
    out[..HEADER_LEN].copy_from_slice(&[VERSION, OP_DATA, seq, c[0], c[1]]);
}

/// One datagram being filled, in a buffer of [`MAX_DATAGRAM`] bytes the encoder
/// owns: [`Encoder::push`] adds a frame while it fits, [`Encoder::finish`] writes
/// the header and gives the datagram, [`Encoder::clear`] starts the next. Nothing
/// is allocated after [`Encoder::new`].
#[derive(Clone)]
pub struct Encoder {
    buf: Box<[u8; MAX_DATAGRAM]>,
    limit: usize,
    len: usize,
    count: u16,
}

impl Default for Encoder {
    fn default() -> Self {
        Encoder::new()
    }
}

impl std::fmt::Debug for Encoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Encoder {{ frames: {}, bytes: {}, limit: {} }}", self.count, self.len, self.limit)
    }
}

impl Encoder {
    /// An empty datagram of at most [`MAX_DATAGRAM`] bytes.
    pub fn new() -> Encoder {
        Encoder::with_limit(MAX_DATAGRAM)
    }

    /// An empty datagram of at most `limit` bytes ([`MAX_DATAGRAM_IPV6`] for an
    /// IPv6 peer), kept between room for one 8-byte frame and [`MAX_DATAGRAM`].
    pub fn with_limit(limit: usize) -> Encoder {
        let limit = limit.clamp(HEADER_LEN + MAX_FRAME_LEN, MAX_DATAGRAM);
        Encoder { buf: Box::new([0u8; MAX_DATAGRAM]), limit, len: HEADER_LEN, count: 0 }
    }

    /// Add `f`: false, and nothing added, when it does not fit (the datagram is
    /// full: finish it, send it, clear, push again).
    pub fn push(&mut self, f: &Frame) -> bool {
        if self.count == u16::MAX {
            return false;
        }
        let room = &mut self.buf[self.len..self.limit];
        match encode_frame(f, room) {
            Some(n) => {
                self.len += n;
                self.count += 1;
                true
            }
            None => false,
        }
    }

    /// Frames pushed since the last clear.
    pub fn frames(&self) -> usize {
        self.count as usize
    }

    /// True when no frame has been pushed since the last clear.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The datagram with its header, sequence number `seq`; empty when no frame
    /// was pushed (a datagram of count 0 is never sent).
    pub fn finish(&mut self, seq: u8) -> &[u8] {
        if self.count == 0 {
            return &[];
        }
        write_header(&mut self.buf[..], seq, self.count);
        &self.buf[..self.len]
    }

    /// Forget the frames pushed: the next push starts a new datagram.
    pub fn clear(&mut self) {
        self.len = HEADER_LEN;
        self.count = 0;
    }
}

/// What one sequence number says, from [`SeqTracker::observe`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The first datagram seen.
    First,
    /// The next one, `lost` datagrams missing before it (0 when none).
    Next {
        /// Datagrams missing between the last one seen and this one.
        lost: u8,
    },
    /// The same number as the last one.
    Repeat,
    /// A number that is not a plausible successor: taken as the new start.
    Resync,
}

/// Counts datagrams missing by the peer's sequence numbers, and never rejects one.
///
/// cannelloni's seq_no starts at 0 when the tool starts, adds 1 per datagram and
/// wraps 255 → 0; its own receiver never checks it. Here, with d the forward
/// distance from the last number seen (mod 256):
/// - d = 1: the next datagram (also across the wrap 255 → 0);
/// - d = 0: a repeat, no loss;
/// - seq 0 with d ≠ 1: the peer restarted (a restart always begins at 0), no loss;
///   a loss of exactly the datagrams before a wrap reads the same and is not
///   counted, which under-counts rarely rather than calling each restart a loss;
/// - 2 ≤ d ≤ 128: d − 1 datagrams lost;
/// - d > 128 (a jump backwards: reordering, or a restart whose first datagrams
///   were lost): resynchronised, no loss.
///
/// Every datagram is delivered whatever its number: a gap only counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqTracker {
    last: Option<u8>,
    lost: u64,
    resyncs: u64,
}

impl SeqTracker {
    /// Largest forward distance read as a gap rather than a jump backwards.
    pub const MAX_GAP: u8 = 128;

    /// A tracker that has seen nothing.
    pub const fn new() -> SeqTracker {
        SeqTracker { last: None, lost: 0, resyncs: 0 }
    }

    /// Take the sequence number of a datagram that arrived.
    pub fn observe(&mut self, seq: u8) -> SeqEvent {
        let Some(last) = self.last.replace(seq) else {
            return SeqEvent::First;
        };
        let d = seq.wrapping_sub(last);
        match d {
            0 => SeqEvent::Repeat,
            1 => SeqEvent::Next { lost: 0 },
            _ if seq == 0 => {
                self.resyncs += 1;
                SeqEvent::Resync
            }
            2..=Self::MAX_GAP => {
                self.lost += u64::from(d - 1);
                SeqEvent::Next { lost: d - 1 }
            }
            _ => {
                self.resyncs += 1;
                SeqEvent::Resync
            }
        }
    }

    /// Datagrams counted lost so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Restarts and jumps backwards seen so far.
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn f(s: &str) -> Frame {
        Frame::parse(s).unwrap()
    }

    fn one(frame: &Frame, seq: u8) -> Vec<u8> {
        let mut buf = [0u8; MAX_DATAGRAM];
        let (n, taken) = encode(std::slice::from_ref(frame), seq, &mut buf);
        assert_eq!(taken, 1);
        buf[..n].to_vec()
    }

    fn frames(b: &[u8]) -> Result<Vec<Frame>, DecodeError> {
        decode(b).map(|x| x.collect())
    }

    #[test]
    fn golden_bytes() {
        // SYNC: standard id 0x080, no data.
        assert_eq!(one(&f("080#"), 0), [2, 0, 0, 0, 1, 0, 0, 0, 0x80, 0]);
        // A CiA 402 RPDO: controlword 0x000F, target torque 1000 (little-endian payload).
        assert_eq!(one(&f("201#0F00E803"), 7), [2, 0, 7, 0, 1, 0, 0, 0x02, 0x01, 4, 0x0F, 0x00, 0xE8, 0x03]);
        // Extended id: CAN_EFF_FLAG on the 29-bit id.
        assert_eq!(one(&f("18FF0001#AB"), 255), [2, 0, 255, 0, 1, 0x98, 0xFF, 0x00, 0x01, 1, 0xAB]);
        // RTR asking for 8 bytes: CAN_RTR_FLAG, len 8, no data bytes.
        assert_eq!(one(&f("701#R8"), 1), [2, 0, 1, 0, 1, 0x40, 0, 0x07, 0x01, 8]);
        // An extended RTR.
        assert_eq!(one(&f("00000123#R2"), 1), [2, 0, 1, 0, 1, 0xC0, 0, 0x01, 0x23, 2]);
        for (s, seq) in [("080#", 0), ("201#0F00E803", 7), ("18FF0001#AB", 255), ("701#R8", 1), ("00000123#R2", 1)] {
            let d = one(&f(s), seq);
            assert_eq!(decode(&d).unwrap().seq(), seq);
            assert_eq!(frames(&d).unwrap(), vec![f(s)], "{s}");
        }
    }

    #[test]
    fn several_frames_keep_their_order() {
        let burst = [f("080#"), f("201#0F00E803"), f("301#0F00"), f("18FF0001#"), f("701#R8")];
        let mut buf = [0u8; MAX_DATAGRAM];
        let (n, taken) = encode(&burst, 3, &mut buf);
        assert_eq!((n, taken), (5 + 5 + 9 + 7 + 5 + 5, 5));
        assert_eq!(u16::from_be_bytes([buf[3], buf[4]]), 5);
        assert_eq!(frames(&buf[..n]).unwrap(), burst);
        assert_eq!(decode(&buf[..n]).unwrap().len(), 5);
    }

    /// 112 frames of 8 bytes take 5 + 112 × 13 = 1461 bytes, and a 113th (13 more)
    /// would pass 1472: it goes into a second datagram. 113 frames whose data
    /// add up to 902 bytes fill exactly 1472; one data byte more splits them.
    #[test]
    fn a_burst_beyond_one_datagram_is_split_in_order() {
        let burst: Vec<Frame> = (0..113u16).map(|k| Frame::new(0x100 + k, &[k as u8; 8]).unwrap()).collect();
        let mut buf = [0u8; 4096];
        let (n, taken) = encode(&burst, 9, &mut buf);
        assert_eq!((n, taken), (1461, 112));
        assert_eq!(n, HEADER_LEN + 112 * MAX_FRAME_LEN);
        assert_eq!(buf[..5], [2, 0, 9, 0, 112]);
        assert_eq!(frames(&buf[..n]).unwrap(), burst[..112]);
        let (n2, taken2) = encode(&burst[112..], 10, &mut buf);
        assert_eq!((n2, taken2), (18, 1));
        assert_eq!(frames(&buf[..n2]).unwrap(), burst[112..]);
        assert_eq!(encode(&[], 0, &mut buf), (0, 0));
        assert_eq!(encode(&burst, 0, &mut buf[..17]), (0, 0), "no room for one frame");
        // Exactly 1472 bytes: 111 frames of 8 bytes and 2 of 7.
        let mut exact = burst.clone();
        for k in [111, 112] {
            exact[k] = Frame::new(0x100 + k as u16, &[7; 7]).unwrap();
        }
        assert_eq!(encode(&exact, 0, &mut buf), (MAX_DATAGRAM, 113));
        assert_eq!(frames(&buf[..MAX_DATAGRAM]).unwrap(), exact);
        exact[111] = burst[111];
        assert_eq!(encode(&exact, 0, &mut buf), (1461, 112), "1473 bytes do not fit");

        // The encoder: the same split.
        let mut e = Encoder::new();
        assert!(e.is_empty() && e.finish(0).is_empty());
        for x in &burst[..112] {
            assert!(e.push(x));
        }
        assert!(!e.push(&burst[112]), "the 113th does not fit");
        let d = e.finish(9).to_vec();
        assert_eq!(d.len(), 1461);
        assert_eq!(d, buf_of(&burst[..112], 9));
        e.clear();
        assert!(e.push(&burst[112]));
        assert_eq!(e.finish(10), &buf_of(&burst[112..], 10)[..]);
        // An IPv6 peer: 1452 bytes, 111 frames.
        let mut e = Encoder::with_limit(MAX_DATAGRAM_IPV6);
        assert_eq!(burst.iter().take_while(|x| e.push(x)).count(), 111);
    }

    fn buf_of(frames: &[Frame], seq: u8) -> Vec<u8> {
        let mut buf = [0u8; MAX_DATAGRAM];
        let (n, _) = encode(frames, seq, &mut buf);
        buf[..n].to_vec()
    }

    #[test]
    fn every_malformed_kind_rejects_the_whole_datagram() {
        let good = buf_of(&[f("181#0102"), f("281#03")], 0);
        assert_eq!(frames(&good).unwrap().len(), 2);
        let with = |edit: &dyn Fn(&mut Vec<u8>)| {
            let mut d = good.clone();
            edit(&mut d);
            frames(&d)
        };
        assert_eq!(frames(&[]), Err(DecodeError::Short(0)));
        assert_eq!(frames(&good[..4]), Err(DecodeError::Short(4)));
        assert_eq!(with(&|d| d[0] = 1), Err(DecodeError::Version(1)));
        assert_eq!(with(&|d| d[0] = 3), Err(DecodeError::Version(3)));
        assert_eq!(with(&|d| d[1] = 1), Err(DecodeError::OpCode(1)), "ACK");
        assert_eq!(with(&|d| d[1] = 2), Err(DecodeError::OpCode(2)), "NACK");
        assert_eq!(frames(&[2, 0, 0, 0, 0]), Err(DecodeError::Empty));
        // Count says 3, two frames there.
        assert_eq!(with(&|d| d[4] = 3), Err(DecodeError::Truncated { index: 2 }));
        // The second frame cut in its data, in its header.
        assert_eq!(frames(&good[..good.len() - 1]), Err(DecodeError::Truncated { index: 1 }));
        assert_eq!(frames(&good[..good.len() - 3]), Err(DecodeError::Truncated { index: 1 }));
        // A classical len of 9 (cannelloni would accept it and then fail to write
        // it to CAN): the first frame is fine and still not taken.
        assert_eq!(with(&|d| d[16] = 9), Err(DecodeError::TooLong { index: 1, len: 9 }));
        assert_eq!(with(&|d| d[9] = 64), Err(DecodeError::TooLong { index: 0, len: 64 }));
        // An error frame.
        assert_eq!(with(&|d| d[12] |= 0x20), Err(DecodeError::ErrorFrame { index: 1 }));
        // A CAN FD frame: len 0x80 | 2, flags FDF, 2 data bytes, well-formed.
        assert_eq!(
            frames(&[2, 0, 0, 0, 1, 0, 0, 1, 0x81, 0x82, 0x04, 0xAA, 0xBB]),
            Err(DecodeError::CanFd { index: 0 })
        );
        assert_eq!(with(&|d| d[16] |= 0x80), Err(DecodeError::CanFd { index: 1 }));
        // A standard frame with id bits above 11.
        assert_eq!(with(&|d| d[7] = 0x08), Err(DecodeError::BadId { index: 0, can_id: 0x0000_0881 }));
        // Trailing bytes: the length and the count disagree.
        assert_eq!(with(&|d| d.push(0)), Err(DecodeError::Trailing(1)));
        assert_eq!(with(&|d| d[4] = 1), Err(DecodeError::Trailing(6)));
        // A remote frame carries no data, whatever its len: the bytes after it are
        // the next frame or trailing.
        assert_eq!(frames(&[2, 0, 0, 0, 1, 0x40, 0, 1, 0x81, 8]).unwrap(), vec![f("181#R8")]);
        assert_eq!(frames(&[2, 0, 0, 0, 1, 0x40, 0, 1, 0x81, 8, 0]), Err(DecodeError::Trailing(1)));
        assert_eq!(frames(&[2, 0, 0, 0, 1, 0x40, 0, 1, 0x81, 9]), Err(DecodeError::TooLong { index: 0, len: 9 }));
        // The header alone reads where the frames do not.
        assert_eq!(header(&with_bytes(&good, 16, 9)), Ok(Header { seq: 0, count: 2 }));
    }

    fn with_bytes(d: &[u8], at: usize, v: u8) -> Vec<u8> {
        let mut d = d.to_vec();
        d[at] = v;
        d
    }

    #[test]
    fn sequence_numbers_count_gaps_and_forgive_wraps_repeats_and_restarts() {
        let run = |seqs: &[u8]| {
            let mut t = SeqTracker::new();
            let ev: Vec<SeqEvent> = seqs.iter().map(|&s| t.observe(s)).collect();
            (t.lost(), ev)
        };
        assert_eq!(run(&[0, 1, 3]).0, 1);
        assert_eq!(
            run(&[254, 255, 0]),
            (0, vec![SeqEvent::First, SeqEvent::Next { lost: 0 }, SeqEvent::Next { lost: 0 }])
        );
        assert_eq!(run(&[250, 3]).0, 8, "a gap across the wrap");
        assert_eq!(run(&[5, 5, 6]), (0, vec![SeqEvent::First, SeqEvent::Repeat, SeqEvent::Next { lost: 0 }]));
        // The peer restarted: back to 0 from anywhere.
        assert_eq!(run(&[40, 41, 0, 1]).0, 0);
        assert_eq!(run(&[200, 0, 1]), (0, vec![SeqEvent::First, SeqEvent::Resync, SeqEvent::Next { lost: 0 }]));
        // A jump backwards (reordering, a restart whose first datagrams were lost).
        assert_eq!(run(&[100, 90, 91]).0, 0);
        assert_eq!(run(&[10, 138]).0, 127, "the largest gap");
        assert_eq!(run(&[10, 139]), (0, vec![SeqEvent::First, SeqEvent::Resync]));
        let mut t = SeqTracker::new();
        for s in [1, 0, 200, 0] {
            t.observe(s);
        }
        assert_eq!((t.lost(), t.resyncs()), (0, 3));
    }

    fn any_frame() -> impl Strategy<Value = Frame> {
        prop_oneof![
            (0u16..=0x7FF, prop::collection::vec(any::<u8>(), 0..=8)).prop_map(|(i, d)| Frame::new(i, &d).unwrap()),
            (0u32..=0x1FFF_FFFF, prop::collection::vec(any::<u8>(), 0..=8))
                .prop_map(|(i, d)| Frame::new_extended(i, &d).unwrap()),
            (0u16..=0x7FF, 0u8..=8).prop_map(|(i, n)| Frame::remote(CanId::Standard(i), n).unwrap()),
            (0u32..=0x1FFF_FFFF, 0u8..=8).prop_map(|(i, n)| Frame::remote(CanId::Extended(i), n).unwrap()),
        ]
    }

    proptest! {
        /// Whatever the frames, the datagrams they make decode to them, in order,
        /// each within MAX_DATAGRAM bytes.
        #[test]
        fn decode_inverts_encode(burst in prop::collection::vec(any_frame(), 1..400), seq in any::<u8>()) {
            let mut buf = [0u8; MAX_DATAGRAM];
            let mut got = Vec::new();
            let mut rest = &burst[..];
            let mut s = seq;
            while !rest.is_empty() {
                let (n, taken) = encode(rest, s, &mut buf);
                prop_assert!(taken > 0 && n <= MAX_DATAGRAM);
                let d = decode(&buf[..n]).unwrap();
                prop_assert_eq!(d.seq(), s);
                got.extend(d);
                rest = &rest[taken..];
                s = s.wrapping_add(1);
            }
            prop_assert_eq!(got, burst);
        }

        /// Any bytes: an error or frames, never a panic; what decodes re-encodes to
        /// the same bytes (nothing was read loosely).
        #[test]
        fn decode_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
            if let Ok(fs) = decode(&bytes) {
                let seq = fs.seq();
                let fs: Vec<Frame> = fs.collect();
                let mut buf = [0u8; MAX_DATAGRAM];
                let (n, _) = encode(&fs, seq, &mut buf);
                prop_assert_eq!(&buf[..n], &bytes[..]);
            }
        }

        /// Bytes shaped like a datagram (version 2, op 0, a small count), so the
        /// frame checks are reached, not only the header's.
        #[test]
        fn decode_never_panics_past_the_header(count in 0u16..6, body in prop::collection::vec(any::<u8>(), 0..80)) {
            let mut bytes = vec![2, 0, 0];
            bytes.extend(count.to_be_bytes());
            bytes.extend(body);
            if let Ok(fs) = decode(&bytes) {
                prop_assert_eq!(fs.len(), count as usize);
                let fs: Vec<Frame> = fs.collect();
                prop_assert_eq!(fs.len(), count as usize);
            }
        }
    }
}
