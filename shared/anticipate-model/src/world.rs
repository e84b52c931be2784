//! The drive system: a ball rolling down a sequence of planes (eq. 17), seen
//! by a camera driven in acceleration; x = v - c in the image plane (eq. 18).

use crate::{Control, DriveModel, Params, Ramp, State};
use serde::{Deserialize, Serialize};

/// Where the ball leaves a plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SegmentEnd {
    /// After this many ticks on the plane.
    Ticks(u64),
    /// Once the ball has travelled this horizontal distance (m, > 0) on it.
    Length(f64),
    /// Never: the last plane.
    Never,
}

/// One plane of the scenario, with its drive parameters precomputed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// theta of eq. (19) on this plane, m/s^2.
    pub theta: Params,
    /// Where the ball leaves it.
    pub end: SegmentEnd,
}

/// The world: ball state v and camera state c, both `[vel1, vel2, pos1, pos2]`
/// (m/s, m), integrated with forward Euler at period `dt`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct World {
    dt: f64,
    segments: Vec<Segment>,
    segment: usize,
    /// Tick at which the ball entered the current plane.
    entered_tick: u64,
    /// Horizontal position (m) at which the ball entered the current plane.
    entered_pos1: f64,
    tick: u64,
    ball: State,
    camera: State,
}

impl World {
    /// A world at rest at tick 0 with the ball centred in the image, on the
    /// first of `segments` (at least one; the caller validates the scenario).
    pub fn new(dt: f64, segments: Vec<Segment>) -> Self {
        Self {
            dt,
            segments,
            segment: 0,
            entered_tick: 0,
            entered_pos1: 0.0,
            tick: 0,
            ball: State::zeros(),
            camera: State::zeros(),
        }
    }

    /// The current tick k.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The drive state x(k) = v(k) - c(k) in the image plane.
    pub fn x(&self) -> State {
        self.ball - self.camera
    }

    /// The ball state v(k) (m/s, m).
    pub fn ball(&self) -> State {
        self.ball
    }

    /// The camera state c(k) (m/s, m).
    pub fn camera(&self) -> State {
        self.camera
    }

    /// The index of the plane the ball is on at tick k.
    pub fn segment(&self) -> usize {
        self.segment
    }

    /// theta(k), the true drive parameters at tick k.
    pub fn theta(&self) -> Params {
        self.current().theta
    }

    fn current(&self) -> &Segment {
        // `segment` only grows while a later segment exists (see `advance_plane`).
        &self.segments[self.segment]
    }

    /// Applies u(k) over one period: tick k becomes k + 1. The camera's
    /// acceleration is cddot = -u[0..2].
    pub fn step(&mut self, u: &Control) {
        let theta = self.theta();
        let cddot = Params::new(-u[0], -u[1]);
        let ramp = Ramp;
        // Forward Euler of eq. (17) for the ball and of the double integrator
        // for the camera; x = v - c then follows eq. (18).
        self.ball += (ramp.f(&self.ball) + ramp.big_f(&self.ball) * theta) * self.dt;
        self.camera += (ramp.f(&self.camera) + ramp.big_f(&self.camera) * cddot) * self.dt;
        self.tick += 1;
        self.advance_plane();
    }

    fn advance_plane(&mut self) {
        if self.segment + 1 >= self.segments.len() {
            return;
        }
        let leave = match self.current().end {
            SegmentEnd::Ticks(n) => self.tick - self.entered_tick >= n,
            SegmentEnd::Length(l) => (self.ball[2] - self.entered_pos1).abs() >= l,
            SegmentEnd::Never => false,
        };
        if leave {
            self.segment += 1;
            self.entered_tick = self.tick;
            self.entered_pos1 = self.ball[2];
        }
    }
}

/// A control as it reached the world: (its tick, u, when it arrived in ns).
type Arrived = (u64, Control, u64);

/// The control the world applies over one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// u, m/s^2.
    pub u: Control,
    /// When it arrived (ns); `None` when no control has arrived yet.
    pub received_ns: Option<u64>,
    /// Whether it is not u(k) itself (real time: u(k) was late).
    pub missed: bool,
}

/// Which control the world applies at each tick. In real time, at tick k's
/// deadline, the freshest control it has: u(k) if it came in time, else the
/// last one (a deadline miss; zero before the first). In lock-step, u(k) at
/// tick k, waiting for it. Pure: arrival times are the caller's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ControlSchedule {
    /// Real time: the freshest control received.
    RealTime(Option<Arrived>),
    /// Lock-step: controls received ahead of use (u(k) for k >= the world's tick).
    LockStep(std::collections::VecDeque<Arrived>),
}

impl ControlSchedule {
    /// An empty schedule for a real-time or a lock-step run.
    pub fn new(realtime: bool) -> Self {
        if realtime {
            Self::RealTime(None)
        } else {
            Self::LockStep(std::collections::VecDeque::new())
        }
    }

    /// u(`tick`) arrived at `at_ns`. A control with a non-finite number is
    /// never applied.
    pub fn offer(&mut self, tick: u64, u: Control, at_ns: u64) {
        if !u.iter().all(|v| v.is_finite()) {
            return;
        }
        match self {
            Self::RealTime(f) => {
                if f.is_none_or(|f| f.0 <= tick) {
                    *f = Some((tick, u, at_ns));
                }
            }
            Self::LockStep(q) => q.push_back((tick, u, at_ns)),
        }
    }

    /// Real time: whether u(k) itself has arrived.
    pub fn has(&self, k: u64) -> bool {
        matches!(self, Self::RealTime(Some(f)) if f.0 == k)
    }

    /// Real time, at tick k's deadline: the freshest control (after a
    /// restart this catches up, one missed tick at a time).
    pub fn at_deadline(&self, k: u64) -> Applied {
        match self {
            Self::RealTime(Some((t, u, at))) => Applied {
                u: *u,
                received_ns: Some(*at),
                missed: *t != k,
            },
            _ => Applied {
                u: Control::zeros(),
                received_ns: None,
                missed: true,
            },
        }
    }

    /// Lock-step: u(k) for the world's tick `k` if it has arrived and `k`
    /// is not the last tick; older controls are dropped.
    pub fn next_for(&mut self, k: u64, last: u64) -> Option<Applied> {
        let Self::LockStep(q) = self else {
            return None;
        };
        while let Some(&(t, u, at)) = q.front() {
            if t < k {
                q.pop_front();
                continue;
            }
            if t > k || k >= last {
                return None;
            }
            q.pop_front();
            return Some(Applied {
                u,
                received_ns: Some(at),
                missed: false,
            });
        }
        None
    }
}

/// The world as `world-simulator` (and the reference loop) runs it: with
/// its control schedule, the control applied last and when it arrived, and
/// the deadlines missed so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduledWorld {
    /// The drive.
    pub world: World,
    /// Which control it applies at each tick.
    pub schedule: ControlSchedule,
    /// The control applied last (m/s^2; zero before the first tick).
    pub applied: Control,
    /// When that control arrived (ns).
    pub received_ns: u64,
    /// Ticks at which u(k) itself was not there in time.
    pub misses: u64,
    /// When tick 0 was published (ns; the real-time schedule's origin).
    pub t0_ns: u64,
    /// How far ahead of the world's tick a control's tick can lie: in real
    /// time none (u(k) is made once x(k) is out); in lock-step
    /// `reference::lockstep_window` of the perception delay.
    #[serde(default)]
    pub lead: u64,
    /// Controls refused because their tick lay further ahead than `lead`.
    #[serde(default)]
    pub controls_refused: u64,
}

impl ScheduledWorld {
    /// A world at tick 0, scheduled for a real-time or a lock-step run.
    pub fn new(world: World, realtime: bool) -> Self {
        Self {
            world,
            schedule: ControlSchedule::new(realtime),
            applied: Control::zeros(),
            received_ns: 0,
            misses: 0,
            t0_ns: 0,
            lead: if realtime { 0 } else { u64::MAX },
            controls_refused: 0,
        }
    }

    /// Tick 0 is published at `now_ns`: the schedule starts.
    pub fn start(&mut self, now_ns: u64) {
        self.t0_ns = now_ns;
        self.received_ns = now_ns;
    }

    /// u(`tick`) arrived at `at_ns` (see `ControlSchedule::offer`); a
    /// control further ahead of the world's tick than `lead` is refused
    /// (counted in `controls_refused`): believed, it would stand for "the
    /// freshest" and hold every true control after it off.
    pub fn offer(&mut self, tick: u64, u: Control, at_ns: u64) {
        if tick.saturating_sub(self.world.tick()) > self.lead {
            self.controls_refused += 1;
            return;
        }
        self.schedule.offer(tick, u, at_ns);
    }

    /// Real time: when the current tick ends and the next control is
    /// applied, with a period of `period_ns` (absolute: no drift).
    pub fn deadline_ns(&self, period_ns: u64) -> u64 {
        self.t0_ns + (self.world.tick() + 1) * period_ns
    }

    /// The world's end line: its deadline misses (real time) and the
    /// controls it refused, if any.
    pub fn report(&self, realtime: bool) -> Option<String> {
        let misses = realtime.then(|| format!("{} deadline misses", self.misses));
        let refused = (self.controls_refused > 0).then(|| {
            format!(
                "{} controls refused (their tick lay ahead of the world's)",
                self.controls_refused
            )
        });
        let parts: Vec<String> = misses.into_iter().chain(refused).collect();
        (!parts.is_empty()).then(|| parts.join(", "))
    }

    /// Lock-step: u(k) for the current tick k, if it has arrived.
    pub fn next_control(&mut self, last_tick: u64) -> Option<Applied> {
        self.schedule.next_for(self.world.tick(), last_tick)
    }

    /// Applies a control over one tick: tick k becomes k + 1.
    pub fn apply(&mut self, a: Applied) {
        if let Some(at) = a.received_ns {
            self.received_ns = at;
        }
        self.misses += u64::from(a.missed);
        self.applied = a.u;
        self.world.step(&a.u);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_planes(end: SegmentEnd) -> World {
        let a = Segment {
            theta: Ramp::theta(9.81, 0.2),
            end,
        };
        let b = Segment {
            theta: Ramp::theta(9.81, 0.5),
            end: SegmentEnd::Never,
        };
        World::new(0.01, vec![a, b])
    }

    #[test]
    fn a_control_further_ahead_than_the_lead_is_refused_and_counted() {
        let mut w = ScheduledWorld::new(two_planes(SegmentEnd::Never), false);
        w.lead = 3;
        let u = Control::zeros();
        for tick in [0, 3, 4, 1_000_000_000] {
            w.offer(tick, u, 0);
        }
        assert_eq!(w.controls_refused, 2);
        assert!(
            w.next_control(u64::MAX)
                .is_some_and(|a| a.received_ns == Some(0))
        );
        // Real time takes none ahead of the world's tick.
        let mut rt = ScheduledWorld::new(two_planes(SegmentEnd::Never), true);
        rt.offer(1, u, 0);
        assert_eq!((rt.lead, rt.controls_refused), (0, 1));
    }

    #[test]
    fn world_changes_plane_after_the_given_ticks() {
        let mut w = two_planes(SegmentEnd::Ticks(3));
        for _ in 0..2 {
            w.step(&Control::zeros());
        }
        assert_eq!(w.segment(), 0);
        w.step(&Control::zeros());
        assert_eq!((w.tick(), w.segment()), (3, 1));
    }

    #[test]
    fn world_changes_plane_after_the_given_horizontal_length() {
        let mut w = two_planes(SegmentEnd::Length(0.05));
        while w.segment() == 0 {
            w.step(&Control::zeros());
            assert!(w.tick() < 10_000);
        }
        assert!(w.ball()[2].abs() >= 0.05);
    }

    #[test]
    fn a_camera_accelerating_with_the_ball_keeps_it_still_in_the_image() {
        let mut w = two_planes(SegmentEnd::Never);
        let th = w.theta();
        for _ in 0..100 {
            w.step(&Control::new(-th[0], -th[1], 0.0, 0.0));
        }
        assert!(w.x().norm() < 1e-12, "{}", w.x());
        assert!(w.ball().norm() > 0.1);
    }
}
