//! `anticipate serve`: runs some of the pipeline's services on this host
//! for a launcher on another (`launch --remote ... --listen ...`), the same
//! service binaries in this host's own domain, joined to the rest by the
//! zenoh bridge.

use crate::launch::children::{self, Service, Spawner};
use crate::launch::rt::RtPlan;
use anticipate_bridge::{self as bridge, Endpoint, Facts, Link, LinkSide};
use anticipate_contract::failure::{Failure, check_out_dir, fail1};
use anticipate_contract::graph::{self, Pipeline, Plan, SERVICES};
use anticipate_contract::topics::Namespace;
use anticipate_ipc::collector::missing_here;
use anticipate_ipc::ipc::{self, Ipc};
use anticipate_model::output;
use anyhow::anyhow;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// `anticipate serve`.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// The services to run here (comma-separated), each named in the
    /// launcher's --remote.
    #[arg(
        value_name = "SERVICE[,SERVICE...]",
        value_delimiter = ',',
        required = true
    )]
    pub services: Vec<String>,
    /// The launcher's endpoint (its --listen), e.g. quic/192.168.1.20:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Endpoint,
    /// This host's certificates, for a quic/ endpoint.
    #[command(flatten)]
    pub tls: bridge::TlsArgs,
    /// Namespace of the pipeline (the launcher's).
    #[arg(long, value_name = "NS", default_value = anticipate_contract::topics::DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// Folder for the services' logs and the scenario they were given.
    #[arg(long, value_name = "DIR", default_value = "out-serve")]
    pub out: PathBuf,
    /// Seconds to reach the launcher and get everything here connected,
    /// once it listens.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub connect_timeout_s: f64,
    /// Seconds to wait for the launcher to listen at all (its first
    /// `deploy/launch.sh --listen` builds the link first, a few minutes).
    #[arg(long, value_name = "S", default_value_t = 600.0)]
    pub wait_for_launcher_s: f64,
    /// Folder holding the service binaries (default: as for `launch`).
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
}

/// `anticipate serve`.
pub fn run(args: &ServeArgs) -> Result<(), Failure> {
    let mut served: Vec<&'static str> = Vec::new();
    for s in &args.services {
        let name = SERVICES.iter().copied().find(|n| n == s).ok_or_else(|| {
            Failure::usage(anyhow!(
                "{s:?} is not a service; the services are {}",
                SERVICES.join(", ")
            ))
        })?;
        if !served.contains(&name) {
            served.push(name);
        }
    }
    let t = args.connect_timeout_s;
    if !(t > 0.0 && t < 1e9) {
        return Err(Failure::usage(anyhow!(
            "--connect-timeout-s must be a number of seconds above 0, not {t}"
        )));
    }
    let timeout = Duration::from_secs_f64(t);
    let w = args.wait_for_launcher_s;
    if !(w > 0.0 && w < 1e9) {
        return Err(Failure::usage(anyhow!(
            "--wait-for-launcher-s must be a number of seconds above 0, not {w}"
        )));
    }
    let bin_dir =
        children::locate_services(args.bin_dir.as_deref(), &served).map_err(Failure::usage)?;
    check_out_dir(&args.out)?;
    let logs = args.out.join("logs");
    std::fs::create_dir_all(&logs)
        .map_err(|e| Failure::usage(anyhow!("cannot create {}: {e}", logs.display())))?;
    let ns = &args.namespace;
    let ep = &args.connect;
    let opts = bridge::SessionOpts {
        tls: args.tls.for_endpoint(ep)?,
        ..bridge::SessionOpts::default()
    };
    let waiting = || {
        eprintln!(
            "anticipate serve: nothing answers at {ep} yet; waiting up to {w} s for the launcher (--wait-for-launcher-s; the first `deploy/launch.sh --listen` builds the link before it listens)"
        );
    };
    let attempt = timeout.min(Duration::from_secs(2));
    let wait = Duration::from_secs_f64(w).max(attempt);
    let session = bridge::open_client_waiting(ep, &opts, attempt, wait, waiting)?;
    let t0 = Instant::now();
    let facts = bridge::fetch_facts(&session, ns, ep, timeout.saturating_sub(t0.elapsed()))?;
    if let Some(m) = facts.mismatch() {
        return Err(fail1(anyhow!(m)));
    }
    if let Some(s) = served
        .iter()
        .find(|s| !facts.remote.iter().any(|r| r == *s))
    {
        return Err(Failure::usage(anyhow!(
            "the launcher at {ep} does not expect {s} from another host (its --remote: {})",
            if facts.remote.is_empty() {
                "none".to_owned()
            } else {
                facts.remote.join(", ")
            }
        )));
    }
    let scenario_file = logs.join("scenario.toml");
    output::write_atomic(&scenario_file, facts.scenario.as_bytes())
        .map_err(|e| fail1(anyhow!("cannot write {e}")))?;
    let (mode, buffer) = facts.mode();
    let node = Ipc::new(ns, "serve", mode, buffer).map_err(fail1)?;
    let peers = node.live_peers();
    if !peers.is_empty() {
        return Err(fail1(anyhow!(
            "namespace {ns} is in use in domain {} on this host ({}); serve it in another domain (--domain NAME)",
            ipc::domain(),
            peers.join(", ")
        )));
    }
    // The bridge's ports first: the stages find their upstream in place.
    let link = Link::start(session, ns, LinkSide::Serve(served.clone()), &facts)?;
    let spawner = Spawner {
        bin_dir,
        ns: ns.clone(),
        scenario_file,
        lockstep: facts.lockstep,
        logs: logs.clone(),
        checkpoints: None,
        fault: children::fault_from_env()?,
        startup_timeout_s: timeout.as_secs_f64() + 1.0,
        rt: RtPlan::new(None, &[], false)?,
    };
    let mut services = Vec::new();
    for name in &served {
        let _ = std::fs::remove_file(logs.join(format!("{name}.log")));
        match spawner.spawn(name, false) {
            Ok(child) => services.push(Service {
                name,
                child: Some(child),
                finished: false,
                restarts: 0,
            }),
            Err(e) => {
                children::stop_all(&mut services);
                link.close();
                return Err(fail1(e));
            }
        }
    }
    let result = serve_loop(&node, &link, &mut services, &served, &facts, args, t0);
    link.close();
    children::stop_all(&mut services);
    node.cleanup_dead_nodes();
    result
}

fn serve_loop(
    node: &Ipc,
    link: &Link,
    services: &mut [Service],
    served: &[&'static str],
    facts: &Facts,
    args: &ServeArgs,
    t0: Instant,
) -> Result<(), Failure> {
    let ns = &args.namespace;
    let plan = Plan::served(Pipeline::of_run(&facts.run), served);
    let deadline = t0 + Duration::from_secs_f64(args.connect_timeout_s);
    let mut ready = false;
    let list = served.join(", ");
    eprintln!(
        "anticipate serve: {list} for the launcher at {} (namespace {ns}, {}), logs in {}",
        args.connect,
        if facts.lockstep {
            "lock-step"
        } else {
            "real time"
        },
        args.out.join("logs").display()
    );
    loop {
        if let Some((i, how)) = children::failed_child(services) {
            let name = services[i].name;
            link.ended(name, &format!("it {how} on its host (see its log there)"));
            return Err(fail1(anyhow!(
                "{name} {how} (see {}/logs/{name}.log); the launcher was told",
                args.out.display()
            )));
        }
        if let Some(why) = link.gone() {
            let finished = served.iter().all(|s| {
                graph::row(s)
                    .and_then(|r| r.writes.first())
                    .is_some_and(|t| link.sent_last_tick(t))
            });
            eprintln!("anticipate serve: link: {}", link.end_line());
            if finished {
                eprintln!("anticipate serve: the run is over ({why})");
                return Ok(());
            }
            return Err(fail1(anyhow!("{why} before the run's end; {list} stopped")));
        }
        if let Some(sig) = ipc::pending_signal() {
            for s in served {
                link.ended(s, &format!("its serve process was stopped by {sig}"));
            }
            return match sig {
                "SIGINT" => Err(Failure {
                    error: anyhow!("interrupted"),
                    code: 130,
                }),
                _ => Ok(()),
            };
        }
        if !ready {
            let missing = missing_here(
                &plan,
                false,
                |t| {
                    let p: Result<_, Failure> =
                        anticipate_contract::with_topic!(t, T => node.peek::<T>().map_err(fail1));
                    Some(p.ok().flatten())
                },
                |t| ns.service(t),
            );
            match missing {
                None => {
                    for s in served {
                        link.ready(s)?;
                    }
                    ready = true;
                    eprintln!(
                        "anticipate serve: {list} connected in {:.1} ms; waiting for the launcher's start",
                        t0.elapsed().as_secs_f64() * 1e3
                    );
                }
                Some(m) if Instant::now() >= deadline => {
                    let what = format!(
                        "{} did not connect within {} s on this host: {}",
                        m.service, args.connect_timeout_s, m.what
                    );
                    for s in served {
                        link.ended(s, &what);
                    }
                    return Err(fail1(anyhow!("{what} (see {}/logs/)", args.out.display())));
                }
                Some(_) => {}
            }
        }
        std::thread::sleep(Duration::from_millis(if ready { 50 } else { 5 }));
    }
}
