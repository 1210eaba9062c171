//! Default COB-IDs of the CiA 301 predefined connection set.

/// NMT command, broadcast.
pub const NMT: u16 = 0x000;
/// SYNC, default COB-ID (0x1005).
pub const SYNC: u16 = 0x080;
/// EMCY base: 0x080 + node.
pub const EMCY: u16 = 0x080;
/// TPDO1..4 bases: 0x180 / 0x280 / 0x380 / 0x480 + node.
pub const TPDO: [u16; 4] = [0x180, 0x280, 0x380, 0x480];
/// RPDO1..4 bases: 0x200 / 0x300 / 0x400 / 0x500 + node.
pub const RPDO: [u16; 4] = [0x200, 0x300, 0x400, 0x500];
/// SDO server → client base: 0x580 + node.
pub const SDO_TX: u16 = 0x580;
/// SDO client → server base: 0x600 + node.
pub const SDO_RX: u16 = 0x600;
/// Heartbeat / boot-up base: 0x700 + node.
pub const HEARTBEAT: u16 = 0x700;

/// What a COB-ID means under the predefined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cob {
    /// 0x000.
    Nmt,
    /// 0x080.
    Sync,
    /// 0x081..0x0FF.
    Emcy(u8),
    /// TPDO n (1..4) of a node.
    Tpdo(u8, u8),
    /// RPDO n (1..4) of a node.
    Rpdo(u8, u8),
    /// SDO response from a node's server.
    SdoTx(u8),
    /// SDO request to a node's server.
    SdoRx(u8),
    /// Heartbeat or boot-up of a node.
    Heartbeat(u8),
    /// Anything else.
    Other(u16),
}

/// Classify an 11-bit id by the predefined connection set.
pub fn classify(id: u16) -> Cob {
    let node = (id & 0x7F) as u8;
    match (id & 0x780, node) {
        (0x000, 0) => Cob::Nmt,
        (0x080, 0) => Cob::Sync,
        (0x080, n) => Cob::Emcy(n),
        (_, 0) => Cob::Other(id),
        (0x180, n) => Cob::Tpdo(1, n),
        (0x280, n) => Cob::Tpdo(2, n),
        (0x380, n) => Cob::Tpdo(3, n),
        (0x480, n) => Cob::Tpdo(4, n),
        (0x200, n) => Cob::Rpdo(1, n),
        (0x300, n) => Cob::Rpdo(2, n),
        (0x400, n) => Cob::Rpdo(3, n),
        (0x500, n) => Cob::Rpdo(4, n),
        (0x580, n) => Cob::SdoTx(n),
        (0x600, n) => Cob::SdoRx(n),
        (0x700, n) => Cob::Heartbeat(n),
        _ => Cob::Other(id),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predefined_connection_set() {
        assert_eq!(classify(0x000), Cob::Nmt);
        assert_eq!(classify(0x080), Cob::Sync);
        assert_eq!(classify(0x081), Cob::Emcy(1));
        assert_eq!(classify(0x182), Cob::Tpdo(1, 2));
        assert_eq!(classify(0x4FF), Cob::Tpdo(4, 127));
        assert_eq!(classify(0x201), Cob::Rpdo(1, 1));
        assert_eq!(classify(0x581), Cob::SdoTx(1));
        assert_eq!(classify(0x602), Cob::SdoRx(2));
        assert_eq!(classify(0x701), Cob::Heartbeat(1));
        assert_eq!(classify(0x700), Cob::Other(0x700));
        assert_eq!(classify(0x7E5), Cob::Other(0x7E5)); // LSS, not a node
    }
}
