//! What stands between the transport and the emulator in time, sans-IO: the
//! modelled wire ([`crate::wire`]), the drives' processing delay, and the drives'
//! own clock. The serve loop ([`crate::run`]) reads the host's clock and the
//! transport and hands both to a [`Link`]; tests run the same object on made-up
//! instants.
//!
//! With the wire model on, a frame from the transport enters the wire at the
//! instant it was received and reaches the emulator at its end of frame; a frame
//! the emulator makes enters the wire when it is ready (a drive's answer the
//! processing delay after the frame it answers, a timer's at once) and goes to
//! the transport at its end of frame. With it off, frames go through at once, as
//! the serve loop has always passed them.
//!
//! The wire carries what reaches the emulator: frames the drives' acceptance
//! filters keep out (other nodes' traffic) take no wire time in the model.
//!
//! The drives' clock: the emulator is told the host's time scaled by
//! (1 + ppm·10⁻⁶), so everything it times (heartbeats, watchdogs, SDO reply
//! delays, the real-time physics) runs that much fast or slow, as a drive whose
//! crystal is off. The wire and the processing delay run on the host's clock.

use crate::emulator::{Emulator, Summary, TruthRecord};
use crate::wire::{Carried, Side, Wire, WireConfig, WireStats};
use drivers::time::{Duration, Instant};
use drivers::Frame;
use std::collections::VecDeque;

/// How the [`Link`] stands between transport and emulator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkConfig {
    /// The modelled wire, or `None`: frames through at once.
    pub wire: Option<WireConfig>,
    /// With the wire: a drive's answer to a frame is ready this long after that
    /// frame's end of frame.
    pub processing_delay: Duration,
    /// The drives' clock against the host's, ppm.
    pub drift_ppm: f64,
}

impl LinkConfig {
    /// Frames through at once, the emulator on the host's clock: the serve loop
    /// as it was before the bus model.
    pub const DIRECT: LinkConfig = LinkConfig { wire: None, processing_delay: Duration::ZERO, drift_ppm: 0.0 };

    /// The wire at `bitrate` with control period `period`, answers `delay` late.
    pub fn modelled(bitrate: u32, period: Duration, delay: Duration, drift_ppm: f64) -> LinkConfig {
        LinkConfig {
            wire: Some(WireConfig { bitrate, period, capacity: WireConfig::CAPACITY }),
            processing_delay: delay,
            drift_ppm,
        }
    }
}

/// The drives' clock: the host's time scaled by (1 + ppm·10⁻⁶), both as
/// nanosecond instants from the serve loop's start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveClock {
    /// Parts per billion.
    ppb: i128,
}

const BILLION: i128 = 1_000_000_000;

impl DriveClock {
    /// A clock `ppm` fast (negative: slow); not finite counts as 0, and the rate
    /// stays positive.
    pub fn new(ppm: f64) -> DriveClock {
        let ppb = if ppm.is_finite() { (ppm * 1e3).round().clamp(-999_999_999.0, 1e9) as i128 } else { 0 };
        DriveClock { ppb }
    }

    /// The drives' time at the host's `host`, rounded down.
    pub fn to_drive(self, host: Instant) -> Instant {
        let d = host.as_nanos() as i128 * (BILLION + self.ppb) / BILLION;
        Instant::from_nanos(d.clamp(0, u64::MAX as i128) as u64)
    }

    /// The host's time at the drives' `drive`, rounded up: never before it, so a
    /// deadline woken for at this host instant has come on the drives' clock.
    pub fn to_host(self, drive: Instant) -> Instant {
        let rate = BILLION + self.ppb;
        let h = (drive.as_nanos() as i128 * BILLION + rate - 1) / rate;
        Instant::from_nanos(h.clamp(0, u64::MAX as i128) as u64)
    }
}

/// How many frames the transport has waiting that enter the wire at one receive
/// instant, at most (a burst: a cycle's SYNC and RPDOs in one datagram).
pub const BURST: usize = 64;

/// Transport ↔ wire ↔ emulator.
#[derive(Debug)]
pub struct Link {
    cfg: LinkConfig,
    wire: Option<Wire>,
    clock: DriveClock,
    /// Drive frames delivered by the wire, for the transport.
    out: VecDeque<Frame>,
    /// CLOCK_MONOTONIC ns at host instant 0.
    mono_origin: u64,
    /// The last host instant the emulator was told of: it is never told an
    /// earlier one.
    told: Instant,
}

impl Link {
    /// A link whose host instants count from `mono_origin` on CLOCK_MONOTONIC
    /// (ns): the truth's `mono_ns` are those instants on that clock.
    pub fn new(cfg: LinkConfig, mono_origin: u64) -> Link {
        Link {
            cfg,
            wire: cfg.wire.map(|w| Wire::new(w, Instant::ZERO)),
            clock: DriveClock::new(cfg.drift_ppm),
            out: VecDeque::with_capacity(WireConfig::CAPACITY),
            mono_origin,
            told: Instant::ZERO,
        }
    }

    /// The wire is modelled.
    pub fn models_wire(&self) -> bool {
        self.wire.is_some()
    }

    /// The drives' clock.
    pub fn clock(&self) -> DriveClock {
        self.clock
    }

    /// The wire's counters, if modelled.
    pub fn wire_stats(&self) -> Option<WireStats> {
        self.wire.as_ref().map(Wire::stats)
    }

    /// Put what the emulator has to send before anything happened (its boot-up
    /// messages) on the wire, ready at the start; without the wire they wait for
    /// [`Link::poll_transmit`] as they are.
    pub fn start(&mut self, emu: &mut Emulator) {
        let at = self.told;
        self.take_frames(emu, at);
    }

    /// A frame from the transport, received at `at`.
    pub fn receive(&mut self, emu: &mut Emulator, f: &Frame, at: Instant) {
        match &mut self.wire {
            Some(w) => {
                w.offer(Side::Gateway, *f, at);
            }
            None => self.deliver_to_emulator(emu, f, at),
        }
    }

    /// Everything due by `now`, in the order it happens: the wire's deliveries
    /// (gateway frames to the emulator, drive frames to [`Link::poll_transmit`])
    /// and the emulator's timers, then the emulator's timers at `now`.
    pub fn handle_timeout(&mut self, emu: &mut Emulator, now: Instant) {
        if self.wire.is_some() {
            // Each timer once per pass (a timer that does not move on after it
            // ran cannot hold the loop), in time order with the deliveries: a
            // timer's frame competes for the wire from its own instant.
            let mut last_timer = None;
            loop {
                let timer = self.emulator_deadline(emu).filter(|&e| e <= now && last_timer < Some(e));
                let delivery = self.wire.as_ref().and_then(Wire::next_deadline).filter(|&d| d <= now);
                match (timer, delivery) {
                    (Some(e), d) if !matches!(d, Some(d) if d < e) => {
                        last_timer = Some(e);
                        self.timeout(emu, e);
                    }
                    (_, Some(_)) => {
                        let Some(c) = self.wire.as_mut().and_then(|w| w.poll(now)) else { break };
                        self.delivered(emu, c);
                    }
                    _ => break,
                }
            }
            if let Some(w) = &mut self.wire {
                w.poll(now);
            }
        }
        self.timeout(emu, now);
    }

    fn delivered(&mut self, emu: &mut Emulator, c: Carried) {
        match c.from {
            Side::Gateway => self.deliver_to_emulator(emu, &c.frame, c.end),
            Side::Drives => self.out.push_back(c.frame),
        }
    }

    fn tell(&mut self, at: Instant) -> Instant {
        self.told = self.told.max(at);
        self.clock.to_drive(self.told)
    }

    fn deliver_to_emulator(&mut self, emu: &mut Emulator, f: &Frame, at: Instant) {
        let drive_now = self.tell(at);
        emu.handle_frame(f, drive_now);
        let ready = self.told + self.cfg.processing_delay;
        self.take_frames(emu, ready);
    }

    fn timeout(&mut self, emu: &mut Emulator, at: Instant) {
        let drive_now = self.tell(at);
        emu.handle_timeout(drive_now);
        let ready = self.told;
        self.take_frames(emu, ready);
    }

    /// The emulator's new frames onto the wire, ready at `ready` (without the
    /// wire they wait in the emulator for [`Link::poll_transmit`]).
    fn take_frames(&mut self, emu: &mut Emulator, ready: Instant) {
        if let Some(w) = &mut self.wire {
            while let Some(f) = emu.poll_frame() {
                w.offer(Side::Drives, f, ready);
            }
        }
    }

    /// The next frame for the transport, now.
    pub fn poll_transmit(&mut self, emu: &mut Emulator) -> Option<Frame> {
        match self.wire {
            Some(_) => self.out.pop_front(),
            None => emu.poll_frame(),
        }
    }

    /// The emulator's next deadline on the host's clock.
    fn emulator_deadline(&self, emu: &Emulator) -> Option<Instant> {
        emu.next_deadline().map(|d| self.clock.to_host(d))
    }

    /// When [`Link::handle_timeout`] has something to do next: a delivery or an
    /// emulator timer (host clock).
    pub fn next_deadline(&self, emu: &Emulator) -> Option<Instant> {
        let wire = self.wire.as_ref().and_then(Wire::next_deadline);
        match (wire, self.emulator_deadline(emu)) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// CLOCK_MONOTONIC ns of the drives' instant `drive`.
    pub fn mono_ns(&self, drive: Instant) -> u64 {
        self.mono_origin.saturating_add(self.clock.to_host(drive).as_nanos())
    }

    /// The next truth record, its instants on CLOCK_MONOTONIC and the wire's
    /// counters so far in it.
    pub fn poll_truth(&mut self, emu: &mut Emulator) -> Option<TruthRecord> {
        let mut t = emu.poll_truth()?;
        t.mono_ns = self.mono_ns(Instant::from_nanos(t.mono_ns));
        for a in &mut t.applied_mono_ns {
            if *a != 0 {
                *a = self.mono_ns(Instant::from_nanos(*a));
            }
        }
        if let Some(s) = self.wire_stats() {
            t.late_frames = s.late;
            t.bus_load_percent = s.load_percent();
        }
        Some(t)
    }

    /// The emulator's summary with the wire's counters and the drives' timing.
    pub fn summary(&self, emu: &Emulator) -> Summary {
        let mut s = emu.summary();
        s.drift_ppm = self.cfg.drift_ppm;
        if let Some(w) = self.wire_stats() {
            s.bus_model = true;
            s.wire_frames = w.frames;
            s.bus_load_percent = w.load_percent();
            s.late_frames = w.late;
            s.max_queueing_us = w.max_queueing.as_micros_f64();
            s.max_backlog = w.max_backlog as u64;
            s.wire_refused = w.dropped;
            s.processing_delay_us = self.cfg.processing_delay.as_micros();
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimSetup;
    use crate::{EmulatorConfig, Pacing};

    /// Node 1's heartbeats on the host's clock when its clock runs `ppm` fast,
    /// producer time 100 ms (0x1017 written by SDO), served through a [`Link`] on
    /// made-up instants, woken at each deadline exactly, for 2 s.
    fn heartbeats(ppm: f64, wire: bool) -> Vec<Instant> {
        let setup = SimSetup::parse(include_str!("../../config/cicese-arm.toml"), "cicese").unwrap();
        let mut emu = Emulator::new(EmulatorConfig::from_setup(&setup, Pacing::Realtime));
        let cfg = if wire {
            LinkConfig::modelled(1_000_000, Duration::from_millis(1), Duration::from_micros(100), ppm)
        } else {
            LinkConfig { drift_ppm: ppm, ..LinkConfig::DIRECT }
        };
        let mut link = Link::new(cfg, 0);
        link.start(&mut emu);
        link.receive(&mut emu, &Frame::parse("601#2B17100064000000").unwrap(), Instant::ZERO);
        let mut now = Instant::ZERO;
        let mut out = Vec::new();
        while now < Instant::from_nanos(2_000_000_000) {
            link.handle_timeout(&mut emu, now);
            while let Some(f) = link.poll_transmit(&mut emu) {
                if f.to_string() == "701#7F" {
                    out.push(now);
                }
            }
            match link.next_deadline(&emu) {
                Some(d) if d > now => now = d,
                _ => break,
            }
        }
        out
    }

    /// A drive whose clock runs 1000 ppm fast sends its 100 ms heartbeat every
    /// 100 ms / 1.001 of the host's; 1000 ppm slow, every 100 ms / 0.999; on time,
    /// every 100 ms; the modelled wire delays each by the same bit time.
    #[test]
    fn drift_scales_the_drives_heartbeat_period() {
        for wire in [false, true] {
            for (ppm, want_ns) in [(0.0, 100_000_000.0), (1000.0, 1e8 / 1.001), (-1000.0, 1e8 / 0.999)] {
                let hb = heartbeats(ppm, wire);
                assert!(hb.len() >= 19, "{ppm} ppm: {} heartbeats", hb.len());
                // From the second on: the first goes out as 0x1017 is written, and
                // on the wire it waits behind the boot-up messages.
                for w in hb[1..].windows(2) {
                    let period = (w[1] - w[0]).as_nanos() as f64;
                    // To the nanosecond the clocks are read at.
                    assert!((period - want_ns).abs() <= 1.0, "{ppm} ppm, wire {wire}: {period} ns, want {want_ns}");
                }
            }
        }
    }

    #[test]
    fn the_drives_clock_scales_the_hosts_and_maps_back_no_earlier() {
        let second = Instant::from_nanos(1_000_000_000);
        assert_eq!(DriveClock::new(100.0).to_drive(second), Instant::from_nanos(1_000_100_000));
        assert_eq!(DriveClock::new(-50.0).to_drive(second), Instant::from_nanos(999_950_000));
        for ppm in [100.0, -50.0, 0.0, 3.7, -4999.0, 5000.0] {
            let clock = DriveClock::new(ppm);
            for ns in [0u64, 1, 999, 123_456_789, 10_000_000_007, u64::MAX / 4] {
                let d = Instant::from_nanos(ns);
                let h = clock.to_host(d);
                assert!(clock.to_drive(h) >= d, "{ppm} ppm, {ns} ns");
                assert!(h.as_nanos() == 0 || clock.to_drive(Instant::from_nanos(h.as_nanos() - 1)) < d, "the first");
            }
        }
        let none = DriveClock::new(0.0);
        assert_eq!(none.to_drive(Instant::from_nanos(987_654_321)), Instant::from_nanos(987_654_321));
        assert_eq!(none.to_host(Instant::from_nanos(987_654_321)), Instant::from_nanos(987_654_321));
        assert_eq!(DriveClock::new(f64::NAN), none);
    }
}
