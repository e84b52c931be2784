//! CLOCK_MONOTONIC in nanoseconds, the time base of every sample header, and
//! an absolute sleep for the world's tick schedule; the wall clock (for
//! stamps from outside, a ROS 2 image's) and the process's CPU time.

use rustix::time::{ClockId, Timespec};

fn ns(id: ClockId) -> u64 {
    let t = rustix::time::clock_gettime(id);
    // These clocks are non-negative.
    (t.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(t.tv_nsec as u64)
}

/// Now, in ns of CLOCK_MONOTONIC (the clock of `Header` timestamps).
pub fn now_ns() -> u64 {
    ns(ClockId::Monotonic)
}

/// Now, in ns since the Unix epoch (CLOCK_REALTIME).
pub fn unix_ns() -> u64 {
    ns(ClockId::Realtime)
}

/// The CPU time this process has used, ns (all its threads).
pub fn process_cpu_ns() -> u64 {
    ns(ClockId::ProcessCPUTime)
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (returns at once if it
/// has passed; an interrupting signal ends the sleep early).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = Timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as i64,
        tv_nsec: (deadline_ns % 1_000_000_000) as _,
    };
    let _ = rustix::thread::clock_nanosleep_absolute(rustix::thread::ClockId::Monotonic, &ts);
}
