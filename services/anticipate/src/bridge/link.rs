//! One side of the link: a thread that reads this host's topics and puts
//! them on zenoh (`out`), a thread that takes the other host's from zenoh
//! and publishes them here (`in`), and the liveliness that tells each side
//! whether the other is still there.

use super::{Facts, key};
use crate::{Failure, fail1};
use anticipate_ipc::graph::{self, Plan};
use anticipate_ipc::ipc::{
    self, Flow, Inbox, Ipc, Mode, Outbox, TransferError, Wakeable, Wire, raw, wait_loop,
};
use anticipate_ipc::samples::FLAG_LAST_TICK;
use anticipate_ipc::stage;
use anticipate_ipc::topics::Namespace;
use anyhow::anyhow;
use std::cell::Cell;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

/// Which side of the link this process is.
#[derive(Debug, Clone)]
pub enum LinkSide {
    /// The launcher (`launch --listen`): it answers the facts, and its
    /// plan says which services are remote.
    Launcher(Plan),
    /// A host that runs `served` (`anticipate serve`).
    Serve(Vec<&'static str>),
    /// A tool's copy of every topic (`--connect`).
    Mirror,
}

impl LinkSide {
    /// Whether `service` runs on this side's host.
    fn here(&self, service: &str) -> bool {
        match self {
            Self::Launcher(plan) => plan.here(service),
            Self::Serve(served) => served.contains(&service),
            Self::Mirror => false,
        }
    }
}

/// What each side knows of the other.
#[derive(Debug, Default)]
struct Status {
    /// Services whose `serve` token is up (launcher).
    served: BTreeSet<String>,
    /// Services connected on their host (launcher).
    ready: BTreeSet<String>,
    /// A served service whose token went away (launcher).
    gone: Option<String>,
    /// How served services ended, as their hosts said (launcher).
    reasons: BTreeMap<String, String>,
    /// The launcher's token was seen, and then went away (serve, mirror).
    launcher_seen: bool,
    launcher_gone: bool,
    /// The first sample whose type tag was not this build's.
    type_error: Option<String>,
    /// Topics whose last tick the out side put on the link.
    last_ticks: BTreeSet<&'static str>,
    /// Samples put on the link, and puts that failed.
    forwarded: u64,
    failed: u64,
    /// Samples taken from the link and published here.
    received: u64,
    /// A thread that could not go on.
    fatal: Option<String>,
}

type Shared = Arc<Mutex<Status>>;

fn lock(s: &Shared) -> MutexGuard<'_, Status> {
    s.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// One side of the link, running.
pub struct Link {
    session: zenoh::Session,
    ns: Namespace,
    side: LinkSide,
    status: Shared,
    stop: Arc<AtomicBool>,
    threads: Vec<(JoinHandle<()>, Receiver<()>)>,
    tokens: Mutex<BTreeMap<String, zenoh::liveliness::LivelinessToken>>,
    /// Subscribers and the queryable, undeclared when the link closes.
    keep: Vec<Box<dyn std::any::Any + Send>>,
}

impl Link {
    /// Starts this side's threads and liveliness over `session`; returns
    /// once every port here exists.
    pub fn start(
        session: zenoh::Session,
        ns: &Namespace,
        side: LinkSide,
        facts: &Facts,
    ) -> Result<Self, Failure> {
        let (mode, buffer) = facts.mode();
        let mut out = Vec::new();
        let mut inn = Vec::new();
        for topic in graph::topics() {
            let writer = graph::writer_of(topic).unwrap_or_default();
            if side.here(writer) {
                // Lossless only where a reader over there is part of the run.
                let needed = match &side {
                    LinkSide::Launcher(_) => graph::readers_of_topic(topic).any(|r| !side.here(r)),
                    // The collector is on the launcher's host.
                    _ => true,
                };
                out.push((topic, mode == Mode::LockStep && needed));
            } else if match &side {
                LinkSide::Serve(_) => graph::readers_of_topic(topic).any(|r| side.here(r)),
                _ => true,
            } {
                inn.push(topic);
            }
        }
        let status = Shared::default();
        let stop = Arc::new(AtomicBool::new(false));
        let mut link = Self {
            session,
            ns: ns.clone(),
            side,
            status,
            stop,
            threads: Vec::new(),
            tokens: Mutex::default(),
            keep: Vec::new(),
        };
        let (ready_tx, ready_rx) = sync_channel::<Result<(), String>>(2);
        let mut started = 0;
        if !out.is_empty() {
            let t = OutThread {
                ns: ns.clone(),
                mode,
                buffer,
                topics: out,
                session: link.session.clone(),
                status: link.status.clone(),
                stop: link.stop.clone(),
            };
            link.spawn("bridge-out", ready_tx.clone(), move |r| t.run(r))?;
            started += 1;
        }
        if !inn.is_empty() {
            let t = InThread {
                ns: ns.clone(),
                // A tool's copy never holds anything up.
                mode: match link.side {
                    LinkSide::Mirror => Mode::RealTime,
                    _ => mode,
                },
                buffer,
                topics: inn,
                run: facts.run.clone(),
                start: matches!(link.side, LinkSide::Serve(_)),
                follow: matches!(link.side, LinkSide::Mirror),
                session: link.session.clone(),
                status: link.status.clone(),
                stop: link.stop.clone(),
            };
            link.spawn("bridge-in", ready_tx, move |r| t.run(r))?;
            started += 1;
        }
        for _ in 0..started {
            match ready_rx.recv_timeout(Duration::from_secs(10)) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(fail1(anyhow!(e))),
                Err(_) => {
                    return Err(fail1(anyhow!(
                        "the bridge's ports did not open within 10 s"
                    )));
                }
            }
        }
        link.liveliness(facts)?;
        Ok(link)
    }

    fn spawn(
        &mut self,
        name: &str,
        ready: SyncSender<Result<(), String>>,
        body: impl FnOnce(SyncSender<Result<(), String>>) + Send + 'static,
    ) -> Result<(), Failure> {
        let (done_tx, done_rx) = sync_channel(1);
        let h = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                body(ready);
                let _ = done_tx.send(());
            })
            .map_err(|e| fail1(anyhow!("cannot start the bridge's {name} thread: {e}")))?;
        self.threads.push((h, done_rx));
        Ok(())
    }

    fn liveliness(&mut self, facts: &Facts) -> Result<(), Failure> {
        let err = |what: &str, e: zenoh::Error| {
            fail1(anyhow!(
                "bridge: cannot declare {what}: {}",
                super::said(&e)
            ))
        };
        let ns = self.ns.clone();
        match &self.side {
            LinkSide::Launcher(_) => {
                let json = serde_json::to_vec(facts).unwrap_or_default();
                let k = key(&ns, "meta/run");
                let q = self
                    .session
                    .declare_queryable(&k)
                    .callback(move |query| {
                        let _ = query.reply(query.key_expr().clone(), json.clone()).wait();
                    })
                    .wait()
                    .map_err(|e| err(&k, e))?;
                self.keep.push(Box::new(q));
                for (what, is_ready) in [("serve", false), ("ready", true)] {
                    let st = self.status.clone();
                    let k = key(&ns, &format!("meta/{what}/*"));
                    let s = self
                        .session
                        .liveliness()
                        .declare_subscriber(&k)
                        .history(true)
                        .callback(move |s| {
                            let name = s.key_expr().as_str().rsplit('/').next().unwrap_or("");
                            let mut st = lock(&st);
                            match (s.kind(), is_ready) {
                                (SampleKind::Put, false) => {
                                    st.served.insert(name.to_owned());
                                }
                                (SampleKind::Put, true) => {
                                    st.ready.insert(name.to_owned());
                                }
                                (SampleKind::Delete, false) => {
                                    st.served.remove(name);
                                    st.gone.get_or_insert_with(|| name.to_owned());
                                }
                                (SampleKind::Delete, true) => {
                                    st.ready.remove(name);
                                }
                            }
                        })
                        .wait()
                        .map_err(|e| err(&k, e))?;
                    self.keep.push(Box::new(s));
                }
                let st = self.status.clone();
                let k = key(&ns, "meta/exit/*");
                let s = self
                    .session
                    .declare_subscriber(&k)
                    .callback(move |s| {
                        let name = s.key_expr().as_str().rsplit('/').next().unwrap_or("");
                        let how = String::from_utf8_lossy(&s.payload().to_bytes()).into_owned();
                        lock(&st).reasons.insert(name.to_owned(), how);
                    })
                    .wait()
                    .map_err(|e| err(&k, e))?;
                self.keep.push(Box::new(s));
                self.token("meta/launcher")?;
            }
            LinkSide::Serve(_) | LinkSide::Mirror => {
                let st = self.status.clone();
                let k = key(&ns, "meta/launcher");
                let s = self
                    .session
                    .liveliness()
                    .declare_subscriber(&k)
                    .history(true)
                    .callback(move |s| {
                        let mut st = lock(&st);
                        match s.kind() {
                            SampleKind::Put => st.launcher_seen = true,
                            SampleKind::Delete => st.launcher_gone = true,
                        }
                    })
                    .wait()
                    .map_err(|e| err(&k, e))?;
                self.keep.push(Box::new(s));
                if let LinkSide::Serve(served) = &self.side {
                    for s in served.clone() {
                        self.token(&format!("meta/serve/{s}"))?;
                    }
                }
            }
        }
        Ok(())
    }

    fn token(&self, name: &str) -> Result<(), Failure> {
        let k = key(&self.ns, name);
        let t = self
            .session
            .liveliness()
            .declare_token(&k)
            .wait()
            .map_err(|e| fail1(anyhow!("bridge: cannot declare {k}: {}", super::said(&e))))?;
        self.tokens
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert(name.to_owned(), t);
        Ok(())
    }

    /// Launcher: the first remote service that is not connected on its host
    /// yet, and what is missing of it.
    pub fn missing(&self) -> Option<(String, String)> {
        let LinkSide::Launcher(plan) = &self.side else {
            return None;
        };
        let st = lock(&self.status);
        plan.services(graph::Placement::Remote).find_map(|s| {
            let what = if !st.served.contains(s) {
                format!(
                    "no `anticipate serve {s} --namespace {}` has connected to this launcher yet",
                    self.ns
                )
            } else if !st.ready.contains(s) {
                "its host has not connected it yet (see that host's logs)".to_owned()
            } else {
                return None;
            };
            Some((s.to_owned(), what))
        })
    }

    /// What ended the link, if something did: on the launcher, a remote
    /// service gone (its serve process, or the link, ended) or a sample of
    /// another build; elsewhere, the launcher gone.
    pub fn gone(&self) -> Option<String> {
        let st = lock(&self.status);
        if let Some(e) = st.type_error.as_ref().or(st.fatal.as_ref()) {
            return Some(e.clone());
        }
        match &self.side {
            LinkSide::Launcher(_) => st.gone.as_ref().map(|s| {
                let how = st
                    .reasons
                    .get(s)
                    .map_or("its serve process or the link to it ended", String::as_str);
                format!("{s} (remote) is gone: {how}")
            }),
            _ => st
                .launcher_gone
                .then(|| "the launcher's end of the link is gone".to_owned()),
        }
    }

    /// Serve, mirror: whether the launcher's token has been seen.
    pub fn launcher_seen(&self) -> bool {
        lock(&self.status).launcher_seen
    }

    /// Launcher: tells the other side the pipeline has started.
    pub fn started(&self) {
        let _ = self
            .session
            .put(key(&self.ns, "meta/start"), Vec::new())
            .wait();
    }

    /// Serve: says that `service` is connected on this host.
    pub fn ready(&self, service: &str) -> Result<(), Failure> {
        self.token(&format!("meta/ready/{service}"))
    }

    /// Serve: says how `service` ended, and withdraws it.
    pub fn ended(&self, service: &str, how: &str) {
        let _ = self
            .session
            .put(
                key(&self.ns, &format!("meta/exit/{service}")),
                how.to_owned(),
            )
            .wait();
        let mut tokens = self
            .tokens
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        tokens.remove(&format!("meta/ready/{service}"));
        tokens.remove(&format!("meta/serve/{service}"));
    }

    /// Whether the last tick of `topic` went out over the link.
    pub fn sent_last_tick(&self, topic: &str) -> bool {
        lock(&self.status).last_ticks.contains(topic)
    }

    /// Samples put on the link, puts that failed, samples taken from it.
    pub fn counts(&self) -> (u64, u64, u64) {
        let st = lock(&self.status);
        (st.forwarded, st.failed, st.received)
    }

    /// Stops the threads (waiting a second at most for each: one may be
    /// held by a reader that is gone) and closes the session.
    pub fn close(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for (h, done) in self.threads.drain(..) {
            if done.recv_timeout(Duration::from_secs(1)).is_ok() {
                let _ = h.join();
            }
        }
        self.tokens
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clear();
        self.keep.clear();
        let _ = self.session.close().wait();
    }
}

/// A topic read here and put on the link.
trait OutPort {
    fn wakeable(&self) -> &dyn Wakeable;
    fn pump(&self, st: &Shared, stop: &AtomicBool) -> Result<usize, TransferError>;
    fn connect(&self);
}

struct Out<T: Wire> {
    inbox: Inbox<T>,
    publisher: zenoh::pubsub::Publisher<'static>,
    tag: String,
    last: Cell<bool>,
    /// Lossless topics: the receivers' acknowledgements.
    credit: Option<Arc<Credit>>,
    _acks: Option<zenoh::pubsub::Subscriber<()>>,
    sent: Cell<u64>,
}

/// How many samples of a lossless topic may be on the way (sent, not yet
/// published by the receiving bridge). Zenoh's blocking congestion control
/// holds a publisher only when the link's buffers are full, which on a
/// fast link is thousands of samples; this keeps the lock-step pipeline as
/// tight across the link as at home, where a reader's buffer holds it.
const WINDOW: u64 = 64;

/// Every how many samples the receiving bridge acknowledges a topic.
const ACK_EVERY: u64 = 16;

/// The receivers' counts of one lossless topic (by zenoh id), and a
/// condition to wait on for more.
#[derive(Default)]
struct Credit {
    acked: Mutex<BTreeMap<String, u64>>,
    more: std::sync::Condvar,
}

impl Credit {
    /// Waits until fewer than `WINDOW` samples after `sent` are unacknowledged
    /// by the slowest receiver (none yet: go), or `stop`.
    fn wait(&self, sent: u64, stop: &AtomicBool) {
        let mut acked = self
            .acked
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        loop {
            let slowest = acked.values().copied().min().unwrap_or(sent);
            if sent < slowest + WINDOW || stop.load(Ordering::Relaxed) {
                return;
            }
            acked = self
                .more
                .wait_timeout(acked, Duration::from_millis(100))
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
    }

    fn ack(&self, from: &str, count: u64) {
        let mut acked = self
            .acked
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let e = acked.entry(from.to_owned()).or_default();
        *e = (*e).max(count);
        self.more.notify_all();
    }
}

impl<T: Wire> OutPort for Out<T> {
    fn wakeable(&self) -> &dyn Wakeable {
        &self.inbox
    }
    fn pump(&self, st: &Shared, stop: &AtomicBool) -> Result<usize, TransferError> {
        let (mut sent, mut failed) = (0, 0);
        let n = self.inbox.take_all(|s| {
            if let Some(c) = &self.credit {
                c.wait(self.sent.get(), stop);
            }
            self.sent.set(self.sent.get() + 1);
            let put = self
                .publisher
                .put(raw::to_bytes(&s).to_vec())
                .attachment(self.tag.clone())
                .wait();
            match put {
                Ok(()) => sent += 1,
                Err(_) => failed += 1,
            }
            if s.header().flags & FLAG_LAST_TICK != 0 {
                self.last.set(true);
            }
        })?;
        if n > 0 {
            let mut st = lock(st);
            st.forwarded += sent;
            st.failed += failed;
            if self.last.get() {
                st.last_ticks.insert(T::NAME);
            }
        }
        Ok(n)
    }
    fn connect(&self) {
        let _ = self.inbox.connect();
    }
}

struct OutThread {
    ns: Namespace,
    mode: Mode,
    buffer: usize,
    topics: Vec<(&'static str, bool)>,
    session: zenoh::Session,
    status: Shared,
    stop: Arc<AtomicBool>,
}

impl OutThread {
    fn open(&self) -> Result<(Ipc, Vec<Box<dyn OutPort>>), String> {
        let node =
            Ipc::new(&self.ns, "bridge-out", self.mode, self.buffer).map_err(|e| e.to_string())?;
        let mut ports: Vec<Box<dyn OutPort>> = Vec::new();
        for &(topic, lossless) in &self.topics {
            let port: Result<Box<dyn OutPort>, Failure> =
                with_topic!(topic, T => self.port::<T>(&node, lossless));
            ports.push(port.map_err(|f| format!("{:#}", f.error))?);
        }
        Ok((node, ports))
    }

    fn port<T: Wire>(&self, node: &Ipc, lossless: bool) -> Result<Box<dyn OutPort>, Failure> {
        let inbox = node
            .subscribe::<T>(graph::BRIDGE, lossless, true)
            .map_err(fail1)?;
        let publisher = self
            .session
            .declare_publisher(key(&self.ns, T::NAME))
            .congestion_control(match lossless {
                true => CongestionControl::Block,
                false => CongestionControl::Drop,
            })
            .express(true)
            .wait()
            .map_err(|e| {
                fail1(anyhow!(
                    "bridge: cannot declare {}: {}",
                    T::NAME,
                    super::said(&e)
                ))
            })?;
        let credit = match lossless {
            true => {
                let c = Arc::new(Credit::default());
                let mine = c.clone();
                let k = key(&self.ns, &format!("meta/ack/{}/*", T::NAME));
                let sub = self
                    .session
                    .declare_subscriber(&k)
                    .callback(move |s| {
                        let from = s.key_expr().as_str().rsplit('/').next().unwrap_or("");
                        let b = s.payload().to_bytes();
                        if let Ok(n) = <[u8; 8]>::try_from(&b[..]) {
                            mine.ack(from, u64::from_le_bytes(n));
                        }
                    })
                    .wait()
                    .map_err(|e| {
                        fail1(anyhow!("bridge: cannot declare {k}: {}", super::said(&e)))
                    })?;
                Some((c, sub))
            }
            false => None,
        };
        let (credit, acks) = credit.unzip();
        Ok(Box::new(Out {
            inbox,
            publisher,
            tag: raw::type_tag::<T>(),
            last: Cell::new(false),
            credit,
            _acks: acks,
            sent: Cell::new(0),
        }))
    }

    fn run(self, ready: SyncSender<Result<(), String>>) {
        let (_node, ports) = match self.open() {
            Ok(p) => p,
            Err(e) => {
                let _ = ready.send(Err(e));
                return;
            }
        };
        let _ = ready.send(Ok(()));
        let wake: Vec<&dyn Wakeable> = ports.iter().map(|p| p.wakeable()).collect();
        // iceoryx2 connects a subscriber on its next receive; until the run
        // is under way, connect every 20 ms so that no early sample waits.
        let t0 = Instant::now();
        let res = wait_loop::<TransferError>(&wake, |_| {
            for p in &ports {
                p.pump(&self.status, &self.stop)?;
            }
            if self.stop.load(Ordering::Relaxed) {
                return Ok(Flow::Stop);
            }
            if t0.elapsed() < Duration::from_secs(120) {
                ports.iter().for_each(|p| p.connect());
                return Ok(Flow::Wait(Some(Duration::from_millis(20))));
            }
            Ok(Flow::Wait(Some(Duration::from_millis(100))))
        });
        if let Err(e) = res {
            lock(&self.status)
                .fatal
                .get_or_insert(format!("bridge: {e}"));
        }
    }
}

/// A topic taken from the link and published here.
trait InPort {
    fn topic(&self) -> &'static str;
    fn push(&mut self, bytes: &[u8], tag: &[u8]) -> Result<bool, String>;
    fn flush(&mut self) -> Result<(), TransferError>;
}

struct In<T: Wire> {
    out: Outbox<T>,
    tag: String,
}

impl<T: Wire> InPort for In<T> {
    fn topic(&self) -> &'static str {
        T::NAME
    }
    fn push(&mut self, bytes: &[u8], tag: &[u8]) -> Result<bool, String> {
        let sample = (tag == self.tag.as_bytes())
            .then(|| raw::from_bytes::<T>(bytes))
            .flatten();
        let Some(s) = sample else {
            return Err(format!(
                "the link carries {} samples tagged {:?} ({} bytes), this build's are {}: run the same anticipate version on both hosts",
                self.out.service_name(),
                String::from_utf8_lossy(tag),
                bytes.len(),
                self.tag
            ));
        };
        self.out.forward(s).map_err(|e| e.to_string())?;
        Ok(true)
    }
    fn flush(&mut self) -> Result<(), TransferError> {
        self.out.flush()
    }
}

fn in_port<T: Wire>(node: &Ipc) -> Result<Box<dyn InPort>, Failure> {
    Ok(Box::new(In::<T> {
        out: node.publish::<T>().map_err(fail1)?,
        tag: raw::type_tag::<T>(),
    }))
}

enum Msg {
    Sample(usize, Vec<u8>, Vec<u8>),
    Start,
}

struct InThread {
    ns: Namespace,
    mode: Mode,
    buffer: usize,
    topics: Vec<&'static str>,
    run: ipc::RunInfo,
    /// Fire the start event here when the launcher starts (serve).
    start: bool,
    /// Close the ports here when the launcher is gone (a tool's copy, which
    /// also sends no acknowledgements: it never holds the sender up).
    follow: bool,
    session: zenoh::Session,
    status: Shared,
    stop: Arc<AtomicBool>,
}

type Subs = Vec<zenoh::pubsub::Subscriber<()>>;

impl InThread {
    fn open(&self, tx: &SyncSender<Msg>) -> Result<(Ipc, Vec<Box<dyn InPort>>, Subs), String> {
        let mut node =
            Ipc::new(&self.ns, "bridge-in", self.mode, self.buffer).map_err(|e| e.to_string())?;
        node.describe_run(self.run.clone());
        let mut ports: Vec<Box<dyn InPort>> = Vec::new();
        let mut subs = Vec::new();
        for (i, &topic) in self.topics.iter().enumerate() {
            let port: Result<Box<dyn InPort>, Failure> =
                with_topic!(topic, T => in_port::<T>(&node));
            ports.push(port.map_err(|f| format!("{:#}", f.error))?);
            let tx = tx.clone();
            let sub = self
                .session
                .declare_subscriber(key(&self.ns, topic))
                .callback(move |s| {
                    let bytes = s.payload().to_bytes().into_owned();
                    let tag = s
                        .attachment()
                        .map(|a| a.to_bytes().into_owned())
                        .unwrap_or_default();
                    // Full (a lock-step reader here is behind): wait, as
                    // the publisher over there waits for us.
                    let _ = tx.send(Msg::Sample(i, bytes, tag));
                })
                .wait()
                .map_err(|e| format!("bridge: cannot subscribe to {topic}: {}", super::said(&e)))?;
            subs.push(sub);
        }
        if self.start {
            let tx = tx.clone();
            let sub = self
                .session
                .declare_subscriber(key(&self.ns, "meta/start"))
                .callback(move |_| {
                    let _ = tx.send(Msg::Start);
                })
                .wait()
                .map_err(|e| {
                    format!("bridge: cannot subscribe to the start: {}", super::said(&e))
                })?;
            subs.push(sub);
        }
        Ok((node, ports, subs))
    }

    fn run(self, ready: SyncSender<Result<(), String>>) {
        let (tx, rx) = sync_channel::<Msg>(self.buffer * 4);
        let (node, mut ports, subs) = match self.open(&tx) {
            Ok(p) => p,
            Err(e) => {
                let _ = ready.send(Err(e));
                return;
            }
        };
        drop(tx);
        let _ = ready.send(Ok(()));
        let fail = |e: String| {
            lock(&self.status).fatal.get_or_insert(e);
        };
        let mut received = 0u64;
        let me = self.session.zid().to_string();
        let mut counts = vec![0u64; ports.len()];
        let ack_keys: Vec<String> = ports
            .iter()
            .map(|p| key(&self.ns, &format!("meta/ack/{}/{me}", p.topic())))
            .collect();
        let ack = |i: usize, n: u64| {
            let _ = self
                .session
                .put(&ack_keys[i], n.to_le_bytes().to_vec())
                .wait();
        };
        'run: while !self.stop.load(Ordering::Relaxed) {
            let first = match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(m) => m,
                Err(RecvTimeoutError::Timeout) => {
                    if self.follow && lock(&self.status).launcher_gone {
                        break;
                    }
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let mut next = Some(first);
            let mut batch = 0;
            while let Some(m) = next {
                match m {
                    Msg::Sample(i, bytes, tag) => match ports[i].push(&bytes, &tag) {
                        Ok(_) => {
                            received += 1;
                            counts[i] += 1;
                            if !self.follow && counts[i] % ACK_EVERY == 0 {
                                ack(i, counts[i]);
                            }
                        }
                        Err(e) => {
                            let mut st = lock(&self.status);
                            st.type_error.get_or_insert(e);
                            break 'run;
                        }
                    },
                    Msg::Start => {
                        if let Err(e) = node.signal(stage::START_EVENT) {
                            fail(format!("bridge: {e}"));
                            break 'run;
                        }
                    }
                }
                batch += 1;
                if batch % 64 == 0 {
                    break;
                }
                next = rx.try_recv().ok();
            }
            lock(&self.status).received = received;
            if let Err(e) = ports.iter_mut().try_for_each(|p| p.flush()) {
                fail(format!("bridge: {e}"));
                break;
            }
        }
        drop(subs);
        // The ports here close with the node; a tool reading them sees the
        // publishers go.
        drop(ports);
        drop(node);
    }
}
