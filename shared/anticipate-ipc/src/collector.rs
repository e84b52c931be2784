//! The launcher's collector: one lossless subscriber on every topic of the
//! run's pipeline (from the registry: nothing here names a topic but the
//! one tools are counted on), what it checks before the start (every
//! service connected, as the graph says) and how it feeds the
//! `collect::RowAssembler`.

use crate::collect::RowAssembler;
use crate::graph::{self, COLLECTOR};
use crate::graph::{Pipeline, Plan};
use crate::ipc::{
    ConnectError, Inbox, Input, Ipc, LOSSLESS_PREFIX, ReaderWake, TopicPorts, TransferError,
    Wakeable, Wire,
};
use crate::topics::{self, Topic, Visit};

/// What the launcher still waits for before the start.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Missing {
    /// The service (or "the tools").
    pub service: &'static str,
    /// What of it is missing, e.g. `no publisher on anticipate/drive yet`.
    pub what: String,
}

impl std::fmt::Display for Missing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.service, self.what)
    }
}

/// The collector's subscribers, one per topic of the run's pipeline, in
/// the registry's order.
pub struct Collector {
    readers: Vec<Box<dyn Reader>>,
    /// The run's pipeline.
    pipeline: Pipeline,
    /// Without a simulated world: the `drive` topic held open for the
    /// run's facts.
    _facts: Option<Inbox<crate::samples::DriveSample>>,
}

/// One of the collector's subscribers, whatever its topic's sample type.
trait Reader {
    /// Its port.
    fn input(&self) -> &dyn Input;
    /// Hands every waiting sample to `asm`; returns how many came of a
    /// topic without a sample at every tick (the events), else 0.
    fn drain_into(&self, asm: &mut RowAssembler) -> Result<u64, TransferError>;
}

impl<T: Wire> Reader for Inbox<T> {
    fn input(&self) -> &dyn Input {
        self
    }

    fn drain_into(&self, asm: &mut RowAssembler) -> Result<u64, TransferError> {
        let n = self.take_all(|s| asm.add(s))?;
        Ok(if T::EVERY_TICK { 0 } else { n as u64 })
    }
}

/// What is not connected yet on one host, if anything, as `plan` places
/// the services: every topic that a service here writes or reads (every
/// topic, where the collector is) needs a publisher (its writer, or the
/// bridge for a writer on the other side) and every reader here by role
/// (`Plan::readers_here`). `ports` gives a topic's ports (`None` inside:
/// the topic does not exist yet), `service` its iceoryx2 service name.
pub fn missing_here(
    plan: &Plan,
    collector_here: bool,
    ports: impl Fn(&str) -> Option<Option<TopicPorts>>,
    service: impl Fn(&str) -> String,
) -> Option<Missing> {
    let pipeline = plan.pipeline();
    for topic in pipeline.topics() {
        let writer = pipeline.writer_of(topic).unwrap_or_default();
        let touched = collector_here
            || plan.here(writer)
            || pipeline.readers_of_topic(topic).any(|r| plan.here(r));
        if !touched {
            continue;
        }
        let now = ports(topic).flatten();
        let publishers = now.as_ref().map_or(0, |p| p.publishers);
        if publishers == 0 {
            return Some(Missing {
                service: writer,
                what: format!("no publisher on {} yet", service(topic)),
            });
        }
        let names: Vec<String> = now
            .map(|p| p.subscribers)
            .unwrap_or_default()
            .into_iter()
            .map(|n| n.strip_prefix(LOSSLESS_PREFIX).unwrap_or(&n).to_owned())
            .collect();
        let ours = [graph::COLLECTOR, graph::BRIDGE];
        let roles = plan.readers_here(topic, collector_here);
        let not_subscribed = |who: &'static str| Missing {
            service: who,
            what: format!("not subscribed to {} yet", service(topic)),
        };
        // The launcher's own readers by name; a missing bridge reader
        // stands for the first reader away.
        if let Some(r) = roles
            .iter()
            .find(|r| ours.contains(r) && !names.iter().any(|n| n == *r))
        {
            let who = match *r {
                graph::BRIDGE => pipeline
                    .readers_of_topic(topic)
                    .find(|r| !plan.here(r))
                    .unwrap_or(graph::COLLECTOR),
                _ => graph::COLLECTOR,
            };
            return Some(not_subscribed(who));
        }
        // The services' by number: an external process may not name its
        // ports (iceoryx2's bindings leave them unnamed); by name, to say who.
        let services: Vec<&'static str> = roles
            .iter()
            .copied()
            .filter(|r| !ours.contains(r))
            .collect();
        let others = names.iter().filter(|n| !ours.contains(&n.as_str())).count();
        if others < services.len() {
            let who = services
                .iter()
                .copied()
                .find(|r| !names.iter().any(|n| n == r))
                .or(services.first().copied())
                .unwrap_or(graph::COLLECTOR);
            return Some(not_subscribed(who));
        }
    }
    None
}

/// The collector's lossless subscriber on `T`'s topic, woken as `ipc` says
/// (per batch in lock-step, periodic in real time), or periodic where
/// another topic is made from it (`Pipeline::wakes_collector`): whatever
/// wakes the collector then finds its samples of that tick in.
fn subscribe<T: Wire>(ipc: &Ipc, pipeline: Pipeline) -> Result<Inbox<T>, ConnectError> {
    let wake = match pipeline.wakes_collector(T::NAME) {
        true => ipc.reader_wake(),
        false => ReaderWake::Periodic,
    };
    ipc.subscribe_with_wake(COLLECTOR, true, true, wake)
}

/// Subscribes to each topic of a pipeline as the registry visits them.
struct Subscriber<'a> {
    ipc: &'a Ipc,
    pipeline: Pipeline,
    readers: Vec<Box<dyn Reader>>,
    failed: Option<ConnectError>,
}

impl Visit for Subscriber<'_> {
    fn topic<T: Topic>(&mut self, _rust_name: &'static str) {
        if self.failed.is_some() || !self.pipeline.topics().any(|t| t == T::NAME) {
            return;
        }
        match subscribe::<T>(self.ipc, self.pipeline) {
            Ok(inbox) => self.readers.push(Box::new(inbox)),
            Err(e) => self.failed = Some(e),
        }
    }
}

impl Collector {
    /// Subscribes to every topic of the run's pipeline (creating them if
    /// needed).
    pub fn open(ipc: &Ipc, pipeline: Pipeline) -> Result<Self, ConnectError> {
        let mut s = Subscriber {
            ipc,
            pipeline,
            readers: Vec::new(),
            failed: None,
        };
        topics::visit(&mut s);
        if let Some(e) = s.failed {
            return Err(e);
        }
        // The run's facts travel on `drive`'s attributes (`Ipc::run_info`):
        // a run without a simulated world has no `drive` to read, so the
        // launcher holds the topic open for them.
        let facts = match pipeline.simulated {
            true => None,
            false => Some(ipc.subscribe::<crate::samples::DriveSample>("facts", false, true)?),
        };
        Ok(Self {
            readers: s.readers,
            pipeline,
            _facts: facts,
        })
    }

    /// The run's pipeline, whose topics it reads.
    pub fn pipeline(&self) -> Pipeline {
        self.pipeline
    }

    /// Every subscriber, in the order of the pipeline's topics.
    pub fn ports(&self) -> Vec<&dyn Input> {
        self.readers.iter().map(|r| r.input()).collect()
    }

    /// What the launcher's wait loop sleeps on.
    pub fn wakeables(&self) -> Vec<&dyn Wakeable> {
        self.ports().into_iter().map(|p| p.wakeable()).collect()
    }

    /// What is not connected yet, if anything: every topic needs its writer
    /// and the readers the graph names (one bridge for those `plan` places
    /// on another host), plus this collector; `tools` more readers are
    /// awaited on `drive` (the topic `record` opens last).
    pub fn missing(&self, tools: usize, plan: &Plan) -> Option<Missing> {
        let ports = |topic: &str| {
            let p = self.ports().into_iter().find(|p| p.topic() == topic)?;
            Some(TopicPorts {
                publishers: p.publishers(),
                subscribers: p.subscriber_names(),
            })
        };
        if let Some(m) = missing_here(plan, true, |t| Some(ports(t)), |t| self.service_of(t)) {
            return Some(m);
        }
        let attach = self.pipeline.attach_topic();
        let drive = self.ports().into_iter().find(|p| p.topic() == attach)?;
        let drive_readers = plan.readers_here(drive.topic(), true).len();
        (drive.subscribers() < drive_readers + tools).then(|| Missing {
            service: "the tools (--wait-for-tools)",
            what: format!(
                "{} of {tools} subscribed to {}",
                drive.subscribers().saturating_sub(drive_readers),
                drive.service_name()
            ),
        })
    }

    fn service_of(&self, topic: &str) -> String {
        self.ports()
            .into_iter()
            .find(|p| p.topic() == topic)
            .map_or_else(|| topic.to_owned(), |p| p.service_name().to_owned())
    }

    /// A topic of `service` that has no publisher any more, if any: the
    /// service is gone (once iceoryx2 has cleaned up its dead node).
    pub fn unpublished(&self, service: &str) -> Option<&str> {
        let writes = graph::row(service)?.writes;
        self.ports()
            .into_iter()
            .find(|p| writes.contains(&p.topic()) && p.publishers() == 0)
            .map(|p| p.service_name())
    }

    /// Connects to every publisher now (before the first sample).
    pub fn connect(&self) -> Result<(), ConnectError> {
        self.ports().into_iter().try_for_each(|p| p.reconnect())
    }

    /// The newest tick the collector has of `service`'s first output.
    pub fn output_of(&self, service: &str) -> Option<u64> {
        let topic = graph::row(service)?.writes.first()?;
        let port = self.ports().into_iter().find(|p| p.topic() == *topic)?;
        port.position().last_tick
    }

    /// Samples lost per topic (sequence gaps), topics without losses left out.
    pub fn lost(&self) -> Vec<(String, u64)> {
        self.ports()
            .into_iter()
            .filter(|p| p.lost() > 0)
            .map(|p| (p.service_name().to_owned(), p.lost()))
            .collect()
    }

    /// The collector's refusals by reason (summary.json's
    /// `samples_refused.collector`): its readers' for their tick, over all
    /// topics (`trust::Refusal::name`), and `row_window`: the row
    /// assembler's `rows` (samples further ahead than the rows it holds).
    pub fn refused_by_reason(&self, rows: u64) -> std::collections::BTreeMap<String, u64> {
        let mut all = [0; 3];
        for p in self.ports() {
            all.iter_mut().zip(p.refused()).for_each(|(a, n)| *a += n);
        }
        let mut out: std::collections::BTreeMap<String, u64> = crate::trust::Refusal::ALL
            .iter()
            .zip(all)
            .filter(|(_, n)| *n > 0)
            .map(|(r, n)| (r.name().to_owned(), n))
            .collect();
        if rows > 0 {
            out.insert("row_window".to_owned(), rows);
        }
        out
    }

    /// Hands every waiting sample to `asm`; returns how many events came.
    pub fn drain(&self, asm: &mut RowAssembler) -> Result<u64, TransferError> {
        self.readers
            .iter()
            .try_fold(0, |n, r| Ok(n + r.drain_into(asm)?))
    }
}
