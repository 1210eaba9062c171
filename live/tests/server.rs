//! The live server over real sockets on loopback, with a tungstenite client:
//! handshake and subprotocols, subscribe and message data as the spec lays them
//! out, the client cap, misbehaving clients closed, and a stalled client's
//! drops counted while the others get everything.

use futures_util::{SinkExt, StreamExt};
use live::{ChannelSpec, Config, Server};
use serde_json::Value;
use std::time::Duration;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

fn server(max_clients: usize, queue: usize) -> Server {
    let mut cfg = Config::new("127.0.0.1:0".parse().unwrap(), "test", "live-test");
    cfg.max_clients = max_clients;
    cfg.queue = queue;
    Server::start(cfg).unwrap()
}

async fn connect(s: &Server, subprotocol: &str) -> Result<Ws, String> {
    let mut req = format!("ws://{}", s.local_addr()).into_client_request().unwrap();
    req.headers_mut().insert("sec-websocket-protocol", subprotocol.parse().unwrap());
    tokio_tungstenite::connect_async(req).await.map(|(ws, _)| ws).map_err(|e| e.to_string())
}

/// The next text message, as JSON (skipping nothing: the order is the server's).
async fn next_json(ws: &mut Ws) -> Value {
    loop {
        match tokio::time::timeout(Duration::from_secs(5), ws.next()).await.expect("a message within 5 s") {
            Some(Ok(Message::Text(t))) => return serde_json::from_str(t.as_str()).unwrap(),
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            other => panic!("expected a text message, got {other:?}"),
        }
    }
}

async fn next_binary(ws: &mut Ws) -> Vec<u8> {
    match tokio::time::timeout(Duration::from_secs(5), ws.next()).await.expect("a message within 5 s") {
        Some(Ok(Message::Binary(b))) => b.to_vec(),
        other => panic!("expected message data, got {other:?}"),
    }
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

#[test]
fn a_client_subscribes_and_gets_the_spec_frames() {
    let s = server(4, 64);
    let ch = s.advertise(ChannelSpec::json("/control", "ControlRecord", r#"{"type":"object"}"#.into()));
    rt().block_on(async {
        for name in ["foxglove.sdk.v1", "foxglove.websocket.v1"] {
            let mut ws = connect(&s, name).await.unwrap();
            let info = next_json(&mut ws).await;
            assert_eq!(info["op"], "serverInfo");
            assert_eq!(info["capabilities"], serde_json::json!([]));
            let adv = next_json(&mut ws).await;
            assert_eq!(adv["op"], "advertise");
            let chan = &adv["channels"][0];
            assert_eq!((chan["topic"].as_str(), chan["id"].as_u64()), (Some("/control"), Some(ch.0 as u64)));
            let sub = serde_json::json!({"op":"subscribe","subscriptions":[{"id":42,"channelId":ch.0}]});
            ws.send(Message::text(sub.to_string())).await.unwrap();
            // The subscription is taken by the server's task: wait until it is.
            for _ in 0..500 {
                if s.subscribed(ch) {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
            s.publish(ch, 1_234_567_890_123, br#"{"cycle":7}"#);
            let f = next_binary(&mut ws).await;
            assert_eq!(f[0], 0x01);
            assert_eq!(u32::from_le_bytes(f[1..5].try_into().unwrap()), 42);
            assert_eq!(u64::from_le_bytes(f[5..13].try_into().unwrap()), 1_234_567_890_123);
            assert_eq!(&f[13..], br#"{"cycle":7}"#);
            ws.close(None).await.unwrap();
        }
    });
}

#[test]
fn clients_without_the_subprotocol_or_past_the_cap_are_refused() {
    let s = server(1, 64);
    rt().block_on(async {
        let e = connect(&s, "chat").await.unwrap_err();
        assert!(e.contains("400"), "{e}");
        let _first = connect(&s, "foxglove.sdk.v1").await.unwrap();
        // The server files a client once its side of the handshake is done, which
        // may be after the client's: wait for it, so the cap is what is tested.
        for _ in 0..500 {
            if s.client_count() == 1 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        let e = connect(&s, "foxglove.sdk.v1").await.unwrap_err();
        assert!(e.contains("503"), "{e}");
        // Counted by the server's task after it answered: wait for the count.
        for _ in 0..500 {
            if s.stats().refused >= 2 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    });
    assert_eq!(s.stats().refused, 2);
}

#[test]
fn a_misbehaving_client_is_told_and_closed_and_others_go_on() {
    let s = server(4, 64);
    let ch = s.advertise(ChannelSpec::json("/x", "X", "{}".into()));
    rt().block_on(async {
        // A subscribe to an unknown channel: an error status, and the client stays.
        let mut ws = connect(&s, "foxglove.sdk.v1").await.unwrap();
        let _ = (next_json(&mut ws).await, next_json(&mut ws).await);
        let sub = serde_json::json!({"op":"subscribe","subscriptions":[{"id":1,"channelId":99999}]});
        ws.send(Message::text(sub.to_string())).await.unwrap();
        let st = next_json(&mut ws).await;
        assert_eq!((st["op"].as_str(), st["level"].as_u64()), (Some("status"), Some(2)), "{st}");

        for (bad, code) in [(Message::text("garbage"), 1003u16), (Message::binary(vec![1u8, 0, 0, 0, 0]), 1008)] {
            let mut bad_ws = connect(&s, "foxglove.sdk.v1").await.unwrap();
            let _ = (next_json(&mut bad_ws).await, next_json(&mut bad_ws).await);
            bad_ws.send(bad).await.unwrap();
            let st = next_json(&mut bad_ws).await;
            assert_eq!(st["level"], 2, "{st}");
            match tokio::time::timeout(Duration::from_secs(5), bad_ws.next()).await.unwrap() {
                Some(Ok(Message::Close(Some(f)))) => assert_eq!(u16::from(f.code), code),
                other => panic!("expected a close, got {other:?}"),
            }
        }

        // The first client still subscribes and receives.
        let sub = serde_json::json!({"op":"subscribe","subscriptions":[{"id":2,"channelId":ch.0}]});
        ws.send(Message::text(sub.to_string())).await.unwrap();
        for _ in 0..500 {
            if s.subscribed(ch) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        s.publish(ch, 5, b"{}");
        assert_eq!(&next_binary(&mut ws).await[13..], b"{}");
    });
    assert_eq!(s.stats().closed_for_messages, 2);
}

/// A client that stops reading fills its own queue and loses messages, counted;
/// a reading one gets every message; publishing never waits.
#[test]
fn a_stalled_client_drops_for_itself_only() {
    let s = server(4, 16);
    let ch = s.advertise(ChannelSpec::json("/big", "Big", "{}".into()));
    let payload = vec![b'x'; 64 * 1024];
    let n = 600u64; // ~38 MB: more than the socket buffers of a client that never reads
    rt().block_on(async {
        let subscribe = |id: u32| serde_json::json!({"op":"subscribe","subscriptions":[{"id":id,"channelId":ch.0}]});
        let mut stalled = connect(&s, "foxglove.sdk.v1").await.unwrap();
        let _ = (next_json(&mut stalled).await, next_json(&mut stalled).await);
        stalled.send(Message::text(subscribe(1).to_string())).await.unwrap();
        let mut reader = connect(&s, "foxglove.sdk.v1").await.unwrap();
        let _ = (next_json(&mut reader).await, next_json(&mut reader).await);
        reader.send(Message::text(subscribe(2).to_string())).await.unwrap();
        while s.stats().clients.iter().filter(|_| true).count() < 2 || !s.subscribed(ch) {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        let mut got = 0u64;
        for k in 0..n {
            s.publish(ch, k, &payload);
            // The reader keeps up: it takes each message before the next.
            let f = next_binary(&mut reader).await;
            assert_eq!(u64::from_le_bytes(f[5..13].try_into().unwrap()), k);
            got += 1;
        }
        assert_eq!(got, n);
        drop(stalled);
    });
    let st = s.stats();
    let stalled = st.clients.iter().find(|c| c.dropped > 0).expect("the stalled client dropped messages");
    assert_eq!(stalled.sent + stalled.dropped, n, "every message queued or counted as dropped");
    let reader = st.clients.iter().find(|c| c.dropped == 0).expect("the reading client dropped none");
    assert_eq!(reader.sent, n);
}
