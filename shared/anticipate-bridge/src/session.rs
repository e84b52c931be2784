//! zenoh sessions: a router that listens or a client that connects, and
//! the run's facts asked of the launcher.

use super::{Endpoint, Facts, SessionOpts, key, secure};
use crate::{Failure, fail1};
use anticipate_contract::topics::Namespace;
use anticipate_ipc::ipc;
use anyhow::anyhow;
use std::fmt;
use std::time::Duration;

/// A zenoh session for one side of the link: a router listening on
/// `listen`, or a client of `connect` that keeps trying for `timeout`.
pub fn open_session(
    listen: Option<&Endpoint>,
    connect: Option<&Endpoint>,
    opts: &SessionOpts,
    timeout: Duration,
) -> Result<zenoh::Session, Failure> {
    open_session_as(listen, connect, opts, timeout, timeout)
}

/// `open_session` whose failure to reach `connect` says it tried for
/// `told` (the whole wait of `open_client_waiting`, not its last attempt).
fn open_session_as(
    listen: Option<&Endpoint>,
    connect: Option<&Endpoint>,
    opts: &SessionOpts,
    timeout: Duration,
    told: Duration,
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
            set("listen/endpoints", serde_json::json!([l.to_string()]))?;
            set("connect/endpoints", serde_json::json!([]))?;
        }
        (None, Some(c)) => {
            set("mode", "client".into())?;
            set("connect/endpoints", serde_json::json!([c.to_string()]))?;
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
                told.as_secs_f64()
            )),
            Some(why) => fail1(anyhow!(
                "cannot reach {c} within {:.1} s: {why}",
                told.as_secs_f64()
            )),
            None => fail1(anyhow!(
                "cannot reach {c} within {:.1} s: {e} (is a launch with --listen {c} running there, and the port open?)",
                told.as_secs_f64()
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
/// The failure of declaring `what` (a key, a topic) on the session.
pub(crate) fn cannot_declare(what: &dyn fmt::Display, e: &dyn fmt::Display) -> Failure {
    fail1(anyhow!("bridge: cannot declare {what}: {}", said(e)))
}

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

/// A client session to `connect` like `open_session`'s, but one that waits
/// for the other side to come: while nothing answers there it tries again
/// (every `attempt`) for at most `wait`, calling `waiting` once when the
/// first attempt found nobody (a launcher whose first `deploy/launch.sh
/// --listen` is still building the link). A refusal of this host's
/// certificate by the other side ends it at once.
pub fn open_client_waiting(
    connect: &Endpoint,
    opts: &SessionOpts,
    attempt: Duration,
    wait: Duration,
    waiting: impl FnOnce(),
) -> Result<zenoh::Session, Failure> {
    let until = std::time::Instant::now() + wait;
    let mut waiting = Some(waiting);
    loop {
        let left = until.saturating_duration_since(std::time::Instant::now());
        let e = match open_session_as(None, Some(connect), opts, attempt.min(left), wait) {
            Ok(session) => return Ok(session),
            Err(e) => e,
        };
        let refused = secure::last_refusal().is_some_and(|why| closed_by_peer(&why));
        if refused || left <= attempt || ipc::pending_signal().is_some() {
            return Err(e);
        }
        if let Some(w) = waiting.take() {
            w();
        }
    }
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
                return crate::Facts::from_json(&bytes).map_err(|e| {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_errors_lose_their_source_locations() {
        let e = "Can not bind: [Address in use (os error 98) at /root/x/src/tcp.rs:61.] at /r/unicast.rs:338.";
        assert_eq!(said(&e), "Can not bind: [Address in use (os error 98)]");
        assert_eq!(said(&"plain"), "plain");
    }
}
