//! The whole loop in one process, tick by tick, with the same pure structs the
//! services use: the reference every other run mode is compared with.

use crate::detectors::Detector;
use crate::output::TraceRow;
use crate::scenario::Scenario;
use crate::{AdaptiveResponse, AnticipatingResponse, DelayedPerception, PdController, Ramp, World};

/// Every stage of the architecture, wired as in the report's figure 1.
#[derive(Debug, Clone)]
pub struct ReferenceLoop {
    rate_hz: f64,
    anticipation: bool,
    world: World,
    perception: DelayedPerception,
    adaptive: AdaptiveResponse<Ramp>,
    anticipating: AnticipatingResponse<Ramp>,
    controller: PdController,
    detector: Detector,
}

impl ReferenceLoop {
    /// The loop at tick 0 of a (validated) scenario.
    pub fn new(s: &Scenario) -> Self {
        let dt = s.dt();
        let d = s.perception.delay_ticks;
        Self {
            rate_hz: s.time.rate_hz,
            anticipation: s.controller.anticipation,
            world: World::new(dt, s.segments()),
            perception: DelayedPerception::new(d, s.perception.noise_std, s.perception.seed),
            adaptive: AdaptiveResponse::new(Ramp, dt, s.response.learning_rate),
            anticipating: AnticipatingResponse::new(Ramp, dt, s.response.coupling_k, d),
            controller: PdController {
                kp: s.controller.kp,
                kd: s.controller.kd,
            },
            detector: Detector::new(s.detector_params()),
        }
    }

    /// Runs tick k and returns its trace row; the world moves on to k + 1.
    pub fn step(&mut self) -> TraceRow {
        let k = self.world.tick();
        let x = self.world.x();
        self.perception.record_state(k, x);
        // x(k - d) and u(k - d) were recorded in earlier ticks (d >= 1).
        let p = self
            .perception
            .percept(k)
            .unwrap_or_else(|| unreachable!("percept of tick {k} missing"));
        let a = self.adaptive.step(&p);
        let y = self.anticipating.y();
        let fed = if self.anticipation { y } else { a.ystar };
        let u = self.controller.control(&fed, &a.alpha);
        self.anticipating.step(&p.x_tau, &a.alpha, &u);
        self.perception.record_control(k, u);
        let det = self.detector.step(a.v);
        let row = TraceRow {
            tick: k,
            t_s: k as f64 / self.rate_hz,
            x,
            x_tau: p.x_tau,
            ystar: a.ystar,
            alpha: a.alpha,
            y,
            u: [u[0], u[1]],
            v: a.v,
            b: det.b,
            event: det.event,
            theta: self.world.theta(),
            segment: self.world.segment(),
        };
        self.world.step(&u);
        row
    }
}

/// Runs the whole scenario in process: one row per tick.
pub fn simulate(s: &Scenario) -> Vec<TraceRow> {
    let mut lp = ReferenceLoop::new(s);
    (0..s.ticks()).map(|_| lp.step()).collect()
}
