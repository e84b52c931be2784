//! The camera's PD controller (eq. 21): cddot = kp y_pos + kd y_vel + alpha,
//! which with a synchronised response gives ydd = -kp y - kd yd (eq. 22).

use crate::ring::TickRing;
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

/// The camera's limits, per axis, as a pan-tilt has them (none: unlimited).
/// The controller never commands more: |u_i| (= |cddot_i|) at most
/// `max_accel`, and the camera's velocity after the tick, by the controller's
/// own account (the sum of what it commanded), at most `max_speed`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraLimits {
    /// m/s^2 a camera axis may accelerate.
    pub max_accel: Option<f64>,
    /// m/s a camera axis may move.
    pub max_speed: Option<f64>,
}

impl CameraLimits {
    /// `u` within the limits for a camera now at velocity `c_vel`, over `dt`.
    pub fn limit(&self, u: Control, c_vel: [f64; 2], dt: f64) -> Control {
        let mut u = u;
        for i in 0..2 {
            if let Some(a) = self.max_accel {
                u[i] = u[i].clamp(-a, a);
            }
            // c_vel(k + 1) = c_vel(k) - u dt stays within +-max_speed.
            if let Some(v) = self.max_speed {
                u[i] = u[i].clamp((c_vel[i] - v) / dt, (c_vel[i] + v) / dt);
            }
        }
        u
    }
}

/// What the controller does while the ball is lost (docs/camera.md,
/// "Losing the ball"): for `hold_ticks` it holds the camera on what the ball
/// is believed to do (cddot = alpha, no feedback), then it searches: the
/// PD steers the frame's centre along a spiral around where the model
/// believes the ball is (y, coasting), `pitch_m` between turns, its aim
/// point moving `step_m` a tick, starting again from the centre beyond
/// `radius_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Search {
    /// Ticks of holding before the search.
    pub hold_ticks: u64,
    /// How far the aim point moves along the spiral in a tick, m.
    pub step_m: f64,
    /// The spiral's distance between turns, m.
    pub pitch_m: f64,
    /// The spiral's largest radius, m.
    pub radius_m: f64,
}

impl Search {
    /// The aim's offset from the believed ball `n` ticks into the search:
    /// an Archimedean spiral by its arc length s, r = sqrt(pitch s / pi) at
    /// the angle sqrt(4 pi s / pitch).
    pub fn offset(&self, n: u64) -> [f64; 2] {
        let turns_len = std::f64::consts::PI * self.radius_m * self.radius_m / self.pitch_m;
        let s = (n as f64 * self.step_m) % turns_len.max(f64::MIN_POSITIVE);
        let r = (self.pitch_m * s / std::f64::consts::PI).sqrt();
        let angle = (4.0 * std::f64::consts::PI * s / self.pitch_m).sqrt();
        [r * angle.cos(), r * angle.sin()]
    }
}

/// The anticipating response and the controller of figure 1 as one step:
/// the controller is fed y (with anticipation) or y* (without), and y then
/// advances with the control it produced. The pipeline's
/// `anticipating-response` and the reference loop both run this step.
///
/// Without a measurement (the ball lost, `Quality::measured`) y coasts on
/// the model, the controller holds and then searches (`Search`), and the
/// first measurement again re-synchronises y (`AnticipatingResponse::resync`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraControl {
    /// y, run tau ahead of the perception (eq. 14).
    pub response: AnticipatingResponse<Ramp>,
    /// The PD law (eq. 21).
    pub controller: PdController,
    /// Whether the controller is fed y (true) or y* (false, the report's fig. 3).
    pub anticipation: bool,
    /// The camera's limits.
    pub limits: CameraLimits,
    /// What it does without the ball.
    pub search: Search,
    /// The period, s.
    pub dt: f64,
    /// The camera's velocity by the controller's account (m/s per axis).
    camera_vel: [f64; 2],
    /// The controls sent for the last d + 1 ticks (for `resync`).
    sent: TickRing<Control>,
    /// Ticks since the loss began, while the ball is lost.
    lost_for: Option<u64>,
    /// The last measured x_tau and its tick.
    last_measured: Option<(u64, State)>,
}

impl CameraControl {
    /// The step of a response and a controller at rest.
    pub fn new(
        response: AnticipatingResponse<Ramp>,
        controller: PdController,
        anticipation: bool,
        limits: CameraLimits,
        search: Search,
        dt: f64,
    ) -> Self {
        let delay = response.delay();
        Self {
            response,
            controller,
            anticipation,
            limits,
            search,
            dt,
            camera_vel: [0.0; 2],
            sent: TickRing::new(usize::try_from(delay.saturating_add(1)).unwrap_or(usize::MAX)),
            lost_for: None,
            last_measured: None,
        }
    }

    /// Tick k from x_tau(k) (and whether it is a measurement) and the
    /// adaptive response's y*(k) and alpha(k): returns y(k) and u(k); y moves
    /// on to k + 1.
    pub fn step(
        &mut self,
        x_tau: &State,
        measured: bool,
        ystar: &State,
        alpha: &Params,
    ) -> (State, Control) {
        let k = self.response.tick();
        let d = self.response.delay();
        // y from a measurement when the ball is lost (the last one: y
        // coasted on since without feedback, and before, while the ball
        // left, it may not have been synchronised) and when it is found
        // again (the first one).
        let from = match (measured, self.lost_for) {
            (true, Some(_)) => Some((k, *x_tau)),
            (false, None) => self.last_measured,
            _ => None,
        };
        if let Some((t, x)) = from {
            let (sent, zero) = (&self.sent, Control::zeros());
            let src = t.saturating_sub(d);
            self.response
                .resync(&x, src, alpha, |j| sent.get(j).unwrap_or(zero));
        }
        self.lost_for = match measured {
            true => None,
            false => Some(self.lost_for.map_or(0, |n| n.saturating_add(1))),
        };
        if measured {
            self.last_measured = Some((k, *x_tau));
        }
        let y = self.response.y();
        let u = match self.lost_for {
            None => {
                let fed = if self.anticipation { y } else { *ystar };
                self.controller.control(&fed, alpha)
            }
            Some(n) if n < self.search.hold_ticks => Control::new(-alpha[0], -alpha[1], 0.0, 0.0),
            Some(n) => {
                let o = self.search.offset(n - self.search.hold_ticks);
                let aim = y - State::new(0.0, 0.0, o[0], o[1]);
                self.controller.control(&aim, alpha)
            }
        };
        let u = self.limits.limit(u, self.camera_vel, self.dt);
        for i in 0..2 {
            // As the world integrates the camera (cddot = -u).
            self.camera_vel[i] += -u[i] * self.dt;
        }
        self.sent.insert(k, u);
        match self.lost_for {
            None => self.response.step(x_tau, alpha, &u),
            Some(_) => self.response.coast(alpha, &u),
        }
        (y, u)
    }

    /// Whether the ball is lost to the controller (since its first tick
    /// without a measurement, until the next measured one).
    pub fn searching(&self) -> bool {
        self.lost_for.is_some()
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
