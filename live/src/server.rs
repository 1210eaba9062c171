//! The live server: a Foxglove WebSocket server on its own thread's tokio runtime,
//! fed by plain calls ([`Server::publish`]) from whatever thread has the data
//! (the gateway's logger thread, never its control thread).
//!
//! Every client has a bounded queue of message data: when it is full (the client
//! reads slower than the data comes), that client's newest message is dropped
//! and counted, and nobody else notices. Control messages (advertise, status)
//! have their own small queue; a client that lets even that fill is closed.
//! Watch only: no capability is offered, and a client that asks for one, or sends
//! anything that is not the protocol, is told why and closed. A cap on clients is
//! enforced at the handshake (HTTP 503).

use crate::protocol::{self, Channel, ClientMessage, Level};
use futures_util::{SinkExt, StreamExt};
use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::protocol::{CloseFrame, WebSocketConfig};
use tokio_tungstenite::tungstenite::Message;

/// How a server is set up.
#[derive(Debug, Clone)]
pub struct Config {
    /// Where to listen. A non-loopback address is the user's explicit choice,
    /// warned about at start.
    pub addr: SocketAddr,
    /// The server's name in `serverInfo`.
    pub name: String,
    /// Most clients connected at once; more are refused at the handshake.
    pub max_clients: usize,
    /// Messages queued per client before that client's newest are dropped.
    pub queue: usize,
    /// Prefix of the lines the server writes to stderr (`gateway`, `sim_drive`).
    pub log_prefix: String,
}

impl Config {
    /// Defaults for `addr`: 8 clients, 4096 messages each (4 s of 1 kHz data).
    pub fn new(addr: SocketAddr, name: &str, log_prefix: &str) -> Config {
        Config { addr, name: name.into(), max_clients: 8, queue: 4096, log_prefix: log_prefix.into() }
    }
}

/// The default address: loopback, Foxglove's usual port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// An address as a user writes it: `host:port` with a numeric host
/// (`localhost` read as 127.0.0.1), or a port alone, on loopback.
pub fn parse_addr(s: &str) -> Result<SocketAddr, String> {
    let s = s.trim();
    if let Ok(port) = s.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    s.replacen("localhost:", "127.0.0.1:", 1)
        .parse()
        .map_err(|_| format!("`{s}`: expected host:port with a numeric host (127.0.0.1:8765), or a port"))
}

/// What a channel is: the server gives it an id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSpec {
    /// Topic.
    pub topic: String,
    /// Message encoding.
    pub encoding: String,
    /// Schema name.
    pub schema_name: String,
    /// Schema.
    pub schema: String,
    /// Schema encoding.
    pub schema_encoding: String,
}

impl ChannelSpec {
    /// A JSON channel with a JSON schema.
    pub fn json(topic: &str, schema_name: &str, schema: String) -> ChannelSpec {
        ChannelSpec {
            topic: topic.into(),
            encoding: "json".into(),
            schema_name: schema_name.into(),
            schema,
            schema_encoding: "jsonschema".into(),
        }
    }
}

/// An advertised channel's id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ChannelId(pub u32);

/// One client, as it went.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientReport {
    /// Where it connected from.
    pub addr: SocketAddr,
    /// The subprotocol it got.
    pub subprotocol: &'static str,
    /// Seconds connected (so far, while it is).
    pub seconds: f64,
    /// Messages queued to it.
    pub sent: u64,
    /// Messages dropped for it because its queue was full.
    pub dropped: u64,
    /// Why it was closed by the server (None: it left, or is still here).
    pub closed_because: Option<String>,
}

/// The server's figures.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ServerStats {
    /// Clients accepted so far.
    pub accepted: u64,
    /// Connections refused (cap reached, no Foxglove subprotocol, bad handshake).
    pub refused: u64,
    /// Clients closed for what they sent.
    pub closed_for_messages: u64,
    /// Every client, connected ones first.
    pub clients: Vec<ClientReport>,
}

impl ServerStats {
    /// Messages dropped over all clients.
    pub fn dropped(&self) -> u64 {
        self.clients.iter().map(|c| c.dropped).sum()
    }
}

struct Client {
    addr: SocketAddr,
    subprotocol: &'static str,
    since: Instant,
    /// Subscription id → channel.
    subs: BTreeMap<u32, u32>,
    data: mpsc::Sender<Message>,
    control: mpsc::Sender<Message>,
    sent: u64,
    dropped: u64,
    closed_because: Option<String>,
}

impl Client {
    fn report(&self) -> ClientReport {
        ClientReport {
            addr: self.addr,
            subprotocol: self.subprotocol,
            seconds: self.since.elapsed().as_secs_f64(),
            sent: self.sent,
            dropped: self.dropped,
            closed_because: self.closed_because.clone(),
        }
    }
}

#[derive(Default)]
struct State {
    channels: BTreeMap<u32, Channel>,
    clients: BTreeMap<u64, Client>,
    gone: Vec<ClientReport>,
    next_client: u64,
    accepted: u64,
    refused: u64,
    closed_for_messages: u64,
}

/// Reports of clients gone kept for the stats; older ones are forgotten.
const GONE_KEPT: usize = 256;
/// Control messages queued per client before it is closed as stuck.
const CONTROL_QUEUE: usize = 256;
/// Time a client has for its handshake, and to answer a close.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

struct Inner {
    cfg: Config,
    state: Mutex<State>,
    next_channel: AtomicU32,
    session: String,
}

impl Inner {
    fn state(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock cannot leave the state torn in a way
        // that matters to a viewer: take it as it is.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn note(&self, what: std::fmt::Arguments<'_>) {
        eprintln!("{}: live: {what}", self.cfg.log_prefix);
    }
}

/// A running live server. Dropping it closes every client (going away) and
/// stops its thread.
pub struct Server {
    inner: Arc<Inner>,
    addr: SocketAddr,
    stop: watch::Sender<bool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Bind `cfg.addr` (an error names the address) and start serving.
    pub fn start(cfg: Config) -> Result<Server, String> {
        let listener =
            TcpListener::bind(cfg.addr).map_err(|e| format!("live view: cannot listen on {}: {e}", cfg.addr))?;
        let addr = listener.local_addr().map_err(|e| e.to_string())?;
        listener.set_nonblocking(true).map_err(|e| e.to_string())?;
        if !addr.ip().is_loopback() {
            eprintln!(
                "{}: live: warning: listening on {addr}, not loopback: anyone who reaches this address can watch \
                 the trial (watch only: nothing a client sends can command the arm)",
                cfg.log_prefix
            );
        }
        let session = format!(
            "{}",
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos())
        );
        let inner =
            Arc::new(Inner { cfg, state: Mutex::new(State::default()), next_channel: AtomicU32::new(1), session });
        let (stop, stop_rx) = watch::channel(false);
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| e.to_string())?;
        let i = inner.clone();
        let thread = std::thread::Builder::new()
            .name("live".into())
            .spawn(move || rt.block_on(serve(listener, i, stop_rx)))
            .map_err(|e| format!("cannot start the live server's thread: {e}"))?;
        Ok(Server { inner, addr, stop, thread: Some(thread) })
    }

    /// Where it listens (the port the system chose, for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Advertise a channel to every client, present and future.
    pub fn advertise(&self, spec: ChannelSpec) -> ChannelId {
        let id = self.inner.next_channel.fetch_add(1, Ordering::Relaxed);
        let ch = Channel {
            id,
            topic: spec.topic,
            encoding: spec.encoding,
            schema_name: spec.schema_name,
            schema: spec.schema,
            schema_encoding: spec.schema_encoding,
        };
        let text = protocol::advertise(&[&ch]);
        let mut st = self.inner.state();
        st.channels.insert(id, ch);
        for c in st.clients.values() {
            let _ = c.control.try_send(Message::text(text.clone()));
        }
        ChannelId(id)
    }

    /// Withdraw a channel: its subscriptions end.
    pub fn unadvertise(&self, id: ChannelId) {
        let text = protocol::unadvertise(&[id.0]);
        let mut st = self.inner.state();
        if st.channels.remove(&id.0).is_none() {
            return;
        }
        for c in st.clients.values_mut() {
            c.subs.retain(|_, ch| *ch != id.0);
            let _ = c.control.try_send(Message::text(text.clone()));
        }
    }

    /// Whether any client is subscribed to `id`: when none is, the caller need not
    /// encode the message.
    pub fn subscribed(&self, id: ChannelId) -> bool {
        self.inner.state().clients.values().any(|c| c.subs.values().any(|ch| *ch == id.0))
    }

    /// Send `payload` on channel `id`, stamped `log_time_ns`, to every client
    /// subscribed to it. Never waits: a full client queue drops the message for
    /// that client, counted.
    pub fn publish(&self, id: ChannelId, log_time_ns: u64, payload: &[u8]) {
        let mut st = self.inner.state();
        for c in st.clients.values_mut() {
            for (&sub, _) in c.subs.iter().filter(|(_, ch)| **ch == id.0) {
                let frame = protocol::message_data(sub, log_time_ns, payload);
                match c.data.try_send(Message::binary(frame)) {
                    Ok(()) => c.sent += 1,
                    Err(mpsc::error::TrySendError::Full(_)) => c.dropped += 1,
                    Err(mpsc::error::TrySendError::Closed(_)) => {}
                }
            }
        }
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        self.inner.state().clients.len()
    }

    /// The figures so far.
    pub fn stats(&self) -> ServerStats {
        let st = self.inner.state();
        let mut clients: Vec<ClientReport> = st.clients.values().map(Client::report).collect();
        clients.extend(st.gone.iter().cloned());
        ServerStats { accepted: st.accepted, refused: st.refused, closed_for_messages: st.closed_for_messages, clients }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

async fn serve(listener: TcpListener, inner: Arc<Inner>, mut stop: watch::Receiver<bool>) {
    let listener = match tokio::net::TcpListener::from_std(listener) {
        Ok(l) => l,
        Err(e) => {
            inner.note(format_args!("cannot serve: {e}"));
            return;
        }
    };
    let mut tasks = tokio::task::JoinSet::new();
    loop {
        tokio::select! {
            _ = stop.changed() => break,
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    let _ = stream.set_nodelay(true);
                    tasks.spawn(connection(stream, peer, inner.clone(), stop.clone()));
                }
                Err(e) => {
                    inner.note(format_args!("accept failed: {e}"));
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
        }
    }
    // Every client is told the server goes away; give them a moment to hear it.
    let _ = tokio::time::timeout(Duration::from_secs(2), async { while tasks.join_next().await.is_some() {} }).await;
}

/// One connection: handshake, then its writer and reader until either ends.
async fn connection(
    stream: tokio::net::TcpStream,
    peer: SocketAddr,
    inner: Arc<Inner>,
    mut stop: watch::Receiver<bool>,
) {
    let chosen: Arc<Mutex<Result<&'static str, String>>> = Arc::new(Mutex::new(Err("no handshake".into())));
    let c = chosen.clone();
    let i = inner.clone();
    let callback = move |req: &Request, mut resp: Response| -> Result<Response, ErrorResponse> {
        let refuse = |code: StatusCode, why: String| {
            *c.lock().unwrap_or_else(|e| e.into_inner()) = Err(why.clone());
            let mut r = ErrorResponse::new(Some(why));
            *r.status_mut() = code;
            r
        };
        if i.state().clients.len() >= i.cfg.max_clients {
            return Err(refuse(StatusCode::SERVICE_UNAVAILABLE, format!("at most {} viewers", i.cfg.max_clients)));
        }
        let offered = req.headers().get("sec-websocket-protocol").and_then(|v| v.to_str().ok()).unwrap_or("");
        let Some(p) = protocol::choose_subprotocol(offered) else {
            let why = format!("offer the subprotocol {} (offered: {offered:?})", protocol::SUBPROTOCOLS.join(" or "));
            return Err(refuse(StatusCode::BAD_REQUEST, why));
        };
        resp.headers_mut().insert("sec-websocket-protocol", HeaderValue::from_static(p));
        *c.lock().unwrap_or_else(|e| e.into_inner()) = Ok(p);
        Ok(resp)
    };
    // Client frames are small (subscriptions): a cap keeps a hostile one from
    // making the server buffer megabytes.
    let ws_cfg = WebSocketConfig::default()
        .max_message_size(Some(protocol::MAX_CLIENT_TEXT * 2))
        .max_frame_size(Some(protocol::MAX_CLIENT_TEXT * 2));
    let handshake = tokio_tungstenite::accept_hdr_async_with_config(stream, callback, Some(ws_cfg));
    let ws = match tokio::time::timeout(HANDSHAKE_TIMEOUT, handshake).await {
        Ok(Ok(ws)) => ws,
        Ok(Err(e)) => {
            let why = chosen.lock().unwrap_or_else(|e| e.into_inner()).clone().err().unwrap_or_default();
            inner.state().refused += 1;
            inner.note(format_args!("{peer}: refused: {}", if why.is_empty() { e.to_string() } else { why }));
            return;
        }
        Err(_) => {
            inner.state().refused += 1;
            inner.note(format_args!("{peer}: refused: no handshake within {HANDSHAKE_TIMEOUT:?}"));
            return;
        }
    };
    let subprotocol = chosen.lock().unwrap_or_else(|e| e.into_inner()).clone().unwrap_or(protocol::SUBPROTOCOLS[0]);
    let (data_tx, mut data_rx) = mpsc::channel::<Message>(inner.cfg.queue.max(1));
    let (control_tx, mut control_rx) = mpsc::channel::<Message>(CONTROL_QUEUE);
    let id = {
        let mut st = inner.state();
        let id = st.next_client;
        st.next_client += 1;
        st.accepted += 1;
        let _ = control_tx.try_send(Message::text(protocol::server_info(&inner.cfg.name, &inner.session)));
        let channels: Vec<&Channel> = st.channels.values().collect();
        if !channels.is_empty() {
            let _ = control_tx.try_send(Message::text(protocol::advertise(&channels)));
        }
        st.clients.insert(
            id,
            Client {
                addr: peer,
                subprotocol,
                since: Instant::now(),
                subs: BTreeMap::new(),
                data: data_tx,
                control: control_tx.clone(),
                sent: 0,
                dropped: 0,
                closed_because: None,
            },
        );
        id
    };
    inner.note(format_args!("{peer}: connected ({subprotocol})"));
    let (mut sink, mut source) = ws.split();

    // The writer: control messages first, then data; a Close ends it.
    let writer = async {
        loop {
            let msg = tokio::select! {
                biased;
                m = control_rx.recv() => m,
                m = data_rx.recv() => m,
            };
            let Some(msg) = msg else { break };
            let closing = matches!(msg, Message::Close(_));
            let sent = sink.send(msg).await;
            if closing {
                // After the client's own close the library has queued its answer
                // and refuses to send another (SendAfterClosing): a flush writes it.
                let _ = sink.flush().await;
                break;
            }
            if sent.is_err() {
                break;
            }
        }
    };

    // The reader: subscriptions, and the end of clients that send anything else.
    let reader = async {
        let close =
            |code: CloseCode, why: &str| Message::Close(Some(CloseFrame { code, reason: why.to_string().into() }));
        loop {
            let msg = tokio::select! {
                m = source.next() => m,
                _ = stop.changed() => {
                    let _ = control_tx.send(close(CloseCode::Away, "the trial's server is stopping")).await;
                    break;
                }
            };
            let parsed = match msg {
                None | Some(Err(_)) => break,
                Some(Ok(Message::Close(_))) => {
                    // Answered by the writer (the library's queued close reply).
                    let _ = control_tx.try_send(Message::Close(None));
                    break;
                }
                Some(Ok(Message::Text(t))) => protocol::parse_client_text(t.as_str()),
                Some(Ok(Message::Binary(b))) => protocol::parse_client_binary(&b),
                Some(Ok(_)) => continue, // ping, pong: the library answers pings itself
            };
            let refusal = match parsed {
                ClientMessage::Subscribe(subs) => {
                    for text in subscribe(&inner, id, &subs) {
                        let _ = control_tx.try_send(Message::text(text));
                    }
                    continue;
                }
                ClientMessage::Unsubscribe(ids) => {
                    let mut st = inner.state();
                    if let Some(c) = st.clients.get_mut(&id) {
                        let unknown: Vec<u32> = ids.iter().copied().filter(|s| c.subs.remove(s).is_none()).collect();
                        if !unknown.is_empty() {
                            let text = protocol::status(Level::Warning, &format!("no subscriptions {unknown:?}"));
                            let _ = control_tx.try_send(Message::text(text));
                        }
                    }
                    continue;
                }
                ClientMessage::NotOffered(op) => {
                    (CloseCode::Policy, format!("{op}: not offered; this server is watch only"))
                }
                ClientMessage::Malformed(why) => {
                    (CloseCode::Unsupported, format!("not a Foxglove protocol message: {why}"))
                }
            };
            let (code, why) = refusal;
            inner.note(format_args!("{peer}: closed: {why}"));
            {
                let mut st = inner.state();
                st.closed_for_messages += 1;
                if let Some(c) = st.clients.get_mut(&id) {
                    c.closed_because = Some(why.clone());
                }
            }
            let _ = control_tx.try_send(Message::text(protocol::status(Level::Error, &why)));
            let reason: String = why.chars().take(100).collect();
            let _ = control_tx.try_send(close(code, &reason));
            // Wait (a bounded time) for the client's side of the close.
            let _ = tokio::time::timeout(HANDSHAKE_TIMEOUT, async {
                while let Some(Ok(m)) = source.next().await {
                    if m.is_close() {
                        break;
                    }
                }
            })
            .await;
            break;
        }
    };

    // The reader ends first (the client left, misbehaved, or the server stops):
    // the writer then gets a bounded time to send what it was handed last (the
    // close frame); a writer that ends first (the socket failed) ends the reader.
    tokio::pin!(writer);
    tokio::select! {
        _ = &mut writer => {}
        _ = reader => {
            let _ = tokio::time::timeout(Duration::from_secs(1), writer).await;
        }
    }
    let mut st = inner.state();
    if let Some(c) = st.clients.remove(&id) {
        inner.note(format_args!(
            "{peer}: gone after {:.1} s ({} messages sent, {} dropped at its queue)",
            c.since.elapsed().as_secs_f64(),
            c.sent,
            c.dropped
        ));
        st.gone.push(c.report());
        if st.gone.len() > GONE_KEPT {
            st.gone.remove(0);
        }
    }
}

/// Take a client's subscriptions; what could not be taken is answered with an
/// error status each (the client stays: a stale channel id is a viewer's
/// ordinary mistake, not an attack).
fn subscribe(inner: &Inner, client: u64, subs: &[protocol::Subscription]) -> Vec<String> {
    let mut st = inner.state();
    let State { channels, clients, .. } = &mut *st;
    let Some(c) = clients.get_mut(&client) else { return vec![] };
    let mut answers = Vec::new();
    for s in subs {
        if !channels.contains_key(&s.channel_id) {
            answers.push(protocol::status(Level::Error, &format!("channel {} is not advertised", s.channel_id)));
        } else if c.subs.contains_key(&s.id) {
            answers.push(protocol::status(Level::Error, &format!("subscription id {} is already in use", s.id)));
        } else if c.subs.values().any(|ch| *ch == s.channel_id) {
            answers.push(protocol::status(Level::Error, &format!("channel {} is already subscribed", s.channel_id)));
        } else {
            c.subs.insert(s.id, s.channel_id);
        }
    }
    answers
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_default_to_loopback() {
        assert_eq!(parse_addr("9000").unwrap(), "127.0.0.1:9000".parse().unwrap());
        assert_eq!(parse_addr("localhost:8765").unwrap(), "127.0.0.1:8765".parse().unwrap());
        assert_eq!(parse_addr(" 0.0.0.0:8765").unwrap(), "0.0.0.0:8765".parse().unwrap());
        assert!(parse_addr("example:80").is_err());
    }
}
