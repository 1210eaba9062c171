//! Serving the emulator on a bus: the I/O edge around the sans-IO [`Emulator`].

use crate::emulator::EmulatorEvent;
use crate::emulator::{Emulator, Summary, TruthRecord};
use drivers::bus::{Bus, BusError, Incoming};
use drivers::time::{Duration, Instant};
use std::sync::atomic::{AtomicBool, Ordering};

/// The longest the loop waits before it looks at `stop` again.
const STOP_POLL: Duration = Duration::from_millis(20);

/// Serve `emu` on `bus` until `stop` is set or the bus closes. `truth` receives
/// every SYNC's truth record (the emulator's own log). Time runs from the call.
pub fn serve(
    emu: &mut Emulator,
    bus: &mut dyn Bus,
    stop: &AtomicBool,
    truth: impl FnMut(&TruthRecord),
) -> Result<Summary, BusError> {
    serve_logged(emu, bus, stop, truth, |_, _, _| {})
}

/// [`serve`], with `event` told of each connection loss a drive noticed and of
/// each disturbance's start and end (node 0): the node, the event, and the wall
/// time since the call (the event itself carries the plant's time).
///
/// Every deadline the drives have is honoured on the wall clock, whatever the
/// pacing of the physics: heartbeats, delayed SDO replies (`sdo_reply_delay_ms`),
/// heartbeat consumers, RPDO deadlines.
pub fn serve_logged(
    emu: &mut Emulator,
    bus: &mut dyn Bus,
    stop: &AtomicBool,
    mut truth: impl FnMut(&TruthRecord),
    mut event: impl FnMut(u8, &EmulatorEvent, Duration),
) -> Result<Summary, BusError> {
    let start = std::time::Instant::now();
    let now = || Instant::ZERO + Duration::from(start.elapsed());
    loop {
        while let Some(f) = emu.poll_frame() {
            bus.send(&f)?;
        }
        while let Some(t) = emu.poll_truth() {
            truth(&t);
        }
        while let Some((node, e)) = emu.poll_event() {
            event(node, &e, Duration::from(start.elapsed()));
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(emu.summary());
        }
        let t = now();
        // Wake for the drives' next deadline, and at least every 20 ms to see `stop`.
        let wait = emu.next_deadline().map_or(STOP_POLL, |d| (d - t).min(STOP_POLL));
        match bus.recv_timeout(wait.max(Duration::from_micros(1))) {
            Ok(Some(Incoming::Frame(f))) => emu.handle_frame(&f, now()),
            Ok(Some(Incoming::BusError { .. })) | Ok(None) => {}
            Err(BusError::Closed) => return Ok(emu.summary()),
            Err(e) => return Err(e),
        }
        emu.handle_timeout(now());
    }
}

/// What the drives' CAN controllers accept, by protocol, as a real drive's
/// hardware filter does (see [`acceptance`]; ODrive: every command id of its
/// node, `node << 5 | cmd`; MIT mode: its own id).
pub fn acceptance_of(models: &crate::emulator::DriveModels) -> Vec<drivers::bus::IdFilter> {
    use crate::emulator::DriveModels;
    use drivers::bus::IdFilter;
    match models {
        DriveModels::Cia402(_) => acceptance(&models.nodes()),
        DriveModels::Odrive(d) => d.axes.iter().map(|a| IdFilter { id: (a.node as u16) << 5, mask: 0x7E0 }).collect(),
        DriveModels::Mit(d) => d.drives.iter().map(|m| IdFilter::exact(m.node as u16)).collect(),
    }
}

/// What CiA 402 drives' CAN controllers accept, as a real drive's hardware filter
/// does: NMT, SYNC, every heartbeat (they consume a master's), and each drive's
/// own receive PDOs and SDO requests. Traffic on every other id never reaches
/// the emulator, so another node's flood cannot slow it down.
pub fn acceptance(nodes: &[u8]) -> Vec<drivers::bus::IdFilter> {
    use drivers::bus::IdFilter;
    use drivers::canopen::cob;
    let mut f =
        vec![IdFilter::exact(cob::NMT), IdFilter::exact(cob::SYNC), IdFilter { id: cob::HEARTBEAT, mask: 0x780 }];
    for &n in nodes {
        f.extend(cob::RPDO.iter().chain([&cob::SDO_RX]).map(|base| IdFilter::exact(base + n as u16)));
    }
    f
}

#[cfg(test)]
mod acceptance_tests {
    use super::acceptance;

    #[test]
    fn the_drives_hear_their_own_ids_and_the_network_ones_only() {
        let f = acceptance(&[1, 2]);
        let hears = |id: u16| f.iter().any(|x| x.accepts(id));
        for id in [0x000, 0x080, 0x201, 0x302, 0x401, 0x502, 0x601, 0x602, 0x77F, 0x701, 0x705] {
            assert!(hears(id), "0x{id:03X}");
        }
        for id in [0x081, 0x181, 0x281, 0x581, 0x603, 0x203, 0x67F, 0x100, 0x17F] {
            assert!(!hears(id), "0x{id:03X}");
        }
    }
}
