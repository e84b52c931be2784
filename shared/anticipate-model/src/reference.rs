//! The whole loop in one process, tick by tick, with the same pure structs
//! and the same constructors the services use: the reference every other
//! run mode is compared with. The constructors here are the only place where
//! a scenario's numbers become a stage's parameters.

use crate::camera::Camera;
use crate::controller::{CameraLimits, Search};
use crate::detect::{Detector, Gated};
use crate::output::TraceRow;
use crate::scenario::Scenario;
use crate::{
    AdaptiveResponse, AnticipatingResponse, CameraControl, CheckedPerception, DelayedPerception,
    PdController, Ramp, ScheduledWorld, World,
};

impl World {
    /// The world at tick 0 of a (validated) scenario.
    pub fn for_scenario(s: &Scenario) -> Self {
        World::new(s.dt(), s.segments())
    }
}

impl ScheduledWorld {
    /// `World::for_scenario` with its control schedule; in lock-step a
    /// control may lie up to `lockstep_window` ticks ahead.
    pub fn for_scenario(s: &Scenario, realtime: bool) -> Self {
        let mut w = ScheduledWorld::new(World::for_scenario(s), realtime);
        if !realtime {
            w.lead = lockstep_window(s.perception.delay_ticks);
        }
        w
    }
}

impl DelayedPerception {
    /// The perception delay and sensor noise of a scenario.
    pub fn for_scenario(s: &Scenario) -> Self {
        let p = &s.perception;
        DelayedPerception::new(p.delay_ticks, p.noise_std, p.seed)
    }
}

impl CheckedPerception {
    /// `DelayedPerception::for_scenario`, guarded against non-finite input;
    /// with a camera a ball found again settles for `settle_ticks`.
    pub fn for_scenario(s: &Scenario) -> Self {
        let settle = s.camera.as_ref().map_or(0, |c| c.tracker.settle_ticks());
        CheckedPerception::new(DelayedPerception::for_scenario(s)).settling(settle)
    }
}

impl AdaptiveResponse<Ramp> {
    /// The adaptive response at rest, learning at the scenario's rate.
    pub fn for_scenario(s: &Scenario) -> Self {
        AdaptiveResponse::new(Ramp, s.dt(), s.response.learning_rate)
    }
}

impl CameraControl {
    /// The anticipating response at rest and the controller of a scenario,
    /// with its camera's limits and its search (the spiral's turns 3/4 of the
    /// frame's smaller side apart, out to three turns).
    pub fn for_scenario(s: &Scenario) -> Self {
        let (r, c) = (&s.response, &s.controller);
        let response =
            AnticipatingResponse::new(Ramp, s.dt(), r.coupling_k, s.perception.delay_ticks);
        let side_m = s.camera.as_ref().map_or(1.0, |cam| {
            f64::from(cam.width.min(cam.height)) * cam.metres_per_pixel
        });
        // The loop knows that the tracker found the ball this long after.
        let settle = s
            .camera
            .as_ref()
            .map_or(0, |cam| cam.tracker.settle_ticks());
        let known_s = (s.perception.delay_ticks + settle) as f64 * s.dt();
        let speed = c.search_speed_m_s.unwrap_or(0.25 * side_m / known_s);
        let search = Search {
            hold_ticks: (c.hold_s * s.time.rate_hz).round() as u64,
            step_m: speed * s.dt(),
            pitch_m: 0.75 * side_m,
            radius_m: 3.0 * 0.75 * side_m,
        };
        let limits = CameraLimits {
            max_accel: c.max_accel_m_s2,
            max_speed: c.max_speed_m_s,
        };
        let pd = PdController { kp: c.kp, kd: c.kd };
        CameraControl::new(response, pd, c.anticipation, limits, search)
    }
}

impl Detector {
    /// The scenario's event detector.
    pub fn for_scenario(s: &Scenario) -> Self {
        Detector::new(s.detector_params())
    }
}

impl Gated {
    /// The scenario's event detector, paused on ticks without a measurement.
    pub fn for_scenario(s: &Scenario) -> Self {
        Gated::new(s.detector_params())
    }
}

/// Every stage of the architecture, wired as in the report's figure 1.
#[derive(Debug, Clone)]
pub struct ReferenceLoop {
    rate_hz: f64,
    last_tick: u64,
    world: ScheduledWorld,
    perception: CheckedPerception,
    adaptive: AdaptiveResponse<Ramp>,
    control: CameraControl,
    detector: Gated,
    camera: Option<Camera>,
    /// Whether the last tick's x_tau was a measurement.
    measured: bool,
}

impl ReferenceLoop {
    /// The loop at tick 0 of a (validated) scenario.
    pub fn new(s: &Scenario) -> Self {
        Self {
            rate_hz: s.time.rate_hz,
            last_tick: s.ticks() - 1,
            world: ScheduledWorld::for_scenario(s, false),
            perception: CheckedPerception::for_scenario(s),
            adaptive: AdaptiveResponse::for_scenario(s),
            control: CameraControl::for_scenario(s),
            detector: Gated::for_scenario(s),
            camera: s.camera.as_ref().map(|c| Camera::new(c, s.dt())),
            measured: true,
        }
    }

    /// Runs tick k and returns its trace row; the world moves on to k + 1.
    pub fn step(&mut self) -> TraceRow {
        let world = &self.world.world;
        let (k, x) = (world.tick(), world.x());
        // With a camera the loop perceives what the tracker makes of the
        // frame, not x itself.
        let (seen, found) = match &mut self.camera {
            Some(cam) => {
                let t = cam.see(k, &x, &world.camera());
                (t.x, t.found)
            }
            None => (x, true),
        };
        self.perception.record(k, seen, self.world.applied, found);
        // x(k - d) and u(k - d) were recorded in earlier ticks (d >= 1).
        let (p, q) = self
            .perception
            .percept(k)
            .unwrap_or_else(|| unreachable!("percept of tick {k} missing"));
        // Without a measurement nothing is learnt nor detected (as the
        // pipeline's stages do on a percept flagged FLAG_NOT_MEASURED).
        let a = match q.measured {
            true => self.adaptive.step(&p),
            false => self.adaptive.pause(&p),
        };
        let (y, u) = self.control.step(&p.x_tau, q.measured, &a.ystar, &a.alpha);
        let det = self.detector.step(a.v, q.measured);
        self.measured = q.measured;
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
            theta: world.theta(),
            segment: world.segment(),
        };
        // As the pipeline's world does: u(k) arrives and is applied to tick
        // k (except after the last tick).
        self.world.offer(k, u, 0);
        if let Some(a) = self.world.next_control(self.last_tick) {
            self.world.apply(a);
        }
        row
    }
}

impl ReferenceLoop {
    /// Whether the last tick's x_tau was a measurement (`Quality::measured`:
    /// false while the ball is lost, and settling after).
    pub fn measured(&self) -> bool {
        self.measured
    }

    /// With a camera: what its tracker made of the frames so far.
    pub fn camera_counts(&self) -> Option<crate::output::CameraCounts> {
        self.camera.as_ref().map(Camera::counts)
    }
}

/// Runs the whole scenario in process: one row per tick.
pub fn simulate(s: &Scenario) -> Vec<TraceRow> {
    let mut lp = ReferenceLoop::new(s);
    (0..s.ticks()).map(|_| lp.step()).collect()
}

/// How far ahead of a stage (in ticks) the rest of a lock-step pipeline can
/// be: the delay line lets the loop run the perception delay and one ahead
/// of what the world published, a world restarted from its checkpoint is
/// behind that by up to a checkpoint interval and a batch, and every stage
/// drains a whole batch per wake-up. It is the subscribers' buffer in
/// lock-step (`anticipate_ipc::ipc::buffer_for_delay`) and the world's lead.
pub fn lockstep_window(delay_ticks: u64) -> u64 {
    delay_ticks.saturating_mul(2).saturating_add(64).max(256)
}
