//! The CAN wire between the gateway and the drives, as a sans-IO model: a bus that
//! takes a real bus's time.
//!
//! Frames become ready at given instants from either side (the gateway's as the
//! transport hands them over, the drives' as the emulator makes them). The wire
//! carries one frame at a time, for the frame's own bit count
//! ([`drivers::frame_bits`], ISO 11898-1) at the configured bit rate. When the
//! wire goes idle (after the intermission that ends the previous frame), the
//! frames waiting at that instant arbitrate and the lowest arbitration field wins
//! ([`drivers::frame_bits::arbitration_key`]); a frame that becomes ready while
//! another is on the wire waits for the next idle instant, however urgent: nothing
//! preempts a frame once its SOF has gone out. A frame reaches its receivers at
//! its end of frame (the end of EOF, when ISO 11898-1 makes it valid for them);
//! the wire is free for the next SOF three bit times later.
//!
//! Who takes part in arbitration: the gateway is one node with one transmit
//! queue sent in order (SocketCAN keeps a socket's frames in order), so only its
//! oldest waiting frame competes; the drives' frames each compete, as the frames
//! of several nodes (and of a controller's several mailboxes) do. A frame with a
//! high identifier waits while other nodes' lower ones keep the wire busy, and
//! the frames behind it in its node's queue wait with it.
//!
//! Time comes in only as arguments: the same model runs in the serve loop on the
//! host's clock and in tests on made-up instants.
//!
//! **Late.** A frame is late when it reached its receivers more than one control
//! period after it was ready: queueing plus transmission above the period. On a
//! cyclic bus such a frame belongs to a cycle that is already over (a TPDO that
//! comes after the next SYNC was due, an RPDO that misses the SYNC it was meant
//! for), so a set-up with late frames cannot keep its period on this bus.

use drivers::frame_bits::{arbitration_key, frame_bits, INTERMISSION_BITS};
use drivers::time::{Duration, Instant};
use drivers::Frame;

/// Who put a frame on the wire; its receivers are the other side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The gateway (frames that came from the transport).
    Gateway,
    /// The emulated drives.
    Drives,
}

/// How the wire is set up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireConfig {
    /// Bits per second (`[bus] bitrate`).
    pub bitrate: u32,
    /// The control period: a frame delivered more than this after it was ready
    /// is late.
    pub period: Duration,
    /// Frames that can wait at once from each side (each has its own
    /// controllers' transmit queues); a frame offered to a full queue is dropped
    /// and counted, as a controller whose transmit queue is full refuses it.
    /// Allocated once.
    pub capacity: usize,
}

impl WireConfig {
    /// Room for this many waiting frames a side by default: 128 cycles of a
    /// two-drive CiA 402 exchange, far beyond any backlog a working set-up builds.
    pub const CAPACITY: usize = 256;
}

/// One frame the wire carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Carried {
    /// The frame.
    pub frame: Frame,
    /// Who sent it.
    pub from: Side,
    /// When it was ready to go.
    pub ready: Instant,
    /// Its SOF.
    pub start: Instant,
    /// Its end of frame: when its receivers have it.
    pub end: Instant,
    /// Its bits, SOF through the intermission.
    pub bits: u32,
    /// Delivered more than one period after it was ready.
    pub late: bool,
}

impl Carried {
    /// Time it waited for the wire (arbitration lost, the wire busy).
    pub fn queued(&self) -> Duration {
        self.start - self.ready
    }

    /// Time from ready to delivered.
    pub fn latency(&self) -> Duration {
        self.end - self.ready
    }
}

/// What the wire did so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WireStats {
    /// Frames delivered.
    pub frames: u64,
    /// Time the wire was carrying frames (their intermissions included).
    pub busy: Duration,
    /// Time since the wire began.
    pub elapsed: Duration,
    /// Frames delivered late (more than a period after they were ready).
    pub late: u64,
    /// The longest a delivered frame waited for the wire.
    pub max_queueing: Duration,
    /// All delivered frames' waits together (their mean: divide by `frames`).
    pub total_queueing: Duration,
    /// Frames waiting now.
    pub backlog: usize,
    /// The most frames that waited at once.
    pub max_backlog: usize,
    /// Frames offered to a full queue, dropped.
    pub dropped: u64,
}

impl WireStats {
    /// Busy time over elapsed time, %.
    pub fn load_percent(&self) -> f64 {
        if self.elapsed.is_zero() {
            0.0
        } else {
            100.0 * self.busy.as_secs_f64() / self.elapsed.as_secs_f64()
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Waiting {
    frame: Frame,
    from: Side,
    ready: Instant,
    key: u32,
    bits: u32,
    seq: u64,
}

/// The wire.
#[derive(Debug)]
pub struct Wire {
    cfg: WireConfig,
    origin: Instant,
    /// How far the model has gone: frames offered for an earlier instant count
    /// as ready now.
    at: Instant,
    /// When the wire is free for the next SOF.
    free: Instant,
    in_flight: Option<Carried>,
    waiting: Vec<Waiting>,
    /// Frames waiting from each side: [gateway, drives].
    queued: [usize; 2],
    seq: u64,
    /// Busy time of every frame started, whole.
    busy: Duration,
    stats: WireStats,
}

impl Wire {
    /// An idle wire from `origin` on. A bit rate of 0 counts as 1 bit/s.
    pub fn new(cfg: WireConfig, origin: Instant) -> Wire {
        let cfg = WireConfig { bitrate: cfg.bitrate.max(1), capacity: cfg.capacity.max(1), ..cfg };
        Wire {
            cfg,
            origin,
            at: origin,
            free: origin,
            in_flight: None,
            waiting: Vec::with_capacity(2 * cfg.capacity),
            queued: [0; 2],
            seq: 0,
            busy: Duration::ZERO,
            stats: WireStats::default(),
        }
    }

    /// The set-up.
    pub fn config(&self) -> WireConfig {
        self.cfg
    }

    /// `bits` bit times at the wire's rate, to the nearest nanosecond.
    pub fn bit_times(&self, bits: u32) -> Duration {
        let r = self.cfg.bitrate as u64;
        Duration::from_nanos((bits as u64 * 1_000_000_000 + r / 2) / r)
    }

    /// `frame` from `from` is ready at `ready` (an instant the model has passed
    /// counts as its present). False when that side's queue is full: the frame
    /// is dropped and counted.
    pub fn offer(&mut self, from: Side, frame: Frame, ready: Instant) -> bool {
        if self.queued[from as usize] >= self.cfg.capacity {
            self.stats.dropped += 1;
            return false;
        }
        self.queued[from as usize] += 1;
        let bits = frame_bits(&frame).total;
        let w = Waiting { frame, from, ready: ready.max(self.at), key: arbitration_key(&frame), bits, seq: self.seq };
        self.seq += 1;
        self.waiting.push(w);
        self.stats.max_backlog = self.stats.max_backlog.max(self.waiting.len());
        true
    }

    /// The next SOF if nothing else is offered: when and which waiting frame
    /// (index), the lowest arbitration field among those ready then; ties (the
    /// same identifier from both sides) by readiness, then by offer.
    ///
    /// The gateway is one node with one transmit queue, sent in order (SocketCAN
    /// keeps a socket's frames in order, as the master relies on: a mode is set
    /// before the state that needs it): only the oldest of its waiting frames
    /// takes part in arbitration. The drives' frames each compete, as the frames
    /// of several nodes (and of a controller's several mailboxes) do.
    fn next_start(&self) -> Option<(Instant, usize)> {
        let head = self.waiting.iter().filter(|w| w.from == Side::Gateway).map(|w| w.seq).min();
        let eligible = |w: &Waiting| w.from != Side::Gateway || Some(w.seq) == head;
        let first = self.waiting.iter().filter(|w| eligible(w)).map(|w| w.ready).min()?;
        let start = first.max(self.free);
        let (i, _) = self
            .waiting
            .iter()
            .enumerate()
            .filter(|(_, w)| eligible(w) && w.ready <= start)
            .min_by_key(|(_, w)| (w.key, w.ready, w.seq))?;
        Some((start, i))
    }

    /// When the next frame reaches its receivers unless other frames are
    /// offered first: for the serve loop's wake-up.
    pub fn next_deadline(&self) -> Option<Instant> {
        if let Some(c) = &self.in_flight {
            return Some(c.end);
        }
        let (start, i) = self.next_start()?;
        Some(start + self.bit_times(self.waiting[i].bits - INTERMISSION_BITS))
    }

    /// Run the wire to `now`: the next frame delivered by then, if any (call
    /// again for more). The arbitrations before `now` are decided here, so every
    /// frame ready before `now` must have been offered; frames ready at `now`
    /// itself may still come (a SOF at `now` is decided on a later call).
    pub fn poll(&mut self, now: Instant) -> Option<Carried> {
        loop {
            if let Some(c) = self.in_flight {
                if c.end > now {
                    self.at = self.at.max(now);
                    return None;
                }
                self.in_flight = None;
                self.at = self.at.max(c.end);
                let s = &mut self.stats;
                s.frames += 1;
                s.late += c.late as u64;
                s.max_queueing = s.max_queueing.max(c.queued());
                s.total_queueing = s.total_queueing + c.queued();
                return Some(c);
            }
            match self.next_start() {
                Some((start, i)) if start < now => {
                    let w = self.waiting.swap_remove(i);
                    self.queued[w.from as usize] -= 1;
                    let end = start + self.bit_times(w.bits - INTERMISSION_BITS);
                    let slot = self.bit_times(w.bits);
                    self.free = start + slot;
                    self.busy = self.busy + slot;
                    let late = end - w.ready > self.cfg.period;
                    self.in_flight =
                        Some(Carried { frame: w.frame, from: w.from, ready: w.ready, start, end, bits: w.bits, late });
                }
                _ => {
                    self.at = self.at.max(now);
                    return None;
                }
            }
        }
    }

    /// Frames waiting now (not the one on the wire).
    pub fn backlog(&self) -> usize {
        self.waiting.len()
    }

    /// The counters up to the model's present (the last `poll`).
    pub fn stats(&self) -> WireStats {
        WireStats {
            // The part of the current frame's slot still to come is not busy yet.
            busy: self.busy.saturating_sub(self.free.saturating_since(self.at)),
            elapsed: self.at - self.origin,
            backlog: self.waiting.len(),
            ..self.stats
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    fn f(s: &str) -> Frame {
        Frame::parse(s).unwrap()
    }

    fn us(t: u64) -> Instant {
        Instant::from_micros(t)
    }

    fn wire(bitrate: u32) -> Wire {
        Wire::new(WireConfig { bitrate, period: MS, capacity: WireConfig::CAPACITY }, Instant::ZERO)
    }

    /// Everything delivered by `until`, the drives answering each SYNC with
    /// `tpdos` ready `delay` after its end of frame; the gateway offers `burst`
    /// every `period` from 0 on (SYNC first).
    fn cycles(w: &mut Wire, burst: &[Frame], tpdos: &[Frame], delay: Duration, until: Instant) -> Vec<Carried> {
        let mut out = Vec::new();
        let mut next_cycle = Instant::ZERO;
        loop {
            // The next thing that happens: a cycle's burst or a delivery.
            let d = w.next_deadline();
            if next_cycle <= until && !matches!(d, Some(d) if d < next_cycle) {
                for fr in burst {
                    w.offer(Side::Gateway, *fr, next_cycle);
                }
                next_cycle += w.config().period;
                continue;
            }
            let Some(d) = d.filter(|&d| d <= until) else { break };
            let c = w.poll(d).expect("delivery at its deadline");
            assert_eq!(c.end, d);
            if c.frame.id() == 0x080 {
                for t in tpdos {
                    w.offer(Side::Drives, *t, c.end + delay);
                }
            }
            out.push(c);
        }
        w.poll(until);
        out
    }

    /// SYNC, two RPDOs, two TPDOs at 1 Mbit/s: 51 + 83 + 86 + 121 + 120 = 461 bit
    /// times (each count from the frame's bits, `drivers::frame_bits`), back to
    /// back. With the TPDOs ready at once after the SYNC they win over the
    /// waiting RPDOs (lower ids); ready 100 µs later, the RPDOs go first.
    #[test]
    fn a_cia402_cycle_takes_its_frames_bit_times_in_arbitration_order() {
        let burst = [f("080#"), f("201#0F00E803"), f("202#0F0018FC")];
        let tpdos = [f("181#3706E8030000FA00"), f("182#3706D0070000F4FF")];
        let bits: Vec<u32> = burst.iter().chain(&tpdos).map(|x| frame_bits(x).total).collect();
        assert_eq!(bits, [51, 83, 86, 121, 120]);
        for (delay, order, starts) in [
            (0, [0x080, 0x181, 0x182, 0x201, 0x202], [0, 51, 172, 292, 375]),
            (100, [0x080, 0x201, 0x202, 0x181, 0x182], [0, 51, 134, 220, 341]),
        ] {
            let mut w = wire(1_000_000);
            let got = cycles(&mut w, &burst, &tpdos, Duration::from_micros(delay), us(999));
            let ids: Vec<u16> = got.iter().map(|c| c.frame.id()).collect();
            assert_eq!(ids, order, "delay {delay} µs");
            let at: Vec<u64> = got.iter().map(|c| c.start.since_origin().as_micros()).collect();
            assert_eq!(at, starts, "delay {delay} µs");
            let last = got.last().unwrap();
            assert_eq!(last.end, us(461 - 3), "the last end of frame, before its intermission");
            let s = w.stats();
            assert_eq!((s.frames, s.busy, s.late, s.backlog), (5, Duration::from_micros(461), 0, 0));
            assert!((s.load_percent() - 461.0 / 999.0 * 100.0).abs() < 1e-9, "{}", s.load_percent());
            if delay == 100 {
                // The TPDOs waited behind the RPDOs: 220 − 148 and 341 − 148 µs.
                assert_eq!(got[3].queued(), Duration::from_micros(72));
                assert_eq!(s.max_queueing, Duration::from_micros(193));
            }
        }
    }

    #[test]
    fn frames_ready_together_go_lowest_id_first() {
        let mut w = wire(500_000);
        for s in ["702#05", "18FF0001#00", "201#R", "201#00", "181#00", "00000181#00"] {
            w.offer(Side::Drives, f(s), us(10));
        }
        let mut order = Vec::new();
        while let Some(c) = w.poll(us(100_000)) {
            order.push(c.frame.to_string());
        }
        // The extended 0x181 has base id 0: it beats every base frame here; 0x18FF0001's
        // base id 0x63F beats 0x702.
        assert_eq!(order, ["00000181#00", "181#00", "201#00", "201#R", "18FF0001#00", "702#05"]);
        assert_eq!(w.stats().max_backlog, 6);
    }

    /// The gateway's frames go in the order it sent them (one node, one queue),
    /// whatever their ids; against the drives' frames only its oldest competes.
    #[test]
    fn the_gateway_s_frames_keep_their_order() {
        let mut w = wire(1_000_000);
        // ODrive node 2: Set_Controller_Mode (0x04B) before Set_Axis_State (0x047).
        w.offer(Side::Gateway, f("04B#0100000001000000"), us(10));
        w.offer(Side::Gateway, f("047#08000000"), us(10));
        w.offer(Side::Drives, f("041#0000000008000000"), us(10));
        let mut order = Vec::new();
        while let Some(c) = w.poll(us(100_000)) {
            order.push(c.frame.to_string());
        }
        // 0x041 beats the gateway's head 0x04B; then the gateway's, in its order.
        assert_eq!(order, ["041#0000000008000000", "04B#0100000001000000", "047#08000000"]);
    }

    /// A frame ready while another is on the wire waits for its end, even with a
    /// lower id; then frames waiting at that instant arbitrate.
    #[test]
    fn a_frame_ready_during_another_waits_for_the_wire() {
        let mut w = wire(1_000_000);
        w.offer(Side::Gateway, f("602#4000100000000000"), us(0)); // 124 bits
        let first = w.poll(us(1)).map(|c| c.frame);
        assert_eq!(first, None, "on the wire, not delivered yet");
        w.offer(Side::Drives, f("080#"), us(10));
        w.offer(Side::Drives, f("701#05"), us(5));
        assert_eq!(w.next_deadline(), Some(us(121)));
        let sdo = w.poll(us(1000)).unwrap();
        let sync = w.poll(us(1000)).unwrap();
        let hb = w.poll(us(1000)).unwrap();
        assert_eq!((sdo.start, sdo.end), (us(0), us(121)));
        assert_eq!((sync.frame.id(), sync.start, sync.queued()), (0x080, us(124), Duration::from_micros(114)));
        assert_eq!((hb.frame.id(), hb.start), (0x701, us(124 + 51)));
        assert_eq!(w.poll(us(1000)), None);
    }

    /// Frames ready at different instants on an idle wire start as they come:
    /// arbitration is only among frames waiting at the same SOF.
    #[test]
    fn an_idle_wire_takes_the_first_ready_frame() {
        let mut w = wire(1_000_000);
        w.offer(Side::Drives, f("701#05"), us(100));
        w.offer(Side::Gateway, f("080#"), us(101));
        assert_eq!(w.poll(us(1000)).map(|c| (c.frame.id(), c.start)), Some((0x701, us(100))));
        assert_eq!(w.poll(us(1000)).map(|c| (c.frame.id(), c.start)), Some((0x080, us(158))));
    }

    /// Four drives at 250 kbit/s every 1 ms: SYNC, four 6-byte RPDOs and four
    /// 8-byte TPDOs are 948 bits, 3.8 ms of wire time per 1 ms period. The
    /// backlog grows cycle after cycle and frames come late; two drives at
    /// 1 Mbit/s keep up with none late and nothing left waiting at a cycle's end.
    #[test]
    fn an_over_full_bus_shows_late_frames_and_a_backlog() {
        let rpdo = |n: u16| Frame::new(0x200 + n, &[0x0F, 0, 0xE8, 0x03, 0, 0]).unwrap();
        let tpdo = |n: u16| Frame::new(0x180 + n, &[0x37, 0x06, 0xE8, 0x03, 0, 0, 0xFA, 0]).unwrap();
        let four: Vec<Frame> = std::iter::once(f("080#")).chain((1..=4).map(rpdo)).collect();
        let four_t: Vec<Frame> = (1..=4).map(tpdo).collect();
        let per_cycle: u32 = four.iter().chain(&four_t).map(|x| frame_bits(x).total).sum();
        assert_eq!(per_cycle, 948, "{per_cycle} bits a cycle");
        let mut w = wire(250_000);
        let got = cycles(&mut w, &four, &four_t, Duration::from_micros(50), us(50_000 - 1));
        let s = w.stats();
        println!("4 drives at 250 kbit/s, 50 ms: {s:?}, load {:.1} %", s.load_percent());
        assert!(s.late > 0 && got.iter().any(|c| c.late), "{s:?}");
        assert!(s.backlog > 50, "the backlog grew: {s:?}");
        assert!(s.max_queueing > MS, "{s:?}");
        assert!(s.load_percent() > 99.0, "{s:?}");
        // The drives' TPDOs (lower ids, other nodes) win every arbitration against
        // the master's RPDOs, and the master's queue goes in its order: its SYNCs
        // wait behind its own RPDOs, and fewer than one a period get out.
        assert!(got.iter().filter(|c| c.frame.id() == 0x080).count() < 50);
        assert!(got.iter().filter(|c| c.frame.id() >= 0x200).count() < 4 * 50);

        let two: Vec<Frame> = std::iter::once(f("080#")).chain((1..=2).map(rpdo)).collect();
        let two_t: Vec<Frame> = (1..=2).map(tpdo).collect();
        let mut w = wire(1_000_000);
        let mut carried = 0;
        for k in 0..50u64 {
            // One cycle at a time: nothing may be left waiting at its end.
            let end = us(1000 * k + 999);
            let cycle = cycles_from(&mut w, &two, &two_t, us(1000 * k), end);
            carried += cycle.len();
            assert_eq!((w.backlog(), w.next_deadline()), (0, None), "cycle {k}");
            assert!(cycle.iter().all(|c| !c.late && c.end <= end), "cycle {k}: {cycle:?}");
        }
        let s = w.stats();
        println!("2 drives at 1 Mbit/s, 50 ms: {s:?}, load {:.1} %", s.load_percent());
        assert_eq!((carried, s.frames, s.late, s.dropped), (250, 250, 0, 0));
        // The second RPDO waits longest: behind the SYNC, the first RPDO and both
        // TPDOs, 51 + 103 + 121 + 120 = 395 µs.
        assert_eq!(s.max_queueing, Duration::from_micros(395), "{s:?}");
    }

    /// One cycle from `at`: the burst at `at`, the drives' answers to its SYNC.
    fn cycles_from(w: &mut Wire, burst: &[Frame], tpdos: &[Frame], at: Instant, until: Instant) -> Vec<Carried> {
        for fr in burst {
            w.offer(Side::Gateway, *fr, at);
        }
        let mut out = Vec::new();
        while let Some(d) = w.next_deadline().filter(|&d| d <= until) {
            let c = w.poll(d).expect("delivery");
            if c.frame.id() == 0x080 {
                for t in tpdos {
                    w.offer(Side::Drives, *t, c.end + Duration::from_micros(50));
                }
            }
            out.push(c);
        }
        w.poll(until);
        out
    }

    #[test]
    fn a_full_queue_drops_and_counts() {
        let mut w = Wire::new(WireConfig { bitrate: 1_000_000, period: MS, capacity: 2 }, Instant::ZERO);
        assert!(w.offer(Side::Gateway, f("080#"), us(0)));
        assert!(w.offer(Side::Gateway, f("081#"), us(0)));
        assert!(!w.offer(Side::Gateway, f("082#"), us(0)));
        assert!(w.offer(Side::Drives, f("181#"), us(0)), "the other side's queue has room");
        assert_eq!(w.stats().dropped, 1);
        let mut n = 0;
        while w.poll(us(10_000)).is_some() {
            n += 1;
        }
        assert_eq!(n, 3);
        assert!(w.offer(Side::Gateway, f("082#"), us(10_000)), "room again");
    }

    /// A frame reaching its receivers more than a period after it was ready is
    /// late; exactly a period is not.
    #[test]
    fn late_means_delivered_more_than_a_period_after_ready() {
        // 1 ms period at 125 kbit/s: 8 µs a bit. An SDO of 124 bits ends 121 bits
        // (968 µs) after its SOF.
        let mut w = Wire::new(WireConfig { bitrate: 125_000, period: MS, capacity: 8 }, Instant::ZERO);
        w.offer(Side::Gateway, f("080#"), us(0));
        w.offer(Side::Gateway, f("601#4000100000000000"), us(0));
        let sync = w.poll(us(10_000)).unwrap();
        let sdo = w.poll(us(10_000)).unwrap();
        assert_eq!((sync.end, sync.late), (us(48 * 8), false));
        assert_eq!(sdo.latency(), Duration::from_micros(51 * 8 + 121 * 8));
        assert!(sdo.late, "{sdo:?}");
        assert_eq!(w.stats().late, 1);
    }

    fn any_frame() -> impl proptest::strategy::Strategy<Value = Frame> {
        use proptest::prelude::*;
        (any::<bool>(), any::<bool>(), 0u32..0x2000_0000, prop::collection::vec(any::<u8>(), 0..=8)).prop_map(
            |(ext, rtr, id, data)| match (ext, rtr) {
                (true, false) => Frame::new_extended(id, &data).unwrap(),
                (false, false) => Frame::new((id & 0x7FF) as u16, &data).unwrap(),
                (true, true) => Frame::remote(drivers::CanId::Extended(id), data.len() as u8).unwrap(),
                (false, true) => {
                    Frame::remote(drivers::CanId::Standard((id & 0x7FF) as u16), data.len() as u8).unwrap()
                }
            },
        )
    }

    proptest::proptest! {
        /// Whatever frames come whenever: each is carried once, after it was
        /// ready, for its own bit time, one at a time; the wire never idles while
        /// a frame waits; and each SOF goes to the lowest arbitration field of
        /// the frames waiting then.
        #[test]
        fn the_wire_carries_one_frame_at_a_time_lowest_field_first(
            offers in proptest::collection::vec((any_frame(), 0u64..3000, proptest::bool::ANY), 1..40),
            bitrate in proptest::sample::select(vec![125_000u32, 250_000, 500_000, 1_000_000]),
        ) {
            let mut w = wire(bitrate);
            let mut offers = offers;
            offers.sort_by_key(|o| o.1);
            let mut carried = Vec::new();
            // Offer in time order, running the wire up to each offer's instant first.
            for (frame, t, gw) in &offers {
                while let Some(c) = w.poll(us(*t)) {
                    carried.push(c);
                }
                w.offer(if *gw { Side::Gateway } else { Side::Drives }, *frame, us(*t));
            }
            while let Some(c) = w.poll(us(1_000_000)) {
                carried.push(c);
            }
            proptest::prop_assert_eq!(carried.len(), offers.len());
            let bit = |n: u32| w.bit_times(n);
            for (k, c) in carried.iter().enumerate() {
                proptest::prop_assert!(c.start >= c.ready);
                proptest::prop_assert_eq!(c.end, c.start + bit(c.bits - INTERMISSION_BITS));
                proptest::prop_assert_eq!(c.bits, frame_bits(&c.frame).total);
                let free = if k == 0 { Instant::ZERO } else { carried[k - 1].start + bit(carried[k - 1].bits) };
                proptest::prop_assert!(c.start >= free, "overlap");
                // No idle wire while this frame waited: it starts when ready or
                // when the wire came free.
                proptest::prop_assert_eq!(c.start, c.ready.max(free));
                // Every frame still waiting at this SOF, ready by then and taking
                // part (each of the drives'; of the gateway's, only its oldest)
                // has a higher (or equal) arbitration field.
                // (When this frame is the gateway's, it was its head: the gateway's
                // later frames were not taking part.)
                let mut gateway_head_seen = c.from == Side::Gateway;
                for later in &carried[k + 1..] {
                    if later.from == Side::Gateway {
                        if gateway_head_seen {
                            continue;
                        }
                        gateway_head_seen = true;
                    }
                    if later.ready <= c.start {
                        proptest::prop_assert!(arbitration_key(&later.frame) >= arbitration_key(&c.frame));
                    }
                }
            }
            // The gateway's frames in the order it offered them.
            let sent: Vec<Frame> = offers.iter().filter(|o| o.2).map(|o| o.0).collect();
            let went: Vec<Frame> = carried.iter().filter(|c| c.from == Side::Gateway).map(|c| c.frame).collect();
            proptest::prop_assert_eq!(sent, went);
            let s = w.stats();
            let busy: u64 = carried.iter().map(|c| bit(c.bits).as_nanos()).sum();
            proptest::prop_assert_eq!(s.busy.as_nanos(), busy);
            proptest::prop_assert!(s.load_percent() <= 100.0 + 1e-9);
        }
    }
}
