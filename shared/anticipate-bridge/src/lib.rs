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

mod inbound;
mod link;
mod out;
mod secure;

pub use link::{Link, LinkSide};
pub use secure::{Tls, TlsArgs, split_remote};
/// A zenoh session (the launcher opens one before it knows the run).
pub use zenoh::Session;

use anticipate_ipc::failure::{Failure, fail1};
use anticipate_ipc::graph;
use anticipate_ipc::ipc::{self, RunInfo, raw};
use anticipate_ipc::topics::Namespace;
use anyhow::anyhow;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::time::Duration;

/// A zenoh endpoint, checked: `tcp/HOST:PORT` (plain) or `quic/HOST:PORT`
/// (TLS 1.3 with mutual authentication): the transports this build has.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    text: String,
    tls: bool,
    /// `HOST:PORT`.
    address: String,
}

impl std::str::FromStr for Endpoint {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let ep = zenoh::config::EndPoint::from_str(s).map_err(|e| {
            format!(
                "{s:?} is not a zenoh endpoint ({}); write tcp/HOST:PORT or quic/HOST:PORT, e.g. tcp/127.0.0.1:7447",
                said(&e)
            )
        })?;
        let locator = ep.to_locator();
        let protocol = locator.protocol();
        let tls = match protocol.as_str() {
            "tcp" => false,
            "quic" => true,
            "tls" => {
                return Err(format!(
                    "{s:?}: write quic/{}: QUIC is TLS 1.3 with the same certificates, while zenoh's tls/ over TCP (1.10.2) loses its link under load (a read and a write race on one TLS connection; see BENCHMARKS.md)",
                    locator.address().as_str()
                ));
            }
            other => {
                return Err(format!(
                    "{s:?}: this build carries the bridge over tcp or quic, not {other}: write tcp/HOST:PORT or quic/HOST:PORT"
                ));
            }
        };
        let address = locator.address().as_str().to_owned();
        let port = address.rsplit_once(':').map(|(_, p)| p);
        if port.is_none_or(|p| p.parse::<u16>().is_err()) {
            return Err(format!(
                "{s:?} has no port: write {}/HOST:PORT, e.g. {}/127.0.0.1:7447",
                protocol.as_str(),
                protocol.as_str()
            ));
        }
        Ok(Self {
            text: s.to_owned(),
            tls,
            address,
        })
    }
}

impl Endpoint {
    /// Whether the link is authenticated and encrypted (QUIC: TLS 1.3).
    pub fn is_tls(&self) -> bool {
        self.tls
    }

    /// `HOST:PORT`.
    pub fn address(&self) -> &str {
        &self.address
    }

    /// Whether only this machine can reach the endpoint: 127.0.0.0/8,
    /// ::1 or localhost.
    pub fn is_loopback(&self) -> bool {
        let host = self.address.rsplit_once(':').map_or("", |(h, _)| h);
        let host = host.trim_start_matches('[').trim_end_matches(']');
        host == "localhost"
            || host
                .parse::<std::net::IpAddr>()
                .is_ok_and(|ip| ip.is_loopback())
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// What a tool needs to attach to a pipeline on another host.
#[derive(Debug, Clone, clap::Args)]
pub struct ConnectArgs {
    /// Attach over zenoh to a launcher on another host that listens
    /// (`launch --listen`), e.g. tcp/192.168.1.20:7447; the tool then reads
    /// a copy of the topics in a private domain of its own.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<Endpoint>,
    /// With --connect: seconds to reach the endpoint and get the run's facts.
    #[arg(long, value_name = "S", default_value_t = 5.0)]
    pub connect_timeout_s: f64,
    /// This host's certificates, for a quic/ endpoint.
    #[command(flatten)]
    pub tls: TlsArgs,
}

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
    /// Every topic's type tag in this build.
    pub fn types_here() -> BTreeMap<String, String> {
        graph::topics()
            .map(|t| {
                let tag: Result<String, Failure> =
                    anticipate_ipc::with_topic!(t, T => Ok(raw::type_tag::<T>()));
                (t.to_owned(), tag.unwrap_or_default())
            })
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
pub(crate) fn key(ns: &Namespace, name: &str) -> String {
    format!("anticipate/{ns}/{name}")
}

/// How a side of the link opens its session besides its endpoint.
#[derive(Debug, Default)]
pub struct SessionOpts {
    /// Scouting for peers by multicast and gossip.
    pub scouting: bool,
    /// This host's certificates (a quic/ endpoint).
    pub tls: Option<Tls>,
    /// The launcher's access control: namespace and remote services with
    /// the hosts allowed to serve them (with TLS only: hosts are told apart
    /// by their certificates).
    pub acl: Option<(Namespace, BTreeMap<String, Option<String>>)>,
}

/// A zenoh session for one side of the link: a router listening on
/// `listen`, or a client of `connect` that keeps trying for `timeout`.
pub fn open_session(
    listen: Option<&Endpoint>,
    connect: Option<&Endpoint>,
    opts: &SessionOpts,
    timeout: Duration,
) -> Result<zenoh::Session, Failure> {
    let scouting = opts.scouting;
    use zenoh::Wait;
    let json = |v: &serde_json::Value| v.to_string();
    let mut cfg = zenoh::Config::default();
    let ms = timeout.as_millis().clamp(1, i64::MAX as u128) as i64;
    let mut set = |k: &str, v: serde_json::Value| {
        cfg.insert_json5(k, &json(&v))
            .map_err(|e| fail_cfg(k, &e.to_string()))
    };
    match (listen, connect) {
        (Some(l), _) => {
            set("mode", "router".into())?;
            set("listen/endpoints", serde_json::json!([l.text]))?;
            set("connect/endpoints", serde_json::json!([]))?;
        }
        (None, Some(c)) => {
            set("mode", "client".into())?;
            set("connect/endpoints", serde_json::json!([c.text]))?;
            set("connect/timeout_ms", ms.into())?;
            set("connect/exit_on_failure", true.into())?;
            set("listen/endpoints", serde_json::json!([]))?;
        }
        (None, None) => return Err(fail_cfg("endpoints", "neither listen nor connect")),
    }
    set("scouting/multicast/enabled", scouting.into())?;
    set("scouting/gossip/enabled", scouting.into())?;
    // A link that goes silent is given up within a second (four keep-alives).
    set("transport/link/tx/lease", 1000.into())?;
    set("transport/link/tx/keep_alive", 4.into())?;
    set("adminspace/enabled", false.into())?;
    if let Some(tls) = &opts.tls {
        secure::watch_refusals(listen.is_some());
        for (k, v) in tls.settings(listen.is_some()) {
            set(&k, v)?;
        }
        if let Some((ns, remote)) = &opts.acl {
            set("access_control", secure::access_control(ns, remote))?;
        }
    }
    zenoh::open(cfg).wait().map_err(|e| match (listen, connect, said(&e)) {
        (Some(l), _, e) => fail1(anyhow!(
            "cannot listen on {l}: {e} (is another launch listening there? pick another port)"
        )),
        (_, Some(c), e) => match secure::last_refusal() {
            Some(why) if closed_by_peer(&why) => fail1(anyhow!(
                "cannot reach {c} within {:.1} s: {why} (the other side refused this host's certificate: is it signed by the CA that side trusts, and still valid?)",
                timeout.as_secs_f64()
            )),
            Some(why) => fail1(anyhow!(
                "cannot reach {c} within {:.1} s: {why}",
                timeout.as_secs_f64()
            )),
            None => fail1(anyhow!(
                "cannot reach {c} within {:.1} s: {e} (is a launch with --listen {c} running there, and the port open?)",
                timeout.as_secs_f64()
            )),
        },
        (_, _, e) => fail1(anyhow!("cannot open a zenoh session: {e}")),
    })
}

/// Whether zenoh's last word on a failed connection says the other side
/// ended the handshake or the link at once (it refused our certificate).
fn closed_by_peer(why: &str) -> bool {
    let why = why.to_lowercase();
    [
        "fatal alert",
        "connection lost",
        "connection closed",
        "aborted by peer",
    ]
    .iter()
    .any(|w| why.contains(w))
}

/// A zenoh error without the source locations zenoh appends to it
/// (` at /path/to/file.rs:123.`), which say nothing to a user.
pub(crate) fn said(e: &dyn fmt::Display) -> String {
    let mut s = e.to_string();
    while let Some(i) = s.find(" at /") {
        let rest = &s[i..];
        let Some(j) = rest.find(".rs:") else { break };
        let digits = rest[j + 4..]
            .chars()
            .take_while(char::is_ascii_digit)
            .count();
        let mut end = i + j + 4 + digits;
        if s[end..].starts_with('.') {
            end += 1;
        }
        s.replace_range(i..end, "");
    }
    s.trim_end_matches(['.', ' ']).to_owned()
}

fn fail_cfg(key: &str, e: &str) -> Failure {
    fail1(anyhow!("zenoh configuration {key}: {e}"))
}

/// Asks the launcher at the other end for the run's facts, for at most `timeout`.
pub fn fetch_facts(
    session: &zenoh::Session,
    ns: &Namespace,
    endpoint: &Endpoint,
    timeout: Duration,
) -> Result<Facts, Failure> {
    use zenoh::Wait;
    let until = std::time::Instant::now() + timeout;
    let k = key(ns, "meta/run");
    loop {
        let replies = session
            .get(&k)
            .timeout(Duration::from_millis(500))
            .wait()
            .map_err(|e| fail1(anyhow!("cannot ask {endpoint} for {k}: {}", said(&e))))?;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                let bytes = sample.payload().to_bytes();
                return serde_json::from_slice(&bytes).map_err(|e| {
                    fail1(anyhow!(
                        "the launcher at {endpoint} answered {k} with something else than its facts ({e}): run the same anticipate version on both hosts"
                    ))
                });
            }
        }
        if std::time::Instant::now() >= until || ipc::pending_signal().is_some() {
            return Err(fail1(anyhow!(
                "{endpoint} is reachable, but no launcher there runs namespace {ns} (no answer on {k} within {:.1} s)",
                timeout.as_secs_f64()
            )));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A tool's copy of a pipeline on another host (`--connect`): the bridge
/// publishes every topic into this process's private domain, where the
/// tool attaches as it would at home. Dropping it ends the copy.
pub struct Mirror {
    link: Option<(Link, String)>,
}

impl Mirror {
    /// The private domain of a tool that connects (set before anything opens).
    pub fn domain() -> ipc::Domain {
        let name = format!("remote{}", std::process::id());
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
        let wanted = graph::topics()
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
            let _ = std::fs::remove_dir_all(ipc::domain().root_path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_errors_lose_their_source_locations() {
        let e = "Can not bind: [Address in use (os error 98) at /root/x/src/tcp.rs:61.] at /r/unicast.rs:338.";
        assert_eq!(said(&e), "Can not bind: [Address in use (os error 98)]");
        assert_eq!(said(&"plain"), "plain");
    }

    #[test]
    fn endpoints_are_tcp_or_tls_with_a_port() {
        assert!("tcp/127.0.0.1:7447".parse::<Endpoint>().is_ok());
        assert!("tcp/[::1]:7447".parse::<Endpoint>().is_ok());
        let ep = |s: &str| s.parse::<Endpoint>().unwrap_or_else(|e| panic!("{e}"));
        assert!(ep("quic/127.0.0.1:7447").is_tls() && !ep("tcp/127.0.0.1:7447").is_tls());
        for (s, loopback) in [
            ("tcp/127.0.0.1:7447", true),
            ("tcp/127.3.2.1:7447", true),
            ("tcp/[::1]:7447", true),
            ("quic/localhost:7447", true),
            ("tcp/0.0.0.0:7447", false),
            ("quic/192.168.1.20:7447", false),
            ("tcp/[::]:7447", false),
        ] {
            assert_eq!(ep(s).is_loopback(), loopback, "{s}");
        }
        let no = |s: &str| s.parse::<Endpoint>().err().unwrap_or_default();
        assert!(
            no("127.0.0.1:7447").contains("not a zenoh endpoint"),
            "{}",
            no("127.0.0.1:7447")
        );
        assert!(no("udp/127.0.0.1:7447").contains("tcp or quic, not udp"));
        assert!(no("tls/127.0.0.1:7447").contains("write quic/127.0.0.1:7447"));
        assert!(
            no("tcp/127.0.0.1").contains("no port"),
            "{}",
            no("tcp/127.0.0.1")
        );
    }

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
            },
            scenario: String::new(),
            lockstep: true,
            remote: vec![],
            types: Facts::types_here(),
        };
        assert_eq!(f.types.len(), graph::topics().count());
        assert_eq!(f.mismatch(), None);
        f.types
            .insert("drive".into(), "anticipate::DriveState/1".into());
        let m = f.mismatch().unwrap_or_default();
        assert!(m.contains("drive is anticipate::DriveState/1 there"), "{m}");
    }
}
