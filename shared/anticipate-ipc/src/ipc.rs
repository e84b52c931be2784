//! The one module that talks to iceoryx2. Services and tools publish with an
//! `Outbox`, subscribe with an `Inbox` and sleep in `wait_loop`; the wake-up
//! strategy, the buffer sizes and the overflow policy are decided here alone.
//!
//! Policy. Real-time services are created with safe overflow: a full
//! subscriber buffer loses its oldest sample, so no reader can block a
//! writer. Lock-step services have no overflow: a publisher waits for a
//! "lossless" subscriber (the pipeline's own, the collector, `record
//! --lossless`) to make room, and drops the sample only for the others (taps).

use crate::topics::{Namespace, Topic};
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeView};
use iceoryx2::port::BackpressureAction;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::cell::Cell;
use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

type Ipc2 = ipc::Service;

/// Most subscribers a topic accepts: the pipeline's own (at most 3 per topic)
/// plus room for 8 tools and more.
pub const MAX_SUBSCRIBERS: usize = 16;
/// Most publishers a topic accepts: its stage, and one more (a restarted
/// stage, or a test injecting samples).
pub const MAX_PUBLISHERS: usize = 2;
/// Most processes that may open one service.
pub const MAX_NODES: usize = 32;
/// Subscriber names that start with this are never dropped in lock-step mode.
pub const LOSSLESS_PREFIX: &str = "lossless-";
/// Longest a wait lasts before the loop checks that its parent still lives
/// (and, for a wait without a timeout, looks at its inputs once more).
const WATCHDOG: Duration = Duration::from_millis(250);

/// How a pipeline moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The world ticks on the wall clock; readers that fall behind lose samples.
    RealTime,
    /// Every stage processes every tick in order; nothing is dropped for the
    /// pipeline's own subscribers.
    LockStep,
}

/// The subscriber buffer (samples) that lock-step needs for a perception
/// delay of `delay_ticks`: the world may run `delay_ticks + 1` ticks ahead of
/// the controller, and every stage drains a whole batch per wake-up.
pub fn buffer_for_delay(delay_ticks: u64) -> usize {
    usize::try_from(2 * delay_ticks + 64)
        .unwrap_or(usize::MAX)
        .max(256)
}

/// Why a connection to the pipeline could not be made.
#[derive(Debug)]
pub enum ConnectError {
    /// The iceoryx2 node of this process could not be created.
    Node {
        /// The node's name.
        name: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// A topic's service could not be created or opened, e.g. because it
    /// exists with another payload type or incompatible limits.
    Service {
        /// The service name, `<namespace>/<topic>`.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// No pipeline runs under this namespace (a tool attaching found nothing).
    NotRunning {
        /// The service that was looked for.
        service: String,
    },
    /// A publisher, subscriber, notifier, listener or waitset could not be made.
    Port {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
}

impl fmt::Display for ConnectError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Node { name, detail } => {
                write!(f, "cannot create iceoryx2 node {name}: {detail}")
            }
            Self::Service { service, detail } => write!(f, "cannot open topic {service}: {detail}"),
            Self::NotRunning { service } => {
                write!(
                    f,
                    "no pipeline is running: topic {service} does not exist (is the namespace right?)"
                )
            }
            Self::Port { service, detail } => {
                write!(f, "cannot connect to topic {service}: {detail}")
            }
        }
    }
}

impl std::error::Error for ConnectError {}

/// Why a sample could not be moved.
#[derive(Debug)]
pub enum TransferError {
    /// Sending on a topic failed.
    Send {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Receiving from a topic failed.
    Receive {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Waiting for samples failed.
    Wait {
        /// iceoryx2's reason.
        detail: String,
    },
}

impl fmt::Display for TransferError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Send { service, detail } => write!(f, "cannot send on {service}: {detail}"),
            Self::Receive { service, detail } => {
                write!(f, "cannot receive from {service}: {detail}")
            }
            Self::Wait { detail } => write!(f, "cannot wait for samples: {detail}"),
        }
    }
}

impl std::error::Error for TransferError {}

/// A sample type that can travel on a topic: the adapter's bound, so that
/// no code outside it names iceoryx2's `ZeroCopySend`.
pub trait Wire: Topic + ZeroCopySend {}
impl<T: Topic + ZeroCopySend> Wire for T {}

/// The iceoryx2 configuration every process of ours uses: iceoryx2's
/// defaults, set in code so that no config file is looked for (and no
/// warning printed about a missing one).
pub fn config() -> Config {
    let mut c = Config::default();
    c.global.node.cleanup_dead_nodes_on_creation = true;
    c.global.node.cleanup_dead_nodes_on_destruction = true;
    c
}

/// Sets iceoryx2's log level from `IOX2_LOG_LEVEL`, default warnings and up.
pub fn init_logging() {
    set_log_level_from_env_or(LogLevel::Warn);
}

/// What a tool needs to know of a run it attaches to, published by the
/// launcher as iceoryx2 attributes of the `drive` topic.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunInfo {
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Perception delay, ticks.
    pub delay_ticks: u64,
    /// Ticks in the run.
    pub ticks: u64,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// Whether the controller is fed y (true) or y* (false).
    pub anticipation: bool,
    /// The level of b above which the detector fires (b_event for `paper`).
    pub threshold: f64,
    /// The detector's method (`[detector] method`, e.g. `paper`).
    pub method: String,
}

impl RunInfo {
    /// The run's facts as key-value pairs (`anticipate.rate_hz`, ...), as
    /// iceoryx2 attributes and MCAP metadata carry them.
    pub fn pairs(&self) -> [(&'static str, String); 7] {
        [
            ("anticipate.rate_hz", format!("{:?}", self.rate_hz)),
            ("anticipate.delay_ticks", self.delay_ticks.to_string()),
            ("anticipate.ticks", self.ticks.to_string()),
            ("anticipate.mode", self.mode.clone()),
            ("anticipate.anticipation", self.anticipation.to_string()),
            ("anticipate.threshold", format!("{:?}", self.threshold)),
            ("anticipate.method", self.method.clone()),
        ]
    }

    /// Reads the pairs back.
    pub fn from_pairs(get: impl Fn(&str) -> Option<String>) -> Option<Self> {
        Some(Self {
            rate_hz: get("anticipate.rate_hz")?.parse().ok()?,
            delay_ticks: get("anticipate.delay_ticks")?.parse().ok()?,
            ticks: get("anticipate.ticks")?.parse().ok()?,
            mode: get("anticipate.mode")?,
            anticipation: get("anticipate.anticipation")?.parse().ok()?,
            threshold: get("anticipate.threshold")?.parse().ok()?,
            // Recordings made before the method was recorded used the report's rule.
            method: get("anticipate.method").unwrap_or_else(|| "paper".to_owned()),
        })
    }

    fn from_attributes(a: &iceoryx2::service::attribute::AttributeSet) -> Option<Self> {
        use iceoryx2::service::attribute::AttributeKey;
        let get = |k: &str| -> Option<String> {
            let key = AttributeKey::new(k.as_bytes()).ok()?;
            a.key_value(&key, 0).map(|v| v.to_string())
        };
        Self::from_pairs(get)
    }

    fn verifier(&self) -> Option<iceoryx2::service::attribute::AttributeVerifier> {
        use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
        let mut v = AttributeVerifier::new();
        for (k, val) in self.pairs() {
            v = v
                .require(
                    &AttributeKey::new(k.as_bytes()).ok()?,
                    &AttributeValue::new(val.as_bytes()).ok()?,
                )
                .ok()?;
        }
        Some(v)
    }
}

/// This process's connection to a namespace.
pub struct Ipc {
    node: Node<Ipc2>,
    ns: Namespace,
    mode: Mode,
    buffer: usize,
    run_info: Option<RunInfo>,
}

impl fmt::Debug for Ipc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Ipc")
            .field("ns", &self.ns)
            .field("mode", &self.mode)
            .finish()
    }
}

impl Ipc {
    /// Creates this process's node `<namespace>/<process>`. `buffer` is the
    /// subscriber buffer the pipeline's topics are created with
    /// (`buffer_for_delay`).
    pub fn new(
        ns: &Namespace,
        process: &str,
        mode: Mode,
        buffer: usize,
    ) -> Result<Self, ConnectError> {
        init_logging();
        install_signal_handlers();
        let _ = supervisor();
        let name = ns.node(process);
        let node_name = NodeName::new(&name).map_err(|e| ConnectError::Node {
            name: name.clone(),
            detail: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc2>()
            .map_err(|e| ConnectError::Node {
                name: name.clone(),
                detail: format!("{e:?}"),
            })?;
        Ok(Self {
            node,
            ns: ns.clone(),
            mode,
            buffer,
            run_info: None,
        })
    }

    /// Attaches `info` to the `drive` topic when this process creates it
    /// (the launcher does, before the services start), for tools to read.
    pub fn describe_run(&mut self, info: RunInfo) {
        self.run_info = Some(info);
    }

    /// The namespace.
    pub fn namespace(&self) -> &Namespace {
        &self.ns
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    fn service_name(&self, topic: &str) -> Result<(String, ServiceName), ConnectError> {
        let s = self.ns.service(topic);
        let name = ServiceName::new(&s).map_err(|e| ConnectError::Service {
            service: s.clone(),
            detail: format!("{e:?}"),
        })?;
        Ok((s, name))
    }

    fn pubsub<T: Topic + ZeroCopySend>(
        &self,
        topic: &str,
        create: bool,
    ) -> Result<PubSubFactory<Ipc2, T, ()>, ConnectError> {
        let (s, name) = self.service_name(topic)?;
        let builder = self.node.service_builder(&name).publish_subscribe::<T>();
        if create {
            let builder = builder
                .max_subscribers(MAX_SUBSCRIBERS)
                .max_publishers(MAX_PUBLISHERS)
                .max_nodes(MAX_NODES)
                .subscriber_max_buffer_size(self.buffer)
                .subscriber_max_borrowed_samples(2)
                .history_size(0)
                .enable_safe_overflow(self.mode == Mode::RealTime);
            let verifier = match &self.run_info {
                Some(info) if T::NAME == <crate::samples::DriveState as Topic>::NAME => {
                    info.verifier()
                }
                _ => None,
            };
            let res = match verifier {
                Some(v) => builder.open_or_create_with_attributes(&v),
                None => builder.open_or_create(),
            };
            res.map_err(|e| ConnectError::Service {
                service: s.clone(),
                detail: format!("{e:?}"),
            })
        } else {
            builder.open().map_err(|e| match e {
                iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::DoesNotExist => {
                    ConnectError::NotRunning { service: s.clone() }
                }
                e => ConnectError::Service { service: s.clone(), detail: format!("{e:?}") },
            })
        }
    }

    fn event(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc2>, ConnectError> {
        let (s, name) = self.service_name(topic)?;
        self.node
            .service_builder(&name)
            .event()
            .max_listeners(MAX_SUBSCRIBERS + 2)
            .max_notifiers(2 * MAX_PUBLISHERS + 2)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| ConnectError::Service {
                service: format!("{s} (event)"),
                detail: format!("{e:?}"),
            })
    }

    /// The publisher of a topic, creating the topic if needed (pipeline stages).
    pub fn publish<T: Topic + ZeroCopySend>(&self) -> Result<Outbox<T>, ConnectError> {
        self.publish_on::<T>(T::NAME)
    }

    /// The publisher of `T` samples on the topic `<namespace>/<topic>` (for
    /// topics outside the pipeline's contract, like the baseline ring's).
    pub fn publish_on<T: Topic + ZeroCopySend>(
        &self,
        topic: &str,
    ) -> Result<Outbox<T>, ConnectError> {
        let service = self.pubsub::<T>(topic, true)?;
        let event = self.event(topic)?;
        let s = self.ns.service(topic);
        let port = |e: String| ConnectError::Port {
            service: s.clone(),
            detail: e,
        };
        let lossy: Arc<Mutex<Vec<u128>>> = Arc::default();
        let handler_set = Arc::clone(&lossy);
        // The handler's own view of the topic, to tell a slow reader from a
        // dead one (iceoryx2 would wait on a dead reader's full buffer forever).
        let watch = self.pubsub::<T>(topic, false)?;

        let publisher = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &iceoryx2::port::BackpressureInfo| {
                // Only lock-step services ever get here (real-time ones overflow).
                let drop = handler_set
                    .lock()
                    .map(|l| l.contains(&info.receiver_port_id))
                    .unwrap_or(false);
                if drop {
                    return BackpressureAction::DiscardData;
                }
                if info.retries % 16 == 15 {
                    // A reader whose process died and was cleaned up (the
                    // launcher does at once) will never make room.
                    let mut listed = false;
                    watch.dynamic_config().list_subscribers(|d| {
                        listed |= d.subscriber_id.value() == info.receiver_port_id;
                        CallbackProgression::Continue
                    });
                    if !listed {
                        return BackpressureAction::DiscardData;
                    }
                }
                BackpressureAction::Retry
            })
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let mut out = Outbox {
            service_name: s,
            factory: service,
            publisher,
            notifier,
            seq: 0,
            pending: false,
            lossy,
            lock_step: self.mode == Mode::LockStep,
            last_tick: None,
            last_sent: false,
            replay: None,
            unnotified: 0,
            notify_every: (self.buffer / 2).max(1),
        };
        out.refresh_lossy();
        Ok(out)
    }

    /// A subscriber of a topic. Pipeline stages (`create`) make the topic if
    /// it does not exist yet; tools only open it and fail with
    /// `ConnectError::NotRunning` if there is no pipeline. `lossless`
    /// subscribers are never dropped from in lock-step mode.
    pub fn subscribe<T: Topic + ZeroCopySend>(
        &self,
        role: &str,
        lossless: bool,
        create: bool,
    ) -> Result<Inbox<T>, ConnectError> {
        self.subscribe_on::<T>(T::NAME, role, lossless, create)
    }

    /// A subscriber of `T` samples on `<namespace>/<topic>`; see `subscribe`.
    pub fn subscribe_on<T: Topic + ZeroCopySend>(
        &self,
        topic: &str,
        role: &str,
        lossless: bool,
        create: bool,
    ) -> Result<Inbox<T>, ConnectError> {
        let service = self.pubsub::<T>(topic, create)?;
        let event = self.event(topic)?;
        let s = self.ns.service(topic);
        let port = |e: String| ConnectError::Port {
            service: s.clone(),
            detail: e,
        };
        let name = if lossless {
            format!("{LOSSLESS_PREFIX}{role}")
        } else {
            role.to_owned()
        };
        let port_name = PortName::new(&name).map_err(|e| port(format!("{e:?}")))?;
        let max = service.static_config().subscriber_max_buffer_size();
        let subscriber = service
            .subscriber_builder()
            .name(&port_name)
            .buffer_size(self.buffer.min(max))
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        Ok(Inbox {
            service_name: s,
            factory: service,
            subscriber,
            listener,
            next_seq: Cell::new(None),
            lost: Cell::new(0),
            last_tick: Cell::new(None),
        })
    }

    /// The run's description on the `drive` topic (without subscribing, so
    /// that a launcher waiting for tools does not count this look).
    pub fn run_info(&self) -> Result<Option<RunInfo>, ConnectError> {
        let f = self.pubsub::<crate::samples::DriveState>(
            <crate::samples::DriveState as Topic>::NAME,
            false,
        )?;
        Ok(RunInfo::from_attributes(f.attributes()))
    }

    /// Notifies `<namespace>/<name>` once (a bare event, e.g. the start signal).
    pub fn signal(&self, name: &str) -> Result<(), ConnectError> {
        let event = self.event(name)?;
        let s = self.ns.service(name);
        let n = event
            .notifier_builder()
            .create()
            .map_err(|e| ConnectError::Port {
                service: s.clone(),
                detail: format!("{e:?}"),
            })?;
        n.notify().map_err(|e| ConnectError::Port {
            service: s,
            detail: format!("{e:?}"),
        })?;
        Ok(())
    }

    /// Notifies `<namespace>/<name>` once with the event id `id` (a stage
    /// answering the launcher).
    pub fn signal_id(&self, name: &str, id: usize) -> Result<(), ConnectError> {
        let event = self.event(name)?;
        let s = self.ns.service(name);
        let port = |e: String| ConnectError::Port {
            service: s.clone(),
            detail: e,
        };
        let n = event
            .notifier_builder()
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        n.notify_with_custom_event_id(EventId::new(id))
            .map_err(|e| port(format!("{e:?}")))?;
        Ok(())
    }

    /// A listener on the bare event `<namespace>/<name>`.
    pub fn signal_listener(&self, name: &str) -> Result<SignalInbox, ConnectError> {
        let event = self.event(name)?;
        let s = self.ns.service(name);
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| ConnectError::Port {
                service: s,
                detail: format!("{e:?}"),
            })?;
        Ok(SignalInbox { listener })
    }

    /// Removes the iceoryx2 resources that dead processes left behind (of
    /// every namespace; iceoryx2 cannot tell whose they were). Returns how
    /// many dead nodes were cleaned.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    /// Names of the live pipeline nodes (the launcher and the five services,
    /// not tools) of this namespace other than this process.
    pub fn live_peers(&self) -> Vec<String> {
        let pipeline: Vec<String> = crate::graph::SERVICES
            .iter()
            .chain(&["launcher"])
            .map(|p| self.ns.node(p))
            .collect();
        live_nodes(&self.ns)
            .into_iter()
            .filter(|n| *n != self.node.name().as_str() && pipeline.contains(n))
            .collect()
    }
}

/// The names of the live iceoryx2 nodes of a namespace.
pub fn live_nodes(ns: &Namespace) -> Vec<String> {
    let prefix = format!("{}/", ns.as_str());
    let mut out = Vec::new();
    let _ = Node::<Ipc2>::list(&config(), |state| {
        if let NodeState::Alive(view) = state
            && let Some(d) = view.details()
        {
            let name = d.name().as_str();
            if name.starts_with(&prefix) {
                out.push(name.to_owned());
            }
        }
        CallbackProgression::Continue
    });
    out
}

/// The names of the services of a namespace that exist now.
pub fn live_services(ns: &Namespace) -> Vec<String> {
    let prefix = format!("{}/", ns.as_str());
    let mut out = Vec::new();
    let _ = Ipc2::list(&config(), |details| {
        let name = details.static_details.name().as_str();
        if name.starts_with(&prefix) {
            out.push(name.to_owned());
        }
        CallbackProgression::Continue
    });
    out.sort();
    out.dedup();
    out
}

/// The termination signals we handle ourselves (iceoryx2's own handler is
/// disabled, so that we know which signal arrived).
const SIGNALS: [(i32, &str); 3] = [
    (signal_hook::consts::SIGINT, "SIGINT"),
    (signal_hook::consts::SIGTERM, "SIGTERM"),
    (signal_hook::consts::SIGHUP, "SIGHUP"),
];

fn signal_flags() -> &'static [Arc<AtomicBool>; 3] {
    static FLAGS: std::sync::OnceLock<[Arc<AtomicBool>; 3]> = std::sync::OnceLock::new();
    FLAGS.get_or_init(|| {
        let flags: [Arc<AtomicBool>; 3] = Default::default();
        for ((sig, _), flag) in SIGNALS.iter().zip(&flags) {
            // Registration fails only for forbidden signals (SIGKILL, ...).
            let _ = signal_hook::flag::register(*sig, Arc::clone(flag));
        }
        flags
    })
}

/// The variable through which a launcher tells its services its pid, so
/// that they can tell when it is gone (they are re-parented).
pub const SUPERVISOR_ENV: &str = "ANTICIPATE_SUPERVISOR_PID";

/// The process this one should outlive: `ANTICIPATE_SUPERVISOR_PID` when a
/// launcher set it, else the parent we had when first asked.
fn supervisor() -> Option<rustix::process::Pid> {
    static PARENT: std::sync::OnceLock<Option<rustix::process::Pid>> = std::sync::OnceLock::new();
    *PARENT.get_or_init(|| {
        let from_env = std::env::var(SUPERVISOR_ENV)
            .ok()
            .and_then(|v| v.parse::<i32>().ok());
        match from_env {
            Some(pid) => rustix::process::Pid::from_raw(pid),
            None => rustix::process::getppid(),
        }
    })
}

/// Whether the process that started us has died (we were re-parented).
pub fn orphaned() -> bool {
    supervisor().is_some_and(|s| rustix::process::getppid() != Some(s))
}

/// Installs our handlers for SIGINT, SIGTERM and SIGHUP (idempotent).
pub fn install_signal_handlers() {
    let _ = signal_flags();
}

/// The termination signal that has arrived, if any.
pub fn pending_signal() -> Option<&'static str> {
    SIGNALS
        .iter()
        .zip(signal_flags())
        .find(|(_, f)| f.load(Ordering::Relaxed))
        .map(|((_, name), _)| *name)
}

/// The sending side of a topic.
pub struct Outbox<T: Topic + ZeroCopySend> {
    service_name: String,
    factory: PubSubFactory<Ipc2, T, ()>,
    publisher: Publisher<Ipc2, T, ()>,
    notifier: Notifier<Ipc2>,
    seq: u64,
    pending: bool,
    lossy: Arc<Mutex<Vec<u128>>>,
    /// Only lock-step services apply backpressure, so only they need `lossy`.
    lock_step: bool,
    last_tick: Option<u64>,
    last_sent: bool,
    replay: Option<Replay<T>>,
    /// Samples sent since readers were last woken.
    unnotified: usize,
    /// A long batch wakes its readers every this many samples, before their
    /// buffers (at least twice as long) can fill: a publisher waiting on a
    /// full reader that was never woken would wait forever.
    notify_every: usize,
}

/// A lock-step publisher's memory for restarts: its last samples, and the
/// pipeline readers it had at the start.
struct Replay<T> {
    ring: std::collections::VecDeque<T>,
    capacity: usize,
    /// The file the launcher keeps while it restarts a stage.
    marker: std::path::PathBuf,
    /// Port names of the pipeline's lossless readers at the first flush.
    readers: Option<Vec<String>>,
    /// Their port ids last seen.
    ids: Vec<u128>,
    /// The ids seen now (kept, so that a flush allocates nothing).
    scratch: Vec<u128>,
}

/// Longest a lock-step publisher waits for a pipeline reader to come back
/// (a restarted stage) before it gives up.
const READER_RETURN: Duration = Duration::from_secs(30);

impl<T: Topic + ZeroCopySend> Outbox<T> {
    /// Marks the sample of `tick` with `FLAG_LAST_TICK` when it is sent.
    pub fn with_last_tick(mut self, tick: u64) -> Self {
        self.last_tick = Some(tick);
        self
    }

    /// Keeps the last `capacity` samples sent, for a restarted reader (lock-step
    /// only; real time needs no replay). A flush then also waits while one of
    /// the pipeline's readers is missing (a crashed stage being restarted)
    /// and, when it is back, sends the kept samples again: readers skip the
    /// ticks they have, the restarted one takes up from its checkpoint.
    /// `marker` is the file that exists while the launcher restarts a stage:
    /// a reader that is missing without it has simply finished.
    pub fn with_replay(mut self, capacity: usize, marker: std::path::PathBuf) -> Self {
        if self.lock_step {
            self.replay = Some(Replay {
                ring: std::collections::VecDeque::with_capacity(capacity),
                capacity: capacity.max(1),
                marker,
                readers: None,
                ids: Vec::new(),
                scratch: Vec::new(),
            });
        }
        self
    }

    /// Publishes one sample; the header's `seq` and `published_ns` are set
    /// here. Readers are woken by `flush`, once per batch.
    pub fn send(&mut self, mut sample: T) -> Result<(), TransferError> {
        let h = sample.header_mut();
        h.seq = self.seq;
        if self.last_tick == Some(h.tick) {
            h.flags |= crate::samples::FLAG_LAST_TICK;
            self.last_sent = true;
        }
        h.published_ns = crate::clock::now_ns();
        self.send_as_is(sample)?;
        if let Some(r) = &mut self.replay {
            if r.ring.len() == r.capacity {
                r.ring.pop_front();
            }
            r.ring.push_back(sample);
        }
        self.seq += 1;
        self.pending = true;
        Ok(())
    }

    fn send_as_is(&mut self, sample: T) -> Result<(), TransferError> {
        let err = |e: String| TransferError::Send {
            service: self.service_name.clone(),
            detail: e,
        };
        if self.unnotified >= self.notify_every {
            self.unnotified = 0;
            self.notifier.notify().map_err(|e| err(format!("{e:?}")))?;
        }
        self.unnotified += 1;
        let slot = self
            .publisher
            .loan_uninit()
            .map_err(|e| err(format!("{e:?}")))?;
        slot.write_payload(sample)
            .send()
            .map_err(|e| err(format!("{e:?}")))?;
        Ok(())
    }

    /// Says that this publisher has sent all it will (a topic without a
    /// sample at every tick, like `events`): its readers may now leave.
    pub fn finished(&mut self) {
        self.last_sent = true;
    }

    /// The sequence number the next sample gets (for a checkpoint).
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Continues the sequence of a previous life of this publisher (from a
    /// checkpoint), so that readers see no gap and no restart.
    pub fn resume_seq(&mut self, seq: u64) {
        self.seq = seq;
    }

    /// Calls `f` with the port name and id of each of the pipeline's own
    /// lossless readers now.
    fn each_pipeline_reader(&self, mut f: impl FnMut(&str, u128)) {
        self.factory.dynamic_config().list_subscribers(|d| {
            let name = d.subscriber_name.as_str();
            let role = name.strip_prefix(LOSSLESS_PREFIX).unwrap_or("");
            if crate::graph::SERVICES.contains(&role) || role == crate::graph::COLLECTOR {
                f(name, d.subscriber_id.value());
            }
            CallbackProgression::Continue
        });
    }

    /// The pipeline's own lossless readers now: (port name, port id).
    fn pipeline_readers(&self) -> Vec<(String, u128)> {
        let mut out = Vec::new();
        self.each_pipeline_reader(|n, id| out.push((n.to_owned(), id)));
        out
    }

    /// With `with_replay`: waits while a pipeline reader is missing and
    /// sends the kept samples again when one has come back. Runs at every
    /// flush; a stage also calls it when the launcher announces a restart
    /// (an idle publisher has nothing to flush).
    pub fn check_readers(&mut self) -> Result<(), TransferError> {
        let Some(mut r) = self.replay.take() else {
            return Ok(());
        };
        // The common case, once per batch: the same readers as before.
        let mut scratch = std::mem::take(&mut r.scratch);
        scratch.clear();
        self.each_pipeline_reader(|_, id| scratch.push(id));
        let unchanged = r.readers.is_some() && scratch == r.ids;
        r.scratch = scratch;
        if unchanged {
            self.replay = Some(r);
            return Ok(());
        }
        let result = self.readers_changed(&mut r);
        self.replay = Some(r);
        result
    }

    /// `check_readers` when the pipeline's readers are not those of the last flush.
    fn readers_changed(&mut self, r: &mut Replay<T>) -> Result<(), TransferError> {
        let mut now = self.pipeline_readers();
        let Some(wanted) = r.readers.clone() else {
            // The first flush: these are the pipeline's readers.
            r.readers = Some(now.iter().map(|(n, _)| n.clone()).collect());
            r.ids = now.iter().map(|(_, i)| *i).collect();
            return Ok(());
        };
        let until = Instant::now() + READER_RETURN;
        // Readers leave when they have all they need (the perception needs
        // no drive sample of the last d ticks, and after the last tick all
        // leave): wait only while the one being restarted (the marker holds
        // its name) is missing.
        let restarting = |marker: &std::path::Path| {
            let name = std::fs::read_to_string(marker).unwrap_or_default();
            format!("{LOSSLESS_PREFIX}{}", name.trim())
        };
        while let Some(gone) = wanted.iter().find(|w| {
            !self.last_sent && !now.iter().any(|(n, _)| n == *w) && **w == restarting(&r.marker)
        }) {
            if pending_signal().is_some() || orphaned() {
                return Ok(());
            }
            if Instant::now() >= until {
                return Err(TransferError::Send {
                    service: self.service_name.clone(),
                    detail: format!(
                        "reader {gone} left and did not come back within {} s",
                        READER_RETURN.as_secs()
                    ),
                });
            }
            // Only while a stage is being restarted: iceoryx2 has no event
            // for "a subscriber appeared".
            std::thread::sleep(Duration::from_millis(1));
            now = self.pipeline_readers();
        }
        let returned = now.iter().any(|(_, id)| !r.ids.contains(id));
        r.ids = now.iter().map(|(_, i)| *i).collect();
        if returned {
            for s in &r.ring {
                self.send_as_is(*s)?;
            }
            self.notifier.notify().map_err(|e| TransferError::Send {
                service: self.service_name.clone(),
                detail: format!("{e:?}"),
            })?;
        }
        Ok(())
    }

    /// Wakes every reader if anything was sent since the last flush.
    pub fn flush(&mut self) -> Result<(), TransferError> {
        if self.pending {
            self.pending = false;
            self.unnotified = 0;
            self.notifier.notify().map_err(|e| TransferError::Send {
                service: self.service_name.clone(),
                detail: format!("{e:?}"),
            })?;
            if self.lock_step {
                self.refresh_lossy();
                self.check_readers()?;
            }
        }
        Ok(())
    }

    /// Re-reads which subscribers may be dropped from under backpressure.
    /// Called once per batch: a new subscriber cannot fill its buffer within
    /// one batch, which is shorter than any buffer (`buffer_for_delay`).
    fn refresh_lossy(&mut self) {
        if let Ok(mut l) = self.lossy.lock() {
            l.clear();
            self.factory.dynamic_config().list_subscribers(|d| {
                if !d.subscriber_name.as_str().starts_with(LOSSLESS_PREFIX) {
                    l.push(d.subscriber_id.value());
                }
                CallbackProgression::Continue
            });
        }
    }

    /// How many lossless subscribers (the pipeline's own, the collector) read this topic now.
    pub fn lossless_subscribers(&self) -> usize {
        let mut n = 0;
        self.factory.dynamic_config().list_subscribers(|d| {
            if d.subscriber_name.as_str().starts_with(LOSSLESS_PREFIX) {
                n += 1;
            }
            CallbackProgression::Continue
        });
        n
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.service_name
    }
}

/// The receiving side of a topic.
pub struct Inbox<T: Topic + ZeroCopySend> {
    service_name: String,
    factory: PubSubFactory<Ipc2, T, ()>,
    subscriber: Subscriber<Ipc2, T, ()>,
    listener: Listener<Ipc2>,
    next_seq: Cell<Option<u64>>,
    lost: Cell<u64>,
    last_tick: Cell<Option<u64>>,
}

/// Where a reader stands in a topic's stream: what a checkpoint keeps of an
/// `Inbox`, so that a restarted stage skips what it had already read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ReadPosition {
    /// The last tick handed to the stage.
    pub last_tick: Option<u64>,
    /// The sequence number expected next.
    pub next_seq: Option<u64>,
}

impl<T: Topic + ZeroCopySend> Inbox<T> {
    /// Hands every sample waiting to `f`, in order; returns how many.
    /// Sequence gaps are counted in `lost`. Stops at the first error of `f`.
    pub fn drain<E: From<TransferError>>(
        &self,
        mut f: impl FnMut(T) -> Result<(), E>,
    ) -> Result<usize, E> {
        // Clear the wake-ups first: one arriving after this point wakes us again.
        let _ = self.listener.try_wait(|_| {});
        let mut n = 0;
        loop {
            let s = self.subscriber.receive().map_err(|e| {
                E::from(TransferError::Receive {
                    service: self.service_name.clone(),
                    detail: format!("{e:?}"),
                })
            })?;
            let Some(sample) = s else { break };
            let v: T = *sample;
            drop(sample);
            let h = *v.header();
            // Ticks only grow on a topic: an old one is a replay after a
            // restart (or a restarted publisher sending again), already seen.
            if self.last_tick.get().is_some_and(|t| h.tick <= t) {
                continue;
            }
            self.last_tick.set(Some(h.tick));
            let seq = h.seq;
            if let Some(want) = self.next_seq.get() {
                // A restarted publisher starts again at 0: not a loss.
                if seq > want {
                    self.lost.set(self.lost.get() + (seq - want));
                }
            }
            self.next_seq.set(Some(seq + 1));
            n += 1;
            f(v)?;
        }
        Ok(n)
    }

    /// `drain` with a callback that cannot fail.
    pub fn take_all(&self, mut f: impl FnMut(T)) -> Result<usize, TransferError> {
        self.drain(|s| {
            f(s);
            Ok::<_, TransferError>(())
        })
    }

    /// Connects to every publisher of the topic now. iceoryx2 connects a
    /// subscriber lazily, on its next receive; a publisher that fills the
    /// buffer of a subscriber that has not connected yet drops samples
    /// (it cannot wait for it without risking a deadlock). Sinks call this
    /// before the run starts, so that lock-step loses nothing.
    pub fn connect(&self) -> Result<(), ConnectError> {
        self.subscriber
            .update_connections()
            .map_err(|e| ConnectError::Port {
                service: self.service_name.clone(),
                detail: format!("{e:?}"),
            })
    }

    /// Waits until the topic has a publisher (at most `timeout`), then
    /// connects to it (`connect`). Stages whose input is outside the
    /// control loop call this before they create their own publishers, so
    /// that "all publishers exist" implies "all such readers are connected".
    pub fn await_publisher(&self, timeout: Duration) -> Result<(), ConnectError> {
        let until = Instant::now() + timeout;
        while self.publishers() == 0 {
            if Instant::now() >= until || pending_signal().is_some() {
                return Err(ConnectError::NotRunning {
                    service: self.service_name.clone(),
                });
            }
            // Start-up only: iceoryx2 has no event for "a publisher appeared".
            std::thread::sleep(Duration::from_millis(1));
        }
        self.connect()
    }

    /// Samples lost so far (gaps in the sequence numbers).
    pub fn lost(&self) -> u64 {
        self.lost.get()
    }

    /// Where this reader stands (for a checkpoint).
    pub fn position(&self) -> ReadPosition {
        ReadPosition {
            last_tick: self.last_tick.get(),
            next_seq: self.next_seq.get(),
        }
    }

    /// Continues from a checkpoint's position: ticks up to its `last_tick`
    /// are skipped, and sequence gaps after it count as losses.
    pub fn resume_at(&self, p: ReadPosition) {
        self.last_tick.set(p.last_tick);
        self.next_seq.set(p.next_seq);
    }

    /// Publishers connected to the topic now.
    pub fn publishers(&self) -> usize {
        self.factory.dynamic_config().number_of_publishers()
    }

    /// Subscribers connected to the topic now (this one included).
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.service_name
    }

    /// The run's description, if the launcher attached one to this topic.
    pub fn run_info(&self) -> Option<RunInfo> {
        RunInfo::from_attributes(self.factory.attributes())
    }

    /// The payload type name the topic was created with.
    pub fn type_name(&self) -> String {
        self.factory
            .static_config()
            .message_type_details()
            .payload
            .type_name()
            .to_string()
    }
}

/// A listener on a bare event.
pub struct SignalInbox {
    listener: Listener<Ipc2>,
}

impl SignalInbox {
    /// Whether the event fired since the last call.
    pub fn fired(&self) -> bool {
        let mut fired = false;
        let _ = self.listener.try_wait(|_| fired = true);
        fired
    }

    /// The event ids notified since the last call (see `Ipc::signal_id`).
    pub fn fired_ids(&self) -> Vec<usize> {
        let mut ids = Vec::new();
        let _ = self.listener.try_wait(|id| ids.push(id.id.as_value()));
        ids
    }
}

/// A stage's input, as the stage runner sees it.
pub trait Input {
    /// Connects to the topic's publishers now (see `Inbox::connect`).
    fn reconnect(&self) -> Result<(), ConnectError>;
    /// See `Inbox::await_publisher`.
    fn await_publisher(&self, timeout: Duration) -> Result<(), ConnectError>;
    /// See `Inbox::position`.
    fn position(&self) -> ReadPosition;
    /// See `Inbox::resume_at`.
    fn resume_at(&self, p: ReadPosition);
    /// What a wait loop sleeps on for this input.
    fn wakeable(&self) -> &dyn Wakeable;
    /// The topic's name (`Topic::NAME`).
    fn topic(&self) -> &'static str;
    /// See `Inbox::publishers`.
    fn publishers(&self) -> usize;
    /// See `Inbox::subscribers`.
    fn subscribers(&self) -> usize;
    /// See `Inbox::lost`.
    fn lost(&self) -> u64;
    /// See `Inbox::service_name`.
    fn service_name(&self) -> &str;
}

impl<T: Topic + ZeroCopySend> Input for Inbox<T> {
    fn reconnect(&self) -> Result<(), ConnectError> {
        self.connect()
    }
    fn await_publisher(&self, timeout: Duration) -> Result<(), ConnectError> {
        Inbox::await_publisher(self, timeout)
    }
    fn position(&self) -> ReadPosition {
        Inbox::position(self)
    }
    fn resume_at(&self, p: ReadPosition) {
        Inbox::resume_at(self, p);
    }
    fn wakeable(&self) -> &dyn Wakeable {
        self
    }
    fn topic(&self) -> &'static str {
        T::NAME
    }
    fn publishers(&self) -> usize {
        Inbox::publishers(self)
    }
    fn subscribers(&self) -> usize {
        Inbox::subscribers(self)
    }
    fn lost(&self) -> u64 {
        Inbox::lost(self)
    }
    fn service_name(&self) -> &str {
        Inbox::service_name(self)
    }
}

/// A stage's output, as the stage runner sees it.
pub trait Output {
    /// See `Outbox::check_readers`.
    fn guard(&mut self) -> Result<(), TransferError>;
    /// See `Outbox::flush`.
    fn flush(&mut self) -> Result<(), TransferError>;
    /// See `Outbox::seq`.
    fn seq(&self) -> u64;
    /// See `Outbox::resume_seq`.
    fn resume_seq(&mut self, seq: u64);
    /// See `Outbox::finished`.
    fn finish(&mut self);
    /// Whether the last tick's sample was sent (or `finish` called).
    fn sent_last(&self) -> bool;
    /// See `Outbox::lossless_subscribers`.
    fn lossless_readers(&self) -> usize;
}

impl<T: Topic + ZeroCopySend> Output for Outbox<T> {
    fn guard(&mut self) -> Result<(), TransferError> {
        self.check_readers()
    }
    fn flush(&mut self) -> Result<(), TransferError> {
        Outbox::flush(self)
    }
    fn seq(&self) -> u64 {
        Outbox::seq(self)
    }
    fn resume_seq(&mut self, seq: u64) {
        Outbox::resume_seq(self, seq);
    }
    fn finish(&mut self) {
        self.finished();
    }
    fn sent_last(&self) -> bool {
        self.last_sent
    }
    fn lossless_readers(&self) -> usize {
        self.lossless_subscribers()
    }
}

/// Something a wait loop can sleep on.
pub trait Wakeable {
    #[doc(hidden)]
    fn listener(&self) -> &Listener<Ipc2>;
}

impl<T: Topic + ZeroCopySend> Wakeable for Inbox<T> {
    fn listener(&self) -> &Listener<Ipc2> {
        &self.listener
    }
}

impl Wakeable for SignalInbox {
    fn listener(&self) -> &Listener<Ipc2> {
        &self.listener
    }
}

/// Why `wait_loop` woke its callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// At least one attached inbox was notified (or this is the first call).
    Notified,
    /// The timeout the callback asked for passed (or, when it asked for
    /// none, the periodic look at its inputs: see `wait_loop`).
    Timeout,
}

/// What the callback wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Sleep until a notification, or at most this long.
    Wait(Option<Duration>),
    /// Leave the loop.
    Stop,
}

impl Flow {
    /// Sleep until a notification or until `deadline_ns` (CLOCK_MONOTONIC).
    pub fn until(deadline_ns: u64) -> Self {
        let now = crate::clock::now_ns();
        Self::Wait(Some(Duration::from_nanos(deadline_ns.saturating_sub(now))))
    }
}

/// Why `wait_loop` returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The callback said `Flow::Stop`.
    Stopped,
    /// SIGINT, SIGTERM or SIGHUP.
    Signal(&'static str),
    /// The process that started us died (we were re-parented).
    Orphaned,
}

/// Sleeps until one of `inboxes` is notified or the callback's timeout
/// passes, and calls `f` each time (once at the start, too). The process
/// blocks in the kernel between wake-ups. A wait without a timeout
/// (`Flow::Wait(None)`) still calls `f` every `WATCHDOG` (250 ms): should a
/// notification ever be missed, a lock-step stage then loses a quarter of
/// a second instead of hanging the pipeline (callbacks drain their inputs
/// and take a call without new samples as a no-op).
pub fn wait_loop<E: From<TransferError>>(
    inboxes: &[&dyn Wakeable],
    mut f: impl FnMut(Wake) -> Result<Flow, E>,
) -> Result<Exit, E> {
    let wait_err = |e: String| E::from(TransferError::Wait { detail: e });
    let ws = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc2>()
        .map_err(|e| wait_err(format!("{e:?}")))?;
    let mut guards = Vec::with_capacity(inboxes.len());
    for i in inboxes {
        guards.push(
            ws.attach_notification(i.listener())
                .map_err(|e| wait_err(format!("{e:?}")))?,
        );
    }
    let mut last_check = Instant::now();
    let mut flow = f(Wake::Notified)?;
    loop {
        let timeout = match flow {
            Flow::Stop => return Ok(Exit::Stopped),
            Flow::Wait(t) => t.map_or(WATCHDOG, |t| t.min(WATCHDOG)),
        };
        let asked = match flow {
            Flow::Wait(Some(t)) => t,
            _ => Duration::MAX,
        };
        let started = Instant::now();
        let mut notified = false;
        let res = ws
            .wait_and_process_once_with_timeout(
                |_| {
                    notified = true;
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| wait_err(format!("{e:?}")))?;
        // An interrupted wait (any signal) lands here too: only ours end the loop.
        let _ = res;
        if let Some(sig) = pending_signal() {
            return Ok(Exit::Signal(sig));
        }
        if last_check.elapsed() >= WATCHDOG {
            last_check = Instant::now();
            if orphaned() {
                return Ok(Exit::Orphaned);
            }
        }
        if notified {
            flow = f(Wake::Notified)?;
        } else if started.elapsed() >= asked.min(timeout) && asked <= timeout {
            flow = f(Wake::Timeout)?;
        }
        // Otherwise the watchdog cut a longer wait short: wait again, or
        // look again when the callback asked for no timeout.
        else if asked != Duration::MAX {
            flow = Flow::Wait(Some(asked.saturating_sub(started.elapsed())));
        } else {
            flow = f(Wake::Timeout)?;
        }
    }
}
