//! The pipeline as data: one row per service, with the topics it reads (and
//! how) and the topics it writes. The launcher's readiness and connection
//! checks, the collector, the restart bookkeeping, the stage runner's check
//! of each stage's ports and the test against docs/topics.md all derive from
//! `GRAPH`; adding a stage is one row here and one `Stage` impl.
//!
//! A row or a read may hold only with the camera (`When`): a scenario with
//! a `[camera]` adds `ball-tracker` between the world's frames and the
//! delay line, which then reads `measured` instead of `drive`. A run's
//! pipeline is its scenario's (`Pipeline::of`), and every question about
//! who writes or reads what is asked of a `Pipeline`; a run's `Plan` holds
//! its pipeline and where each service runs. `SERVICES` lists every
//! service either pipeline has (the binaries).

use crate::topics::{
    ADAPTIVE, ALL, CONTROL, DETECTION, DRIVE, EVENTS, FRAME, MEASURED, PERCEPT, TRUTH, same,
};

/// When a row or a read is part of a run's pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum When {
    /// In every run.
    Always,
    /// Only when the scenario has a `[camera]`.
    Camera,
    /// Only when it has none (the report's experiment as printed).
    NoCamera,
    /// Only when the world is simulated (no `[source]`).
    Simulated,
    /// Only when the frames come from outside (`[source]`: a bag).
    Source,
}

impl When {
    /// Whether it holds in a run of pipeline `p`.
    pub const fn holds(self, p: Pipeline) -> bool {
        match self {
            Self::Always => true,
            Self::Camera => p.camera,
            Self::NoCamera => !p.camera,
            Self::Simulated => p.simulated,
            Self::Source => !p.simulated,
        }
    }
}

/// One of the three pipelines `GRAPH` describes: the report's, the one
/// with the camera and its tracker, and the one whose frames come from
/// outside (a bag: `camera-source` instead of `world-simulator`, no ground
/// truth). A run's is its scenario's (`Pipeline::of`); whoever reads the
/// scenario says it, and every question about the graph is asked of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pipeline {
    /// With the camera and its tracker.
    pub camera: bool,
    /// With `world-simulator` (and so `drive` and `truth`, the ground
    /// truth); false: `camera-source` gives the frames.
    pub simulated: bool,
}

impl Default for Pipeline {
    fn default() -> Self {
        Self::REPORT
    }
}

impl Pipeline {
    /// The report's pipeline (no `[camera]`).
    pub const REPORT: Self = Self {
        camera: false,
        simulated: true,
    };
    /// The pipeline with the camera and its tracker.
    pub const CAMERA: Self = Self {
        camera: true,
        simulated: true,
    };
    /// The camera's pipeline on frames from outside (`[source]`).
    pub const RECORDED: Self = Self {
        camera: true,
        simulated: false,
    };

    /// The pipeline of a run of `scenario`.
    pub fn of(scenario: &anticipate_model::Scenario) -> Self {
        Self {
            camera: scenario.camera.is_some(),
            simulated: scenario.source.is_none(),
        }
    }

    /// The pipeline of a run known by its facts (a recording's metadata,
    /// another host's launcher's answer).
    pub fn of_run(info: &anticipate_model::output::RunInfo) -> Self {
        Self {
            camera: info.camera,
            simulated: info.ground_truth || !info.camera,
        }
    }

    /// The pipeline of a run's facts, if a tool has them (the report's
    /// without).
    pub fn of_facts(info: Option<&anticipate_model::output::RunInfo>) -> Self {
        info.map_or(Self::REPORT, Self::of_run)
    }

    /// The topic a tool reads last when it attaches (a lock-step launcher
    /// waiting for tools counts them there): the first the pipeline writes,
    /// `drive`, or `measured` without a simulated world.
    pub fn attach_topic(self) -> &'static str {
        self.topics().next().unwrap_or(DRIVE)
    }

    /// Its rows, in start order.
    pub fn rows(self) -> impl Iterator<Item = &'static Row> {
        GRAPH.iter().filter(move |r| r.when.holds(self))
    }

    /// Its services, in start order.
    pub fn services(self) -> impl Iterator<Item = &'static str> {
        self.rows().map(|r| r.service)
    }

    /// The topics `row` reads in it, in row order.
    pub fn reads(self, row: &'static Row) -> impl Iterator<Item = &'static Read> {
        row.reads.iter().filter(move |r| r.when.holds(self))
    }

    /// The topics `row` writes in it (`frame` only with the camera).
    pub fn writes(self, row: &'static Row) -> impl Iterator<Item = &'static str> {
        row.writes
            .iter()
            .copied()
            .filter(move |w| *w != FRAME || self.camera)
    }

    /// Its topics of fixed-size samples, in the order the rows write them
    /// (`frame`, whose samples are not, aside).
    pub fn topics(self) -> impl Iterator<Item = &'static str> {
        self.rows()
            .flat_map(move |r| self.writes(r).filter(|w| *w != FRAME))
    }

    /// The service that writes `topic`.
    pub fn writer_of(self, topic: &str) -> Option<&'static str> {
        self.rows()
            .find(|r| self.writes(r).any(|w| w == topic))
            .map(|r| r.service)
    }

    /// The services that read `topic` (the collector aside).
    pub fn readers_of_topic(self, topic: &str) -> impl Iterator<Item = &'static str> + '_ {
        self.rows()
            .filter(move |r| self.reads(r).any(|i| i.topic == topic))
            .map(|r| r.service)
    }

    /// The services that read any of `service`'s topics (the collector
    /// aside): whom a restarted service must wait for.
    pub fn readers_of(self, service: &str) -> Vec<&'static str> {
        let writes: Vec<&str> = row(service).map_or(Vec::new(), |r| self.writes(r).collect());
        self.rows()
            .filter(|r| self.reads(r).any(|i| writes.contains(&i.topic)))
            .map(|r| r.service)
            .collect()
    }

    /// Whether `row` is its source (no upstream input): it waits for the
    /// launcher's `start` event before its first output.
    pub fn is_source(self, row: &'static Row) -> bool {
        self.reads(row).all(|r| r.role == Role::Feedback)
    }

    /// Whether the sample of `topic` of a tick is made, through one stage
    /// or more, from the sample of `from` of the same tick (reads with
    /// `same_tick`), so that it is always published after it.
    pub fn made_from(self, topic: &str, from: &str) -> bool {
        self.made_from_within(topic, from, GRAPH.len())
    }

    /// `made_from` through at most `hops` stages (same-tick reads form no
    /// cycle: a sample is not made from itself; the bound keeps a wrong row
    /// from recursing for ever, and the tests check it).
    fn made_from_within(self, topic: &str, from: &str, hops: usize) -> bool {
        hops > 0
            && self
                .rows()
                .filter(|r| self.reads(r).any(|i| i.topic == from && i.same_tick))
                .any(|r| {
                    self.writes(r)
                        .any(|w| w == topic || self.made_from_within(topic, w, hops - 1))
                })
    }

    /// Which of `row`'s inputs must wake it, in the order of `reads`: all
    /// but one that another input is made from (anticipating-response's
    /// `percept`: `adaptive` of a tick is published only after its percept,
    /// so whenever `adaptive` wakes the stage the percept is already there,
    /// and a wake-up per percept would be wasted).
    pub fn wakes(self, row: &'static Row) -> Vec<bool> {
        self.reads(row)
            .map(|x| {
                !self
                    .reads(row)
                    .any(|y| y.topic != x.topic && self.made_from(y.topic, x.topic))
            })
            .collect()
    }

    /// Whether `topic` must wake the launcher's collector in lock-step:
    /// unless another topic is made from it in the same tick (`percept`,
    /// `adaptive`: their samples of a tick are in by the time `control` and
    /// `detection` of that tick wake the collector, which then drains every
    /// topic).
    pub fn wakes_collector(self, topic: &str) -> bool {
        !self
            .topics()
            .any(|y| y != topic && self.made_from(y, topic))
    }
}

/// How a stage reads a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// From upstream: the stage waits (at start-up) for the topic's
    /// publisher before it creates its own publishers, so that "every
    /// publisher exists" implies "every upstream reader is connected".
    Upstream,
    /// Closes the control loop (the world's `control`): its publisher comes
    /// later, so it is not waited for. A stage that reads only such topics
    /// is the pipeline's source: it starts on the launcher's `start` event.
    Feedback,
}

/// One topic a stage reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Read {
    /// The topic's name (`topics::Topic::NAME`).
    pub topic: &'static str,
    /// How it is read.
    pub role: Role,
    /// Whether the stage's output of a tick is made from this input's
    /// sample of the same tick (`made_from`): not so for the delay line
    /// (the percept of tick k is made from the drive of k - delay_ticks) nor
    /// for the loop's feedback (u(k) moves the world to x(k + 1)).
    pub same_tick: bool,
    /// In which runs the stage reads it.
    pub when: When,
}

/// One service of the pipeline (where it runs in a given run is its
/// `Placement` in that run's `Plan`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Row {
    /// The service's name: its binary, its iceoryx2 node `<namespace>/<service>`
    /// and the role (port name) of its subscribers.
    pub service: &'static str,
    /// The topics it reads, in the order its `Stage::Inputs` lists them.
    pub reads: &'static [Read],
    /// The topics it writes, in the order its `Stage::Outputs` lists them
    /// (`frame` only with the camera).
    pub writes: &'static [&'static str],
    /// In which runs it is there.
    pub when: When,
}

const fn up(topic: &'static str) -> Read {
    Read {
        topic,
        role: Role::Upstream,
        same_tick: true,
        when: When::Always,
    }
}

/// The delay line's input: read in the tick it is, delayed by the stage.
const fn delayed(topic: &'static str, when: When) -> Read {
    Read {
        topic,
        role: Role::Upstream,
        same_tick: false,
        when,
    }
}

/// The loop's feedback to its source: u(k) moves the world (or, open loop
/// on a bag, paces it) to tick k + 1.
const FEEDBACK: Read = Read {
    topic: CONTROL,
    role: Role::Feedback,
    same_tick: false,
    when: When::Always,
};

/// The pipeline of the report's figure 1, in start order, with the camera's
/// tracker where the camera puts it.
pub const GRAPH: [Row; 7] = [
    Row {
        service: "world-simulator",
        reads: &[FEEDBACK],
        writes: &[DRIVE, TRUTH, FRAME],
        when: When::Simulated,
    },
    Row {
        service: "camera-source",
        reads: &[FEEDBACK],
        writes: &[FRAME],
        when: When::Source,
    },
    Row {
        service: "ball-tracker",
        reads: &[up(FRAME)],
        writes: &[MEASURED],
        when: When::Camera,
    },
    Row {
        service: "delayed-perception",
        reads: &[
            delayed(DRIVE, When::NoCamera),
            delayed(MEASURED, When::Camera),
        ],
        writes: &[PERCEPT],
        when: When::Always,
    },
    Row {
        service: "adaptive-response",
        reads: &[up(PERCEPT)],
        writes: &[ADAPTIVE],
        when: When::Always,
    },
    Row {
        service: "anticipating-response",
        reads: &[up(PERCEPT), up(ADAPTIVE)],
        writes: &[CONTROL],
        when: When::Always,
    },
    Row {
        service: "event-detector",
        reads: &[up(ADAPTIVE)],
        writes: &[DETECTION, EVENTS],
        when: When::Always,
    },
];

// The rows write exactly the registry's topics, in its order (and `frame`).
const _: () = {
    let mut n = 0;
    let mut i = 0;
    while i < GRAPH.len() {
        let mut j = 0;
        while j < GRAPH[i].writes.len() {
            // `frame` is no `Topic` (its samples have no fixed size).
            if !same(GRAPH[i].writes[j], FRAME) {
                assert!(
                    n < ALL.len() && same(GRAPH[i].writes[j], ALL[n]),
                    "the graph must write the registry's topics, in its order"
                );
                n += 1;
            }
            j += 1;
        }
        i += 1;
    }
    assert!(n == ALL.len(), "a topic of the registry that nobody writes");
};

/// The services, in start order.
pub const SERVICES: [&str; GRAPH.len()] = {
    let mut names = [""; GRAPH.len()];
    let mut i = 0;
    while i < GRAPH.len() {
        names[i] = GRAPH[i].service;
        i += 1;
    }
    names
};

/// The role (subscriber port name) of the launcher's collector, which
/// reads every topic of the graph.
pub const COLLECTOR: &str = "collector";

/// The row of a service (of either pipeline).
pub fn row(service: &str) -> Option<&'static Row> {
    GRAPH.iter().find(|r| r.service == service)
}

/// A service's index in `SERVICES` (the event id of its restart answers).
pub fn index_of(service: &str) -> Option<usize> {
    SERVICES.iter().position(|s| *s == service)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOTH: [Pipeline; 2] = [Pipeline::REPORT, Pipeline::CAMERA];

    #[test]
    fn every_topic_has_one_writer_and_every_read_topic_is_written() {
        for p in BOTH {
            let mut all: Vec<_> = p.rows().flat_map(|r| p.writes(r)).collect();
            let n = all.len();
            all.sort_unstable();
            all.dedup();
            assert_eq!(all.len(), n, "a topic with two writers: {all:?}");
            for r in p.rows() {
                for i in p.reads(r) {
                    assert!(all.contains(&i.topic), "{} reads {}", r.service, i.topic);
                }
            }
        }
    }

    #[test]
    fn an_input_another_input_is_made_from_does_not_wake_its_stage() {
        let wakes = |p: Pipeline| -> Vec<(&str, Vec<bool>)> {
            p.rows().map(|r| (r.service, p.wakes(r))).collect()
        };
        let paper = [
            ("world-simulator", vec![true]),
            ("delayed-perception", vec![true]),
            ("adaptive-response", vec![true]),
            ("anticipating-response", vec![false, true]),
            ("event-detector", vec![true]),
        ];
        assert_eq!(wakes(BOTH[0]), paper);
        let mut camera = paper.to_vec();
        camera.insert(1, ("ball-tracker", vec![true]));
        assert_eq!(wakes(BOTH[1]), camera);
    }

    #[test]
    fn only_topics_no_other_is_made_from_in_the_same_tick_wake_the_collector() {
        let p = Pipeline::REPORT;
        for t in p.topics() {
            assert!(!p.made_from(t, t), "{t} is made from itself");
        }
        assert!(p.made_from("control", "percept"));
        assert!(p.made_from("events", "percept"));
        assert!(!p.made_from("percept", "drive"), "the delay line");
        assert!(!p.made_from("drive", "control"), "the loop's feedback");
        let wake: Vec<(&str, bool)> = p.topics().map(|t| (t, p.wakes_collector(t))).collect();
        assert_eq!(
            wake,
            [
                ("drive", true),
                ("truth", true),
                ("percept", false),
                ("adaptive", false),
                ("control", true),
                ("detection", true),
                ("events", true),
            ]
        );
        let cam = BOTH[1];
        assert!(cam.made_from(MEASURED, FRAME), "the tracker's output");
        assert!(!cam.made_from(PERCEPT, MEASURED), "the delay line");
        assert_eq!(
            cam.topics().collect::<Vec<_>>(),
            [
                "drive",
                "truth",
                "measured",
                "percept",
                "adaptive",
                "control",
                "detection",
                "events"
            ]
        );
    }

    #[test]
    fn the_world_is_the_only_source_and_readers_follow_from_the_rows() {
        let p = Pipeline::REPORT;
        for q in BOTH {
            let sources: Vec<_> = q.rows().filter(|r| q.is_source(r)).collect();
            assert_eq!(sources.len(), 1);
            assert_eq!(sources[0].service, "world-simulator");
        }
        assert_eq!(
            p.readers_of("delayed-perception"),
            ["adaptive-response", "anticipating-response"]
        );
        assert_eq!(p.readers_of("anticipating-response"), ["world-simulator"]);
        assert!(p.readers_of("event-detector").is_empty());
        assert_eq!(p.readers_of_topic("truth").count(), 0);
        assert_eq!(
            p.readers_of_topic("drive").collect::<Vec<_>>(),
            ["delayed-perception"]
        );
        // With the camera nothing in the loop reads the drive's true state:
        // the delay line reads what the tracker made of the frames.
        let cam = BOTH[1];
        assert_eq!(cam.readers_of_topic(DRIVE).count(), 0);
        assert_eq!(
            cam.readers_of_topic(FRAME).collect::<Vec<_>>(),
            ["ball-tracker"]
        );
        assert_eq!(
            cam.readers_of_topic(MEASURED).collect::<Vec<_>>(),
            ["delayed-perception"]
        );
        assert_eq!(cam.writer_of(FRAME), Some("world-simulator"));
        assert_eq!(p.writer_of(FRAME), None, "no frames without the camera");
        assert_eq!(BOTH[1].readers_of("world-simulator"), ["ball-tracker"]);
        assert!(!p.services().any(|s| s == "ball-tracker"));
        assert_eq!(cam.services().count(), SERVICES.len() - 1);
        assert!(!cam.services().any(|s| s == "camera-source"));
    }

    /// On frames from outside `camera-source` is the source instead of the
    /// world: no `drive`, no `truth`, and the rest as with the camera.
    #[test]
    fn frames_from_outside_replace_the_world_and_its_ground_truth() {
        let r = Pipeline::RECORDED;
        let sources: Vec<_> = r.rows().filter(|row| r.is_source(row)).collect();
        assert_eq!(sources.len(), 1);
        assert_eq!(sources[0].service, "camera-source");
        assert!(!r.services().any(|s| s == "world-simulator"));
        assert_eq!(r.writer_of(FRAME), Some("camera-source"));
        assert_eq!(r.writer_of(DRIVE), None);
        assert_eq!(r.writer_of(TRUTH), None);
        assert_eq!(r.attach_topic(), MEASURED);
        assert_eq!(Pipeline::CAMERA.attach_topic(), DRIVE);
        let cam: Vec<_> = Pipeline::CAMERA
            .services()
            .filter(|s| *s != "world-simulator")
            .collect();
        let rec: Vec<_> = r.services().filter(|s| *s != "camera-source").collect();
        assert_eq!(cam, rec);
        assert_eq!(r.readers_of("anticipating-response"), ["camera-source"]);
    }

    /// docs/topics.md's table says who publishes and who reads each topic:
    /// it must say what this table says.
    #[test]
    fn docs_topics_md_lists_the_graph() {
        let doc = include_str!("../../../docs/topics.md");
        let p = Pipeline::REPORT;
        for topic in p.topics() {
            let cell = format!("| `{topic}` |");
            let line = doc
                .lines()
                .find(|l| l.starts_with(&cell))
                .unwrap_or_else(|| panic!("docs/topics.md has no row for {topic}"));
            let cols: Vec<&str> = line.split('|').map(str::trim).collect();
            // | topic | type | published by | read by (pipeline) | rate |
            assert_eq!(Some(cols[3]), p.writer_of(topic), "publisher of {topic}");
            let mut want: Vec<&str> = p.readers_of_topic(topic).collect();
            want.push(COLLECTOR);
            let listed: Vec<&str> = cols[4]
                .split([',', '('])
                .map(str::trim)
                .map(|s| s.trim_end_matches(" only"))
                .filter(|s| want.contains(s) || SERVICES.contains(s))
                .collect();
            assert_eq!(listed, want, "readers of {topic} in docs/topics.md");
        }
        // The camera's topics: their writer first in its cell, their readers.
        let cam = Pipeline::CAMERA;
        for topic in [FRAME, MEASURED] {
            let cell = format!("| `{topic}` |");
            let line = doc.lines().find(|l| l.starts_with(&cell));
            let cols: Vec<&str> = line.unwrap_or_default().split('|').map(str::trim).collect();
            let writer = cols.get(3).and_then(|c| c.split(' ').next());
            assert_eq!(writer, cam.writer_of(topic), "publisher of {topic}");
            let mut want: Vec<&str> = cam.readers_of_topic(topic).collect();
            if topic == MEASURED {
                want.push(COLLECTOR);
            }
            let listed: Vec<&str> = cols.get(4).map_or(vec![], |c| c.split(", ").collect());
            assert_eq!(listed, want, "readers of {topic} in docs/topics.md");
        }
    }
}

/// The subscriber role of a zenoh bridge: on its host it reads a topic for
/// every reader placed on the other side of the link.
pub const BRIDGE: &str = "bridge";

/// Where a service of a run runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// The launcher spawns it (and restarts it under `--restart`).
    Spawned,
    /// Someone else starts it (`launch --external`): our binary by hand, or
    /// any process that opens the row's ports; the launcher waits for it.
    External,
    /// It runs on another host (`launch --remote`, `anticipate serve` there),
    /// its topics carried by the zenoh bridge.
    Remote,
}

/// A run's graph: its pipeline, and every row with its placement.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    pipeline: Pipeline,
    placements: [Placement; GRAPH.len()],
}

impl Plan {
    /// Every service of `pipeline` spawned here.
    pub fn spawned(pipeline: Pipeline) -> Self {
        Self {
            pipeline,
            placements: [Placement::Spawned; GRAPH.len()],
        }
    }

    /// Every service spawned but `external` ones; an unknown name is an
    /// error naming the services there are.
    pub fn with_external(pipeline: Pipeline, external: &[String]) -> Result<Self, String> {
        Self::new(pipeline, external, &[])
    }

    /// Every service spawned but the `external` and the `remote` ones
    /// (`--external`, `--remote`); a service in both, or an unknown one, is
    /// an error.
    pub fn new(pipeline: Pipeline, external: &[String], remote: &[String]) -> Result<Self, String> {
        let mut plan = Self::spawned(pipeline);
        for (flag, names, p) in [
            ("--external", external, Placement::External),
            ("--remote", remote, Placement::Remote),
        ] {
            for name in names {
                let i = index_of(name).ok_or_else(|| {
                    format!(
                        "{flag} {name:?} is not a service; the services are {}",
                        SERVICES.join(", ")
                    )
                })?;
                if plan.placements[i] != Placement::Spawned && plan.placements[i] != p {
                    return Err(format!("{name} cannot be both --external and --remote"));
                }
                plan.placements[i] = p;
            }
        }
        Ok(plan)
    }

    /// The plan of the host that serves `served` (`anticipate serve`): those
    /// spawned there, every other service remote from it.
    pub fn served(pipeline: Pipeline, served: &[&str]) -> Self {
        let mut plan = Self {
            pipeline,
            placements: [Placement::Remote; GRAPH.len()],
        };
        for s in served {
            if let Some(i) = index_of(s) {
                plan.placements[i] = Placement::Spawned;
            }
        }
        plan
    }

    /// The run's pipeline.
    pub fn pipeline(&self) -> Pipeline {
        self.pipeline
    }

    /// Where `service` runs (an unknown one: spawned).
    pub fn placement(&self, service: &str) -> Placement {
        index_of(service).map_or(Placement::Spawned, |i| self.placements[i])
    }

    /// Whether `service` runs on this host (spawned or external).
    pub fn here(&self, service: &str) -> bool {
        self.placement(service) != Placement::Remote
    }

    /// The services of the run's pipeline of one placement, in graph order.
    pub fn services(&self, p: Placement) -> impl Iterator<Item = &'static str> + '_ {
        let pipeline = self.pipeline;
        GRAPH
            .iter()
            .zip(&self.placements)
            .filter(move |(r, q)| **q == p && r.when.holds(pipeline))
            .map(|(r, _)| r.service)
    }

    /// Whether any service is remote (the run needs a bridge).
    pub fn has_remote(&self) -> bool {
        self.placements.contains(&Placement::Remote)
    }

    /// The readers of `topic` on this host, by subscriber role: each
    /// service here, and, for a topic written here, `BRIDGE` once if a
    /// reader is on the other side (a remote service, or the collector when
    /// it is not here).
    pub fn readers_here(&self, topic: &str, collector_here: bool) -> Vec<&'static str> {
        let p = self.pipeline;
        let mut here: Vec<&'static str> =
            p.readers_of_topic(topic).filter(|r| self.here(r)).collect();
        // Readers away get the topic from the bridge of the writer's host.
        let away = self.here(p.writer_of(topic).unwrap_or_default())
            && (p.readers_of_topic(topic).any(|r| !self.here(r)) || !collector_here);
        if collector_here {
            here.push(COLLECTOR);
        }
        if away {
            here.push(BRIDGE);
        }
        here
    }
}

#[cfg(test)]
mod plan_tests {
    use super::*;

    #[test]
    fn a_remote_reader_is_one_bridge_reader_on_each_side() {
        let p = Pipeline::REPORT;
        let plan = Plan::new(p, &[], &["adaptive-response".to_owned()])
            .unwrap_or_else(|_| Plan::spawned(p));
        assert_eq!(
            plan.readers_here("percept", true),
            ["anticipating-response", COLLECTOR, BRIDGE]
        );
        assert_eq!(
            plan.readers_here("adaptive", true),
            ["anticipating-response", "event-detector", COLLECTOR]
        );
        let there = Plan::served(p, &["adaptive-response"]);
        assert_eq!(there.readers_here("percept", false), ["adaptive-response"]);
        assert_eq!(there.readers_here("adaptive", false), [BRIDGE]);
        assert!(!there.here("event-detector"));
        assert!(
            Plan::new(
                p,
                &["event-detector".to_owned()],
                &["event-detector".to_owned()]
            )
            .is_err()
        );
        assert!(Plan::new(p, &[], &["camera".to_owned()]).is_err());
    }
}
