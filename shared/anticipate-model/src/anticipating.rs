//! The anticipating response (eq. 14, with the sign fixed in docs/report.md):
//! ydot = f(y) + F alpha + u + k (x_tau - y_tau), y_tau = y(k - d). Once
//! synchronised, y(k) = x(k): it runs the perception delay ahead of x_tau.

use crate::ring::TickRing;
use crate::{Control, DriveModel, Params, Ramp, State};
use serde::{Deserialize, Serialize};

/// y and its own delay line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnticipatingResponse<D = Ramp> {
    drive: D,
    dt: f64,
    coupling: f64,
    delay: u64,
    tick: u64,
    y: State,
    past: TickRing<State>,
}

impl<D: DriveModel> AnticipatingResponse<D> {
    /// A response at rest (y = 0) with period `dt` (s), coupling gain
    /// `coupling` (k, 1/s; report: 1) and the perception delay `delay` (ticks).
    pub fn new(drive: D, dt: f64, coupling: f64, delay: u64) -> Self {
        let mut past = TickRing::new(usize::try_from(delay + 1).unwrap_or(usize::MAX));
        past.insert(0, State::zeros());
        Self {
            drive,
            dt,
            coupling,
            delay,
            tick: 0,
            y: State::zeros(),
            past,
        }
    }

    /// y(k), the anticipated drive state (m/s, m).
    pub fn y(&self) -> State {
        self.y
    }

    /// The period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The perception delay d, ticks.
    pub fn delay(&self) -> u64 {
        self.delay
    }

    /// The tick k of `y()`.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// y_tau(k) = y(k - d), or y(0) before the delay has passed.
    fn y_tau(&self) -> State {
        let src = self.tick.saturating_sub(self.delay);
        // The ring holds d + 1 ticks and every tick since 0 was inserted.
        self.past.get(src).unwrap_or(self.y)
    }

    /// Advances y(k) to y(k + 1) with x_tau(k), alpha(k) and the control u(k)
    /// that was computed from y(k) (or y*(k)).
    pub fn step(&mut self, x_tau: &State, alpha: &Params, u: &Control) {
        let coupling = (x_tau - self.y_tau()) * self.coupling;
        self.advance(alpha, u, coupling);
    }

    /// Advances y(k) to y(k + 1) without a measurement (the ball lost): on
    /// the model alone, alpha(k) and u(k), without the coupling.
    pub fn coast(&mut self, alpha: &Params, u: &Control) {
        self.advance(alpha, u, State::zeros());
    }

    fn advance(&mut self, alpha: &Params, u: &Control, coupling: State) {
        let ydot = self.drive.f(&self.y) + self.drive.big_f(&self.y) * alpha + u + coupling;
        self.y += ydot * self.dt;
        self.tick += 1;
        self.past.insert(self.tick, self.y);
    }

    /// y from a measurement: y(src) = `x` (x_tau of tick src + d, the drive
    /// at src), carried forward on the model to y(k) with alpha and the
    /// controls `controls(j)` = u(j) sent for ticks src .. k - 1 (what a
    /// synchronised y would be), y(src .. k) rewritten with it so that the
    /// coupling starts from no error. `src` at most k and at least k - d - 1.
    /// The controller re-synchronises y so with the last measurement when
    /// the ball is lost, and with the first one when it is found again.
    pub fn resync(
        &mut self,
        x: &State,
        src: u64,
        alpha: &Params,
        controls: impl Fn(u64) -> Control,
    ) {
        let k = self.tick;
        let src = src.clamp(k.saturating_sub(self.delay + 1), k);
        let mut y = *x;
        self.past.insert(src, y);
        for j in src..k {
            let ydot = self.drive.f(&y) + self.drive.big_f(&y) * alpha + controls(j);
            y += ydot * self.dt;
            self.past.insert(j + 1, y);
        }
        self.y = y;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anticipating_response_runs_the_delay_ahead_of_a_known_drive() {
        let theta = Ramp::theta(9.81, 0.3);
        let d = 20u64;
        let dt = 0.01;
        let mut xs = vec![State::zeros()];
        // A drive steered by a P controller fed with y: x'' = theta - y_pos.
        let pd = crate::PdController { kp: 1.0, kd: 0.0 };
        let mut r = AnticipatingResponse::new(Ramp, dt, 1.0, d);
        for k in 0..4000usize {
            let x = xs[k];
            let x_tau = xs[k.saturating_sub(d as usize)];
            // The same u, computed from the anticipated state, drives both.
            let u = pd.control(&r.y(), &Params::zeros());
            r.step(&x_tau, &theta, &u);
            xs.push(x + (Ramp.f(&x) + Ramp.big_f(&x) * theta + u) * dt);
            if k > 3000 {
                // y(k+1) should match x(k+1) once synchronised.
                let err = (r.y() - xs[k + 1]).norm();
                assert!(err < 1e-2, "tick {k}: {err}");
            }
        }
    }
}
