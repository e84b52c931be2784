//! The pipeline's topics: one name and one sample type each, under a
//! namespace prefix (`<namespace>/<topic>`, default namespace `anticipate`).
//! The user-facing description of each is docs/topics.md.

use crate::graph::GRAPH;
use crate::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveSample, EventSample, PerceptSample,
    TruthSample,
};
use std::fmt;

/// A sample type bound to the topic it travels on.
pub trait Topic:
    Copy
    + Default
    + fmt::Debug
    + serde::Serialize
    + serde::de::DeserializeOwned
    + schemars::JsonSchema
    + crate::samples::HasHeader
    + bytemuck::Pod
    + 'static
{
    /// The topic's name inside a namespace.
    const NAME: &'static str;
    /// Whether the topic has a sample at every tick (all but `events`):
    /// its readers then hold its ticks to their buffer's worth of jump
    /// (`trust::TickGate`).
    const EVERY_TICK: bool = true;
    /// Whether the numbers a stage reading this topic checks are finite
    /// (a stage holds its output on a non-finite input): what the bridge
    /// checks before a sample enters a domain in real time.
    fn values_finite(&self) -> bool {
        true
    }
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// `drive`: x(k) from `world-simulator`.
impl Topic for DriveSample {
    const NAME: &'static str = "drive";
    fn values_finite(&self) -> bool {
        finite(&self.x) && finite(&self.u_applied)
    }
}
/// `truth`: ground truth from `world-simulator`.
impl Topic for TruthSample {
    const NAME: &'static str = "truth";
}
/// `percept`: x_tau(k), u_tau(k) from `delayed-perception`.
impl Topic for PerceptSample {
    const NAME: &'static str = "percept";
    fn values_finite(&self) -> bool {
        finite(&self.x_tau) && finite(&self.u_tau)
    }
}
/// `adaptive`: y*(k), alpha(k), V(k) from `adaptive-response`.
impl Topic for AdaptiveSample {
    const NAME: &'static str = "adaptive";
    fn values_finite(&self) -> bool {
        finite(&self.ystar) && finite(&self.alpha) && self.v.is_finite()
    }
}
/// `control`: y(k), u(k) from `anticipating-response`.
impl Topic for ControlSample {
    const NAME: &'static str = "control";
    fn values_finite(&self) -> bool {
        finite(&self.y) && finite(&self.u)
    }
}
/// `detection`: b(k) from `event-detector`.
impl Topic for DetectionSample {
    const NAME: &'static str = "detection";
}
/// `events`: event boundaries from `event-detector`.
impl Topic for EventSample {
    const NAME: &'static str = "events";
    const EVERY_TICK: bool = false;
}

/// `ring/<i>`: the baseline ring's hops (not part of the pipeline).
impl Topic for crate::samples::RingToken {
    const NAME: &'static str = "ring/0";
}

/// Every topic's name, in the order the graph's rows write them
/// (`graph::topics`); each is the `NAME` of one sample type above.
pub const ALL: [&str; 7] = {
    let mut names = [""; 7];
    let (mut i, mut n) = (0, 0);
    while i < GRAPH.len() {
        let mut j = 0;
        while j < GRAPH[i].writes.len() {
            names[n] = GRAPH[i].writes[j];
            n += 1;
            j += 1;
        }
        i += 1;
    }
    assert!(
        n == names.len(),
        "topics::ALL must hold every topic of the graph"
    );
    names
};

/// The default namespace.
pub const DEFAULT_NAMESPACE: &str = "anticipate";

/// A validated namespace: 1 to 32 characters of `[A-Za-z0-9_-]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Namespace(String);

/// Why a namespace was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NamespaceError(pub String);

impl fmt::Display for NamespaceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "namespace {:?} must be 1 to 32 characters of A-Z, a-z, 0-9, '_' or '-'",
            self.0
        )
    }
}

impl std::error::Error for NamespaceError {}

impl Namespace {
    /// Checks a namespace name.
    pub fn new(name: &str) -> Result<Self, NamespaceError> {
        let ok = !name.is_empty()
            && name.len() <= 32
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(Self(name.to_owned()))
        } else {
            Err(NamespaceError(name.to_owned()))
        }
    }

    /// The namespace's name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The iceoryx2 service name of a topic: `<namespace>/<topic>`.
    pub fn service(&self, topic: &str) -> String {
        format!("{}/{topic}", self.0)
    }

    /// The iceoryx2 node name of a process: `<namespace>/<process>`.
    pub fn node(&self, process: &str) -> String {
        format!("{}/{process}", self.0)
    }
}

impl Default for Namespace {
    fn default() -> Self {
        Self(DEFAULT_NAMESPACE.to_owned())
    }
}

impl fmt::Display for Namespace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for Namespace {
    type Err = NamespaceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_of_the_graph_is_the_name_of_a_sample_type() {
        let typed = [
            DriveSample::NAME,
            TruthSample::NAME,
            PerceptSample::NAME,
            AdaptiveSample::NAME,
            ControlSample::NAME,
            DetectionSample::NAME,
            EventSample::NAME,
        ];
        assert_eq!(ALL, typed);
    }

    #[test]
    fn namespaces_are_checked_and_prefix_every_name() {
        assert!(Namespace::new("").is_err());
        assert!(Namespace::new("a/b").is_err());
        assert!(Namespace::new(&"x".repeat(33)).is_err());
        let ns = Namespace::new("test-1_a").map_err(|e| e.to_string());
        assert_eq!(
            ns.map(|n| n.service("drive")),
            Ok("test-1_a/drive".to_owned())
        );
    }
}
