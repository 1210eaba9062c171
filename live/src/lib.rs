//! Watching a running trial: a watch-only Foxglove WebSocket server ([`server`],
//! over the sans-IO [`protocol`]) and the two-link arm in Foxglove's own schemas
//! ([`foxglove`], [`arm_view`]), shared by the gateway and the emulator.

pub mod arm_view;
pub mod foxglove;
pub mod protocol;
#[cfg(feature = "server")]
pub mod server;

#[cfg(feature = "server")]
pub use server::{parse_addr, ChannelId, ChannelSpec, ClientReport, Config, Server, ServerStats, DEFAULT_ADDR};
