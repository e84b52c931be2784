//! CLOCK_MONOTONIC in nanoseconds, the time base of every sample header, and
//! an absolute sleep for the world's tick schedule.

use rustix::time::{ClockId, Timespec};

/// Now, in ns of CLOCK_MONOTONIC (the clock of `Header` timestamps).
pub fn now_ns() -> u64 {
    let t = rustix::time::clock_gettime(ClockId::Monotonic);
    // CLOCK_MONOTONIC is non-negative.
    (t.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(t.tv_nsec as u64)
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
