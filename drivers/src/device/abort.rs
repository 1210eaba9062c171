//! The SDO abort codes (CiA 301 §7.2.4.3.17, Table 22) a strict device needs
//! beyond those in [`crate::canopen::sdo::AbortCode`], and which rule each serves.

use crate::canopen::sdo::AbortCode;

/// 0x06070012: data type does not match, length of service parameter too high.
pub const TOO_LONG: AbortCode = AbortCode(0x0607_0012);
/// 0x06070013: data type does not match, length of service parameter too low.
pub const TOO_SHORT: AbortCode = AbortCode(0x0607_0013);
/// 0x06040043: general parameter incompatibility (CiA 301 §7.5.2.12: two 0x1016
/// entries for the same producer node).
pub const INCOMPATIBLE: AbortCode = AbortCode(0x0604_0043);
/// 0x08000022: not possible in the present device state (a PDO set up out of the
/// CiA 301 §7.5.2.35/36 order: its mapping or transmission type written while the
/// PDO is valid, its entries while sub-index 0 is not zero, its COB-ID changed
/// while valid).
pub const DEVICE_STATE: AbortCode = AbortCode::DEVICE_STATE;
