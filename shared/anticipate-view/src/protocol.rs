//! The Foxglove WebSocket protocol (`foxglove.websocket.v1`), the part a
//! live viewer needs: `serverInfo` and `advertise` on connect, `subscribe`
//! and `unsubscribe` from the client, and binary message frames (opcode 1,
//! subscription id u32 LE, log time u64 LE ns, payload). HTTP and the
//! WebSocket itself are axum's (on tokio-tungstenite).

use super::access::{Access, forbidden};
use axum::extract::State;
use axum::extract::ws::{
    Message, WebSocket, WebSocketUpgrade, rejection::WebSocketUpgradeRejection,
};
use axum::response::{Html, IntoResponse, Response};
use serde_json::json;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use tokio::sync::mpsc;

/// The WebSocket subprotocol Foxglove and Lichtblick ask for.
pub(super) const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// One advertised channel.
#[derive(Debug, Clone)]
pub(super) struct Channel {
    pub(super) id: u32,
    pub(super) topic: String,
    /// `json` (a topic's samples, a frame's header) or `protobuf` (a frame's picture).
    pub(super) encoding: &'static str,
    pub(super) schema_name: String,
    /// The schema as text (a protobuf FileDescriptorSet in base64).
    pub(super) schema: String,
    /// `jsonschema` or `protobuf`.
    pub(super) schema_encoding: &'static str,
}

/// Bytes queued for one client at most (a frame is 0.3 to 6 MB): past it
/// the client loses what does not fit, counted as a dropped message.
pub(super) const CLIENT_QUEUE_BYTES: usize = 64 << 20;

struct Client {
    id: u64,
    /// channel id -> the client's subscription id.
    subs: HashMap<u32, u32>,
    tx: mpsc::Sender<Vec<u8>>,
    /// Bytes in `tx` not yet sent (at most `CLIENT_QUEUE_BYTES`).
    queued: Arc<AtomicUsize>,
}

/// The channels, the connected clients and their subscriptions.
pub(super) struct Hub {
    channels: Vec<Channel>,
    metadata: Vec<(String, String)>,
    backlog: usize,
    clients: Mutex<Vec<Client>>,
    served: AtomicU64,
    dropped: AtomicU64,
}

impl Hub {
    pub(super) fn new(
        channels: Vec<Channel>,
        metadata: Vec<(String, String)>,
        backlog: usize,
    ) -> Self {
        Self {
            channels,
            metadata,
            backlog: backlog.max(1),
            clients: Mutex::default(),
            served: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    /// Whether any client is subscribed to `channel`.
    pub(super) fn subscribed(&self, channel: u32) -> bool {
        self.clients
            .lock()
            .is_ok_and(|cs| cs.iter().any(|c| c.subs.contains_key(&channel)))
    }

    /// Sends `payload` of `channel` to every client subscribed to it; a
    /// client whose queue is full (in messages, or in bytes: at most
    /// `CLIENT_QUEUE_BYTES`) loses this message (counted). Never blocks.
    pub(super) fn publish(&self, channel: u32, log_time: u64, payload: &[u8]) {
        let Ok(clients) = self.clients.lock() else {
            return;
        };
        for c in clients.iter() {
            let Some(&sub) = c.subs.get(&channel) else {
                continue;
            };
            let len = 13 + payload.len();
            if c.queued.load(Ordering::Relaxed) + len > CLIENT_QUEUE_BYTES {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let mut frame = Vec::with_capacity(len);
            frame.push(1);
            frame.extend_from_slice(&sub.to_le_bytes());
            frame.extend_from_slice(&log_time.to_le_bytes());
            frame.extend_from_slice(payload);
            // Counted before it is queued: the client's task takes it off
            // once sent, which may come before `try_send` returns.
            c.queued.fetch_add(len, Ordering::Relaxed);
            if c.tx.try_send(frame).is_err() {
                c.queued.fetch_sub(len, Ordering::Relaxed);
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// (clients served, messages dropped for clients that did not keep up).
    pub(super) fn totals(&self) -> (u64, u64) {
        (
            self.served.load(Ordering::Relaxed),
            self.dropped.load(Ordering::Relaxed),
        )
    }

    fn server_info(&self) -> String {
        let metadata: serde_json::Map<String, serde_json::Value> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), json!(v)))
            .collect();
        json!({
            "op": "serverInfo",
            "name": "anticipate view",
            "capabilities": [],
            "supportedEncodings": [],
            "metadata": metadata,
            "sessionId": format!("{}", std::process::id()),
        })
        .to_string()
    }

    fn advertise(&self) -> String {
        let channels: Vec<_> = self
            .channels
            .iter()
            .map(|c| {
                json!({
                    "id": c.id,
                    "topic": c.topic,
                    "encoding": c.encoding,
                    "schemaName": c.schema_name,
                    "schema": c.schema,
                    "schemaEncoding": c.schema_encoding,
                })
            })
            .collect();
        json!({ "op": "advertise", "channels": channels }).to_string()
    }

    /// A client's `subscribe` or `unsubscribe`; other ops are ignored.
    fn client_op(&self, id: u64, text: &str) {
        let Ok(msg) = serde_json::from_str::<serde_json::Value>(text) else {
            return;
        };
        let Ok(mut clients) = self.clients.lock() else {
            return;
        };
        let Some(c) = clients.iter_mut().find(|c| c.id == id) else {
            return;
        };
        match msg["op"].as_str() {
            Some("subscribe") => {
                for s in msg["subscriptions"].as_array().into_iter().flatten() {
                    // Only the channels advertised: a client cannot grow the map.
                    if let (Some(sub), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64())
                        && let (Ok(sub), Ok(ch)) = (u32::try_from(sub), u32::try_from(ch))
                        && self.channels.iter().any(|k| k.id == ch)
                    {
                        c.subs.insert(ch, sub);
                    }
                }
            }
            Some("unsubscribe") => {
                let gone: Vec<u64> = msg["subscriptionIds"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(serde_json::Value::as_u64)
                    .collect();
                c.subs.retain(|_, sub| !gone.contains(&u64::from(*sub)));
            }
            _ => {}
        }
    }
}

/// What a client's text messages do to a hub of three channels, one
/// message a line of `data`: the fuzz target `view_client` (fuzz/). A
/// client may subscribe to advertised channels only, so its map never
/// holds more than there are channels, whatever it sends.
pub(super) fn client_messages(data: &[u8]) {
    let channel = |id| Channel {
        id,
        topic: format!("t/{id}"),
        encoding: "json",
        schema_name: String::new(),
        schema: String::new(),
        schema_encoding: "jsonschema",
    };
    let hub = Hub::new(vec![channel(1), channel(2), channel(7)], Vec::new(), 4);
    let (tx, _rx) = mpsc::channel(4);
    if let Ok(mut cs) = hub.clients.lock() {
        cs.push(Client {
            id: 0,
            subs: HashMap::new(),
            tx,
            queued: Arc::default(),
        });
    }
    for line in data.split(|b| *b == b'\n') {
        hub.client_op(0, &String::from_utf8_lossy(line));
        hub.publish(1, 0, line);
    }
    let subs = hub
        .clients
        .lock()
        .map(|cs| cs.iter().map(|c| c.subs.len()).sum::<usize>())
        .unwrap_or(0);
    assert!(subs <= hub.channels.len(), "{subs} subscriptions");
}

/// `/hold?s=S`: answers after S seconds (at most 60), so that a page that
/// asks for it (`/?wait=S`) holds its load event that long.
async fn hold(uri: axum::http::Uri) -> axum::http::StatusCode {
    let s = uri
        .query()
        .and_then(|q| q.split('&').find_map(|kv| kv.strip_prefix("s=")))
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|v| v.is_finite())
        .unwrap_or(0.0)
        .clamp(0.0, 60.0);
    tokio::time::sleep(std::time::Duration::from_secs_f64(s)).await;
    axum::http::StatusCode::NO_CONTENT
}

#[derive(Clone)]
struct App {
    hub: Arc<Hub>,
    page: &'static str,
    access: Arc<Access>,
}

/// Every request passes `Access` first (access.rs): refused, it gets 403.
async fn guard(
    State(app): State<App>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    match app.access.check(req.headers(), req.uri().query()) {
        Ok(()) => next.run(req).await,
        Err(why) => forbidden(why).into_response(),
    }
}

async fn root(
    State(app): State<App>,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Response {
    match ws {
        Ok(ws) => ws
            .protocols([SUBPROTOCOL])
            .on_upgrade(move |socket| client(socket, app.hub))
            .into_response(),
        Err(_) => Html(app.page).into_response(),
    }
}

async fn client(mut socket: WebSocket, hub: Arc<Hub>) {
    let (tx, mut rx) = mpsc::channel::<Vec<u8>>(hub.backlog);
    let id = hub.served.fetch_add(1, Ordering::Relaxed);
    let queued = Arc::new(AtomicUsize::new(0));
    if let Ok(mut clients) = hub.clients.lock() {
        clients.push(Client {
            id,
            subs: HashMap::new(),
            tx,
            queued: Arc::clone(&queued),
        });
    }
    let hello = [hub.server_info(), hub.advertise()];
    let mut ok = true;
    for h in hello {
        ok &= socket.send(Message::Text(h.into())).await.is_ok();
    }
    while ok {
        tokio::select! {
            msg = socket.recv() => match msg {
                Some(Ok(Message::Text(t))) => hub.client_op(id, t.as_str()),
                Some(Ok(Message::Close(_)) | Err(_)) | None => break,
                Some(Ok(_)) => {}
            },
            frame = rx.recv() => match frame {
                Some(f) => {
                    let len = f.len();
                    ok = socket.send(Message::Binary(f.into())).await.is_ok();
                    queued.fetch_sub(len, Ordering::Relaxed);
                }
                None => break,
            },
        }
    }
    if let Ok(mut clients) = hub.clients.lock() {
        clients.retain(|c| c.id != id);
    }
}

/// The running server: its thread, and how to stop it.
pub(super) struct Server {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Stops serving and waits for the server's thread.
    pub(super) fn stop(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Serves `page` at `/` and the protocol on the same port, on a thread of
/// its own (a one-thread tokio runtime), to the requests `access` lets in.
pub(super) fn serve(
    listener: std::net::TcpListener,
    hub: Arc<Hub>,
    page: &'static str,
    access: Arc<Access>,
) -> std::io::Result<Server> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let listener = {
        let _guard = rt.enter();
        tokio::net::TcpListener::from_std(listener)?
    };
    let app = App { hub, page, access };
    let app = axum::Router::new()
        .route("/", axum::routing::get(root))
        .route("/hold", axum::routing::get(hold))
        .layer(axum::middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("view-server".into())
        .spawn(move || {
            // Not a graceful shutdown: open WebSockets would hold it forever.
            rt.block_on(async move {
                tokio::select! {
                    _ = axum::serve(listener, app) => {}
                    _ = stopped => {}
                }
            });
        })?;
    Ok(Server {
        stop: Some(stop),
        thread: Some(thread),
    })
}
