//! The one crate that talks to zenoh: the bridge that carries a
//! namespace's topics between this host's iceoryx2 domain and another host.
//!
//! One link, three sides. The launcher (`launch --listen`) is a zenoh router
//! on the endpoint it is given; `anticipate serve` (remote stages) and the
//! tools' `--connect` are zenoh clients of it. Nothing is discovered:
//! endpoints are explicit, and multicast and gossip scouting stay off
//! unless `--scouting` asks for them.
//!
//! Keys (`<ns>` the namespace), all documented in docs/topics.md:
//! - `anticipate/<ns>/<topic>`: the samples, as the bytes of their
//!   `#[repr(C)]` layout, each with the attachment `<payload type name>/<size>`
//!   that the receiver checks against its own before it takes them;
//! - `anticipate/<ns>/meta/run`: the launcher's queryable, answering the
//!   run's facts and scenario (`Facts`, JSON);
//! - `anticipate/<ns>/meta/start`: the launcher's start, put once;
//! - `anticipate/<ns>/meta/launcher`, `.../meta/serve/<service>`,
//!   `.../meta/ready/<service>`: liveliness tokens (the launcher is up; a
//!   service is served; a served service is connected on its host);
//! - `anticipate/<ns>/meta/exit/<service>`: how a served service ended.
//!
//! Policy. In lock-step the link is lossless where the pipeline needs it:
//! samples that a remote stage (or, from a serving host, the collector)
//! reads go reliable and in order with blocking congestion control, so the
//! pipeline's backpressure reaches across. Everything else (the tools'
//! copies; every topic in real time) is dropped under congestion, never
//! holding up a publisher here: a real-time topic that a stage or the
//! collector over there reads keeps at most 32 samples on the way to it
//! (by the receiver's acknowledgements) and drops the rest here, counted,
//! so that a slow link delivers fresh samples, not old ones seconds late
//! out of its buffers. The receiving bridge counts the gaps in the
//! sequence numbers (which it forwards unchanged) as lost on the way.

mod args;
#[cfg(feature = "link")]
mod arrive;
#[cfg(feature = "link")]
mod inbound;
#[cfg(feature = "link")]
mod link;
#[cfg(not(feature = "link"))]
mod nolink;
#[cfg(feature = "link")]
mod out;
#[cfg(feature = "link")]
mod probe;
#[cfg(feature = "link")]
mod secure;
#[cfg(feature = "link")]
mod session;
#[cfg(feature = "link")]
mod status;

pub use args::{ConnectArgs, Endpoint, LinkSide, SessionOpts, Tls, TlsArgs, split_remote};
#[cfg(feature = "link")]
pub use link::Link;
#[cfg(not(feature = "link"))]
pub use nolink::{
    Link, ProbeReceiver, ProbeSender, Session, fetch_facts, open_client_waiting, open_session,
};
#[cfg(feature = "link")]
pub use probe::{ProbeReceiver, ProbeSender};
#[cfg(feature = "link")]
pub use session::{fetch_facts, open_client_waiting, open_session};
/// Whether this build has the link (the `link` feature: zenoh).
pub const LINKED: bool = cfg!(feature = "link");

/// A zenoh session (the launcher opens one before it knows the run).
#[cfg(feature = "link")]
pub use zenoh::Session;

use anticipate_contract::failure::{Failure, fail1};
use anticipate_contract::graph;
use anticipate_contract::topics::{self, Namespace};
use anticipate_ipc::ipc::{self, RunInfo, raw};
use anyhow::anyhow;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Duration;

/// The run's facts as the launcher answers them on `meta/run`: what a
/// serving host or a remote tool needs besides the namespace and the endpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Facts {
    /// The launcher's anticipate version.
    pub version: String,
    /// The run's facts, as tools read them from the `drive` topic.
    pub run: RunInfo,
    /// The resolved scenario (TOML) every service reads.
    pub scenario: String,
    /// Whether the pipeline runs in lock-step.
    pub lockstep: bool,
    /// The services the launcher expects from other hosts.
    pub remote: Vec<String>,
    /// Every topic's type tag (`raw::type_tag`) in the launcher's build.
    pub types: BTreeMap<String, String>,
}

impl Facts {
    /// The facts a launcher answered on `meta/run` (JSON), if they are a
    /// run's (`RunInfo::check`): they come from another host, and the
    /// readers' buffers are sized by them.
    pub fn from_json(bytes: &[u8]) -> Result<Self, String> {
        let f: Self = serde_json::from_slice(bytes).map_err(|e| e.to_string())?;
        f.run.check()?;
        Ok(f)
    }

    /// Every topic's type tag in this build, the camera's included
    /// (whichever pipeline this process is part of: the facts are fetched
    /// before it knows).
    pub fn types_here() -> BTreeMap<String, String> {
        let frames = (topics::FRAME.to_owned(), raw::frame_tag());
        graph::Pipeline::CAMERA
            .topics()
            .map(|t| {
                let tag: Result<String, Failure> =
                    anticipate_contract::with_topic!(t, T => Ok(raw::type_tag::<T>()));
                (t.to_owned(), tag.unwrap_or_default())
            })
            .chain([frames])
            .collect()
    }

    /// Why this build cannot take part in the launcher's run, if it cannot.
    pub fn mismatch(&self) -> Option<String> {
        let here = Self::types_here();
        let differ: Vec<String> = here
            .iter()
            .filter(|(t, tag)| self.types.get(*t) != Some(tag))
            .map(|(t, tag)| {
                format!(
                    "{t} is {} there, {tag} here",
                    self.types.get(t).map_or("missing", String::as_str)
                )
            })
            .collect();
        (!differ.is_empty()).then(|| {
            format!(
                "the launcher's samples differ from this build's ({}; it runs anticipate {}, this is {}): run the same version on both hosts",
                differ.join(", "),
                self.version,
                env!("CARGO_PKG_VERSION")
            )
        })
    }

    /// The run's camera, from its scenario (a scenario that this build
    /// cannot read is an error naming it).
    pub fn camera(&self) -> Result<Option<anticipate_model::camera::CameraConfig>, Failure> {
        anticipate_model::Scenario::from_toml_str(&self.scenario, "the launcher's scenario")
            .map(|s| s.camera)
            .map_err(|e| fail1(anyhow!(e)))
    }

    /// The iceoryx2 mode and subscriber buffer of the run.
    pub fn mode(&self) -> (ipc::Mode, usize) {
        let mode = match self.lockstep {
            true => ipc::Mode::LockStep,
            false => ipc::Mode::RealTime,
        };
        (mode, ipc::buffer_for_delay(self.run.delay_ticks))
    }
}

/// The key of a topic or meta entry of a namespace.
#[cfg(feature = "link")]
pub(crate) fn key(ns: &Namespace, name: &str) -> String {
    format!("anticipate/{ns}/{name}")
}

/// A connecting tool's private domain: `remote<pid>`.
const MIRROR_TAG: &str = "remote";

/// A tool's copy of a pipeline on another host (`--connect`): the bridge
/// publishes every topic into this process's private domain, where the
/// tool attaches as it would at home. Dropping it ends the copy.
pub struct Mirror {
    link: Option<(Link, String)>,
}

impl Mirror {
    /// The private domain of a tool that connects (set before anything
    /// opens), once the private domains of killed tools are gone
    /// (`Domain::remove_dead_private`).
    pub fn domain() -> ipc::Domain {
        ipc::Domain::remove_dead_private(MIRROR_TAG);
        let name = format!("{MIRROR_TAG}{}", std::process::id());
        name.parse()
            .unwrap_or_else(|_| unreachable!("a valid domain name"))
    }

    /// Connects to `args.connect` (if given) and mirrors `topics` of
    /// namespace `ns` (none: every topic).
    pub fn open(args: &ConnectArgs, ns: &Namespace, topics: &[String]) -> Result<Self, Failure> {
        let Some(ep) = &args.connect else {
            return Ok(Self { link: None });
        };
        let t = args.connect_timeout_s;
        if !(t > 0.0 && t < 1e9) {
            return Err(Failure::usage(anyhow!(
                "--connect-timeout-s must be a number of seconds above 0, not {t}"
            )));
        }
        let timeout = Duration::from_secs_f64(t);
        let opts = SessionOpts {
            tls: args.tls.for_endpoint(ep)?,
            ..SessionOpts::default()
        };
        let session = open_session(None, Some(ep), &opts, timeout)?;
        let facts = fetch_facts(&session, ns, ep, timeout)?;
        if let Some(m) = facts.mismatch() {
            return Err(fail1(anyhow!(m)));
        }
        let wanted = graph::Pipeline::of_run(&facts.run)
            .topics()
            .filter(|t| topics.iter().any(|w| w == t))
            .collect();
        let link = Link::start(session, ns, LinkSide::Mirror(wanted), &facts)?;
        Ok(Self {
            link: Some((link, ep.to_string())),
        })
    }
}

impl Drop for Mirror {
    fn drop(&mut self) {
        if let Some((link, ep)) = self.link.take() {
            // A tool's copy is real-time and lossy by contract: what the
            // link lost or refused is said, never hidden.
            if link.carried().lost > 0 || !link.refused().is_empty() {
                eprintln!("anticipate: the link to {ep}: {}", link.end_line());
            }
            link.close();
            // The private domain goes with the tool.
            ipc::domain().remove_unused();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn facts_name_every_topic_and_spot_a_different_build() {
        let mut f = Facts {
            version: "0".into(),
            run: RunInfo {
                rate_hz: 100.0,
                delay_ticks: 20,
                ticks: 10,
                mode: anticipate_model::output::RunMode::LockStep,
                anticipation: true,
                threshold: 1.0,
                method: "paper".into(),
                camera: false,
                metres_per_pixel: None,
                ground_truth: true,
            },
            scenario: String::new(),
            lockstep: true,
            remote: vec![],
            types: Facts::types_here(),
        };
        // Every topic of the camera's pipeline (a superset of the
        // report's), and the frames.
        let all = graph::Pipeline::CAMERA.topics().count() + 1;
        assert_eq!(f.types.len(), all);
        assert!(f.types["frame"].starts_with("anticipate::FrameHeader/80"));
        assert_eq!(f.mismatch(), None);
        f.types
            .insert("drive".into(), "anticipate::DriveState/1".into());
        let m = f.mismatch().unwrap_or_default();
        assert!(m.contains("drive is anticipate::DriveState/1 there"), "{m}");
    }
}
