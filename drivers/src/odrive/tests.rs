//! The drive set alone, fed frames by hand: what the rig tests do not reach.

use super::frames::{axis_error, Heartbeat, Message, RxSdo, SdoOpcode, TxSdo};
use super::*;
use proptest::prelude::*;

const PERIOD: Duration = Duration::from_millis(1);

fn settings() -> OdriveSettings {
    OdriveSettings::with_endpoints(Endpoints {
        watchdog_timeout: 1,
        enable_watchdog: 2,
        encoder_msg_rate_ms: 3,
        heartbeat_msg_rate_ms: 4,
        current_state: 5,
    })
}

fn axes() -> [OdriveAxis; 2] {
    [
        OdriveAxis { node: 1, direction: 1, zero_offset_turns: 0.0 },
        OdriveAxis { node: 2, direction: -1, zero_offset_turns: 0.0 },
    ]
}

fn ms(n: u64) -> Instant {
    Instant::ZERO + Duration::from_millis(n)
}

fn heartbeat(node: u8, axis_error: u32, axis_state: u8) -> Frame {
    Message::Heartbeat(Heartbeat { axis_error, axis_state, procedure_result: 0, trajectory_done: 1 }).encode(node)
}

fn drain(o: &mut Odrive) -> (Vec<Frame>, Vec<DriveEvent>) {
    (std::iter::from_fn(|| o.poll_frame()).collect(), std::iter::from_fn(|| o.poll_event()).collect())
}

/// Answer every read the drive set sent with the value the device would have.
fn answer(o: &mut Odrive, sent: &[Frame], state: u8, now: Instant) {
    let s = settings();
    let mut last_write = std::collections::HashMap::new();
    for f in sent {
        if let Ok((node, Message::RxSdo(r))) = Message::decode(f) {
            match r.opcode {
                SdoOpcode::Write => {
                    last_write.insert((node, r.endpoint), r.value);
                }
                SdoOpcode::Read => {
                    let value = if r.endpoint == s.endpoints.current_state {
                        [state, 0, 0, 0]
                    } else {
                        last_write.get(&(node, r.endpoint)).copied().unwrap_or_default()
                    };
                    o.handle_frame(&Message::TxSdo(TxSdo { endpoint: r.endpoint, value }).encode(node), now);
                }
            }
        }
    }
}

/// Booted and set up by hand, at t = 0.
fn ready() -> Odrive {
    let mut o = Odrive::new(&settings(), &axes(), PERIOD, 3, ms(0));
    for node in [1, 2] {
        o.handle_frame(&heartbeat(node, 0, 1), ms(0));
    }
    for _ in 0..5 {
        let (sent, _) = drain(&mut o);
        answer(&mut o, &sent, 1, ms(0));
    }
    assert_eq!(o.phase(), Phase::Ready);
    o
}

#[test]
fn wrong_axes_fail_at_once_and_nothing_is_sent() {
    let bad = [OdriveAxis { node: 64, direction: 1, zero_offset_turns: 0.0 }, axes()[0], axes()[0]];
    let mut o = Odrive::new(&settings(), &bad, PERIOD, 3, ms(0));
    let (sent, events) = drain(&mut o);
    assert!(sent.is_empty());
    assert_eq!(o.phase(), Phase::Stopped);
    let messages: Vec<String> = events
        .iter()
        .filter_map(|e| match e {
            DriveEvent::Failed { message, .. } => Some(message.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(messages.len(), 2, "{messages:?}");
    assert!(messages[0].starts_with("drives[0].node: 64"));
    assert_eq!(messages[1], "drives[2].node: node 1 is given twice");
}

#[test]
fn deadlines_of_boot_and_heartbeat() {
    let mut o = Odrive::new(&settings(), &axes(), PERIOD, 3, ms(0));
    assert_eq!(o.next_deadline(), Some(ms(2000) + TICK));
    // The boot timeout counts from the owner's first run of the set, not from
    // construction: run later, it starts later.
    let mut late = Odrive::new(&settings(), &axes(), PERIOD, 3, ms(0));
    late.handle_timeout(ms(1500));
    late.handle_timeout(ms(2001));
    assert!(drain(&mut late).1.is_empty(), "armed at 1.5 s: not yet");
    late.handle_timeout(ms(3501));
    assert_eq!(late.phase(), Phase::Stopped);
    o.handle_timeout(ms(0));
    let mut o2 = ready();
    // The heartbeat is supervised from its rate's read-back (t = 0) on: 50 ms.
    assert_eq!(o2.next_deadline(), Some(ms(50) + TICK));
    o2.handle_timeout(ms(50) + TICK);
    let (_, events) = drain(&mut o2);
    assert_eq!(events, [DriveEvent::HeartbeatLost { drive: 1 }, DriveEvent::HeartbeatLost { drive: 2 }]);
    // Reported once, and again only after a heartbeat came back.
    o2.handle_timeout(ms(200));
    assert!(drain(&mut o2).1.is_empty());
    o2.handle_frame(&heartbeat(1, 0, 1), ms(200));
    o2.handle_timeout(ms(251));
    let (_, events) = drain(&mut o2);
    // The first heartbeat after the set-up also says the axis is ready.
    assert_eq!(
        events,
        [DriveEvent::DriveState { drive: 1, state: PowerState::Ready, raw: 1 }, DriveEvent::HeartbeatLost { drive: 1 }]
    );
    o.handle_timeout(ms(2001));
    let (_, events) = drain(&mut o);
    assert!(
        events.contains(&DriveEvent::Failed { drive: Some(1), message: "node 1: no heartbeat within 2000 ms".into() })
    );
    assert_eq!(o.phase(), Phase::Stopped);
}

#[test]
fn an_axis_left_in_closed_loop_is_idled_before_its_set_up() {
    let mut o = Odrive::new(&settings(), &axes(), PERIOD, 3, ms(0));
    o.handle_frame(&heartbeat(2, 0, 8), ms(1));
    let (sent, events) = drain(&mut o);
    let sent: Vec<String> = sent.iter().map(|f| f.to_string()).collect();
    assert_eq!(&sent[..2], ["04E#00000000", "047#01000000"]);
    assert_eq!(sent[2], "044#010400000A000000", "then the set-up");
    assert_eq!(events[0], DriveEvent::BootUp { drive: 2 });
    assert_eq!(events[1], DriveEvent::DriveState { drive: 2, state: PowerState::Enabled, raw: 8 });
    assert!(!o.torque_off(1) && o.torque_off(0));
}

#[test]
fn torques_are_f32_at_the_motor_and_reversed_where_the_axis_is() {
    let o = ready();
    assert_eq!(o.quantise_torque(0, 1.0 / 3.0), (1.0f32 / 3.0) as f64);
    assert_eq!(o.quantise_torque(1, 1.0 / 3.0), (1.0f32 / 3.0) as f64);
    assert_eq!(o.quantise_torque(0, f64::INFINITY), 0.0);
    assert_eq!(o.quantise_torque(1, -1e40), -(f32::MAX as f64));
    assert_eq!(to_f32(-1e40), (-f32::MAX, true));
    assert_eq!(to_f32(f64::NAN), (0.0, true));
}

#[test]
fn cycles_send_zero_torque_until_running_and_estimates_age_by_cycles() {
    let mut o = ready();
    o.begin_cycle(ms(1));
    assert!(!o.replies_complete(), "no estimate yet");
    assert_eq!(o.feedback(0), JointFeedback { age: 1, ..JointFeedback::default() });
    let r = o.end_cycle(&[5.0, 5.0], ms(1));
    assert_eq!(r.missing, 0b11);
    let (sent, _) = drain(&mut o);
    let sent: Vec<String> = sent.iter().map(|f| f.to_string()).collect();
    assert_eq!(sent, ["02E#00000000", "04E#00000000"], "zero while ready, no reads");
    let est = Message::EncoderEstimates(frames::EncoderEstimates { pos_turns: 1.0, vel_turns_s: 2.0 });
    o.handle_frame(&est.encode(1), ms(1));
    o.begin_cycle(ms(2));
    let fb = o.feedback(0);
    assert_eq!((fb.age, fb.received, fb.valid, fb.qd.is_some()), (0, ms(1), true, true));
    assert_eq!(o.end_cycle(&[0.0, 0.0], ms(2)).missing, 0b10);
    o.begin_cycle(ms(3));
    assert_eq!(o.feedback(0).age, 1);
}

#[test]
fn enable_refused_with_an_error_fails_at_once() {
    let mut o = ready();
    o.enable(ms(1));
    let (sent, _) = drain(&mut o);
    assert_eq!(sent[0].to_string(), "027#08000000");
    o.handle_frame(&heartbeat(2, axis_error::DC_BUS_UNDER_VOLTAGE, 1), ms(2));
    let (_, events) = drain(&mut o);
    assert!(events.contains(&DriveEvent::Fault { drive: 2, detail: FaultDetail::Code { code: 0x200 } }));
    let failed = events.iter().find(|e| matches!(e, DriveEvent::Failed { .. }));
    assert_eq!(
        failed,
        Some(&DriveEvent::Failed {
            drive: Some(2),
            message: "node 2: axis error while enabling: 0x00000200 (DC_BUS_UNDER_VOLTAGE)".into()
        })
    );
    assert_eq!(o.phase(), Phase::Stopping);
}

#[test]
fn a_foreign_sdo_write_is_a_command_and_a_stop_before_set_up_ends_at_once() {
    let mut o = ready();
    let w = Message::RxSdo(RxSdo { opcode: SdoOpcode::Write, endpoint: 2, value: [0; 4] }).encode(1);
    o.handle_frame(&w, ms(1));
    let (_, events) = drain(&mut o);
    assert!(matches!(events[..], [DriveEvent::Foreign { drive: Some(1), kind: ForeignKind::Command, id: 0x24, .. }]));
    let mut b = Odrive::new(&settings(), &axes(), PERIOD, 3, ms(0));
    b.safe_stop(ms(1));
    assert_eq!(b.phase(), Phase::Stopped);
    let (sent, _) = drain(&mut b);
    assert_eq!(sent.len(), 4, "zero torque and idle to both, unconfirmed");
}

#[test]
fn a_heartbeat_neither_confirms_nor_undoes_the_enable() {
    let mut o = ready();
    o.enable(ms(1));
    drain(&mut o);
    for node in [1, 2] {
        o.handle_frame(&heartbeat(node, 0, 8), ms(1));
    }
    let (_, events) = drain(&mut o);
    assert!(events.contains(&DriveEvent::DriveState { drive: 1, state: PowerState::Enabled, raw: 8 }));
    assert!(!o.torque_off(0) && !o.torque_off(1), "the state is known");
    for k in 2..5 {
        o.begin_cycle(ms(k));
        o.end_cycle(&[0.0, 0.0], ms(k));
        let (sent, events) = drain(&mut o);
        assert_eq!(sent.iter().filter(|f| f.to_string().ends_with("#0005000000000000")).count(), 2, "still read");
        assert!(!events.contains(&DriveEvent::Enabled));
    }
    // Node 1's read says 8; a stale heartbeat of IDLE does not undo it.
    o.handle_frame(&Message::TxSdo(TxSdo { endpoint: 5, value: [8, 0, 0, 0] }).encode(1), ms(5));
    o.handle_frame(&heartbeat(1, 0, 1), ms(5));
    o.begin_cycle(ms(5));
    o.end_cycle(&[0.0, 0.0], ms(5));
    let (sent, events) = drain(&mut o);
    assert_eq!(
        sent.iter().map(|f| f.to_string()).collect::<Vec<_>>(),
        ["02E#00000000", "04E#00000000", "044#0005000000000000"]
    );
    assert!(!events.contains(&DriveEvent::Enabled));
    answer(&mut o, &sent, 8, ms(5));
    o.begin_cycle(ms(6));
    o.end_cycle(&[0.0, 0.0], ms(6));
    assert_eq!((o.phase(), drain(&mut o).1.last()), (Phase::Running, Some(&DriveEvent::Enabled)));
}

#[test]
fn a_latched_watchdog_expiry_is_cleared_before_the_set_up() {
    let mut o = Odrive::new(&settings(), &axes(), PERIOD, 3, ms(0));
    o.handle_frame(&heartbeat(1, 0, 1), ms(0));
    o.handle_frame(&heartbeat(2, axis_error::WATCHDOG_TIMER_EXPIRED, 1), ms(0));
    let (sent, events) = drain(&mut o);
    assert_eq!(sent.last().map(|f| f.to_string()), Some("058#".into()), "Clear_Errors to node 2");
    assert_eq!(sent.iter().filter(|f| f.raw_id() >> 5 == 2).count(), 1, "and nothing else yet");
    assert_eq!(
        events[2..],
        [DriveEvent::BootUp { drive: 2 }, DriveEvent::DriveState { drive: 2, state: PowerState::Disabled, raw: 1 }]
    );
    assert_eq!((o.phase(), o.axis_error(1)), (Phase::Booting, axis_error::WATCHDOG_TIMER_EXPIRED));
    // Node 1's set-up goes on meanwhile; node 2's watchdog is on, and it is fed.
    answer(&mut o, &sent, 1, ms(0));
    assert_eq!(o.next_deadline(), Some(ms(5)));
    o.handle_timeout(ms(5));
    let (sent, _) = drain(&mut o);
    assert!(sent.contains(&Message::SetInputTorque(0.0).encode(2)));
    // A heartbeat sent before the clear took changes nothing; one without error
    // starts the set-up.
    o.handle_frame(&heartbeat(2, axis_error::WATCHDOG_TIMER_EXPIRED, 1), ms(6));
    assert!(drain(&mut o).1.is_empty());
    o.handle_frame(&heartbeat(2, 0, 1), ms(7));
    let (sent, events) = drain(&mut o);
    assert_eq!(events, [DriveEvent::FaultCleared { drive: 2 }]);
    assert_eq!(sent[0].to_string(), "044#010400000A000000");
    assert_eq!((o.phase(), o.axis_error(1)), (Phase::Configuring, 0));
    // Another error while it clears fails the boot.
    let mut b = Odrive::new(&settings(), &axes(), PERIOD, 3, ms(0));
    b.handle_frame(&heartbeat(2, axis_error::WATCHDOG_TIMER_EXPIRED, 1), ms(0));
    b.handle_frame(&heartbeat(2, axis_error::WATCHDOG_TIMER_EXPIRED | axis_error::MOTOR_OVER_TEMP, 1), ms(1));
    let (_, events) = drain(&mut b);
    assert!(events.contains(&DriveEvent::Fault { drive: 2, detail: FaultDetail::Code { code: 0x0100_2000 } }));
    assert_eq!(b.phase(), Phase::Stopped);
}

fn any_frame() -> impl Strategy<Value = Frame> {
    (0u16..0x800, any::<bool>(), any::<bool>(), 0usize..=8, any::<[u8; 8]>()).prop_map(|(id, ext, rtr, len, b)| match (
        ext, rtr,
    ) {
        (true, _) => Frame::new_extended(id as u32, &b[..len]).unwrap_or_default(),
        (false, true) => Frame::remote(crate::CanId::Standard(id), len as u8).unwrap_or_default(),
        (false, false) => Frame::new(id, &b[..len]).unwrap_or_default(),
    })
}

proptest! {
    /// Whatever is on the bus, in any phase, the drive set neither panics nor
    /// sends a torque while not running.
    #[test]
    fn any_frames_in_any_phase(frames in proptest::collection::vec(any_frame(), 0..40), phase in 0u8..4) {
        let mut o = ready();
        match phase {
            0 => {}
            1 => o.enable(ms(1)),
            2 => o.safe_stop(ms(1)),
            _ => o = Odrive::new(&settings(), &axes(), PERIOD, 3, ms(0)),
        }
        for (k, f) in frames.iter().enumerate() {
            let now = ms(1 + k as u64);
            o.handle_frame(f, now);
            o.handle_timeout(now);
            o.begin_cycle(now);
            let _ = o.replies_complete();
            let _ = o.feedback(1);
            o.end_cycle(&[1.0, 1.0], now);
            while let Some(f) = o.poll_frame() {
                if o.phase() != Phase::Running {
                    if let Ok((_, Message::SetInputTorque(t))) = Message::decode(&f) {
                        prop_assert_eq!(t, 0.0);
                    }
                }
            }
            while o.poll_event().is_some() {}
        }
    }
}
