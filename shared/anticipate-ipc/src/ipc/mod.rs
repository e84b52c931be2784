//! The one module that talks to iceoryx2. Services and tools publish with an
//! `Outbox`, subscribe with an `Inbox` and sleep in `wait_loop`; the wake-up
//! strategy, the buffer sizes and the overflow policy are decided here alone.
//!
//! Policy. Real-time services are created with safe overflow: a full
//! subscriber buffer loses its oldest sample, so no reader can block a
//! writer. Lock-step services have no overflow: a publisher waits for a
//! "lossless" subscriber (the pipeline's own, the collector, `record
//! --lossless`) to make room, and drops the sample only for the others (taps).

mod domain;
mod error;
mod facts;
mod frame_out;
mod frames;
mod inbox;
mod outbox;
mod payload;
pub mod raw;
mod replay;
mod supervise;
mod wait;

pub use anticipate_model::output::RunInfo;
pub use domain::{DOMAIN_ENV, Domain, config, domain, set_domain};
pub use error::{ConnectError, TransferError};
pub use frame_out::{FrameOutbox, FrameSending, KeptFrame};
pub use frames::{FRAME_BORROWED, FRAME_BUFFER, FRAME_SUBSCRIBERS, Frame, frame_segment_bytes};
pub use inbox::{FrameInbox, Inbox, ReadPosition, SignalInbox};
pub use outbox::Batching;
pub use outbox::Outbox;
pub use payload::{Payload, Pixels};
use supervise::supervisor;
pub use supervise::{SUPERVISOR_ENV, install_signal_handlers, orphaned, pending_signal};
pub use wait::{Exit, Flow, Input, Output, POLL_PERIOD, Wake, Wakeable, wait_loop};

use crate::topics::{Namespace, Topic};
use iceoryx2::node::{Node, NodeView};

use iceoryx2::prelude::*;

use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt;
use std::sync::{Arc, Mutex};

/// The iceoryx2 service kind every port of ours uses (inter-process, shared memory).
type Ipc2 = ipc::Service;

/// The builder of a publisher of `P`.
type PublisherBuilder<'a, P> = iceoryx2::service::port_factory::publisher::PortFactoryPublisher<
    'a,
    Ipc2,
    <P as Payload>::Data,
    <P as Payload>::User,
>;

/// Most subscribers a topic accepts: the pipeline's own (at most 3 per topic)
/// plus room for 8 tools and more.
pub const MAX_SUBSCRIBERS: usize = 16;
/// Most publishers a topic accepts: its stage, and one more (a restarted
/// stage, or a test injecting samples).
pub const MAX_PUBLISHERS: usize = 2;
/// Most processes that may open one service.
pub const MAX_NODES: usize = 32;
/// Most listeners of the event service beside each topic (every subscriber
/// has one, and a few bare-event readers).
pub const EVENT_MAX_LISTENERS: usize = MAX_SUBSCRIBERS + 2;
/// Most notifiers of the event service beside each topic.
pub const EVENT_MAX_NOTIFIERS: usize = 2 * MAX_PUBLISHERS + 2;
/// Subscriber names that start with this are never dropped in lock-step mode.
pub const LOSSLESS_PREFIX: &str = "lossless-";

/// How old an empty dynamic config must be to count as a killed creator's
/// (`sweep_half_created`): far beyond the microseconds a creator takes to size
/// it, and beyond a stall of the VM.
const HALF_CREATED_AFTER: std::time::Duration = std::time::Duration::from_secs(5);
/// How a subscriber learns of new samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReaderWake {
    /// Its publishers notify it once per batch: the pipeline's stages, which
    /// react to every tick, and every reader in lock-step.
    PerBatch,
    /// No publisher notifies it (it has no listener, so they have one fewer
    /// to notify); its wait loop looks every `POLL_PERIOD`: real-time readers
    /// that need no per-sample latency (the collector, the tools), and a
    /// reader whose samples are in whenever another input wakes it
    /// (`graph::Row::wakes`, `graph::wakes_collector`).
    Periodic,
}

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
/// delay of `delay_ticks`: `anticipate_model::reference::lockstep_window`
/// (the world may run `delay_ticks + 1` ticks ahead of the controller, and
/// every stage drains a whole batch per wake-up).
pub fn buffer_for_delay(delay_ticks: u64) -> usize {
    usize::try_from(anticipate_model::reference::lockstep_window(delay_ticks)).unwrap_or(usize::MAX)
}

/// A type with an iceoryx2 payload type name (its `#[type_name]`), which a
/// process in another language must give its payload: every sample type
/// and the header.
pub trait PayloadName {
    /// The name.
    fn payload_name() -> &'static str;
}

impl<T: ZeroCopySend> PayloadName for T {
    fn payload_name() -> &'static str {
        // SAFETY: this only reads the name; the layout promise that makes
        // the trait unsafe is kept by `#[repr(C)]` and checked by `headers`.
        unsafe { <T as ZeroCopySend>::type_name() }
    }
}

/// A sample type that can travel on a topic: the adapter's bound, so that
/// no code outside it names iceoryx2's `ZeroCopySend`.
pub trait Wire: Topic + ZeroCopySend {}
impl<T: Topic + ZeroCopySend> Wire for T {}

/// Sets iceoryx2's log level from `IOX2_LOG_LEVEL`, default warnings and up.
pub fn init_logging() {
    set_log_level_from_env_or(LogLevel::Warn);
}

/// This process's connection to a namespace.
pub struct Ipc {
    node: Node<Ipc2>,
    ns: Namespace,
    mode: Mode,
    buffer: usize,
    run_info: Option<RunInfo>,
    reader_wake: ReaderWake,
    limits: TickLimits,
}

/// The ticks the subscribers of a process believe (`Ipc::limit_ticks`).
#[derive(Debug, Clone, Copy, Default)]
struct TickLimits {
    /// The run's last tick.
    last_tick: Option<u64>,
    /// Whether the readers start with the run (at tick 0).
    from_start: bool,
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
        // Before the node: its creation cleans up dead nodes' services.
        sweep_half_created();
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc2>()
            .map_err(|e| ConnectError::Node {
                name: name.clone(),
                detail: domain::explain(e),
            })?;
        Ok(Self {
            node,
            ns: ns.clone(),
            mode,
            buffer,
            run_info: None,
            reader_wake: ReaderWake::PerBatch,
            limits: TickLimits::default(),
        })
    }

    /// Attaches `info` to the `drive` topic when this process creates it
    /// (the launcher does, before the services start), for tools to read.
    pub fn describe_run(&mut self, info: RunInfo) {
        self.run_info = Some(info);
    }

    /// The subscribers this process makes from now on refuse a tick beyond
    /// `last_tick`, the run's last; `from_start`: they start with the run,
    /// so that their first tick is near 0 too (the pipeline's stages and
    /// the collector, not a tool that attaches to a running pipeline). A
    /// tool that does not call this takes the run's last tick from the
    /// facts on the `drive` topic, if the launcher attached them.
    pub fn limit_ticks(&mut self, last_tick: u64, from_start: bool) {
        self.limits = TickLimits {
            last_tick: Some(last_tick),
            from_start,
        };
    }

    /// How the subscribers this process makes from now on are woken
    /// (`subscribe_with_wake` chooses per subscriber).
    pub fn set_reader_wake(&mut self, wake: ReaderWake) {
        self.reader_wake = wake;
    }

    /// How the subscribers this process makes are woken by default.
    pub fn reader_wake(&self) -> ReaderWake {
        self.reader_wake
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

    pub(super) fn pubsub<T: Topic + ZeroCopySend>(
        &self,
        topic: &str,
        create: bool,
    ) -> Result<PubSubFactory<Ipc2, T, ()>, ConnectError> {
        let (s, name) = self.service_name(topic)?;
        let builder = || self.node.service_builder(&name).publish_subscribe::<T>();
        if create {
            let ours = || {
                builder()
                    .max_subscribers(MAX_SUBSCRIBERS)
                    .max_publishers(MAX_PUBLISHERS)
                    .max_nodes(MAX_NODES)
                    .subscriber_max_buffer_size(self.buffer)
                    .subscriber_max_borrowed_samples(2)
                    .history_size(0)
                    .enable_safe_overflow(self.mode == Mode::RealTime)
            };
            let verifier = match &self.run_info {
                Some(info) if T::NAME == <crate::samples::DriveSample as Topic>::NAME => {
                    facts::verifier(info)
                }
                _ => None,
            };
            let res = match verifier {
                Some(v) => ours().open_or_create_with_attributes(&v).or_else(|e| {
                    // An external world created the topic before the
                    // launcher: the run goes on without the facts on it.
                    use iceoryx2::service::builder::publish_subscribe::{
                        PublishSubscribeOpenError as Open,
                        PublishSubscribeOpenOrCreateError as OpenOrCreate,
                    };
                    if !matches!(
                        e,
                        OpenOrCreate::PublishSubscribeOpenError(Open::IncompatibleAttributes)
                    ) {
                        return Err(e);
                    }
                    eprintln!(
                        "anticipate: {s} was created by another process first: the run's facts are not attached to it"
                    );
                    ours().open_or_create()
                }),
                None => ours().open_or_create(),
            };
            res.map_err(|e| ConnectError::Service {
                service: s.clone(),
                detail: domain::explain(e),
            })
        } else {
            builder().open().map_err(|e| match e {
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
            .max_listeners(EVENT_MAX_LISTENERS)
            .max_notifiers(EVENT_MAX_NOTIFIERS)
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
        let batching = outbox::Batching {
            unnotified: 0,
            notify_every: (self.buffer / 2).max(1),
        };
        self.publisher::<T>(topic, |b| b, batching)
    }

    /// A publisher of `P` on `<namespace>/<topic>`, creating the topic if
    /// needed: `configure` sets what is the payload's own (a frame's size
    /// and loans), the rest is every publisher's (lock-step backpressure
    /// that waits only for a lossless reader, `own` its payload's state).
    pub(super) fn publisher<P: Payload>(
        &self,
        topic: &str,
        configure: impl for<'a> FnOnce(PublisherBuilder<'a, P>) -> PublisherBuilder<'a, P>,
        own: P::Sending,
    ) -> Result<Outbox<P>, ConnectError> {
        let service = P::service(self, topic, true)?;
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
        let watch = P::service(self, topic, false)?;
        let publisher = configure(service.publisher_builder())
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(outbox::backpressure(handler_set, move |id| {
                outbox::listed(|f| watch.dynamic_config().list_subscribers(f), id)
            }))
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
            own,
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
        self.subscriber::<T>(topic, role, lossless, create, self.reader_wake)
    }

    /// `subscribe`, woken as `wake` says rather than as `set_reader_wake` did.
    pub fn subscribe_with_wake<T: Topic + ZeroCopySend>(
        &self,
        role: &str,
        lossless: bool,
        create: bool,
        wake: ReaderWake,
    ) -> Result<Inbox<T>, ConnectError> {
        self.subscriber::<T>(T::NAME, role, lossless, create, wake)
    }

    /// A reader of `P` on `<namespace>/<topic>` (see `subscribe`; a payload
    /// that wakes every reader, the frames, is woken per batch whatever
    /// `wake` says).
    fn subscriber<P: Payload>(
        &self,
        topic: &str,
        role: &str,
        lossless: bool,
        create: bool,
        wake: ReaderWake,
    ) -> Result<Inbox<P>, ConnectError> {
        let service = P::service(self, topic, create)?;
        let event = self.event(topic)?;
        let s = self.ns.service(topic);
        let port = |e: String| ConnectError::Port {
            service: s.clone(),
            detail: e,
        };
        let port_name = inbox::reader_port(role, lossless).map_err(|e| port(format!("{e:?}")))?;
        let subscriber = service
            .subscriber_builder()
            .name(&port_name)
            .buffer_size(P::reader_buffer(self, &service))
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let wake = match P::WAKES_EVERY_READER {
            true => ReaderWake::PerBatch,
            false => wake,
        };
        let listener = match wake {
            ReaderWake::PerBatch => Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| port(format!("{e:?}")))?,
            ),
            ReaderWake::Periodic => None,
        };
        let stream = self.stream(lossless, self.buffer, P::EVERY_TICK);
        Ok(Inbox {
            service_name: s,
            factory: service,
            subscriber,
            listener,
            stream,
            malformed: std::cell::Cell::new(0),
            last_malformed: std::cell::Cell::new(None),
        })
    }

    /// The stream bookkeeping of a new reader: a `lossless` one, of a topic
    /// with a sample at `every_tick` or not, whose buffer holds `buffer`
    /// samples (the largest jump a stream can make between two samples it
    /// takes: a real-time publisher overflows it).
    fn stream(&self, lossless: bool, buffer: usize, every_tick: bool) -> inbox::Stream {
        let last_tick = self.limits.last_tick.or_else(|| {
            let info = self
                .run_info
                .clone()
                .or_else(|| self.run_info().ok().flatten());
            info.map(|i| i.ticks.saturating_sub(1))
        });
        let origin = self.limits.from_start.then_some(0);
        let lock_step_lossless = lossless && self.mode == Mode::LockStep;
        // Lock-step loses nothing on a lossless reader: every tick of such
        // a topic is the one after the newest.
        let gate = crate::trust::TickGate::new(last_tick, Some(buffer as u64), origin)
            .exact(lock_step_lossless)
            .for_topic(every_tick);
        inbox::Stream::new(lock_step_lossless, gate)
    }

    /// The ports of `T`'s topic now, without opening one (`None`: the topic
    /// does not exist): what the bridge's side of a link waits for.
    pub fn peek<T: Topic + ZeroCopySend>(&self) -> Result<Option<TopicPorts>, ConnectError> {
        match self.pubsub::<T>(T::NAME, false) {
            Ok(f) => {
                let d = f.dynamic_config();
                let mut subscribers = Vec::new();
                d.list_subscribers(|s| {
                    subscribers.push(s.subscriber_name.as_str().to_owned());
                    CallbackProgression::Continue
                });
                Ok(Some(TopicPorts {
                    publishers: d.number_of_publishers(),
                    subscribers,
                }))
            }
            Err(ConnectError::NotRunning { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// The run's description on the `drive` topic (without subscribing, so
    /// that a launcher waiting for tools does not count this look).
    pub fn run_info(&self) -> Result<Option<RunInfo>, ConnectError> {
        let f = self.pubsub::<crate::samples::DriveSample>(
            <crate::samples::DriveSample as Topic>::NAME,
            false,
        )?;
        Ok(facts::from_attributes(f.attributes()))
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
        sweep_half_created();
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

/// A topic's ports at one moment (`Ipc::peek`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicPorts {
    /// How many publishers it has.
    pub publishers: usize,
    /// The port names of its subscribers (`lossless-` first for the lossless).
    pub subscribers: Vec<String>,
}

/// The names of the live iceoryx2 nodes of a namespace.
pub fn live_nodes(ns: &Namespace) -> Vec<String> {
    let prefix = format!("{}/", ns.as_str());
    let mut out = all_live_nodes(domain());
    out.retain(|n| n.starts_with(&prefix));
    out
}

/// The names of every live iceoryx2 node of a domain, sorted.
pub fn all_live_nodes(domain: &Domain) -> Vec<String> {
    let mut out = Vec::new();
    let _ = Node::<Ipc2>::list(&domain.config(), |state| {
        if let NodeState::Alive(view) = state
            && let Some(d) = view.details()
        {
            out.push(d.name().as_str().to_owned());
        }
        CallbackProgression::Continue
    });
    out.sort();
    out
}

/// Removes the domain's services that killed processes left half-created,
/// before anything that opens every service of the domain (its list, a
/// node's creation and its cleanup of dead nodes): iceoryx2 would wait on
/// them without end (`Domain::remove_empty_dynamic_configs`).
fn sweep_half_created() {
    domain().remove_empty_dynamic_configs(HALF_CREATED_AFTER);
}

/// The names of the services of a namespace that exist now.
pub fn live_services(ns: &Namespace) -> Vec<String> {
    let prefix = format!("{}/", ns.as_str());
    let mut out = Vec::new();
    sweep_half_created();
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
