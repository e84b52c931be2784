//! Scoring a run's event boundaries against the true changes of plane: a
//! one-to-one, causal match within a margin. Pure: works on any run's rows.

use crate::output::{ChangeRecord, EventRecord};
use serde::{Deserialize, Serialize};

/// One true change and the detection matched to it, if any.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Match {
    /// The first tick on the new plane.
    pub change_tick: u64,
    /// Its time, s.
    pub change_t_s: f64,
    /// The matched detection's tick, if one came within the margin.
    pub detected_tick: Option<u64>,
    /// Detection delay, s (detection - change).
    pub delay_s: Option<f64>,
    /// Delay beyond the perception delay, s (what the architecture adds).
    pub delay_beyond_perception_s: Option<f64>,
}

/// The score of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// The margin, s: a detection counts for a change when it comes at or
    /// after the change and at most this much later.
    pub margin_s: f64,
    /// One entry per true change.
    pub changes: Vec<Match>,
    /// Changes without a detection.
    pub misses: usize,
    /// Detections matched to no change.
    pub false_alarms: usize,
    /// Matched detections / all detections (1 when there are none).
    pub precision: f64,
    /// Matched changes / all changes (1 when there are none).
    pub recall: f64,
    /// Harmonic mean of precision and recall.
    pub f1: f64,
}

/// Matches detections to changes in time order: each change takes the
/// earliest unmatched detection in `[change, change + margin]` (ticks).
pub fn score(
    changes: &[ChangeRecord],
    events: &[EventRecord],
    rate_hz: f64,
    delay_ticks: u64,
    margin_s: f64,
) -> Score {
    let margin_ticks = (margin_s * rate_hz).round().max(0.0) as u64;
    let mut used = vec![false; events.len()];
    let mut out = Vec::with_capacity(changes.len());
    for c in changes {
        let hit = events
            .iter()
            .enumerate()
            .find(|(i, e)| !used[*i] && e.tick >= c.tick && e.tick - c.tick <= margin_ticks);
        let m = match hit {
            Some((i, e)) => {
                used[i] = true;
                let delay = (e.tick - c.tick) as f64 / rate_hz;
                Match {
                    change_tick: c.tick,
                    change_t_s: c.t_s,
                    detected_tick: Some(e.tick),
                    delay_s: Some(delay),
                    // Whole ticks first, one rounding: 1 tick at 100 Hz is 0.01, not
                    // 0.010000000000000009.
                    delay_beyond_perception_s: Some(
                        (e.tick as f64 - c.tick as f64 - delay_ticks as f64) / rate_hz,
                    ),
                }
            }
            None => Match {
                change_tick: c.tick,
                change_t_s: c.t_s,
                detected_tick: None,
                delay_s: None,
                delay_beyond_perception_s: None,
            },
        };
        out.push(m);
    }
    let matched = used.iter().filter(|u| **u).count();
    let precision = if events.is_empty() {
        1.0
    } else {
        matched as f64 / events.len() as f64
    };
    let recall = if changes.is_empty() {
        1.0
    } else {
        matched as f64 / changes.len() as f64
    };
    let f1 = if precision + recall == 0.0 {
        0.0
    } else {
        2.0 * precision * recall / (precision + recall)
    };
    Score {
        margin_s,
        misses: changes.len() - matched,
        false_alarms: events.len() - matched,
        changes: out,
        precision,
        recall,
        f1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ch(tick: u64) -> ChangeRecord {
        ChangeRecord {
            tick,
            t_s: tick as f64 / 100.0,
        }
    }
    fn ev(tick: u64) -> EventRecord {
        EventRecord {
            tick,
            t_s: tick as f64 / 100.0,
            b: 5.0,
            stamp_ns: None,
        }
    }

    #[test]
    fn score_matches_one_to_one_causally_within_the_margin() {
        let s = score(
            &[ch(100), ch(500)],
            &[ev(90), ev(170), ev(180), ev(700)],
            100.0,
            65,
            1.0,
        );
        assert_eq!(s.changes[0].detected_tick, Some(170));
        assert_eq!(s.changes[1].detected_tick, None, "700 is 2 s late");
        assert_eq!((s.misses, s.false_alarms), (1, 3));
        assert!((s.precision - 0.25).abs() < 1e-12 && (s.recall - 0.5).abs() < 1e-12);
        let d = s.changes[0].delay_beyond_perception_s.unwrap_or(f64::NAN);
        assert!((d - 0.05).abs() < 1e-12, "{d}");
    }

    #[test]
    fn a_perfect_run_scores_f1_one() {
        let s = score(&[ch(3300), ch(6600)], &[ev(3366), ev(6666)], 100.0, 65, 1.0);
        assert_eq!(s.f1, 1.0);
    }
}
