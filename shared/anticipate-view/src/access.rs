//! Who may read the view: a page in the user's browser is outside the
//! process too. Every HTTP request (the page, `/hold`, the WebSocket
//! upgrade) passes three checks, as Jupyter's server makes them:
//! - `Host` names one of the addresses the view listens on, at its port (a
//!   DNS-rebinding page reaches 127.0.0.1 under a name of its own);
//! - `Origin`, when there is one, is the view's own or one the user allowed
//!   (`--allow-origin`): a page of another site sends its own and cannot
//!   change it. No `Origin` at all is a desktop client (Foxglove, a script);
//! - off loopback, the token the view printed (`?token=` or
//!   `Authorization: Bearer`), unless `--insecure`.
//!
//! What fails is answered 403 with the reason, and counted.

use axum::http::{HeaderMap, StatusCode, header};
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU64, Ordering};

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Refusal {
    /// `Host` is missing or names no address the view listens on.
    Host,
    /// `Origin` is neither the view's own nor an allowed one.
    Origin,
    /// Off loopback, the token is missing or wrong.
    Token,
}

impl Refusal {
    /// The body of the 403 answer.
    pub(super) fn message(self) -> &'static str {
        match self {
            Self::Host => {
                "refused: the Host header names no address this view listens on (DNS rebinding?)\n"
            }
            Self::Origin => {
                "refused: a page of another origin may not read this view (anticipate view --allow-origin URL allows one)\n"
            }
            Self::Token => {
                "refused: this view needs the token it printed when it started (?token=...)\n"
            }
        }
    }
}

/// The rules of one view, and what they refused.
#[derive(Debug)]
pub(super) struct Access {
    /// The port every accepted `Host` and own `Origin` carries.
    port: u16,
    /// The address the view listens on (unspecified: every address).
    ip: IpAddr,
    /// Host names accepted besides IP literals: `localhost` on loopback,
    /// this machine's name on every address, and `--allow-host` names.
    names: Vec<String>,
    /// `--allow-origin` values, as `scheme://host[:port]`, lower case.
    origins: Vec<String>,
    /// The token off loopback (None: loopback, or `--insecure`).
    token: Option<String>,
    refused: [AtomicU64; 3],
}

impl Access {
    /// The rules for a view listening on `addr`. `token` is required off
    /// loopback (the caller makes it; None with `--insecure`).
    pub(super) fn new(
        addr: SocketAddr,
        allow_origins: &[String],
        allow_hosts: &[String],
        token: Option<String>,
    ) -> Self {
        let ip = addr.ip();
        let mut names: Vec<String> = allow_hosts.iter().map(|h| h.to_ascii_lowercase()).collect();
        if ip.is_loopback() || ip.is_unspecified() {
            names.push("localhost".into());
        }
        if ip.is_unspecified() {
            let node = rustix::system::uname();
            if let Ok(n) = node.nodename().to_str()
                && !n.is_empty()
            {
                names.push(n.to_ascii_lowercase());
            }
        }
        Self {
            port: addr.port(),
            ip,
            names,
            origins: allow_origins.iter().map(|o| normal_origin(o)).collect(),
            token: token.filter(|_| !ip.is_loopback()),
            refused: Default::default(),
        }
    }

    /// The token a URL of this view must carry, if any.
    pub(super) fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    /// Checks one request; a refusal is counted.
    pub(super) fn check(&self, headers: &HeaderMap, query: Option<&str>) -> Result<(), Refusal> {
        let r = self.judge(headers, query);
        if let Err(why) = r {
            self.refused[why as usize].fetch_add(1, Ordering::Relaxed);
        }
        r
    }

    fn judge(&self, headers: &HeaderMap, query: Option<&str>) -> Result<(), Refusal> {
        let host = headers
            .get(header::HOST)
            .and_then(|v| v.to_str().ok())
            .ok_or(Refusal::Host)?;
        if !self.is_own(host) {
            return Err(Refusal::Host);
        }
        if let Some(origin) = headers.get(header::ORIGIN) {
            let origin = origin.to_str().map_err(|_| Refusal::Origin)?;
            let own = origin
                .strip_prefix("http://")
                .is_some_and(|rest| self.is_own(rest));
            if !own && !self.origins.contains(&normal_origin(origin)) {
                return Err(Refusal::Origin);
            }
        }
        if let Some(want) = &self.token {
            let bearer = headers
                .get(header::AUTHORIZATION)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.strip_prefix("Bearer "));
            let given = query
                .into_iter()
                .flat_map(|q| q.split('&'))
                .find_map(|kv| kv.strip_prefix("token="))
                .or(bearer);
            let ok = given.is_some_and(|g| {
                use subtle::ConstantTimeEq;
                bool::from(g.as_bytes().ct_eq(want.as_bytes()))
            });
            if !ok {
                return Err(Refusal::Token);
            }
        }
        Ok(())
    }

    /// Whether `authority` (`host[:port]`, as in `Host` or after an
    /// origin's scheme) is one of the view's own addresses at its port.
    fn is_own(&self, authority: &str) -> bool {
        let (name, port) = split_authority(authority);
        if port.unwrap_or(80) != self.port {
            return false;
        }
        let name = name.to_ascii_lowercase();
        match name
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<IpAddr>()
        {
            // An IP literal cannot be rebound: on every address any of
            // the machine's, else the one listened on.
            Ok(ip) => self.ip.is_unspecified() || ip == self.ip,
            Err(_) => self.names.contains(&name),
        }
    }

    /// (for the Host, for the Origin, for the token) refused so far.
    pub(super) fn refused(&self) -> [u64; 3] {
        self.refused.each_ref().map(|c| c.load(Ordering::Relaxed))
    }
}

/// The 403 answer to a refusal.
pub(super) fn forbidden(why: Refusal) -> (StatusCode, &'static str) {
    (StatusCode::FORBIDDEN, why.message())
}

/// `host[:port]` split; `[v6]:port` keeps its brackets; a port that is
/// not a number is no port of ours (Some(0)).
fn split_authority(a: &str) -> (&str, Option<u16>) {
    let a = a.trim_end_matches('/');
    let colon = if a.starts_with('[') {
        a.rfind("]:").map(|i| i + 1)
    } else {
        a.rfind(':')
    };
    match colon {
        Some(i) => (&a[..i], Some(a[i + 1..].parse().unwrap_or(0))),
        None => (a, None),
    }
}

/// An origin as a browser sends it: `scheme://host[:port]`, lower case,
/// without a trailing slash (a user may write one).
fn normal_origin(o: &str) -> String {
    o.trim().trim_end_matches('/').to_ascii_lowercase()
}

/// A new token: 128 bits from the operating system, as 32 hex digits.
pub(super) fn new_token() -> std::io::Result<String> {
    let mut b = [0u8; 16];
    getrandom::fill(&mut b).map_err(std::io::Error::other)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(pairs: &[(&str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(
                header::HeaderName::from_bytes(k.as_bytes()).unwrap_or_else(|e| panic!("{e}")),
                v.parse().unwrap_or_else(|e| panic!("{e}")),
            );
        }
        h
    }

    fn loopback() -> Access {
        Access::new(
            "127.0.0.1:8765".parse().unwrap_or_else(|e| panic!("{e}")),
            &["https://app.foxglove.dev/".into()],
            &[],
            Some("t".into()),
        )
    }

    #[test]
    fn loopback_accepts_its_own_page_and_desktop_clients() {
        let a = loopback();
        assert_eq!(a.token(), None, "no token on loopback");
        for host in ["127.0.0.1:8765", "localhost:8765", "LOCALHOST:8765"] {
            assert_eq!(a.check(&req(&[("host", host)]), None), Ok(()), "{host}");
            let own = format!("http://{host}");
            assert_eq!(
                a.check(&req(&[("host", host), ("origin", &own)]), None),
                Ok(()),
                "{own}"
            );
        }
        let fox = req(&[
            ("host", "127.0.0.1:8765"),
            ("origin", "https://app.foxglove.dev"),
        ]);
        assert_eq!(a.check(&fox, None), Ok(()));
        assert_eq!(a.refused(), [0, 0, 0]);
    }

    #[test]
    fn another_sites_page_and_a_rebound_name_are_refused_and_counted() {
        let a = loopback();
        let cases = [
            (vec![("host", "evil.example:8765")], Refusal::Host),
            (vec![("host", "127.0.0.1:9999")], Refusal::Host),
            (vec![("host", "127.0.0.2:8765")], Refusal::Host),
            (vec![("host", "127.0.0.1")], Refusal::Host),
            (vec![], Refusal::Host),
            (
                vec![
                    ("host", "127.0.0.1:8765"),
                    ("origin", "https://evil.example"),
                ],
                Refusal::Origin,
            ),
            (
                vec![("host", "127.0.0.1:8765"), ("origin", "null")],
                Refusal::Origin,
            ),
            (
                vec![("host", "127.0.0.1:8765"), ("origin", "http://127.0.0.1:1")],
                Refusal::Origin,
            ),
            (
                vec![
                    ("host", "127.0.0.1:8765"),
                    ("origin", "https://127.0.0.1:8765"),
                ],
                Refusal::Origin,
            ),
        ];
        for (h, why) in &cases {
            assert_eq!(a.check(&req(h), None), Err(*why), "{h:?}");
        }
        assert_eq!(a.refused(), [5, 4, 0]);
    }

    #[test]
    fn off_loopback_the_token_is_required() {
        let a = Access::new(
            "0.0.0.0:8765".parse().unwrap_or_else(|e| panic!("{e}")),
            &[],
            &["robot.lab".into()],
            Some("abc".into()),
        );
        let h = req(&[("host", "192.0.2.7:8765")]);
        assert_eq!(a.check(&h, None), Err(Refusal::Token));
        assert_eq!(a.check(&h, Some("token=abd")), Err(Refusal::Token));
        assert_eq!(a.check(&h, Some("wait=3&token=abc")), Ok(()));
        let bearer = req(&[("host", "robot.lab:8765"), ("authorization", "Bearer abc")]);
        assert_eq!(a.check(&bearer, None), Ok(()));
        let other = req(&[("host", "other.lab:8765"), ("authorization", "Bearer abc")]);
        assert_eq!(a.check(&other, None), Err(Refusal::Host));
        assert_eq!(a.refused(), [1, 0, 2]);
        assert_eq!(new_token().map(|t| t.len()).ok(), Some(32));
    }

    #[test]
    fn authorities_split_with_and_without_ports() {
        assert_eq!(split_authority("a:80"), ("a", Some(80)));
        assert_eq!(split_authority("[::1]:8765"), ("[::1]", Some(8765)));
        assert_eq!(split_authority("[::1]"), ("[::1]", None));
        assert_eq!(split_authority("a:x"), ("a", Some(0)));
    }
}
