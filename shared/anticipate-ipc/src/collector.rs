//! The launcher's collector: one lossless subscriber on every topic of the
//! graph, what it checks before the start (every service connected, as the
//! graph says) and how it feeds the `collect::RowAssembler`.

use crate::collect::RowAssembler;
use crate::graph::{self, COLLECTOR};
use crate::ipc::{ConnectError, Inbox, Input, Ipc, TransferError, Wakeable};
use crate::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveSample, EventSample, PerceptSample,
    TruthSample,
};

/// The collector's subscribers, one per topic.
pub struct Collector {
    drive: Inbox<DriveSample>,
    truth: Inbox<TruthSample>,
    percept: Inbox<PerceptSample>,
    adaptive: Inbox<AdaptiveSample>,
    control: Inbox<ControlSample>,
    detection: Inbox<DetectionSample>,
    events: Inbox<EventSample>,
}

impl Collector {
    /// Subscribes to every topic (creating them if needed).
    pub fn open(ipc: &Ipc) -> Result<Self, ConnectError> {
        Ok(Self {
            drive: ipc.subscribe(COLLECTOR, true, true)?,
            truth: ipc.subscribe(COLLECTOR, true, true)?,
            percept: ipc.subscribe(COLLECTOR, true, true)?,
            adaptive: ipc.subscribe(COLLECTOR, true, true)?,
            control: ipc.subscribe(COLLECTOR, true, true)?,
            detection: ipc.subscribe(COLLECTOR, true, true)?,
            events: ipc.subscribe(COLLECTOR, true, true)?,
        })
    }

    /// Every subscriber, in the order of `topics::ALL`.
    pub fn ports(&self) -> [&dyn Input; 7] {
        [
            &self.drive,
            &self.truth,
            &self.percept,
            &self.adaptive,
            &self.control,
            &self.detection,
            &self.events,
        ]
    }

    /// What the launcher's wait loop sleeps on.
    pub fn wakeables(&self) -> Vec<&dyn Wakeable> {
        self.ports().into_iter().map(|p| p.wakeable()).collect()
    }

    /// Which service is not connected yet, if any: every topic needs its
    /// writer and the readers the graph names, plus this collector; `tools`
    /// more readers are awaited on `drive` (the topic `record` opens last).
    pub fn missing(&self, tools: usize) -> Option<&'static str> {
        for p in self.ports() {
            let readers = graph::readers_of_topic(p.topic()).count() + 1;
            if p.publishers() == 0 || p.subscribers() < readers {
                return graph::writer_of(p.topic());
            }
        }
        let drive: &dyn Input = &self.drive;
        let drive_readers = graph::readers_of_topic(drive.topic()).count() + 1;
        (self.drive.subscribers() < drive_readers + tools).then_some("the tools (--wait-for-tools)")
    }

    /// Connects to every publisher now (before the first sample).
    pub fn connect(&self) -> Result<(), ConnectError> {
        self.ports().iter().try_for_each(|p| p.reconnect())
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
            .iter()
            .filter(|p| p.lost() > 0)
            .map(|p| (p.service_name().to_owned(), p.lost()))
            .collect()
    }

    /// Hands every waiting sample to `asm`; returns how many events came.
    pub fn drain(&self, asm: &mut RowAssembler) -> Result<u64, TransferError> {
        self.drive.take_all(|s| asm.drive(s))?;
        self.truth.take_all(|s| asm.truth(s))?;
        self.percept.take_all(|s| asm.percept(s))?;
        self.adaptive.take_all(|s| asm.adaptive(s))?;
        self.control.take_all(|s| asm.control(s))?;
        self.detection.take_all(|s| asm.detection(s))?;
        let events = self.events.take_all(|_| ())?;
        Ok(events as u64)
    }
}
