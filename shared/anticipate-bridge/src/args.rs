//! The command line's side of the link, in every build (with or without
//! the `link` feature): endpoints, the options of `--connect`, `--listen`
//! and `--remote`, and which side of the link a process is.

use anticipate_contract::graph::Plan;
use anticipate_contract::topics::Namespace;
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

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
        // zenoh's PROTOCOL/ADDRESS, without its ?metadata and #config.
        let (protocol, address) = s
            .split_once('/')
            .filter(|(p, a)| !p.is_empty() && !a.is_empty() && !a.contains(['?', '#']))
            .ok_or_else(|| {
                format!(
                    "{s:?} is not a zenoh endpoint (PROTOCOL/HOST:PORT); write tcp/HOST:PORT or quic/HOST:PORT, e.g. tcp/127.0.0.1:7447"
                )
            })?;
        let tls = match protocol {
            "tcp" => false,
            "quic" => true,
            "tls" => {
                return Err(format!(
                    "{s:?}: write quic/{address}: QUIC is TLS 1.3 with the same certificates, while zenoh's tls/ over TCP (1.10.2) loses its link under load (a read and a write race on one TLS connection; see BENCHMARKS.md)"
                ));
            }
            other => {
                return Err(format!(
                    "{s:?}: this build carries the bridge over tcp or quic, not {other}: write tcp/HOST:PORT or quic/HOST:PORT"
                ));
            }
        };
        let address = address.to_owned();
        let port = address.rsplit_once(':').map(|(_, p)| p);
        if port.is_none_or(|p| p.parse::<u16>().is_err()) {
            return Err(format!(
                "{s:?} has no port: write {}/HOST:PORT, e.g. {}/127.0.0.1:7447",
                protocol, protocol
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

/// The certificate files of this host, for a `quic/` endpoint.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct TlsArgs {
    /// With a quic/ endpoint: the CA certificate (PEM) that signed the hosts
    /// of this deployment (deploy/certs.sh makes one).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// With a quic/ endpoint: this host's certificate (PEM), signed by the CA.
    #[arg(long, value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// With a quic/ endpoint: this host's private key (PEM).
    #[arg(long, value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
}

/// The checked certificate files of this host.
#[cfg_attr(not(feature = "link"), allow(dead_code))]
#[derive(Debug, Clone)]
pub struct Tls {
    pub(crate) ca: PathBuf,
    pub(crate) cert: PathBuf,
    pub(crate) key: PathBuf,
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

/// `--remote SERVICE[@HOST]`: the service names, and for each the common
/// name of the host allowed to serve it, if one is named.
pub fn split_remote(remote: &[String]) -> (Vec<String>, BTreeMap<String, Option<String>>) {
    let mut names = Vec::new();
    let mut hosts = BTreeMap::new();
    for r in remote {
        let (service, host) = match r.split_once('@') {
            Some((s, h)) => (s.to_owned(), Some(h.to_owned())),
            None => (r.clone(), None),
        };
        names.push(service.clone());
        hosts.insert(service, host);
    }
    (names, hosts)
}

/// Which side of the link this process is.
#[derive(Debug, Clone)]
pub enum LinkSide {
    /// The launcher (`launch --listen`): it answers the facts, and its
    /// plan says which services are remote.
    Launcher(Plan),
    /// A host that runs `served` (`anticipate serve`).
    Serve(Vec<&'static str>),
    /// A tool's copy of the topics it reads (`--connect`; none named: all),
    /// and of `drive`, which carries the run's facts.
    Mirror(Vec<&'static str>),
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
