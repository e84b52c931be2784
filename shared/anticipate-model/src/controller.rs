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
/// is believed to do (cddot = the measured acceleration, `BallAccel`, no
/// feedback), then it searches: the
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
    /// The camera's velocity by the controller's account (m/s per axis).
    camera_vel: [f64; 2],
    /// The controls sent for the last d + 1 ticks (for `resync`).
    sent: TickRing<Control>,
    /// Ticks since the loss began, while the ball is lost.
    lost_for: Option<u64>,
    /// The last measured x_tau and its tick.
    last_measured: Option<(u64, State)>,
    /// The drive's acceleration as the measurements show it (`BallAccel`).
    accel: BallAccel,
}

/// How long the measured acceleration is averaged over, s.
pub const ACCEL_TAU_S: f64 = 0.25;

/// The drive's acceleration theta as consecutive measurements show it,
/// x_vel(j + 1) - x_vel(j) = (theta + u(j)) dt, averaged exponentially
/// over `ACCEL_TAU_S`: what the controller believes the ball does while it
/// is lost. Unlike alpha, it needs no learning: right after a change of
/// plane, or in the first second of a run, alpha is far from theta and
/// this is not (a ball lost then and coasted on alpha runs away from its
/// belief quadratically).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BallAccel {
    mean: Option<Params>,
}

impl BallAccel {
    /// One difference of measured velocities `dv` over `dt`, the camera's
    /// command `u` over it.
    pub fn add(&mut self, dv: [f64; 2], u: &Control, dt: f64) {
        let raw = Params::new(dv[0] / dt - u[0], dv[1] / dt - u[1]);
        let w = (dt / ACCEL_TAU_S).min(1.0);
        self.mean = Some(self.mean.map_or(raw, |m| m + (raw - m) * w));
    }

    /// The estimate, or `fallback` before any.
    pub fn or(&self, fallback: &Params) -> Params {
        self.mean.unwrap_or(*fallback)
    }
}

impl CameraControl {
    /// The step of a response and a controller at rest.
    pub fn new(
        response: AnticipatingResponse<Ramp>,
        controller: PdController,
        anticipation: bool,
        limits: CameraLimits,
        search: Search,
    ) -> Self {
        let delay = response.delay();
        Self {
            response,
            controller,
            anticipation,
            limits,
            search,
            camera_vel: [0.0; 2],
            sent: TickRing::new(usize::try_from(delay.saturating_add(1)).unwrap_or(usize::MAX)),
            lost_for: None,
            last_measured: None,
            accel: BallAccel::default(),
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
        let (k, d, dt) = (
            self.response.tick(),
            self.response.delay(),
            self.response.dt(),
        );
        let (sent, zero) = (&self.sent, Control::zeros());
        if let (true, Some((t, prev))) = (measured, self.last_measured)
            && t + 1 == k
        {
            // x_tau(k) - x_tau(k - 1) is what u(k - d - 1) and theta did.
            let u = k
                .checked_sub(d + 1)
                .and_then(|j| sent.get(j))
                .unwrap_or(zero);
            self.accel
                .add([x_tau[0] - prev[0], x_tau[1] - prev[1]], &u, dt);
        }
        // While lost the controller believes the ball does what the
        // measurements last showed.
        let believed = self.accel.or(alpha);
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
            let src = t.saturating_sub(d);
            self.response
                .resync(&x, src, &believed, |j| sent.get(j).unwrap_or(zero));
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
            Some(n) if n < self.search.hold_ticks => {
                Control::new(-believed[0], -believed[1], 0.0, 0.0)
            }
            Some(n) => {
                let o = self.search.offset(n - self.search.hold_ticks);
                let aim = y - State::new(0.0, 0.0, o[0], o[1]);
                self.controller.control(&aim, &believed)
            }
        };
        let u = self.limits.limit(u, self.camera_vel, dt);
        for i in 0..2 {
            // As the world integrates the camera (cddot = -u).
            self.camera_vel[i] += -u[i] * dt;
        }
        self.sent.insert(k, u);
        match self.lost_for {
            None => self.response.step(x_tau, alpha, &u),
            Some(_) => self.response.coast(&believed, &u),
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
    use crate::DriveModel;

    #[test]
    fn controller_cancels_the_learnt_acceleration_at_the_image_centre() {
        let pd = PdController { kp: 1.0, kd: 2.0 };
        let u = pd.control(&State::zeros(), &Params::new(-2.0, -0.5));
        assert_eq!(u, Control::new(2.0, 0.5, 0.0, 0.0));
        let u = pd.control(&State::new(1.0, 0.0, 3.0, 0.0), &Params::zeros());
        assert_eq!(u[0], -(3.0 + 2.0));
    }

    #[test]
    fn the_limits_bound_the_command_and_the_camera_velocity_it_gives() {
        let none = CameraLimits::default();
        let u = Control::new(50.0, -50.0, 0.0, 0.0);
        assert_eq!(none.limit(u, [0.0; 2], 0.01), u);
        let lim = CameraLimits {
            max_accel: Some(6.0),
            max_speed: Some(2.0),
        };
        assert_eq!(
            lim.limit(u, [0.0; 2], 0.01),
            Control::new(6.0, -6.0, 0.0, 0.0)
        );
        // At 1.99 m/s only 0.01 m/s more is left: u = -1 m/s^2 over 0.01 s.
        let got = lim.limit(Control::new(-6.0, 6.0, 0.0, 0.0), [1.99, -1.99], 0.01);
        assert!(
            (got[0] + 1.0).abs() < 1e-9 && (got[1] - 1.0).abs() < 1e-9,
            "{got}"
        );
        // Driven hard for a long time, the camera's speed never exceeds 2.
        let (mut v, dt) = ([0.0f64; 2], 0.01);
        for k in 0..10_000 {
            let s = if k % 3000 < 1500 { 1.0 } else { -1.0 };
            let u = lim.limit(Control::new(100.0 * s, -7.0 * s, 0.0, 0.0), v, dt);
            assert!(u[0].abs() <= 6.0 && u[1].abs() <= 6.0);
            for i in 0..2 {
                v[i] += -u[i] * dt;
                assert!(v[i].abs() <= 2.0 + 1e-12, "tick {k}: {v:?}");
            }
        }
    }

    #[test]
    fn the_search_spirals_out_at_its_speed_and_starts_again_beyond_its_radius() {
        let s = Search {
            hold_ticks: 0,
            step_m: 0.05,
            pitch_m: 5.0,
            radius_m: 15.0,
        };
        assert_eq!(s.offset(0), [0.0, 0.0]);
        let r = |n: u64| s.offset(n)[0].hypot(s.offset(n)[1]);
        let mut prev = s.offset(0);
        let mut restarts = 0;
        for n in 1..20_000 {
            let o = s.offset(n);
            let step = (o[0] - prev[0]).hypot(o[1] - prev[1]);
            if r(n) < r(n - 1) {
                restarts += 1;
            } else if r(n) > 2.5 {
                // (Near the centre r = sqrt(pitch s / pi) grows faster.)
                // Along the spiral the aim moves about its step (more near the centre).
                assert!(step < 0.05 * 3.0 + 1e-9, "tick {n}: {step}");
            }
            assert!(r(n) <= 15.0 + 1e-9);
            prev = o;
        }
        // pi r^2 / pitch = 141 m of spiral a round, 2.8k ticks: seven rounds.
        assert_eq!(restarts, 7);
        // Two turns out, the spiral is two pitches from the centre.
        let turn2 = (0..20_000)
            .find(|&n| {
                let o = s.offset(n);
                o[1].atan2(o[0]).abs() < 0.01 && r(n) > 7.0
            })
            .map(r);
        assert!(turn2.is_some_and(|x| (x - 10.0).abs() < 0.3), "{turn2:?}");
    }

    fn control_at_rest(delay: u64) -> CameraControl {
        let search = Search {
            hold_ticks: 10,
            step_m: 0.05,
            pitch_m: 5.0,
            radius_m: 15.0,
        };
        CameraControl::new(
            AnticipatingResponse::new(Ramp, 0.01, 1.0, delay),
            PdController { kp: 1.0, kd: 2.0 },
            true,
            CameraLimits::default(),
            search,
        )
    }

    #[test]
    fn without_a_measurement_the_camera_holds_then_searches_and_a_measurement_resynchronises_y() {
        let (d, dt) = (5usize, 0.01);
        let mut c = control_at_rest(d as u64);
        // A drive of theta, steered by the controller; alpha never learnt.
        let theta = Params::new(-2.0, -0.5);
        let alpha = Params::zeros();
        let mut xs = vec![State::zeros()];
        let mut run = |c: &mut CameraControl, measured: bool| {
            let k = xs.len() - 1;
            let x_tau = xs[k.saturating_sub(d)];
            let (_, u) = c.step(&x_tau, measured, &State::zeros(), &alpha);
            let x = xs[k];
            xs.push(x + (Ramp.f(&x) + Ramp.big_f(&x) * theta + u) * dt);
            u
        };
        for _ in 0..200 {
            run(&mut c, true);
        }
        assert!(!c.searching());
        // Lost: holds for hold_ticks on what the measurements showed the
        // ball do (cddot = theta: u = -theta), not on alpha.
        for _ in 0..10 {
            let u = run(&mut c, false);
            assert!(
                (u[0] - 2.0).abs() < 0.05 && (u[1] - 0.5).abs() < 0.05,
                "{u}"
            );
            assert!(c.searching());
        }
        // Then the PD steers on y less the spiral's offset: not the hold.
        let u = run(&mut c, false);
        assert!(
            (u[0] - 2.0).abs() > 0.05 || (u[1] - 0.5).abs() > 0.05,
            "{u}"
        );
        for _ in 0..100 {
            run(&mut c, false);
        }
        // Found: y(k) is x_tau(k) carried forward d ticks with what was sent.
        let found = State::new(0.0, 0.0, 3.0, -1.0);
        let (y, u) = c.step(&found, true, &State::zeros(), &alpha);
        assert!(!c.searching());
        assert!((y[2] - 3.0).abs() < 0.2 && (y[3] + 1.0).abs() < 0.2, "{y}");
        // And the coupling started from no error (y_tau(k) was x_tau(k)):
        // y(k + 1) is y(k) moved on the model alone.
        let coasted = y + (Ramp.f(&y) + Ramp.big_f(&y) * alpha + u) * 0.01;
        assert!((c.response.y() - coasted).norm() < 1e-12);
    }
}
