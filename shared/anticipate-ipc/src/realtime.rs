//! Real-time settings of a process for a robot: SCHED_FIFO priority, CPU
//! affinity and locked memory. Each is asked for, tried once at start-up,
//! and where the kernel refuses it (no CAP_SYS_NICE, RLIMIT_RTPRIO or
//! RLIMIT_MEMLOCK too low) the process says in one line what was refused and
//! how to grant it, and goes on without it. What a process really runs with
//! is read back from /proc (`observe`), for the run's summary.

use anticipate_model::output::RtSettings;
use std::fmt;
use std::str::FromStr;

/// A set of CPUs as Linux writes it: `0-2,5`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpuList(Vec<usize>);

impl FromStr for CpuList {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?} is not a CPU list like 0-1,3");
        let mut cpus = Vec::new();
        for part in s.split(',') {
            let (a, b) = part.split_once('-').unwrap_or((part, part));
            let (a, b): (usize, usize) = (
                a.trim().parse().map_err(|_| bad())?,
                b.trim().parse().map_err(|_| bad())?,
            );
            if a > b || b >= rustix::thread::CpuSet::MAX_CPU {
                return Err(bad());
            }
            cpus.extend(a..=b);
        }
        cpus.sort_unstable();
        cpus.dedup();
        Ok(Self(cpus))
    }
}

impl fmt::Display for CpuList {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let parts: Vec<String> = self.0.iter().map(usize::to_string).collect();
        f.write_str(&parts.join(","))
    }
}

impl CpuList {
    /// The CPUs this process may run on now.
    pub fn allowed() -> Self {
        let set = rustix::thread::sched_getaffinity(None).unwrap_or_default();
        Self(
            (0..rustix::thread::CpuSet::MAX_CPU)
                .filter(|&i| set.is_set(i))
                .collect(),
        )
    }

    /// The CPUs of `self` that are not in `of`.
    pub fn outside(&self, of: &CpuList) -> Vec<usize> {
        self.0
            .iter()
            .copied()
            .filter(|c| !of.0.contains(c))
            .collect()
    }
}

/// What a process asks for.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO at this priority (1 to 99).
    pub priority: Option<u8>,
    /// Run only on these CPUs.
    pub cpus: Option<CpuList>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub lock_memory: bool,
}

/// How to grant what was refused, per option.
const GRANT_RTPRIO: &str = "grant it with `rtprio 99` for the user in /etc/security/limits.conf, LimitRTPRIO=99 in a systemd unit, or `setcap cap_sys_nice+ep` on the binaries";
const GRANT_MEMLOCK: &str = "raise it with `memlock unlimited` in /etc/security/limits.conf, LimitMEMLOCK=infinity in a systemd unit, or CAP_IPC_LOCK";

/// The limit `r` as text (soft limit).
fn limit(r: rustix::process::Resource) -> String {
    match rustix::process::getrlimit(r).current {
        Some(v) => v.to_string(),
        None => "unlimited".to_owned(),
    }
}

/// Applies `req` to this process (its calling thread for the scheduler:
/// our services are single-threaded); returns one line per refused option.
pub fn apply(req: &RtRequest) -> Vec<String> {
    let mut refused = Vec::new();
    if let Some(cpus) = &req.cpus {
        let mut set = rustix::thread::CpuSet::new();
        cpus.0.iter().for_each(|&c| set.set(c));
        if let Err(e) = rustix::thread::sched_setaffinity(None, &set) {
            refused.push(format!(
                "--cpus {cpus} refused ({e}): this process may run on {}; going on there",
                CpuList::allowed()
            ));
        }
    }
    if let Some(p) = req.priority {
        let param = libc::sched_param {
            sched_priority: i32::from(p),
        };
        // SAFETY: a plain system call on this thread with a valid pointer
        // to a parameter that lives across the call.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc != 0 {
            let e = std::io::Error::last_os_error();
            refused.push(format!(
                "--rt-priority {p} refused ({e}; RLIMIT_RTPRIO is {}): {GRANT_RTPRIO}; going on with the normal scheduler",
                limit(rustix::process::Resource::Rtprio)
            ));
        }
    }
    if req.lock_memory {
        use rustix::mm::MlockAllFlags;
        if let Err(e) = rustix::mm::mlockall(MlockAllFlags::CURRENT | MlockAllFlags::FUTURE) {
            refused.push(format!(
                "--lock-memory refused ({e}; RLIMIT_MEMLOCK is {} bytes): {GRANT_MEMLOCK}; going on without it",
                limit(rustix::process::Resource::Memlock)
            ));
        }
    }
    refused
}

/// What process `pid` runs with now, from /proc (None if it is gone).
pub fn observe(pid: u32) -> Option<RtSettings> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command (which may hold spaces), from field 3 on.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let field = |n: usize| fields.get(n - 3).and_then(|v| v.parse::<u64>().ok());
    let (rt_priority, policy) = (field(40)?, field(41)?);
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let value = |key: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .map(|v| v.trim().to_owned())
    };
    Some(RtSettings {
        policy: match policy {
            0 => "SCHED_OTHER",
            1 => "SCHED_FIFO",
            2 => "SCHED_RR",
            3 => "SCHED_BATCH",
            5 => "SCHED_IDLE",
            _ => "other",
        }
        .to_owned(),
        priority: rt_priority,
        cpus: value("Cpus_allowed_list:").unwrap_or_default(),
        locked_kb: value("VmLck:")
            .and_then(|v| v.trim_end_matches("kB").trim().parse().ok())
            .unwrap_or(0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_parse_as_linux_writes_them() {
        let l: CpuList = "0-2,5,1".parse().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(l.to_string(), "0,1,2,5");
        for bad in ["", "a", "3-1", "1,,2", "99999"] {
            assert!(bad.parse::<CpuList>().is_err(), "{bad}");
        }
        assert!(!CpuList::allowed().0.is_empty());
    }

    #[test]
    fn this_process_is_observed_as_the_kernel_runs_it() {
        let me = observe(std::process::id()).unwrap_or_else(|| panic!("no /proc"));
        assert_eq!(me.policy, "SCHED_OTHER");
        assert_eq!(me.priority, 0);
        assert!(!me.cpus.is_empty());
    }

    #[test]
    fn nothing_asked_nothing_refused() {
        assert!(apply(&RtRequest::default()).is_empty());
    }
}
