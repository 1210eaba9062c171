//! What `--iface` names, and the bus it opens: a SocketCAN interface (`can0`,
//! `vcan0`) or a cannelloni-compatible UDP link (`udp:BIND_HOST:PORT@PEER_HOST:PORT`),
//! so the gateway and `sim_drive` run where the kernel has no CAN.

use super::socketcan::SocketCanBus;
use super::{Bus, BusError, BusStats, IdFilter, Incoming};
use crate::time::Duration;
use crate::Frame;

/// A transport named on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Iface {
    /// A SocketCAN interface by name.
    SocketCan(String),
    /// A UDP link in cannelloni's format: (bind, peer).
    Udp(std::net::SocketAddr, std::net::SocketAddr),
}

impl Iface {
    /// Read `--iface`: `udp:BIND_HOST:PORT@PEER_HOST:PORT`, else a SocketCAN name.
    pub fn parse(s: &str) -> Result<Iface, String> {
        match s.strip_prefix("udp:") {
            None => Ok(Iface::SocketCan(s.to_string())),
            Some(rest) => {
                let (bind, peer) = rest
                    .split_once('@')
                    .ok_or_else(|| format!("--iface {s}: expected udp:BIND_HOST:PORT@PEER_HOST:PORT"))?;
                let addr = |what: &str, a: &str| {
                    use std::net::ToSocketAddrs;
                    a.to_socket_addrs()
                        .ok()
                        .and_then(|mut it| it.next())
                        .ok_or_else(|| format!("--iface {s}: {what} `{a}` is not HOST:PORT"))
                };
                Ok(Iface::Udp(addr("bind address", bind)?, addr("peer address", peer)?))
            }
        }
    }
}

/// The bus an [`Iface`] opens.
pub enum AnyBus {
    /// SocketCAN.
    SocketCan(SocketCanBus),
}

/// Open `iface` with acceptance `filters` (empty = all); `receive_own` asks a
/// SocketCAN interface to echo this socket's own frames.
pub fn open(iface: &str, filters: &[IdFilter], receive_own: bool) -> Result<AnyBus, BusError> {
    match Iface::parse(iface).map_err(|e| BusError::Open {
        iface: iface.to_string(),
        what: "parse",
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, e),
    })? {
        Iface::SocketCan(name) => SocketCanBus::open(&name, filters, receive_own).map(AnyBus::SocketCan),
        Iface::Udp(..) => Err(BusError::Open {
            iface: iface.to_string(),
            what: "open",
            source: std::io::Error::new(std::io::ErrorKind::Unsupported, "UDP links are not built yet"),
        }),
    }
}

/// Refuse an interface that cannot carry a trial before any file or frame: a
/// SocketCAN interface must exist, be CAN and be up.
pub fn check(iface: &str) -> Result<(), String> {
    match Iface::parse(iface)? {
        Iface::SocketCan(name) => super::socketcan::check_interface(&name),
        Iface::Udp(..) => Ok(()),
    }
}

impl Bus for AnyBus {
    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        match self {
            AnyBus::SocketCan(b) => b.send(f),
        }
    }
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Incoming>, BusError> {
        match self {
            AnyBus::SocketCan(b) => b.recv_timeout(timeout),
        }
    }
    fn try_recv(&mut self) -> Result<Option<Incoming>, BusError> {
        match self {
            AnyBus::SocketCan(b) => b.try_recv(),
        }
    }
    fn flush(&mut self) -> Result<(), BusError> {
        match self {
            AnyBus::SocketCan(b) => b.flush(),
        }
    }
    fn stats(&self) -> BusStats {
        match self {
            AnyBus::SocketCan(b) => b.stats(),
        }
    }
}
