//! `launch --rt-priority N --cpus ... --lock-memory`: what each process of
//! the pipeline asks the kernel for, and what it got.
//!
//! Priorities (SCHED_FIFO): the control loop's stages (world-simulator,
//! delayed-perception, adaptive-response, anticipating-response) run at N,
//! event-detector at N - 1 and the launcher's collector at N - 2 (never
//! below 1): a late event or a late row costs nothing, a late control is a
//! deadline miss.

use anticipate_contract::failure::Failure;
use anticipate_contract::graph::SERVICES;
use anticipate_ipc::realtime::{self, CpuList, RtRequest};
use anticipate_model::output::RtSettings;
use anyhow::anyhow;
use std::collections::BTreeMap;

/// The services below the loop's priority, and by how much.
const BELOW_LOOP: [(&str, u8); 2] = [("event-detector", 1), ("launcher", 2)];

/// What the run asks for, per process.
#[derive(Debug, Clone, Default)]
pub(crate) struct RtPlan {
    priority: Option<u8>,
    cpus_all: Option<CpuList>,
    cpus: BTreeMap<String, CpuList>,
    lock_memory: bool,
}

impl RtPlan {
    /// From the flags: `--cpus LIST` for every process, `--cpus
    /// SERVICE=LIST` (repeated) for one (`launcher` for the collector).
    pub(crate) fn new(
        priority: Option<u8>,
        cpus: &[String],
        lock_memory: bool,
    ) -> Result<Self, Failure> {
        let usage = |e: String| Failure::usage(anyhow!(e));
        let allowed = CpuList::allowed();
        let mut plan = Self {
            priority,
            lock_memory,
            ..Self::default()
        };
        for spec in cpus {
            let (who, list) = match spec.split_once('=') {
                Some((w, l)) => (Some(w), l),
                None => (None, spec.as_str()),
            };
            let list: CpuList = list.parse().map_err(|e| usage(format!("--cpus: {e}")))?;
            let outside = list.outside(&allowed);
            if !outside.is_empty() {
                return Err(usage(format!(
                    "--cpus {spec}: CPU {outside:?} is not one this process may use ({allowed})"
                )));
            }
            match who {
                None => plan.cpus_all = Some(list),
                Some(w) if SERVICES.contains(&w) || w == "launcher" => {
                    plan.cpus.insert(w.to_owned(), list);
                }
                Some(w) => {
                    return Err(usage(format!(
                        "--cpus {spec}: {w:?} is not a service; the services are {} (and launcher)",
                        SERVICES.join(", ")
                    )));
                }
            }
        }
        Ok(plan)
    }

    /// Whether anything is asked for.
    pub(crate) fn any(&self) -> bool {
        self.priority.is_some()
            || self.cpus_all.is_some()
            || !self.cpus.is_empty()
            || self.lock_memory
    }

    /// What process `name` (a service, or `launcher`) asks for.
    pub(crate) fn request(&self, name: &str) -> RtRequest {
        let below = BELOW_LOOP
            .iter()
            .find(|(n, _)| *n == name)
            .map_or(0, |(_, b)| *b);
        RtRequest {
            priority: self.priority.map(|p| p.saturating_sub(below).max(1)),
            cpus: self.cpus.get(name).or(self.cpus_all.as_ref()).cloned(),
            lock_memory: self.lock_memory,
        }
    }

    /// The service flags for `name`.
    pub(crate) fn args(&self, name: &str) -> Vec<String> {
        let r = self.request(name);
        let mut a = Vec::new();
        if let Some(p) = r.priority {
            a.extend(["--rt-priority".to_owned(), p.to_string()]);
        }
        if let Some(c) = r.cpus {
            a.extend(["--cpus".to_owned(), c.to_string()]);
        }
        if r.lock_memory {
            a.push("--lock-memory".to_owned());
        }
        a
    }

    /// What every process runs with (read from /proc once they are all
    /// connected: the spawned services' `pids` and the launcher), and one
    /// line per option that some were refused, naming them; `own` are the
    /// launcher's own refusals (they give the reason).
    pub(crate) fn report(
        &self,
        pids: impl Iterator<Item = (&'static str, u32)>,
        own: &[String],
    ) -> BTreeMap<String, RtSettings> {
        let mut seen = BTreeMap::new();
        let pids = pids.chain([("launcher", std::process::id())]);
        let mut refused: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
        for (name, pid) in pids {
            let Some(got) = realtime::observe(pid) else {
                continue;
            };
            let want = self.request(name);
            if want
                .priority
                .is_some_and(|p| got.policy != "SCHED_FIFO" || got.priority != u64::from(p))
            {
                refused.entry("--rt-priority").or_default().push(name);
            }
            if want
                .cpus
                .as_ref()
                .is_some_and(|c| got.cpus.parse::<CpuList>().ok().as_ref() != Some(c))
            {
                refused.entry("--cpus").or_default().push(name);
            }
            if want.lock_memory && got.locked_kb == 0 {
                refused.entry("--lock-memory").or_default().push(name);
            }
            seen.insert(name.to_owned(), got);
        }
        for (option, who) in refused {
            // The launcher's own line gives the reason; said with the value asked.
            let asked = match option {
                "--rt-priority" => format!("{option} {}", self.priority.unwrap_or(0)),
                _ => option.to_owned(),
            };
            let reason = own
                .iter()
                .find(|l| l.starts_with(option))
                .and_then(|l| l.split_once(" refused"))
                .map_or("", |(_, r)| r);
            let why = format!("{asked} refused{reason}");
            eprintln!("anticipate: {why} [for {}]", who.join(", "));
        }
        seen
    }
}
