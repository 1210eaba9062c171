//! CANopen as data: a small `Copy` frame, CiA 301 objects and CiA 402, as sans-IO
//! state machines for both roles, and the bus transports (SocketCAN, in-memory).
//!
//! Protocol code here takes frames and time in and gives frames and events out;
//! only `bus` touches sockets. `rig` is the harness that runs a drive set
//! against devices, for tests and benches.

pub mod alloc_count;
pub mod bus;
pub mod canopen;
pub mod cia402;
pub mod device;
pub mod drive;
pub mod eds;
pub mod frame;
pub mod frame_bits;
pub mod master;
pub mod mit;
pub mod odrive;
pub mod probe;
pub mod profile;
pub mod rig;
pub mod time;
pub mod units;

pub use frame::{CanId, Frame, FrameError};
