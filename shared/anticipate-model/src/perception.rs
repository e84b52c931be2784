//! The perception delay: x_tau(k) = x(k - d), u_tau(k) = u(k - d), with the
//! initial state and u = 0 before the first delayed sample exists (docs/report.md),
//! plus optional seeded Gaussian sensor noise on every perceived component.

use crate::ring::TickRing;
use crate::{Control, State};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// What the architecture perceives at tick k.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Percept {
    /// x_tau(k): the drive state d ticks ago, plus sensor noise (m/s, m).
    pub x_tau: State,
    /// u_tau(k): the control applied d ticks ago (m/s^2), noise-free (it is
    /// the robot's own command, not a measurement).
    pub u_tau: Control,
}

/// The delay line between the world and the responses. It keeps enough
/// history that a producer may run up to `delay` ticks ahead of its reader.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DelayedPerception {
    delay: u64,
    noise_std: f64,
    seed: u64,
    states: TickRing<State>,
    controls: TickRing<Control>,
}

impl DelayedPerception {
    /// A delay of `delay` ticks (at least 1, validated by the scenario), with
    /// Gaussian noise of standard deviation `noise_std` (m, m/s; 0 for none)
    /// drawn from a stream seeded by `seed` and the tick.
    pub fn new(delay: u64, noise_std: f64, seed: u64) -> Self {
        // 2(d + 2) slots: d for the delay itself and as much again for a
        // producer running ahead in lock-step.
        let capacity = usize::try_from(2 * (delay + 2)).unwrap_or(usize::MAX);
        Self {
            delay,
            noise_std,
            seed,
            states: TickRing::new(capacity),
            controls: TickRing::new(capacity),
        }
    }

    /// The delay d in ticks.
    pub fn delay(&self) -> u64 {
        self.delay
    }

    /// Records x(k).
    pub fn record_state(&mut self, tick: u64, x: State) {
        self.states.insert(tick, x);
    }

    /// Records u(k).
    pub fn record_control(&mut self, tick: u64, u: Control) {
        self.controls.insert(tick, u);
    }

    /// The ticks of x and u that the percept of `tick` is made of:
    /// `(max(k - d, 0), k - d if k >= d)`.
    pub fn sources(&self, tick: u64) -> (u64, Option<u64>) {
        match tick.checked_sub(self.delay) {
            Some(src) => (src, Some(src)),
            None => (0, None),
        }
    }

    /// The percept of `tick`, or `None` while x or u of its source tick has not
    /// been recorded (or has already been overwritten).
    pub fn percept(&self, tick: u64) -> Option<Percept> {
        let (xs, us) = self.sources(tick);
        let x = self.states.get(xs)?;
        let u_tau = match us {
            Some(t) => self.controls.get(t)?,
            None => Control::zeros(),
        };
        Some(Percept {
            x_tau: x + self.noise(tick),
            u_tau,
        })
    }

    fn noise(&self, tick: u64) -> State {
        if self.noise_std == 0.0 {
            return State::zeros();
        }
        // One stream per tick: the noise of tick k depends on (seed, k) alone,
        // so every run mode (and a restarted stage) draws the same numbers.
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(tick);
        State::from_fn(|_, _| {
            let z: f64 = StandardNormal.sample(&mut rng);
            self.noise_std * z
        })
    }
}

/// The delay line as a pipeline stage sees it: fed with the world's samples
/// as they arrive, some of which may hold a non-finite number. Such a
/// sample never enters the line: the last good state and control stand in
/// for it, and every percept made of it is marked, so that the next stages
/// hold their output instead of learning from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckedPerception {
    line: DelayedPerception,
    /// The last finite x and u (stand-ins for a rejected one).
    held_x: State,
    held_u: Control,
    /// Which recent ticks of the world were rejected.
    rejected: TickRing<bool>,
    /// Which recent ticks were measurements (`Quality::measured`).
    measured: TickRing<bool>,
    /// Consecutive ticks the ball has been found since a loss long enough
    /// to need settling (None before the first: the start counts as settled).
    found_since_loss: Option<u64>,
    /// Consecutive ticks without the ball, so far or in the last loss.
    lost_run: u64,
    /// How many ticks a ball found again must stay found before its
    /// positions count as measured again.
    settle: u64,
    /// How many samples were rejected so far.
    rejections: u64,
}

/// What a percept is made of, beside its numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Quality {
    /// Made of a rejected (non-finite) sample: the stages hold their output.
    pub rejected: bool,
    /// x_tau(k) is a measurement: false when the tracker had not found the
    /// ball in the frame of tick k - d, or, after a loss longer than
    /// `settle` ticks, had found it again within the `settle` ticks before.
    /// The learning, the detector and the anticipating response's coupling
    /// pause on it, and the controller searches.
    pub measured: bool,
    /// Real time: its sources had not come (the last good percept repeated,
    /// `rejected` as well).
    pub missing: bool,
}

impl Quality {
    /// A percept repeated in real time for one whose sources never came.
    pub const MISSING: Quality = Quality {
        rejected: true,
        measured: true,
        missing: true,
    };
}

impl CheckedPerception {
    /// Wraps a delay line.
    pub fn new(line: DelayedPerception) -> Self {
        let capacity = usize::try_from(2 * (line.delay() + 2)).unwrap_or(usize::MAX);
        Self {
            line,
            held_x: State::zeros(),
            held_u: Control::zeros(),
            rejected: TickRing::new(capacity),
            measured: TickRing::new(capacity),
            found_since_loss: None,
            lost_run: 0,
            settle: 0,
            rejections: 0,
        }
    }

    /// With a camera: a ball found again after a loss of more than `ticks`
    /// ticks counts as measured once it has been found for `ticks` ticks in
    /// a row after (its tracker's filter, restarted at rest, converges
    /// meanwhile). A shorter loss (a frame or two missed) needs none: the
    /// filter's prediction bridges it and finds the ball where it looks.
    pub fn settling(mut self, ticks: u64) -> Self {
        self.settle = ticks;
        self
    }

    /// Records what the world reported at `tick`: x(k) (with a camera what
    /// the tracker made of frame k, and whether it `found` the ball there)
    /// and the control u(k - 1) it applied to get there. Returns false when
    /// either holds a non-finite number (the sample is then rejected).
    pub fn record(&mut self, tick: u64, x: State, u_applied: Control, found: bool) -> bool {
        let was_lost = self.lost_run;
        self.lost_run = if found {
            0
        } else {
            self.lost_run.saturating_add(1)
        };
        let streak = match (found, self.found_since_loss) {
            (false, n) => n,
            // The first frame with the ball after a long loss starts the settling.
            (true, _) if was_lost > self.settle => Some(1),
            (true, n) => n.map(|n| n.saturating_add(1)),
        };
        self.found_since_loss = streak;
        let settled = streak.is_none_or(|n| n > self.settle);
        self.measured.insert(tick, found && settled);
        let ok = x.iter().chain(u_applied.iter()).all(|v| v.is_finite());
        if ok {
            self.held_x = x;
            self.held_u = u_applied;
        } else {
            self.rejections += 1;
        }
        self.rejected.insert(tick, !ok);
        self.line.record_state(tick, self.held_x);
        if tick > 0 {
            self.line.record_control(tick - 1, self.held_u);
        }
        ok
    }

    /// The percept of `tick` and what it is made of; `None` while its
    /// sources have not arrived.
    pub fn percept(&self, tick: u64) -> Option<(Percept, Quality)> {
        let q = self.line.percept(tick)?;
        let (xs, us) = self.line.sources(tick);
        let bad = |t: u64| self.rejected.get(t).unwrap_or(false);
        Some((
            q,
            Quality {
                // u(k - d) came with the world's sample of tick k - d + 1.
                rejected: bad(xs) || us.is_some_and(|u| bad(u + 1)),
                measured: self.measured.get(xs).unwrap_or(true),
                missing: false,
            },
        ))
    }

    /// How many samples were rejected so far.
    pub fn rejections(&self) -> u64 {
        self.rejections
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perception_repeats_the_initial_state_until_the_delay_has_passed() {
        let mut p = DelayedPerception::new(3, 0.0, 1);
        for k in 0..6u64 {
            let kf = k as f64;
            p.record_state(k, State::repeat(kf));
            let got = p.percept(k).map(|q| q.x_tau[0]);
            assert_eq!(got, Some(k.saturating_sub(3) as f64), "tick {k}");
            p.record_control(k, Control::repeat(kf));
        }
    }

    #[test]
    fn delayed_control_is_zero_before_the_delay_and_then_u_of_k_minus_d() {
        let mut p = DelayedPerception::new(2, 0.0, 1);
        for k in 0..5u64 {
            p.record_state(k, State::zeros());
            let q = p.percept(k).map(|q| q.u_tau[0]);
            let want = if k < 2 { 0.0 } else { (k - 2) as f64 + 0.5 };
            assert_eq!(q, Some(want), "tick {k}");
            p.record_control(k, Control::repeat(k as f64 + 0.5));
        }
    }

    #[test]
    fn a_percept_of_a_frame_without_the_ball_or_settling_after_it_is_not_measured() {
        let mut p = CheckedPerception::new(DelayedPerception::new(2, 0.0, 1)).settling(3);
        // Found at 0..5, lost at 5 and 6 (shorter than the settling: none
        // after), found, lost at 9..13 (longer), found again from 13: ticks
        // 13, 14, 15 settle, 16 on are measured. The start counts as settled.
        let found = |k: u64| !(5..7).contains(&k) && !(9..13).contains(&k);
        let measured: Vec<bool> = (0..20u64)
            .map(|k| {
                p.record(k, State::zeros(), Control::zeros(), found(k));
                let (_, q) = p.percept(k).unwrap_or_else(|| panic!("tick {k}"));
                assert!(!q.rejected);
                q.measured
            })
            .collect();
        // Percept k is made of tick k - 2.
        let want: Vec<bool> = (0..20u64)
            .map(|k| {
                let src = k.saturating_sub(2);
                !(5..7).contains(&src) && !(9..16).contains(&src)
            })
            .collect();
        assert_eq!(measured, want);
    }

    #[test]
    fn noise_depends_only_on_seed_and_tick() {
        let mut a = DelayedPerception::new(1, 0.1, 7);
        let mut b = DelayedPerception::new(1, 0.1, 7);
        a.record_state(0, State::zeros());
        b.record_state(0, State::zeros());
        assert_eq!(a.percept(0), b.percept(0));
        let q = a.percept(0).map(|q| q.x_tau).unwrap_or_default();
        assert!(q.norm() > 0.0 && q.norm() < 1.0, "{q}");
        let c = DelayedPerception::new(1, 0.1, 8);
        assert_ne!(c.noise(0), a.noise(0));
    }
}
