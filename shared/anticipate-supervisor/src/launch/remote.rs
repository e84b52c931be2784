//! The launcher's side of the zenoh bridge (`--listen`).

use super::LaunchArgs;
use anticipate_bridge::{self as bridge, Link, LinkSide};
use anticipate_contract::failure::Failure;
use anticipate_contract::graph::{Placement, Plan};
use anticipate_ipc::ipc::RunInfo;
use anyhow::anyhow;
use std::collections::BTreeMap;
use std::time::Duration;

/// The launcher's zenoh session on `ep`: plain TCP on loopback (or with
/// --insecure), else TLS with mutual authentication and access control
/// (`hosts`: each remote service and the host allowed to serve it).
pub(super) fn open(
    ep: &bridge::Endpoint,
    args: &LaunchArgs,
    hosts: BTreeMap<String, Option<String>>,
    timeout_s: f64,
) -> Result<bridge::Session, Failure> {
    if !ep.is_tls() && !ep.is_loopback() && !args.insecure {
        return Err(Failure::usage(anyhow!(
            "--listen {ep} is reachable from other hosts and plain TCP is neither encrypted nor authenticated: listen on quic/{} with --tls-ca, --tls-cert and --tls-key (deploy/certs.sh makes them), or add --insecure",
            ep.address()
        )));
    }
    let tls = args.tls.for_endpoint(ep)?;
    if tls.is_none()
        && let Some(h) = hosts.values().flatten().next()
    {
        return Err(Failure::usage(anyhow!(
            "--remote ...@{h} names a host by its certificate, which needs a quic/ endpoint"
        )));
    }
    let opts = bridge::SessionOpts {
        scouting: args.scouting,
        acl: tls.is_some().then(|| (args.namespace.clone(), hosts)),
        tls,
    };
    bridge::open_session(Some(ep), None, &opts, Duration::from_secs_f64(timeout_s))
}

/// The launcher's side of the bridge (`--listen`), answering the run's facts.
pub(super) fn listen(
    session: bridge::Session,
    args: &LaunchArgs,
    plan: &Plan,
    scenario: &anticipate_model::Scenario,
    run: RunInfo,
) -> Result<Link, Failure> {
    let facts = bridge::Facts {
        version: env!("CARGO_PKG_VERSION").to_owned(),
        run,
        scenario: scenario.to_toml_string(),
        lockstep: args.lockstep,
        remote: plan
            .services(Placement::Remote)
            .map(str::to_owned)
            .collect(),
        types: bridge::Facts::types_here(),
    };
    let ns = &args.namespace;
    let link = Link::start(session, ns, LinkSide::Launcher(plan.clone()), &facts)?;
    if let Some(ep) = &args.listen {
        eprintln!("anticipate: listening on {ep} (namespace {ns})");
    }
    Ok(link)
}
