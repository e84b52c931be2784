//! The launcher's children: how the services are spawned (and respawned
//! under `--restart`), how a failed one is noticed and said, and how all of
//! them are stopped.

use anticipate_contract::failure::Failure;
use anticipate_contract::graph::SERVICES;
use anticipate_contract::topics::Namespace;
use anticipate_ipc::collector::Collector;
use anticipate_ipc::ipc::Ipc;
use anticipate_ipc::{ipc, stage};
use anyhow::anyhow;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A service of the run: spawned (`child`), or external (no child: someone
/// else runs it, `launch --external`).
pub(crate) struct Service {
    pub(crate) name: &'static str,
    pub(crate) child: Option<Child>,
    pub(crate) finished: bool,
    pub(crate) restarts: u32,
}

/// How to start (and restart) the services.
pub(crate) struct Spawner {
    pub(crate) bin_dir: PathBuf,
    pub(crate) ns: Namespace,
    pub(crate) scenario_file: PathBuf,
    pub(crate) lockstep: bool,
    pub(crate) logs: PathBuf,
    /// With --restart: where each service keeps its checkpoint.
    pub(crate) checkpoints: Option<PathBuf>,
    /// From `ANTICIPATE_FAULT`: (service, tick) for each service that crashes.
    pub(crate) fault: Vec<(String, u64)>,
    /// How long a stage waits at start-up for its upstream publishers (s).
    pub(crate) startup_timeout_s: f64,
    /// What each service asks the kernel for.
    pub(crate) rt: crate::launch::rt::RtPlan,
}

impl Spawner {
    pub(crate) fn checkpoint(&self, name: &str) -> Option<PathBuf> {
        self.checkpoints
            .as_ref()
            .map(|d| d.join(format!("{name}.ckpt")))
    }

    /// The restart marker (see `stage::restart_marker`).
    pub(crate) fn marker(&self) -> Option<PathBuf> {
        self.checkpoints
            .as_ref()
            .map(|d| d.join(stage::RESTART_MARKER))
    }

    /// Starts `name`; `resume` restarts it from its checkpoint. Its log is
    /// appended to, so that a restarted service's log follows the crashed one's.
    pub(crate) fn spawn(&self, name: &'static str, resume: bool) -> anyhow::Result<Child> {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.logs.join(format!("{name}.log")))
            .map_err(|e| anyhow!("cannot create log for {name}: {e}"))?;
        let err = log.try_clone()?;
        let mut cmd = Command::new(service_binary(&self.bin_dir, name));
        cmd.arg("--domain")
            .arg(ipc::domain().as_str())
            .arg("--namespace")
            .arg(self.ns.as_str())
            .arg("--scenario")
            .arg(&self.scenario_file);
        if self.lockstep {
            cmd.arg("--lockstep");
        }
        cmd.arg("--startup-timeout-s")
            .arg(self.startup_timeout_s.to_string())
            .args(self.rt.args(name));
        if let Some(c) = self.checkpoint(name) {
            cmd.arg("--checkpoint").arg(c);
            if resume {
                cmd.arg("--resume");
            }
        }
        if let Some((_, tick)) = self.fault.iter().find(|(s, _)| s == name && !resume) {
            cmd.arg("--crash-at-tick").arg(tick.to_string());
        }
        cmd.env(ipc::SUPERVISOR_ENV, std::process::id().to_string());
        cmd.stdin(Stdio::null()).stdout(log).stderr(err);
        cmd.spawn().map_err(|e| anyhow!("cannot start {name}: {e}"))
    }
}

pub(crate) fn service_binary(dir: &Path, name: &str) -> PathBuf {
    dir.join(name)
}

/// The folder of the binaries of the services `needed` (a run's: the five of
/// the report's pipeline, and `ball-tracker` with the camera; those a host
/// serves): `bin_dir` if given, else the folder of this executable, else
/// the first folder on PATH that holds them all. The error names what is
/// missing and every folder looked in.
pub(crate) fn locate_services(
    bin_dir: Option<&Path>,
    needed: &[&str],
) -> Result<PathBuf, anyhow::Error> {
    let has_all = |d: &Path| needed.iter().all(|s| service_binary(d, s).is_file());
    let candidates: Vec<PathBuf> = match bin_dir {
        Some(d) => vec![d.to_path_buf()],
        None => std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
            .into_iter()
            .chain(
                std::env::var_os("PATH")
                    .iter()
                    .flat_map(std::env::split_paths),
            )
            .collect(),
    };
    if let Some(d) = candidates.iter().find(|d| has_all(d)) {
        return Ok(d.clone());
    }
    let looked: Vec<String> = candidates.iter().map(|d| d.display().to_string()).collect();
    let missing: Vec<&str> = match candidates.first() {
        Some(d) => needed
            .iter()
            .copied()
            .filter(|s| !service_binary(d, s).is_file())
            .collect(),
        None => needed.to_vec(),
    };
    Err(anyhow!(
        "service binaries not found: {} missing in {}{} (build them with `cargo build --release`, or install the set with deploy/install.sh; deploy/launch.sh builds ball-tracker for a scenario with a [camera])",
        missing.join(", "),
        looked.first().map_or("", String::as_str),
        if looked.len() > 1 {
            format!(
                ", and no folder on PATH holds them all (looked in {})",
                looked[1..].join(", ")
            )
        } else {
            String::new()
        }
    ))
}

/// The first service that has failed, said with how.
pub(crate) fn check_children(services: &mut [Service]) -> Option<String> {
    failed_child(services).map(|(i, how)| format!("{} {how}", services[i].name))
}

/// The first service that has failed: its index and how it ended.
pub(crate) fn failed_child(services: &mut [Service]) -> Option<(usize, String)> {
    failed_child_but(services, None)
}

/// As `failed_child`, leaving the child of service `skip` alone.
pub(crate) fn failed_child_but(
    services: &mut [Service],
    skip: Option<usize>,
) -> Option<(usize, String)> {
    for (i, s) in services.iter_mut().enumerate() {
        if skip == Some(i) {
            continue;
        }
        let Some(child) = s.child.as_mut().filter(|_| !s.finished) else {
            continue;
        };
        if let Ok(Some(status)) = child.try_wait() {
            s.finished = true;
            if !status.success() {
                return Some((i, describe(status)));
            }
        }
    }
    None
}

pub(crate) fn describe(status: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (_, Some(sig)) => format!("was killed by signal {sig} ({})", signal_name(sig)),
        (Some(c), None) => format!("exited with code {c}"),
        (None, None) => "ended".to_owned(),
    }
}

pub(crate) fn signal_name(sig: i32) -> &'static str {
    match sig {
        1 => "SIGHUP",
        2 => "SIGINT",
        6 => "SIGABRT",
        9 => "SIGKILL",
        11 => "SIGSEGV",
        15 => "SIGTERM",
        _ => "signal",
    }
}

/// Lets finished services leave, then SIGTERM, then SIGKILL whoever remains.
pub(crate) fn stop_all(services: &mut [Service]) {
    let grace = Instant::now() + Duration::from_millis(300);
    let alive = |services: &mut [Service]| {
        services.iter_mut().filter(|s| !s.finished).fold(0, |n, s| {
            let Some(child) = s.child.as_mut() else {
                return n; // external: not ours to stop
            };
            if let Ok(Some(_)) = child.try_wait() {
                s.finished = true;
                n
            } else {
                n + 1
            }
        })
    };
    while alive(services) > 0 && Instant::now() < grace {
        std::thread::sleep(Duration::from_millis(2));
    }
    let running = services.iter().filter(|s| !s.finished);
    for child in running.filter_map(|s| s.child.as_ref()) {
        if let Some(pid) = rustix::process::Pid::from_raw(child.id() as i32) {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
    }
    let hard = Instant::now() + Duration::from_millis(1500);
    while alive(services) > 0 && Instant::now() < hard {
        std::thread::sleep(Duration::from_millis(2));
    }
    for s in services.iter_mut().filter(|s| !s.finished) {
        if let Some(child) = s.child.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
        s.finished = true;
    }
}

/// How often the launcher looks whether an external service is gone.
pub(crate) const EXTERNAL_CHECK: Duration = Duration::from_millis(200);

/// An external service that is gone before its last tick, said: iceoryx2
/// notices a dead node (node liveness), cleans up its ports, and its topics
/// are left without a publisher. One whose last tick is in has finished.
pub(crate) fn external_gone(
    node: &Ipc,
    inputs: &Collector,
    services: &mut [Service],
    last_tick: u64,
) -> Option<String> {
    let mut running = services
        .iter_mut()
        .filter(|s| s.child.is_none() && !s.finished)
        .peekable();
    running.peek()?;
    let mut waiting = Vec::new();
    for s in running {
        if inputs.output_of(s.name) == Some(last_tick) {
            s.finished = true;
        } else {
            waiting.push(s.name);
        }
    }
    if waiting.is_empty() {
        return None;
    }
    node.cleanup_dead_nodes();
    waiting.into_iter().find_map(|name| {
        inputs
            .unpublished(name)
            .map(|topic| format!("{name} (external) is gone: no publisher on {topic} any more"))
    })
}

/// The variable that makes services crash (SIGKILL themselves) at a tick,
/// to try `--restart`: `ANTICIPATE_FAULT=<service>@<tick>[,<service>@<tick>...]`
/// (first start only; one tick per service).
pub const FAULT_ENV: &str = "ANTICIPATE_FAULT";

/// Parses `ANTICIPATE_FAULT` (`<service>@<tick>`, comma-separated).
pub(crate) fn fault_from_env() -> Result<Vec<(String, u64)>, Failure> {
    let Ok(v) = std::env::var(FAULT_ENV) else {
        return Ok(Vec::new());
    };
    let one = |f: &str| {
        let (s, t) = f.trim().split_once('@')?;
        let t = t.parse::<u64>().ok()?;
        SERVICES.contains(&s).then(|| (s.to_owned(), t))
    };
    let each_once = |f: &Vec<(String, u64)>| {
        let mut names: Vec<&str> = f.iter().map(|(s, _)| s.as_str()).collect();
        names.sort_unstable();
        names.dedup();
        names.len() == f.len()
    };
    let parsed: Option<Vec<(String, u64)>> = v.split(',').map(one).collect();
    match parsed.filter(each_once) {
        Some(f) => Ok(f),
        None => Err(Failure::usage(anyhow!(
            "{FAULT_ENV}={v:?} must be <service>@<tick>[,<service>@<tick>...], each service once, of: {}",
            SERVICES.join(", ")
        ))),
    }
}

/// Why a lock-step run that stopped making progress is ended: where each
/// topic stands, so that the stage that holds the others up can be seen.
pub(crate) fn stalled(next_row: u64, inputs: &Collector, after: Duration) -> String {
    let newest = inputs
        .pipeline()
        .services()
        .map(|s| {
            let t = inputs
                .output_of(s)
                .map_or_else(|| "none".to_owned(), |t| t.to_string());
            format!("{s} {t}")
        })
        .collect::<Vec<_>>()
        .join(", ");
    format!(
        "the lock-step pipeline made no progress for {:.0} s: row {next_row} never completed (newest tick received from {newest}; see the logs)",
        after.as_secs_f64()
    )
}
