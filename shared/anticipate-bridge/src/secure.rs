//! Who may use the link: QUIC, which is TLS 1.3, with mutual authentication
//! (every host shows a certificate of the deployment's CA, `deploy/certs.sh`)
//! and, on the launcher, zenoh's access control, so that a host may put
//! only on the keys of the services it serves. Loopback stays plain TCP if
//! you like.

use super::{Endpoint, Tls, TlsArgs};
use crate::Failure;
use anticipate_contract::graph;
use anticipate_contract::topics::Namespace;
use anyhow::anyhow;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

impl TlsArgs {
    /// The files for a link over `ep`: all three for `quic/` (each a PEM
    /// file that can be read), none for `tcp/`. Refused: exit 2, naming
    /// what is missing or wrong.
    pub fn for_endpoint(&self, ep: &Endpoint) -> Result<Option<Tls>, Failure> {
        let given = [
            ("--tls-ca", &self.tls_ca),
            ("--tls-cert", &self.tls_cert),
            ("--tls-key", &self.tls_key),
        ];
        if !ep.is_tls() {
            if let Some((flag, _)) = given.iter().find(|(_, v)| v.is_some()) {
                return Err(Failure::usage(anyhow!(
                    "{flag} is for a quic/ endpoint; {ep} is plain TCP: write quic/{}",
                    ep.address()
                )));
            }
            return Ok(None);
        }
        let missing: Vec<&str> = given
            .iter()
            .filter(|(_, v)| v.is_none())
            .map(|(f, _)| *f)
            .collect();
        if !missing.is_empty() {
            return Err(Failure::usage(anyhow!(
                "{ep} needs {} (deploy/certs.sh makes a lab's CA and host certificates)",
                missing.join(", ")
            )));
        }
        for (flag, path) in given {
            let p = path.as_deref().unwrap_or(Path::new(""));
            let text = std::fs::read_to_string(p)
                .map_err(|e| Failure::usage(anyhow!("{flag} {}: cannot read: {e}", p.display())))?;
            if !text.contains("-----BEGIN ") {
                return Err(Failure::usage(anyhow!(
                    "{flag} {}: not a PEM file",
                    p.display()
                )));
            }
            if flag != "--tls-key" {
                valid_now(flag, p, text.as_bytes())?;
            }
        }
        let path = |p: &Option<PathBuf>| p.clone().unwrap_or_default();
        Ok(Some(Tls {
            ca: path(&self.tls_ca),
            cert: path(&self.tls_cert),
            key: path(&self.tls_key),
        }))
    }
}

/// Refuses a certificate that is not valid now (expired, or not yet
/// valid): the other side would refuse it with a less telling message.
fn valid_now(flag: &str, path: &Path, pem: &[u8]) -> Result<(), Failure> {
    let bad = |what: String| Failure::usage(anyhow!("{flag} {}: {what}", path.display()));
    let (_, pem) = x509_parser::pem::parse_x509_pem(pem)
        .map_err(|e| bad(format!("not a PEM certificate ({e})")))?;
    let cert = pem
        .parse_x509()
        .map_err(|e| bad(format!("not an X.509 certificate ({e})")))?;
    let v = cert.validity();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    if v.not_after.timestamp() < now {
        return Err(bad(format!(
            "the certificate expired on {} (deploy/certs.sh makes a new one)",
            v.not_after
        )));
    }
    if v.not_before.timestamp() > now {
        return Err(bad(format!(
            "the certificate is not valid before {} (is this host's clock right?)",
            v.not_before
        )));
    }
    Ok(())
}

impl Tls {
    /// zenoh's settings for this host's side of the link: the listener's
    /// (`router`) or a client's key and certificate, the CA both check the
    /// other against, and mutual authentication.
    pub(super) fn settings(&self, router: bool) -> Vec<(String, Value)> {
        let side = if router { "listen" } else { "connect" };
        let s = |p: &Path| Value::from(p.to_string_lossy().into_owned());
        [
            ("root_ca_certificate".to_owned(), s(&self.ca)),
            ("enable_mtls".to_owned(), true.into()),
            ("close_link_on_expiration".to_owned(), true.into()),
            (format!("{side}_private_key"), s(&self.key)),
            (format!("{side}_certificate"), s(&self.cert)),
        ]
        .into_iter()
        .map(|(k, v)| (format!("transport/link/tls/{k}"), v))
        .collect()
    }
}

/// zenoh's access control for the launcher of namespace `ns` whose remote
/// services are `remote` (service -> the common name of the host allowed
/// to serve it; none: any host of the CA): every host of the CA may read
/// every topic and the run's facts, and put nothing on a topic but those
/// the services it serves write.
pub(super) fn access_control(ns: &Namespace, remote: &BTreeMap<String, Option<String>>) -> Value {
    let k = |name: &str| format!("anticipate/{ns}/{name}");
    let mut rules = vec![
        json!({"id": "read", "permission": "allow", "flows": ["ingress", "egress"],
            "messages": ["declare_subscriber", "query", "declare_queryable", "reply",
                         "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": [k("**")]}),
        json!({"id": "from-launcher", "permission": "allow", "flows": ["egress"],
            "messages": ["put", "delete", "liveliness_token"], "key_exprs": [k("**")]}),
    ];
    let mut subjects = vec![json!({"id": "any-host"})];
    let mut policies = vec![json!({"rules": ["read", "from-launcher"], "subjects": ["any-host"]})];
    for (i, (service, host)) in remote.iter().enumerate() {
        let mut keys: Vec<String> = graph::row(service)
            .map(|r| r.writes.iter().map(|t| k(t)).collect())
            .unwrap_or_default();
        for meta in ["serve", "ready", "exit"] {
            keys.push(k(&format!("meta/{meta}/{service}")));
        }
        // Acknowledgements of the topics its services read.
        keys.push(k("meta/ack/**"));
        let rule = format!("serve-{i}");
        rules.push(
            json!({"id": rule, "permission": "allow", "flows": ["ingress"],
            "messages": ["put", "delete", "liveliness_token"], "key_exprs": keys}),
        );
        let subject = match host {
            Some(cn) => {
                let id = format!("host-{i}");
                subjects.push(json!({"id": id, "cert_common_names": [cn]}));
                id
            }
            None => "any-host".to_owned(),
        };
        policies.push(json!({"rules": [rule], "subjects": [subject]}));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// What zenoh said last of a link it could not open or accept (a refused
/// certificate, a handshake that failed): zenoh logs it and retries, so a
/// tracing layer catches it for our own one-line messages.
static LAST_REFUSAL: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

/// The refusals a listener has said already (each said once).
static SAID: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());

/// Catches zenoh's events on links it could not open or accept; the
/// launcher says each distinct refusal once, a client keeps the last for
/// its error.
struct LinkRefusals {
    listener: bool,
}

/// zenoh's QUIC links (whose handshake failures its listener logs).
fn quic_target(target: &str) -> bool {
    target.starts_with("zenoh_link_quic") || target.starts_with("zenoh_link_commons::quic")
}

fn link_event(m: &tracing::Metadata<'_>) -> bool {
    *m.level() <= tracing::Level::DEBUG
        && (quic_target(m.target()) || m.target() == "zenoh::net::runtime::orchestrator")
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for LinkRefusals {
    fn register_callsite(
        &self,
        m: &'static tracing::Metadata<'static>,
    ) -> tracing::subscriber::Interest {
        match link_event(m) {
            true => tracing::subscriber::Interest::always(),
            false => tracing::subscriber::Interest::never(),
        }
    }

    fn enabled(
        &self,
        m: &tracing::Metadata<'_>,
        _: tracing_subscriber::layer::Context<'_, S>,
    ) -> bool {
        link_event(m)
    }

    fn on_event(&self, e: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        struct Message(String);
        impl tracing::field::Visit for Message {
            fn record_debug(&mut self, f: &tracing::field::Field, v: &dyn std::fmt::Debug) {
                if f.name() == "message" {
                    self.0 = format!("{v:?}");
                }
            }
        }
        let mut m = Message(String::new());
        e.record(&mut m);
        let text = super::session::said(&m.0);
        // A handshake that failed reaches zenoh's listener as an accept
        // error (which it takes for a lack of file descriptors).
        let listener_side =
            quic_target(e.metadata().target()) && *e.metadata().level() <= tracing::Level::WARN;
        if !listener_side && !text.starts_with("Unable to connect to configured peer") {
            return;
        }
        // The reason alone, where zenoh wraps it in its error's debug form;
        // without the retry period or the hint about open files.
        let text = match text.split_once("reason: \"") {
            Some((_, r)) => r.split('"').next().unwrap_or(r).to_owned(),
            None => text,
        };
        let text = text
            .split(". Retry in")
            .next()
            .and_then(|t| t.split(" Hint: ").next())
            .unwrap_or(&text)
            .trim_end_matches(['.', ' '])
            .to_owned();
        if self.listener {
            // Each kind once: the same refusal with other numbers in it
            // (times, addresses) is the same kind.
            let kind: String = text.chars().filter(|c| !c.is_ascii_digit()).collect();
            let mut said = SAID
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            if said.len() < 32 && !said.contains(&kind) {
                eprintln!("anticipate: bridge: refused a peer: {text}");
                said.push(kind);
            }
        }
        *LAST_REFUSAL
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(text);
    }
}

/// Starts catching zenoh's link refusals (once per process; `listener`:
/// say each as it comes).
pub(super) fn watch_refusals(listener: bool) {
    use tracing_subscriber::layer::SubscriberExt;
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let sub = tracing_subscriber::registry().with(LinkRefusals { listener });
        let _ = tracing::subscriber::set_global_default(sub);
    });
}

/// What zenoh said last of a link it could not open, if anything.
pub(super) fn last_refusal() -> Option<String> {
    LAST_REFUSAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .clone()
}
