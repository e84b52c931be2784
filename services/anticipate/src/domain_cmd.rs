//! `anticipate domain`: what a domain is on this machine (iceoryx2's root
//! folder and prefix, the pipelines running in it), and its iceoryx2
//! configuration file for `iox2` and the language bindings.

use crate::Failure;
use anticipate_ipc::ipc::{self, Domain};
use std::collections::BTreeMap;

/// `anticipate domain`.
#[derive(Debug, clap::Args)]
pub struct DomainArgs {
    /// The domain (default: --domain, else ANTICIPATE_DOMAIN, else this user's own).
    #[arg(value_name = "NAME")]
    pub name: Option<Domain>,
    /// Print only the domain's iceoryx2 configuration (TOML), for `iox2
    /// --config FILE` or `iceoryx2.config.from_file(FILE)`.
    #[arg(long)]
    pub iceoryx2_config: bool,
}

/// `anticipate domain`.
pub fn run(args: &DomainArgs) -> Result<(), Failure> {
    let d = args.name.as_ref().unwrap_or_else(|| ipc::domain());
    if args.iceoryx2_config {
        print!("{}", d.iceoryx2_toml());
        return Ok(());
    }
    let own = *d == Domain::for_user();
    println!("domain {d}{}", if own { " (this user's own)" } else { "" });
    println!("  iceoryx2 root folder: {}/", d.root_path().display());
    println!("  iceoryx2 file prefix: {}", d.prefix());
    if let Some(p) = d.access_problem() {
        println!("  not usable: {p}");
        return Ok(());
    }
    // Live nodes by namespace (a node is `<namespace>/<process>`).
    let mut by_ns: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for n in ipc::all_live_nodes(d) {
        let (ns, process) = n.split_once('/').unwrap_or(("", n.as_str()));
        by_ns
            .entry(ns.to_owned())
            .or_default()
            .push(process.to_owned());
    }
    if by_ns.is_empty() {
        println!("  running: nothing");
    }
    for (ns, processes) in &by_ns {
        println!("  namespace {ns}: {}", processes.join(", "));
    }
    println!(
        "for iox2 or iceoryx2's Python binding: anticipate domain {d} --iceoryx2-config > {d}.toml"
    );
    Ok(())
}
