//! A build without the `link` feature (deploy/launch.sh's, for the report's
//! run on one host): the options parse as in every build, and whatever would
//! open a link fails with one error that says how to build one. A `Session`
//! and a `Link` cannot exist here, so what takes one is never reached.

use super::{Endpoint, Facts, LinkSide, SessionOpts, Tls, TlsArgs};
use anticipate_contract::failure::Failure;
use anticipate_contract::topics::Namespace;
use anticipate_model::output::LinkCounts;
use std::collections::BTreeMap;
use std::convert::Infallible;
use std::time::Duration;

/// The error of every use of a link in this build.
fn not_built(ep: &Endpoint) -> Failure {
    Failure::usage(anyhow::anyhow!(
        "{ep}: this build of anticipate has no link to other hosts (it was built for one host, as deploy/launch.sh does without --listen, --remote or --connect): deploy/install.sh builds everything, or cargo build --release -p anticipate"
    ))
}

impl TlsArgs {
    /// Refused: a link over `ep` needs the `link` feature.
    pub fn for_endpoint(&self, ep: &Endpoint) -> Result<Option<Tls>, Failure> {
        Err(not_built(ep))
    }
}

/// No zenoh session in this build.
#[derive(Debug)]
pub enum Session {}

/// Refused: a session needs the `link` feature.
pub fn open_session(
    listen: Option<&Endpoint>,
    connect: Option<&Endpoint>,
    _opts: &SessionOpts,
    _timeout: Duration,
) -> Result<Session, Failure> {
    let ep = listen.or(connect);
    Err(ep.map_or_else(
        || Failure::usage(anyhow::anyhow!("no endpoint to open a link on")),
        not_built,
    ))
}

/// Refused at once: a session needs the `link` feature.
pub fn open_client_waiting(
    connect: &Endpoint,
    opts: &SessionOpts,
    attempt: Duration,
    _wait: Duration,
    _waiting: impl FnOnce(),
) -> Result<Session, Failure> {
    open_session(None, Some(connect), opts, attempt)
}

/// Never called: there is no session to ask.
pub fn fetch_facts(
    session: &Session,
    _ns: &Namespace,
    _endpoint: &Endpoint,
    _timeout: Duration,
) -> Result<Facts, Failure> {
    match *session {}
}

/// No probe's sending end in this build.
#[derive(Debug)]
pub enum ProbeSender {}

#[allow(missing_docs, clippy::unused_self)]
impl ProbeSender {
    pub fn listen(ep: &Endpoint, _ns: &Namespace, _topic: &str) -> Result<Self, Failure> {
        Err(not_built(ep))
    }
    pub fn has_receiver(&self) -> bool {
        match *self {}
    }
    pub fn put(&self, _bytes: Vec<u8>) -> Result<(), Failure> {
        match *self {}
    }
}

/// No probe's receiving end in this build.
#[derive(Debug)]
pub enum ProbeReceiver {}

#[allow(missing_docs, clippy::unused_self)]
impl ProbeReceiver {
    pub fn connect(ep: &Endpoint, _ns: &Namespace, _topic: &str) -> Result<Self, Failure> {
        Err(not_built(ep))
    }
    pub fn recv<T>(&self, _timeout: Duration, _f: impl FnOnce(&[u8]) -> T) -> Option<T> {
        match *self {}
    }
}

/// No link in this build: the methods of the real one, none reachable.
#[derive(Debug)]
pub struct Link(Infallible);

#[allow(missing_docs, clippy::unused_self)]
impl Link {
    pub fn start(
        session: Session,
        _ns: &Namespace,
        _side: LinkSide,
        _facts: &Facts,
    ) -> Result<Self, Failure> {
        match session {}
    }
    pub fn missing(&self) -> Option<(String, String)> {
        match self.0 {}
    }
    pub fn gone(&self) -> Option<String> {
        match self.0 {}
    }
    pub fn started(&self) {
        match self.0 {}
    }
    pub fn ready(&self, _service: &str) -> Result<(), Failure> {
        match self.0 {}
    }
    pub fn ended(&self, _service: &str, _how: &str) {
        match self.0 {}
    }
    pub fn sent_last_tick(&self, _topic: &str) -> bool {
        match self.0 {}
    }
    pub fn refused(&self) -> BTreeMap<String, u64> {
        match self.0 {}
    }
    pub fn carried(&self) -> LinkCounts {
        match self.0 {}
    }
    pub fn end_line(&self) -> String {
        match self.0 {}
    }
    pub fn close(self) {
        match self.0 {}
    }
}

#[cfg(test)]
mod tests {
    use crate::{ConnectArgs, Mirror, SessionOpts, open_session};
    use anticipate_contract::topics::Namespace;
    use std::time::Duration;

    #[test]
    fn a_link_asked_of_a_build_without_one_is_refused_naming_how_to_build_it() {
        let ep: crate::Endpoint = "tcp/127.0.0.1:7447"
            .parse()
            .unwrap_or_else(|e| panic!("{e}"));
        let args = ConnectArgs {
            connect: Some(ep.clone()),
            connect_timeout_s: 5.0,
            tls: crate::TlsArgs::default(),
        };
        let ns = Namespace::new("nolink").unwrap_or_else(|e| panic!("{e}"));
        let Err(e) = Mirror::open(&args, &ns, &[]) else {
            panic!("a mirror opened without the link feature");
        };
        assert_eq!(e.code, 2);
        let said = format!("{:#}", e.error);
        assert!(
            said.starts_with(
                "tcp/127.0.0.1:7447: this build of anticipate has no link to other hosts"
            ),
            "{said}"
        );
        assert!(
            said.contains("deploy/install.sh builds everything"),
            "{said}"
        );
        let opened = open_session(Some(&ep), None, &SessionOpts::default(), Duration::ZERO);
        assert!(opened.is_err_and(|e| e.code == 2));
        // Without --connect a tool reads this host's pipeline as in every build.
        let here = ConnectArgs {
            connect: None,
            ..args
        };
        assert!(Mirror::open(&here, &ns, &[]).is_ok());
    }
}
