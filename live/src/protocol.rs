//! The Foxglove WebSocket protocol, the part a watch-only server speaks: what it
//! sends (serverInfo, advertise, unadvertise, status, message data) and what it
//! accepts from a client (subscribe, unsubscribe). Sans-IO: bytes and JSON in,
//! values out; the server ([`crate::server`]) does the sockets.
//!
//! Spec: github.com/foxglove/ws-protocol `docs/spec.md`. The subprotocol is named
//! `foxglove.sdk.v1` by the current Foxglove SDK and `foxglove.websocket.v1` before
//! it; the messages are the same, so both are accepted (Foxglove and the
//! `@foxglove/ws-protocol` client of npm still offer the old name).

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

/// The subprotocol names accepted, the preferred first.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// The subprotocol to answer a client offering `offered` (the comma-separated
/// `Sec-WebSocket-Protocol` header): the preferred one it offers, or `None`.
pub fn choose_subprotocol(offered: &str) -> Option<&'static str> {
    let names: Vec<&str> = offered.split(',').map(str::trim).collect();
    SUBPROTOCOLS.iter().copied().find(|p| names.contains(p))
}

/// The binary opcode of a message-data frame, server to client.
pub const OP_MESSAGE_DATA: u8 = 0x01;

/// A channel as advertised.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Channel {
    /// Its id, unique for the server's lifetime.
    pub id: u32,
    /// Topic, e.g. `/control`.
    pub topic: String,
    /// Message encoding (`json`).
    pub encoding: String,
    /// Schema name (`foxglove.FrameTransforms`, or the record type's name).
    pub schema_name: String,
    /// The schema itself.
    pub schema: String,
    /// Schema encoding (`jsonschema`).
    pub schema_encoding: String,
}

/// `serverInfo`: who the server is and what it offers: nothing but channels to
/// watch (no capabilities: no client publishing, parameters or services).
pub fn server_info(name: &str, session_id: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": session_id,
    })
    .to_string()
}

/// `advertise` of `channels`.
pub fn advertise(channels: &[&Channel]) -> String {
    json!({ "op": "advertise", "channels": channels }).to_string()
}

/// `unadvertise` of channel `ids`.
pub fn unadvertise(ids: &[u32]) -> String {
    json!({ "op": "unadvertise", "channelIds": ids }).to_string()
}

/// Status levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Information.
    Info = 0,
    /// A warning.
    Warning = 1,
    /// An error.
    Error = 2,
}

/// `status`: a message for the client's user.
pub fn status(level: Level, message: &str) -> String {
    json!({ "op": "status", "level": level as u8, "message": message }).to_string()
}

/// A message-data frame: opcode, the client's subscription id and the log time
/// (ns), little-endian, then the payload.
pub fn message_data(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + payload.len());
    out.push(OP_MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&log_time_ns.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// One subscription a client asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Subscription {
    /// The client's id for it (message data carries it).
    pub id: u32,
    /// The channel.
    pub channel_id: u32,
}

/// What a client's message asks, as far as a watch-only server is concerned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClientMessage {
    /// Subscribe to channels.
    Subscribe(Vec<Subscription>),
    /// End subscriptions, by the client's ids.
    Unsubscribe(Vec<u32>),
    /// A request of the protocol this server does not offer (publishing,
    /// parameters, services, assets, the connection graph): the op's name.
    NotOffered(String),
    /// Not a message of the protocol: why.
    Malformed(String),
}

/// Operations of the protocol that need a capability this server never
/// advertises.
const NOT_OFFERED: [&str; 11] = [
    "advertise",
    "unadvertise",
    "getParameters",
    "setParameters",
    "subscribeParameterUpdates",
    "unsubscribeParameterUpdates",
    "subscribeConnectionGraph",
    "unsubscribeConnectionGraph",
    "fetchAsset",
    "playbackControl",
    "callService",
];

/// The longest text message a client may send, bytes: a subscribe to every
/// channel fits many times over.
pub const MAX_CLIENT_TEXT: usize = 64 * 1024;

/// Read one text message of a client.
pub fn parse_client_text(text: &str) -> ClientMessage {
    if text.len() > MAX_CLIENT_TEXT {
        return ClientMessage::Malformed(format!("a {} byte message (at most {MAX_CLIENT_TEXT})", text.len()));
    }
    let v: Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => return ClientMessage::Malformed(format!("not JSON: {e}")),
    };
    let Some(op) = v.get("op").and_then(Value::as_str) else {
        return ClientMessage::Malformed("no `op` string".into());
    };
    match op {
        "subscribe" => match v.get("subscriptions").cloned().map(serde_json::from_value::<Vec<Subscription>>) {
            Some(Ok(s)) => ClientMessage::Subscribe(s),
            Some(Err(e)) => ClientMessage::Malformed(format!("subscribe: {e}")),
            None => ClientMessage::Malformed("subscribe without `subscriptions`".into()),
        },
        "unsubscribe" => match v.get("subscriptionIds").cloned().map(serde_json::from_value::<Vec<u32>>) {
            Some(Ok(ids)) => ClientMessage::Unsubscribe(ids),
            Some(Err(e)) => ClientMessage::Malformed(format!("unsubscribe: {e}")),
            None => ClientMessage::Malformed("unsubscribe without `subscriptionIds`".into()),
        },
        op if NOT_OFFERED.contains(&op) => ClientMessage::NotOffered(op.into()),
        op => ClientMessage::Malformed(format!("unknown op `{}`", op.chars().take(40).collect::<String>())),
    }
}

/// Read one binary message of a client: the protocol's client binary messages
/// are publishing and service calls, neither offered here.
pub fn parse_client_binary(data: &[u8]) -> ClientMessage {
    match data.first() {
        Some(0x01) => ClientMessage::NotOffered("client message data (publishing)".into()),
        Some(0x02) => ClientMessage::NotOffered("service call request".into()),
        Some(op) => ClientMessage::Malformed(format!("binary message with opcode 0x{op:02X}")),
        None => ClientMessage::Malformed("an empty binary message".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_new_name_is_preferred_and_the_old_one_accepted() {
        assert_eq!(choose_subprotocol("foxglove.websocket.v1, foxglove.sdk.v1"), Some("foxglove.sdk.v1"));
        assert_eq!(choose_subprotocol("foxglove.websocket.v1"), Some("foxglove.websocket.v1"));
        assert_eq!(choose_subprotocol("foxglove.sdk.v1.1"), None, "v1.1 (schema tables) is not spoken");
        assert_eq!(choose_subprotocol("chat"), None);
    }

    #[test]
    fn a_message_data_frame_is_laid_out_as_the_spec() {
        let f = message_data(0x0403_0201, 0x0C0B_0A09_0807_0605, b"{}");
        assert_eq!(f, [1, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, b'{', b'}']);
    }

    #[test]
    fn server_messages_have_the_spec_fields() {
        let ch = Channel {
            id: 3,
            topic: "/tf".into(),
            encoding: "json".into(),
            schema_name: "foxglove.FrameTransforms".into(),
            schema: "{}".into(),
            schema_encoding: "jsonschema".into(),
        };
        let v: Value = serde_json::from_str(&advertise(&[&ch])).unwrap();
        assert_eq!(v["op"], "advertise");
        assert_eq!(v["channels"][0]["schemaName"], "foxglove.FrameTransforms");
        assert_eq!(v["channels"][0]["schemaEncoding"], "jsonschema");
        let info: Value = serde_json::from_str(&server_info("gw", "s")).unwrap();
        assert_eq!(info["capabilities"], json!([]), "watch only");
        let st: Value = serde_json::from_str(&status(Level::Error, "no")).unwrap();
        assert_eq!((st["op"].as_str(), st["level"].as_u64()), (Some("status"), Some(2)));
    }

    #[test]
    fn client_messages_are_read_or_refused() {
        assert_eq!(
            parse_client_text(r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":7}]}"#),
            ClientMessage::Subscribe(vec![Subscription { id: 0, channel_id: 7 }])
        );
        assert_eq!(
            parse_client_text(r#"{"op":"unsubscribe","subscriptionIds":[0, 4]}"#),
            ClientMessage::Unsubscribe(vec![0, 4])
        );
        assert!(matches!(parse_client_text(r#"{"op":"setParameters","parameters":[]}"#), ClientMessage::NotOffered(_)));
        assert!(matches!(parse_client_text(r#"{"op":"advertise","channels":[]}"#), ClientMessage::NotOffered(_)));
        for bad in ["garbage", "{}", r#"{"op":"dance"}"#, r#"{"op":"subscribe","subscriptions":[{"id":-1}]}"#] {
            assert!(matches!(parse_client_text(bad), ClientMessage::Malformed(_)), "{bad}");
        }
        assert!(matches!(parse_client_binary(&[1, 0, 0]), ClientMessage::NotOffered(_)));
        assert!(matches!(parse_client_binary(&[]), ClientMessage::Malformed(_)));
    }

    proptest! {
        #[test]
        fn no_client_text_or_bytes_panic(s in ".{0,200}", b in proptest::collection::vec(any::<u8>(), 0..64)) {
            let _ = parse_client_text(&s);
            let _ = parse_client_binary(&b);
        }
    }
}
