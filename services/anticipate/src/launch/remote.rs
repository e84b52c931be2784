//! The launcher's side of the zenoh bridge (`--listen`).

use super::LaunchArgs;
use crate::Failure;
use crate::bridge::{self, Link, LinkSide};
use anticipate_ipc::graph::{Placement, Plan};
use anticipate_ipc::ipc::RunInfo;

/// The launcher's side of the bridge (`--listen`), answering the run's facts.
pub(super) fn listen(
    session: zenoh::Session,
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
