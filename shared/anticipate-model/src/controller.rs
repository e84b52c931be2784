//! The camera's PD controller (eq. 21): cddot = kp y_pos + kd y_vel + alpha,
//! which with a synchronised response gives ydd = -kp y - kd yd (eq. 22).

use crate::{AnticipatingResponse, Control, Params, Ramp, State};
use serde::{Deserialize, Serialize};

/// Gains of eq. (21). The report takes kd^2 = 4 kp (a double pole at -kd/2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PdController {
    /// Proportional gain kp, 1/s^2 (report: 1).
    pub kp: f64,
    /// Derivative gain kd, 1/s (report: 2).
    pub kd: f64,
}

impl PdController {
    /// The control u(k) = [-cddot1, -cddot2, 0, 0] from the state the controller
    /// is fed (y with anticipation, y* without) and alpha(k).
    pub fn control(&self, y: &State, alpha: &Params) -> Control {
        let c1 = self.kp * y[2] + self.kd * y[0] + alpha[0];
        let c2 = self.kp * y[3] + self.kd * y[1] + alpha[1];
        Control::new(-c1, -c2, 0.0, 0.0)
    }
}

/// The anticipating response and the controller of figure 1 as one step:
/// the controller is fed y (with anticipation) or y* (without), and y then
/// advances with the control it produced. The pipeline's
/// `anticipating-response` and the reference loop both run this step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraControl {
    /// y, run tau ahead of the perception (eq. 14).
    pub response: AnticipatingResponse<Ramp>,
    /// The PD law (eq. 21).
    pub controller: PdController,
    /// Whether the controller is fed y (true) or y* (false, the report's fig. 3).
    pub anticipation: bool,
}

impl CameraControl {
    /// Tick k from x_tau(k) and the adaptive response's y*(k) and alpha(k):
    /// returns y(k) and u(k); y moves on to k + 1.
    pub fn step(&mut self, x_tau: &State, ystar: &State, alpha: &Params) -> (State, Control) {
        let y = self.response.y();
        let fed = if self.anticipation { y } else { *ystar };
        let u = self.controller.control(&fed, alpha);
        self.response.step(x_tau, alpha, &u);
        (y, u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controller_cancels_the_learnt_acceleration_at_the_image_centre() {
        let pd = PdController { kp: 1.0, kd: 2.0 };
        let u = pd.control(&State::zeros(), &Params::new(-2.0, -0.5));
        assert_eq!(u, Control::new(2.0, 0.5, 0.0, 0.0));
        let u = pd.control(&State::new(1.0, 0.0, 3.0, 0.0), &Params::zeros());
        assert_eq!(u[0], -(3.0 + 2.0));
    }
}
