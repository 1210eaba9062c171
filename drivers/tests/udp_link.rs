//! The UDP link (`drivers::bus::udp`) on loopback: bursts both ways in order, one
//! datagram per flush; datagrams from anywhere but the peer, and malformed ones
//! from the peer, counted and never taken; sequence gaps counted; a peer that is
//! not there yet; acceptance filters; and no allocation after open.

use drivers::bus::cannelloni;
use drivers::bus::udp::UdpBus;
use drivers::bus::{Bus, IdFilter, Incoming};
use drivers::time::Duration;
use drivers::{CanId, Frame};
use std::net::{SocketAddr, UdpSocket};

#[global_allocator]
static GLOBAL: drivers::alloc_count::Counting = drivers::alloc_count::Counting;

const WAIT: Duration = Duration::from_millis(2000);

fn socket() -> (UdpSocket, SocketAddr) {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    let a = s.local_addr().unwrap();
    (s, a)
}

/// Two buses joined on loopback, on ports the kernel picked.
fn link() -> (UdpBus, UdpBus) {
    let ((sa, a), (sb, b)) = (socket(), socket());
    (UdpBus::from_socket(sa, b, &[]).unwrap(), UdpBus::from_socket(sb, a, &[]).unwrap())
}

/// A bus whose peer is a plain socket the test writes raw datagrams from.
fn bus_and_raw_peer(filters: &[IdFilter]) -> (UdpBus, UdpSocket) {
    let ((sa, _), (raw, r)) = (socket(), socket());
    let bus = UdpBus::from_socket(sa, r, filters).unwrap();
    raw.set_read_timeout(Some(std::time::Duration::from_secs(2))).unwrap();
    (bus, raw)
}

fn f(s: &str) -> Frame {
    Frame::parse(s).unwrap()
}

fn datagram(frames: &[Frame], seq: u8) -> Vec<u8> {
    let mut buf = [0u8; cannelloni::MAX_DATAGRAM];
    let (n, taken) = cannelloni::encode(frames, seq, &mut buf);
    assert_eq!(taken, frames.len());
    buf[..n].to_vec()
}

fn recv_n(bus: &mut UdpBus, n: usize) -> Vec<Frame> {
    (0..n)
        .map(|k| match bus.recv_timeout(WAIT).unwrap() {
            Some(Incoming::Frame(x)) => x,
            other => panic!("frame {k} of {n}: {other:?}"),
        })
        .collect()
}

/// Everything that arrives within `ms` milliseconds.
fn drain(bus: &mut UdpBus, ms: u64) -> Vec<Frame> {
    let mut got = Vec::new();
    while let Some(Incoming::Frame(x)) = bus.recv_timeout(Duration::from_millis(ms)).unwrap() {
        got.push(x);
    }
    got
}

fn burst(base: u16, n: usize) -> Vec<Frame> {
    (0..n).map(|k| Frame::new(base + k as u16, &[k as u8, (k >> 8) as u8, 2, 3, 4, 5, 6, 7]).unwrap()).collect()
}

#[test]
fn bursts_cross_both_ways_in_order_one_datagram_per_flush() {
    let (mut a, mut b) = link();
    let mixed = vec![
        f("080#"),
        f("201#0F00E803"),
        f("18FF0001#0102030405060708"),
        f("701#R8"),
        f("00000123#R"),
        f("000#"),
        f("7FF#FF"),
        f("1FFFFFFF#AA"),
    ];
    for x in &mixed {
        a.send(x).unwrap();
    }
    a.flush().unwrap();
    assert_eq!(a.stats().datagrams_sent, 1);
    assert_eq!(recv_n(&mut b, mixed.len()), mixed);
    assert_eq!(b.try_recv().unwrap(), None);

    // The other way, several cycles, each burst one datagram.
    for cycle in 0..10u16 {
        let frames = burst(0x180 + cycle, 5);
        for x in &frames {
            b.send(x).unwrap();
        }
        b.flush().unwrap();
        assert_eq!(recv_n(&mut a, 5), frames, "cycle {cycle}");
    }
    assert_eq!(b.stats().datagrams_sent, 10);
    assert_eq!(a.stats().datagrams_received, 10);

    // A burst beyond one datagram: 112 frames of 8 bytes fit, the 113th to 250th
    // follow in two more, in order.
    let big = burst(0x100, 250);
    for x in &big {
        a.send(x).unwrap();
    }
    a.flush().unwrap();
    assert_eq!(a.stats().datagrams_sent, 1 + 3);
    assert_eq!(recv_n(&mut b, 250), big);

    // A flush with nothing queued sends nothing.
    a.flush().unwrap();
    assert_eq!(a.stats().datagrams_sent, 4);
    let (sa, sb) = (a.stats(), b.stats());
    assert_eq!((sa.sent, sb.received), (8 + 250, 8 + 250));
    assert_eq!((sb.sent, sa.received), (50, 50));
    assert_eq!((sa.datagrams_rejected, sb.datagrams_rejected, sa.datagrams_lost, sb.datagrams_lost), (0, 0, 0, 0));
}

/// A receive sends what was queued first: a caller that forgets to flush before
/// it waits for replies still gets them.
#[test]
fn a_receive_flushes_what_was_queued() {
    let (mut a, mut b) = link();
    a.send(&f("080#")).unwrap();
    assert_eq!(a.stats().datagrams_sent, 0);
    assert_eq!(a.try_recv().unwrap(), None);
    assert_eq!(a.stats().datagrams_sent, 1);
    assert_eq!(recv_n(&mut b, 1), vec![f("080#")]);
    // The same on the other end: its receive sends the answer.
    b.send(&f("181#01")).unwrap();
    assert_eq!(b.try_recv().unwrap(), None);
    assert_eq!(recv_n(&mut a, 1), vec![f("181#01")]);
}

/// Datagrams from another port of the peer's IP, garbage or well-formed, are
/// counted and dropped; the link's own traffic is unchanged around them.
#[test]
fn datagrams_from_elsewhere_are_counted_and_never_taken() {
    let (mut a, mut b) = link();
    let (stranger, _) = socket();
    let to_b = b.local_addr();
    let garbage: [&[u8]; 4] = [b"", b"hello", &[2, 0, 0, 0, 1, 0, 0, 0, 0x80], &[0xFF; 64]];
    for g in garbage {
        stranger.send_to(g, to_b).unwrap();
    }
    // Well-formed, with a frame that would matter on a motion bus.
    stranger.send_to(&datagram(&[f("201#0F00E803")], 0), to_b).unwrap();
    a.send(&f("080#")).unwrap();
    a.flush().unwrap();
    stranger.send_to(&datagram(&[f("000#8001")], 1), to_b).unwrap();
    a.send(&f("181#0102")).unwrap();
    a.flush().unwrap();
    assert_eq!(drain(&mut b, 200), vec![f("080#"), f("181#0102")]);
    let s = b.stats();
    assert_eq!((s.datagrams_rejected, b.foreign()), (6, 6));
    assert_eq!((s.datagrams_received, s.received, s.datagrams_lost), (2, 2, 0));
}

/// Malformed datagrams from the peer's own address: counted, no frame taken
/// from them, the good ones around them delivered.
#[test]
fn malformed_datagrams_from_the_peer_are_counted_and_ignored() {
    let (mut bus, raw) = bus_and_raw_peer(&[]);
    let to = bus.local_addr();
    let good = datagram(&[f("181#0102"), f("281#03")], 0);
    let mut bad: Vec<Vec<u8>> = vec![
        vec![],
        good[..4].to_vec(),
        vec![2, 0, 1, 0, 0],                                           // count 0
        [&[1u8][..], &good[1..]].concat(),                             // version 1
        [&[2u8, 1][..], &good[2..]].concat(),                          // op ACK
        good[..good.len() - 1].to_vec(),                               // the last frame cut
        [&good[..], &[0][..]].concat(),                                // a trailing byte
        vec![2, 0, 1, 0, 1, 0, 0, 1, 0x81, 0x82, 0x04, 1, 2],          // CAN FD
        vec![2, 0, 1, 0, 1, 0x20, 0, 0, 4, 8, 0, 0, 0, 0, 0, 0, 0, 0], // error frame
    ];
    // A classical len of 9 in the second frame: the first is not taken either.
    let mut nine = good.clone();
    nine[16] = 9;
    bad.push(nine);
    // Longer than any datagram taken.
    bad.push(vec![2; drivers::bus::udp::MAX_RECEIVED_DATAGRAM + 100]);
    raw.send_to(&good, to).unwrap();
    for d in &bad {
        raw.send_to(d, to).unwrap();
    }
    raw.send_to(&datagram(&[f("381#04")], 1), to).unwrap();
    assert_eq!(drain(&mut bus, 200), vec![f("181#0102"), f("281#03"), f("381#04")]);
    let s = bus.stats();
    assert_eq!((s.datagrams_rejected, bus.foreign()), (bad.len() as u64, 0));
    assert_eq!((s.datagrams_received, s.received), (2, 3));
    // The malformed ones with a good header carried seq 0 or 1: no gap counted.
    assert_eq!(s.datagrams_lost, 0);
}

#[test]
fn sequence_gaps_are_counted_wraps_and_restarts_are_not() {
    let run = |seqs: &[u8]| {
        let (mut bus, raw) = bus_and_raw_peer(&[]);
        for (k, &s) in seqs.iter().enumerate() {
            raw.send_to(&datagram(&[Frame::new(0x180, &[k as u8]).unwrap()], s), bus.local_addr()).unwrap();
        }
        // Every datagram delivered whatever its number.
        assert_eq!(drain(&mut bus, 200).len(), seqs.len(), "{seqs:?}");
        bus.stats().datagrams_lost
    };
    assert_eq!(run(&[0, 1, 3]), 1);
    assert_eq!(run(&[254, 255, 0]), 0);
    assert_eq!(run(&[250, 2]), 7);
    assert_eq!(run(&[7, 7, 8]), 0, "a repeat");
    assert_eq!(run(&[40, 41, 0, 1]), 0, "the peer restarted");
    assert_eq!(run(&[100, 60, 61]), 0, "a jump backwards");
}

/// A peer that is not started yet is normal for UDP: sends and flushes go on,
/// and frames arrive once it is there.
#[test]
fn a_peer_that_is_not_there_yet_does_not_end_the_link() {
    let (sa, _) = socket();
    let (gone, p) = socket();
    drop(gone);
    let mut a = UdpBus::from_socket(sa, p, &[]).unwrap();
    for k in 0..50u8 {
        a.send(&Frame::new(0x80, &[k]).unwrap()).unwrap();
        a.flush().unwrap();
        assert_eq!(a.recv_timeout(Duration::from_micros(200)).unwrap(), None);
    }
    // The same through a connected socket would report ECONNREFUSED: this one is
    // not connected, and either way the link goes on.
    let mut b = UdpBus::from_socket(UdpSocket::bind(p).unwrap(), a.local_addr(), &[]).unwrap();
    a.send(&f("080#")).unwrap();
    a.flush().unwrap();
    assert_eq!(recv_n(&mut b, 1), vec![f("080#")]);
    // Its sequence numbers started at 0 and b saw the 51st: the first datagram a
    // tracker sees is no gap.
    assert_eq!(b.stats().datagrams_lost, 0);
    assert_eq!(a.stats().datagrams_sent, 51);
}

#[test]
fn acceptance_filters_apply_to_decoded_frames() {
    let filters = [IdFilter::exact(0x181), IdFilter { id: 0x700, mask: 0x780 }];
    let (mut bus, raw) = bus_and_raw_peer(&filters);
    let frames = [
        f("181#01"),
        f("182#02"),
        f("701#05"),
        f("77F#R"),
        f("080#"),
        f("00000181#03"), // extended: passes no filter, as on SocketCAN
        f("181#R2"),
    ];
    raw.send_to(&datagram(&frames, 0), bus.local_addr()).unwrap();
    assert_eq!(drain(&mut bus, 200), vec![f("181#01"), f("701#05"), f("77F#R"), f("181#R2")]);
    assert_eq!((bus.stats().datagrams_received, bus.stats().received), (1, 4));
}

/// What the bus sends is cannelloni's bytes, with a sequence number per datagram.
#[test]
fn the_wire_carries_cannelloni_datagrams() {
    let (mut bus, raw) = bus_and_raw_peer(&[]);
    let mut buf = [0u8; 2048];
    for seq in 0..3u8 {
        bus.send(&f("080#")).unwrap();
        bus.send(&f("201#0F00E803")).unwrap();
        bus.flush().unwrap();
        let (n, from) = raw.recv_from(&mut buf).unwrap();
        assert_eq!(from, bus.local_addr());
        assert_eq!(
            buf[..n],
            [2, 0, seq, 0, 2, 0, 0, 0, 0x80, 0, 0, 0, 0x02, 0x01, 4, 0x0F, 0x00, 0xE8, 0x03],
            "datagram {seq}"
        );
    }
}

/// A wait shorter than a millisecond sleeps its whole time (ppoll), and a
/// datagram that comes during a wait ends it.
#[test]
fn waits_sleep_and_wake() {
    let (mut bus, raw) = bus_and_raw_peer(&[]);
    let t = std::time::Instant::now();
    assert_eq!(bus.recv_timeout(Duration::from_micros(300)).unwrap(), None);
    assert!(t.elapsed() >= std::time::Duration::from_micros(300), "{:?}", t.elapsed());
    let to = bus.local_addr();
    let peer = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(5));
        raw.send_to(&datagram(&[f("182#01")], 0), to).unwrap();
        raw
    });
    assert_eq!(bus.recv_timeout(Duration::from_millis(5000)).unwrap(), Some(Incoming::Frame(f("182#01"))));
    drop(peer.join().unwrap());
}

/// After open, cycles of send, flush and receive allocate nothing, on both ends
/// (a burst of several datagrams, rejected and filtered datagrams included).
#[test]
fn send_flush_and_receive_allocate_nothing() {
    drivers::alloc_count::assert_counting();
    let (mut a, mut b) = link();
    let ((sc, _), (stranger, _)) = (socket(), socket());
    let mut c = UdpBus::from_socket(sc, a.local_addr(), &[IdFilter::exact(0x181)]).unwrap();
    let frames = [f("080#"), f("201#0F00E803"), f("18FF0001#01"), f("701#R8")];
    let big = burst(0x100, 130);
    let junk = [2u8, 0, 0, 0, 1, 0xFF];
    let to_b = b.local_addr();
    let mut got = 0usize;
    let n = drivers::alloc_count::allocations(|| {
        for cycle in 0..200u32 {
            for x in &frames {
                a.send(x).unwrap();
            }
            if cycle % 50 == 0 {
                for x in &big {
                    a.send(x).unwrap();
                }
                stranger.send_to(&junk, to_b).unwrap();
            }
            a.flush().unwrap();
            let want = frames.len() + if cycle % 50 == 0 { big.len() } else { 0 };
            for _ in 0..want {
                if let Some(Incoming::Frame(_)) = b.recv_timeout(WAIT).unwrap() {
                    got += 1;
                }
            }
            b.send(&f("181#01")).unwrap();
            b.send(&f("182#02")).unwrap();
            b.flush().unwrap();
            let _ = a.try_recv().unwrap();
            c.send(&f("281#01")).unwrap();
            c.flush().unwrap();
            let _ = c.try_recv().unwrap();
        }
    });
    assert_eq!(n, 0, "allocations on the UDP link's hot path");
    got += drain(&mut b, 100).len();
    assert_eq!(got, 200 * frames.len() + 4 * big.len());
    assert_eq!(b.stats().datagrams_rejected, 4);
}

#[test]
fn remote_and_extended_frames_keep_their_form() {
    let (mut a, mut b) = link();
    let frames = [
        Frame::remote(CanId::Standard(0x7FF), 8).unwrap(),
        Frame::remote(CanId::Extended(0x1FFF_FFFF), 0).unwrap(),
        Frame::new_extended(0, &[]).unwrap(),
        Frame::new(0, &[0; 8]).unwrap(),
    ];
    for x in &frames {
        a.send(x).unwrap();
    }
    a.flush().unwrap();
    let got = recv_n(&mut b, frames.len());
    assert_eq!(got, frames);
    assert!(got[0].is_remote() && got[0].len() == 8 && got[0].data().is_empty());
    assert!(got[1].is_remote() && got[1].is_extended());
    assert!(got[2].is_extended() && !got[2].is_remote());
}
