//! `anticipate view`: a live view of a running pipeline. One port speaks
//! the Foxglove WebSocket protocol (`foxglove.websocket.v1`: Foxglove and
//! Lichtblick connect to `ws://HOST:PORT`) and serves, at `/`, a page of our
//! own that speaks it too (`page.html`, shipped inside the binary).
//!
//! Every topic is a channel with `encoding: json` and `schemaEncoding:
//! jsonschema`: the JSON and the schemas `record` writes; the camera's
//! frames, thinned to `--frame-hz`, are Foxglove's `foxglove.RawImage`
//! (protobuf) with their header beside them, as in a recording (frames.rs).
//! The run's facts go in `serverInfo.metadata`. A reader thread takes the samples from iceoryx2
//! (lossy, as every tool: it never slows the pipeline) and hands each
//! client's subscribed ones to that client's bounded queue; a client that
//! stops reading loses its own oldest messages only, counted.

mod access;
mod frames;
mod protocol;

use access::Access;
use anticipate_contract::failure::{Failure, fail1};
use anticipate_contract::samples::FLAG_LAST_TICK;
use anticipate_contract::topics::{self, DEFAULT_NAMESPACE, Namespace};
use anticipate_ipc::ipc::{self, Exit, Flow, Inbox, Ipc, Wire};
use anticipate_ipc::tool::{self as tools, Stamps};
use anyhow::anyhow;
use protocol::{Channel, Hub};
use std::sync::Arc;
use std::time::Duration;

/// `anticipate view`.
#[derive(Debug, clap::Args)]
pub struct ViewArgs {
    /// Namespace of the pipeline to view.
    #[arg(long, value_name = "NS", default_value = DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// A pipeline on another host.
    #[command(flatten)]
    pub remote: anticipate_bridge::ConnectArgs,
    /// Port of the WebSocket server and the page.
    #[arg(long, value_name = "PORT", default_value_t = 8765)]
    pub port: u16,
    /// Address to listen on (0.0.0.0 for the LAN: then every request needs
    /// the token the view prints; the view is not encrypted).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1")]
    pub host: String,
    /// A web origin whose pages may read the view besides its own page,
    /// e.g. https://app.foxglove.dev (repeatable). Desktop clients send
    /// none and need none.
    #[arg(long, value_name = "URL")]
    pub allow_origin: Vec<String>,
    /// A host name (besides localhost and this machine's name) under which
    /// browsers may reach the view, e.g. robot.lab (repeatable).
    #[arg(long, value_name = "NAME")]
    pub allow_host: Vec<String>,
    /// Off loopback, serve without the token: anyone who can reach the
    /// port reads the run.
    #[arg(long)]
    pub insecure: bool,
    /// Seconds to wait for the pipeline to appear.
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    pub wait_s: f64,
    /// Messages queued per client before its oldest are dropped.
    #[arg(long, value_name = "N", default_value_t = 2048)]
    pub backlog: usize,
    /// The camera's frames a second at most, of the run's rate (a browser
    /// draws 10 VGA frames a second with ease; 0.3 MB each on the socket).
    #[arg(long, value_name = "HZ", default_value_t = 10.0)]
    pub frame_hz: f64,
}

/// What a client's text messages (one a line of `data`) do to the view's
/// hub: the fuzz target `view_client` (fuzz/) and its regression tests.
/// Panics only on a broken invariant.
pub fn fuzz_client_messages(data: &[u8]) {
    protocol::client_messages(data);
}

/// The page, as served at `/`.
const PAGE: &str = include_str!("page.html");

/// One topic's reader.
trait Feed {
    fn wakeable(&self) -> &dyn ipc::Wakeable;
    /// Forwards every waiting sample; returns whether the run's last tick came.
    fn forward(&self, hub: &Hub, stamps: &Stamps) -> Result<bool, ipc::TransferError>;
}

struct TopicFeed<T: Wire> {
    inbox: Inbox<T>,
    channel: u32,
}

impl<T: Wire> Feed for TopicFeed<T> {
    fn wakeable(&self) -> &dyn ipc::Wakeable {
        &self.inbox
    }
    fn forward(&self, hub: &Hub, stamps: &Stamps) -> Result<bool, ipc::TransferError> {
        let mut last = false;
        let mut buf = Vec::with_capacity(512);
        self.inbox.take_all(|s: T| {
            let h = *s.header();
            last |= h.flags & FLAG_LAST_TICK != 0;
            buf.clear();
            if serde_json::to_writer(&mut buf, &s).is_ok() {
                hub.publish(
                    self.channel,
                    stamps.log_time(&h, anticipate_contract::clock::now_ns()),
                    &buf,
                );
            }
        })?;
        Ok(last)
    }
}

fn feed<T: Wire>(ipc: &Ipc, id: u32) -> Result<(Box<dyn Feed>, Channel), Failure> {
    let inbox = ipc
        .subscribe::<T>("view", false, false)
        .map_err(|e| tools::not_running(e, ipc.namespace()))?;
    inbox.connect().map_err(fail1)?;
    let channel = Channel {
        id,
        topic: ipc.namespace().service(T::NAME),
        encoding: "json",
        schema_name: inbox.type_name(),
        schema: String::from_utf8(tools::schema_of::<T>()).unwrap_or_default(),
        schema_encoding: "jsonschema",
    };
    Ok((Box::new(TopicFeed { inbox, channel: id }), channel))
}

/// `anticipate view`.
pub fn run(args: &ViewArgs) -> Result<(), Failure> {
    let hz = args.frame_hz;
    if !(hz > 0.0 && hz <= 1000.0) {
        return Err(Failure::usage(anyhow!(
            "--frame-hz must be above 0 and at most 1000, not {hz}"
        )));
    }
    let addr = format!("{}:{}", args.host, args.port);
    let listener = std::net::TcpListener::bind(&addr)
        .map_err(|e| fail1(anyhow!("cannot listen on {addr}: {e}")))?;
    listener.set_nonblocking(true).map_err(fail1)?;
    let bound = listener.local_addr().map_err(fail1)?;
    let token = match args.insecure {
        true => None,
        false => Some(access::new_token().map_err(fail1)?),
    };
    let access = Arc::new(Access::new(
        bound,
        &args.allow_origin,
        &args.allow_host,
        token,
    ));
    let _mirror = anticipate_bridge::Mirror::open(&args.remote, &args.namespace, &[])?;
    let until = tools::deadline(args.wait_s)?;
    let (ipc, info) = tools::attach_run(&args.namespace, "view", until)?;
    let mut feeds = Vec::new();
    let mut channels = Vec::new();
    // The run's topics (its facts say whether it has the camera's), each
    // with the channel id of its place in the registry.
    let pipeline = anticipate_contract::graph::Pipeline::of_facts(info.as_ref());
    let in_run: Vec<&str> = pipeline.topics().collect();
    for (i, name) in topics::ALL.iter().enumerate() {
        if !in_run.contains(name) {
            continue;
        }
        let (f, c) = anticipate_contract::with_topic!(*name, T => feed::<T>(&ipc, i as u32 + 1))?;
        feeds.push(f);
        channels.push(c);
    }
    if pipeline.camera {
        // After the registry's ids; one frame every `rate / frame_hz` ticks.
        let rate = info.as_ref().map_or(100.0, |i| i.rate_hz);
        let every = (rate / hz).round().max(1.0) as u64;
        let (f, c) = frames::feed(&ipc, topics::ALL.len() as u32 + 1, every)?;
        feeds.push(f);
        channels.extend(c);
    }
    let mut metadata = vec![("namespace".to_owned(), args.namespace.to_string())];
    if let Some(i) = &info {
        metadata.extend(i.pairs().into_iter().map(|(k, v)| (k.to_owned(), v)));
    }
    let hub = Arc::new(Hub::new(channels, metadata, args.backlog));
    let server =
        protocol::serve(listener, Arc::clone(&hub), PAGE, Arc::clone(&access)).map_err(fail1)?;
    let query = access
        .token()
        .map_or(String::new(), |t| format!("?token={t}"));
    let shown = format!("http://{addr}/{query}");
    println!(
        "view: serving {} ({}): open {shown} in a browser, or connect Foxglove / Lichtblick to ws://{addr}/{query}",
        args.namespace,
        ipc::domain()
    );
    if !bound.ip().is_loopback() && access.token().is_none() {
        println!("view: --insecure: anyone who can reach {addr} reads the run, unencrypted");
    }
    let stamps = Stamps::new(info.as_ref());
    let wake: Vec<&dyn ipc::Wakeable> = feeds.iter().map(|f| f.wakeable()).collect();
    let mut ended = false;
    let exit = ipc::wait_loop::<ipc::TransferError>(&wake, |_| {
        for f in &feeds {
            ended |= f.forward(&hub, &stamps)?;
        }
        Ok(if ended { Flow::Stop } else { Flow::Wait(None) })
    })
    .map_err(fail1)?;
    if matches!(exit, Exit::Stopped) {
        println!("view: the run has ended; still serving {shown} (Ctrl-C to stop)");
        drop(feeds);
        while ipc::pending_signal().is_none() {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    let (clients, dropped) = hub.totals();
    server.stop();
    println!(
        "view: {clients} clients served; messages dropped for clients that did not keep up: {dropped}"
    );
    let [host, origin, token] = access.refused();
    if host + origin + token > 0 {
        println!(
            "view: {} requests refused (403): {host} for their Host, {origin} for their Origin, {token} without the token",
            host + origin + token
        );
    }
    Ok(())
}
