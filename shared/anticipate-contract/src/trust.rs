//! What a reader believes of a sample's tick. Nothing from outside the
//! process is trusted: every reader (a stage's or the collector's `Inbox`,
//! the bridge taking samples from a link, `replay` reading a file) passes
//! each tick through a `TickGate` before it uses the sample. Pure: no IPC,
//! no clock, no allocation.

use serde::Serialize;
use std::fmt;

/// What a gate says of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The stream's next sample (perhaps after a gap it may have): take it.
    Take,
    /// At or behind the newest tick taken: a replay after a restart, or a
    /// stale copy; skipped, not counted.
    Behind,
    /// Not believed, and why (counted by the gate).
    Refused(Refusal),
}

/// Why a tick was not believed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    /// Beyond the run's last tick.
    BeyondRun,
    /// Further ahead of the newest tick taken than the stream can jump
    /// (the reader's buffer), and not followed by the tick after it.
    TooFarAhead,
    /// Not exactly the next tick where nothing may be lost (the bridge in
    /// lock-step).
    NotNext,
}

impl Refusal {
    /// Every reason, in the order of `TickGate::refused`.
    pub const ALL: [Refusal; 3] = [Self::BeyondRun, Self::TooFarAhead, Self::NotNext];

    /// The reason as one word (summary.json's key).
    pub fn name(self) -> &'static str {
        match self {
            Self::BeyondRun => "beyond_run",
            Self::TooFarAhead => "too_far_ahead",
            Self::NotNext => "not_next",
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::BeyondRun => "tick beyond the run's last",
            Self::TooFarAhead => "tick further ahead than the stream can jump",
            Self::NotNext => "not the next tick",
        })
    }
}

/// The bounds one reader holds a topic's ticks to, and what it refused.
///
/// A stream of ticks only grows. A sample more than `window` ticks beyond
/// the newest one taken cannot be the stream's (a reader's buffer holds at
/// most `window` samples, so that is the largest jump losses can make)
/// unless the stream really moved on while the reader was away (a stall, a
/// restart in real time): then the next sample is the tick after it, with
/// the sequence number after its. So such a sample is refused and
/// remembered, and the one that continues it is taken. A single forged
/// sample, however far ahead, costs nothing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickGate {
    /// The run's last tick: nothing beyond it is believed.
    pub horizon: Option<u64>,
    /// The largest jump a stream of this topic can make; None: a sparse
    /// topic (events), whose ticks may lie far apart.
    pub window: Option<u64>,
    /// Before the first sample: the tick the stream starts at (a fresh
    /// run's readers: 0), so that the window holds from the first sample.
    pub origin: Option<u64>,
    /// Every tick must be the one after the newest taken (from `origin`).
    pub exact: bool,
    /// The last sample refused as too far ahead: (tick, seq).
    candidate: Option<(u64, u64)>,
    /// Refused so far, per `Refusal::ALL`.
    refused: [u64; 3],
}

impl TickGate {
    /// A gate with these bounds.
    pub fn new(horizon: Option<u64>, window: Option<u64>, origin: Option<u64>) -> Self {
        Self {
            horizon,
            window,
            origin,
            ..Self::default()
        }
    }

    /// The same gate, taking only the tick after the newest where `exact`.
    pub fn exact(self, exact: bool) -> Self {
        Self { exact, ..self }
    }

    /// The same gate for a topic with a sample at every tick
    /// (`every_tick`) or a sparse one: no window, nothing exact.
    pub fn for_topic(self, every_tick: bool) -> Self {
        Self {
            window: self.window.filter(|_| every_tick),
            exact: self.exact && every_tick,
            ..self
        }
    }

    /// Judges a sample of `tick` with sequence number `seq`, given the
    /// newest tick the reader has taken (`last`).
    pub fn check(&mut self, last: Option<u64>, tick: u64, seq: u64) -> Verdict {
        if self.horizon.is_some_and(|h| tick > h) {
            return self.refuse(Refusal::BeyondRun);
        }
        if last.is_some_and(|l| tick <= l) {
            return Verdict::Behind;
        }
        // The tick the stream must be at or before, if there is a bound.
        let base = last.or(self.origin.map(|o| o.saturating_sub(1)));
        if self.exact {
            let next = match (last, self.origin) {
                (Some(l), _) => Some(l + 1),
                (None, o) => o,
            };
            if next.is_some_and(|n| tick != n) {
                return self.refuse(Refusal::NotNext);
            }
        } else if let (Some(b), Some(w)) = (base, self.window) {
            let jump = tick - b.min(tick);
            let continues = self.candidate.is_some_and(|(t, s)| {
                t.checked_add(1) == Some(tick) && s.checked_add(1) == Some(seq)
            });
            if jump > w && !continues {
                self.candidate = Some((tick, seq));
                return self.refuse(Refusal::TooFarAhead);
            }
        }
        self.candidate = None;
        Verdict::Take
    }

    fn refuse(&mut self, why: Refusal) -> Verdict {
        let i = Refusal::ALL.iter().position(|r| *r == why).unwrap_or(0);
        self.refused[i] += 1;
        Verdict::Refused(why)
    }

    /// Samples refused so far, per reason (`Refusal::ALL`'s order).
    pub fn refused(&self) -> [u64; 3] {
        self.refused
    }

    /// Samples refused so far, all reasons.
    pub fn refused_total(&self) -> u64 {
        self.refused.iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `ticks` (seq = tick) through `g`; returns the ticks taken.
    fn taken(g: &mut TickGate, ticks: &[(u64, u64)]) -> Vec<u64> {
        let mut last = None;
        let mut out = Vec::new();
        for &(t, s) in ticks {
            if g.check(last, t, s) == Verdict::Take {
                last = Some(t);
                out.push(t);
            }
        }
        out
    }

    #[test]
    fn one_forged_tick_far_ahead_is_refused_and_the_stream_goes_on() {
        let mut g = TickGate::new(Some(9999), Some(256), Some(0));
        let s = [(0, 0), (1, 1), (1_000_000_000, 7), (500, 9), (2, 2), (3, 3)];
        assert_eq!(taken(&mut g, &s), [0, 1, 2, 3]);
        assert_eq!(g.refused(), [1, 1, 0]);
    }

    #[test]
    fn a_stream_that_moved_on_while_the_reader_was_away_is_taken_from_its_second_sample() {
        let mut g = TickGate::new(Some(9999), Some(256), Some(0));
        let s = [(0, 0), (1, 1), (900, 900), (901, 901), (902, 902)];
        assert_eq!(taken(&mut g, &s), [0, 1, 901, 902]);
        assert_eq!(g.refused_total(), 1);
    }

    #[test]
    fn a_fresh_reader_holds_the_window_from_the_origin() {
        let mut g = TickGate::new(None, Some(256), Some(0));
        assert!(matches!(
            g.check(None, 5000, 0),
            Verdict::Refused(Refusal::TooFarAhead)
        ));
        assert_eq!(g.check(None, 0, 0), Verdict::Take);
        // A tool attaching in the middle of a run has no origin.
        let mut tool = TickGate::new(Some(9999), Some(256), None);
        assert_eq!(tool.check(None, 5000, 5000), Verdict::Take);
        assert!(matches!(
            tool.check(None, 10_000, 0),
            Verdict::Refused(Refusal::BeyondRun)
        ));
    }

    #[test]
    fn replays_and_stale_ticks_are_behind_not_refused() {
        let mut g = TickGate::new(None, Some(256), Some(0));
        assert_eq!(
            taken(&mut g, &[(0, 0), (1, 1), (0, 0), (1, 1), (2, 2)]),
            [0, 1, 2]
        );
        assert_eq!(g.refused_total(), 0);
    }

    #[test]
    fn a_sparse_topic_takes_ticks_far_apart() {
        let mut g = TickGate::new(Some(9999), None, Some(0));
        assert_eq!(
            taken(&mut g, &[(3366, 0), (6666, 1), (20_000, 2)]),
            [3366, 6666]
        );
    }

    #[test]
    fn an_exact_gate_takes_only_the_next_tick() {
        let mut g = TickGate::new(Some(9999), Some(256), Some(0)).exact(true);
        let s = [(0, 0), (2, 2), (1, 1), (1, 1), (3, 3), (2, 2)];
        assert_eq!(taken(&mut g, &s), [0, 1, 2]);
        assert_eq!(g.refused(), [0, 0, 2]);
    }
}
