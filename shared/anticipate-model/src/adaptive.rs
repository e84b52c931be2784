//! The adaptive response (eq. 13) with Chen and Lu's learning rule (eq. 7),
//! using V = 1/2 e^T e (eq. 9) and e = y* - x_tau.

#[cfg(test)]
use crate::Control;
use crate::{DriveModel, Params, Percept, Ramp, State};
use serde::{Deserialize, Serialize};

/// What the adaptive response publishes at tick k.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveOutput {
    /// y*(k), the adaptive response's state (m/s, m).
    pub ystar: State,
    /// alpha(k), the learnt parameters before this tick's update (m/s^2).
    pub alpha: Params,
    /// V(k) = 1/2 |y*(k) - x_tau(k)|^2, the prediction error (m^2, m^2/s^2 mixed).
    pub v: f64,
}

/// y* and alpha, learnt online from the delayed perception.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveResponse<D = Ramp> {
    drive: D,
    dt: f64,
    learning_rate: f64,
    ystar: State,
    alpha: Params,
    /// The last output published (what a tick without a measurement holds).
    last: AdaptiveOutput,
    /// Consecutive ticks without a measurement so far (after
    /// `detect::gated::RESTART_S` of them the next one restarts y*).
    paused: u64,
}

impl<D: DriveModel> AdaptiveResponse<D> {
    /// A response at rest (y* = 0, alpha = 0) with period `dt` (s) and learning
    /// rate `learning_rate` (gamma, > 0; the report's is 1).
    pub fn new(drive: D, dt: f64, learning_rate: f64) -> Self {
        Self {
            drive,
            dt,
            learning_rate,
            ystar: State::zeros(),
            alpha: Params::zeros(),
            last: AdaptiveOutput {
                ystar: State::zeros(),
                alpha: Params::zeros(),
                v: 0.0,
            },
            paused: 0,
        }
    }

    /// alpha(k): the parameters the next `step` will publish.
    pub fn alpha(&self) -> Params {
        self.alpha
    }

    /// Consumes the percept of tick k: publishes y*(k), alpha(k), V(k) and
    /// advances to k + 1.
    pub fn step(&mut self, p: &Percept) -> AdaptiveOutput {
        if crate::detect::gated::ends_long_gap(&mut self.paused, self.dt) {
            // The first measurement after a long loss: y* starts again from
            // it (what it coasted to says little of the drive by now).
            self.ystar = p.x_tau;
        }
        let e = self.ystar - p.x_tau;
        let v = 0.5 * e.dot(&e); // (eq. 9)
        let out = AdaptiveOutput {
            ystar: self.ystar,
            alpha: self.alpha,
            v,
        };
        let big_f = self.drive.big_f(&p.x_tau);
        // (eq. 13) with Chen's controller (eq. 8): f(y*) + U = f(x_tau) - e.
        let ystar_dot: State = self.drive.f(&p.x_tau) + big_f * self.alpha + p.u_tau - e;
        // (eq. 7) with grad V = e^T, scaled by the learning rate.
        let alpha_dot: Params = -(big_f.transpose() * e) * self.learning_rate;
        self.ystar += ystar_dot * self.dt;
        self.alpha += alpha_dot * self.dt;
        self.last = out;
        out
    }

    /// A tick whose x_tau is not a measurement (the ball lost): nothing is
    /// learnt and the last output is held; y* coasts on the model with
    /// alpha and u_tau (no correction), so that a gap of a few missed frames
    /// resumes smoothly, and after a long one (`RESTART_S`) the next
    /// measured tick starts y* again from its x_tau.
    pub fn pause(&mut self, p: &Percept) -> AdaptiveOutput {
        self.paused = self.paused.saturating_add(1);
        let ystar_dot: State =
            self.drive.f(&self.ystar) + self.drive.big_f(&self.ystar) * self.alpha + p.u_tau;
        self.ystar += ystar_dot * self.dt;
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adaptive_response_learns_constant_parameters_of_an_unforced_drive() {
        let theta = Ramp::theta(9.81, 0.4);
        let mut x = State::zeros();
        let mut r = AdaptiveResponse::new(Ramp, 0.01, 1.0);
        for _ in 0..6000 {
            r.step(&Percept {
                x_tau: x,
                u_tau: Control::zeros(),
            });
            x += (Ramp.f(&x) + Ramp.big_f(&x) * theta) * 0.01;
        }
        assert!(
            (r.alpha() - theta).norm() < 1e-3,
            "{} vs {}",
            r.alpha(),
            theta
        );
    }

    #[test]
    fn a_pause_holds_the_output_learns_nothing_and_the_next_step_restarts_ystar() {
        let mut r = AdaptiveResponse::new(Ramp, 0.01, 1.0);
        let p = |x: f64| Percept {
            x_tau: State::new(x, 0.0, 2.0 * x, 0.0),
            u_tau: Control::zeros(),
        };
        let mut last = r.step(&p(1.0));
        for k in 0..50 {
            last = r.step(&p(1.0 + 0.01 * f64::from(k)));
        }
        let alpha = r.alpha();
        for _ in 0..10 {
            assert_eq!(r.pause(&p(1.5)), last);
            assert_eq!(r.alpha(), alpha);
        }
        // After a short gap y* goes on from where it coasted (V not 0).
        assert_ne!(r.step(&p(1.6)).v, 0.0);
        // A long gap: the first measurement after it restarts y* (V 0),
        // then it learns.
        let last = r.step(&p(1.6));
        for _ in 0..101 {
            assert_eq!(r.pause(&p(1.5)), last);
        }
        let out = r.step(&p(7.0));
        assert_eq!((out.ystar, out.v), (p(7.0).x_tau, 0.0));
        r.step(&p(7.5));
        assert_ne!(r.alpha(), alpha);
    }

    #[test]
    fn prediction_error_is_half_the_squared_distance() {
        let mut r = AdaptiveResponse::new(Ramp, 0.01, 1.0);
        let out = r.step(&Percept {
            x_tau: State::new(3.0, 4.0, 0.0, 0.0),
            u_tau: Control::zeros(),
        });
        assert_eq!(out.v, 12.5);
    }
}
