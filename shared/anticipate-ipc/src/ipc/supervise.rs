//! Process supervision: the termination signals we handle ourselves, and
//! whether the launcher that started us is still there.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The termination signals we handle ourselves (iceoryx2's own handler is
/// disabled, so that we know which signal arrived).
const SIGNALS: [(i32, &str); 3] = [
    (signal_hook::consts::SIGINT, "SIGINT"),
    (signal_hook::consts::SIGTERM, "SIGTERM"),
    (signal_hook::consts::SIGHUP, "SIGHUP"),
];

fn signal_flags() -> &'static [Arc<AtomicBool>; 3] {
    static FLAGS: std::sync::OnceLock<[Arc<AtomicBool>; 3]> = std::sync::OnceLock::new();
    FLAGS.get_or_init(|| {
        let flags: [Arc<AtomicBool>; 3] = Default::default();
        for ((sig, _), flag) in SIGNALS.iter().zip(&flags) {
            // Registration fails only for forbidden signals (SIGKILL, ...).
            let _ = signal_hook::flag::register(*sig, Arc::clone(flag));
        }
        flags
    })
}

/// The variable through which a launcher tells its services its pid, so
/// that they can tell when it is gone (they are re-parented).
pub const SUPERVISOR_ENV: &str = "ANTICIPATE_SUPERVISOR_PID";

/// The process this one should outlive: `ANTICIPATE_SUPERVISOR_PID` when a
/// launcher set it, else the parent we had when first asked.
pub(super) fn supervisor() -> Option<rustix::process::Pid> {
    static PARENT: std::sync::OnceLock<Option<rustix::process::Pid>> = std::sync::OnceLock::new();
    *PARENT.get_or_init(|| {
        let from_env = std::env::var(SUPERVISOR_ENV)
            .ok()
            .and_then(|v| v.parse::<i32>().ok());
        match from_env {
            Some(pid) => rustix::process::Pid::from_raw(pid),
            None => rustix::process::getppid(),
        }
    })
}

/// Whether the process that started us has died (we were re-parented).
pub fn orphaned() -> bool {
    supervisor().is_some_and(|s| rustix::process::getppid() != Some(s))
}

/// Installs our handlers for SIGINT, SIGTERM and SIGHUP (idempotent).
pub fn install_signal_handlers() {
    let _ = signal_flags();
}

/// The termination signal that has arrived, if any.
pub fn pending_signal() -> Option<&'static str> {
    SIGNALS
        .iter()
        .zip(signal_flags())
        .find(|(_, f)| f.load(Ordering::Relaxed))
        .map(|((_, name), _)| *name)
}
