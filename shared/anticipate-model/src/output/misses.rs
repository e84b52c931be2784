//! Deadline misses by cause (summary.json's `deadline_miss_causes`, and
//! `anticipate latency`'s): pure, fed what the collector receives.

use super::absent;
use serde::{Deserialize, Serialize};

/// Why the world missed its deadlines (`summary.json`'s
/// `deadline_miss_causes`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MissCauses {
    /// Misses because the host did not run the world on time: the tick
    /// before went out more than half a period late (after a stall the world
    /// catches up one tick at a time, and the controls of those ticks cannot
    /// be there yet).
    pub world_late: u64,
    /// Misses with the world on time: u(k) came after its deadline.
    pub control_late: u64,
    /// A live camera's ticks without a frame: none came within 1.5 periods
    /// (docs/ros2.md, "A live camera"); absent when 0.
    #[serde(default, skip_serializing_if = "absent::is_zero")]
    pub frame_late: u64,
    /// A live camera's ticks whose frame was refused (its encoding, size or
    /// layout); absent when 0.
    #[serde(default, skip_serializing_if = "absent::is_zero")]
    pub frame_refused: u64,
}

/// Tells the causes of deadline misses apart from the drive samples: the
/// world publishes x(k) at its deadline t0 + k period, so `origin_ns(k) - t0
/// - k period` is how late the host ran the world at tick k (t0 is taken as
/// the earliest `origin_ns - k period` seen). A miss at tick k + 1 (u(k)
/// not there) is the host's when x(k) went out more than half a period
/// late: the control then had less than half of its period. Pure: the
/// collector and `anticipate latency` feed it what they receive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissClassifier {
    period_ns: u64,
    t0: Option<u64>,
    /// The previous drive sample's tick and lateness.
    prev: Option<(u64, u64)>,
    /// The misses so far, by cause.
    pub causes: MissCauses,
    /// The world's largest lateness so far, ns.
    pub longest_stall_ns: u64,
}

impl MissClassifier {
    /// A classifier for a run at `rate_hz`.
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period_ns: (1e9 / rate_hz).round() as u64,
            t0: None,
            prev: None,
            causes: MissCauses::default(),
            longest_stall_ns: 0,
        }
    }

    /// The drive sample of tick `tick`, published at `origin_ns`, flagged
    /// `missed` when u(tick - 1) had not come by the deadline.
    pub fn drive(&mut self, tick: u64, origin_ns: u64, missed: bool) {
        let start = origin_ns.saturating_sub(tick.saturating_mul(self.period_ns));
        let t0 = *self.t0.insert(self.t0.map_or(start, |t| t.min(start)));
        let late = start - t0;
        self.longest_stall_ns = self.longest_stall_ns.max(late);
        if missed {
            // Without the tick before (a loss), this tick's own lateness.
            let before = self
                .prev
                .filter(|(t, _)| t + 1 == tick)
                .map_or(late, |(_, l)| l);
            if before > self.period_ns / 2 {
                self.causes.world_late += 1;
            } else {
                self.causes.control_late += 1;
            }
        }
        self.prev = Some((tick, late));
    }

    /// A live camera's tick that went out without a frame (`missed`), its
    /// frame refused (`refused`) or not.
    pub fn frame(&mut self, missed: bool, refused: bool) {
        match (missed, refused) {
            (false, _) => {}
            (true, false) => self.causes.frame_late += 1,
            (true, true) => self.causes.frame_refused += 1,
        }
    }

    /// All misses so far.
    pub fn misses(&self) -> u64 {
        let c = &self.causes;
        c.world_late + c.control_late + c.frame_late + c.frame_refused
    }
}
