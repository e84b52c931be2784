//! `world-simulator`: the `Stage` over `model::ScheduledWorld`. It owns the
//! scenario clock: in real time tick k is published at t0 + k / rate_hz
//! (absolute, no drift) and the freshest u it has is applied at each
//! deadline; in lock-step x(k + 1) follows as soon as u(k) arrives. With a
//! `[camera]` it also renders what the camera sees of tick k, in place into
//! the loaned `frame` sample (`FrameOutbox::send_view`).

use anticipate_contract::clock;
use anticipate_contract::samples::{ControlSample, DriveSample, FLAG_DEADLINE_MISSED, TruthSample};
use anticipate_contract::samples::{Header, control};
use anticipate_ipc::ipc::{Flow, TransferError};
use anticipate_ipc::stage::{Context, Frames, Out, Sent, Stage, View};
use anticipate_model::{Applied, ScheduledWorld};

/// Everything the world carries from tick to tick.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Drive(ScheduledWorld);

impl Drive {
    /// Publishes what the camera sees of the world's current tick, x(k)
    /// and the ground truth: the loop's input first (the frame with a
    /// camera, else x(k)).
    fn publish(&mut self, out: &mut Out<Self>, flags: u32) -> Sent {
        let header = Header::originating(self.0.world.tick(), self.0.received_ns, flags);
        out.2.send_view(header, &self.0)?;
        out.0.send(DriveSample::new(header, &self.0))?;
        out.1.send(TruthSample::new(header, &self.0.world))
    }

    /// Applies a control over one tick and publishes the next. With
    /// `early` (real time, u(k) here before tick k's deadline), x(k + 1)
    /// and its frame are made at once and published exactly on the
    /// deadline.
    fn apply(&mut self, a: Applied, out: &mut Out<Self>, early: Option<u64>) -> Sent {
        self.0.apply(a);
        early.map_or(Ok(()), |deadline| out.2.wait_ahead(&self.0, deadline))?;
        self.publish(out, if a.missed { FLAG_DEADLINE_MISSED } else { 0 })
    }
}

impl Stage for Drive {
    const NAME: &'static str = "world-simulator";
    const ABOUT: &'static str = "The drive: integrates ball and camera on the scenario clock, publishes x(k) and the ground truth, applies u(k).";
    type Inputs = (ControlSample,);
    type Outputs = (DriveSample, TruthSample, Frames);

    fn new(cx: &Context) -> Self {
        Self(ScheduledWorld::for_scenario(&cx.scenario, cx.realtime))
    }

    fn tick(&self) -> Option<u64> {
        Some(self.0.world.tick())
    }

    fn start(&mut self, cx: &Context, out: &mut Out<Self>) -> Sent {
        self.0.start(cx.now_ns);
        self.publish(out, 0)
    }

    fn input(&mut self, cx: &Context, c: ControlSample, _: &mut Out<Self>) -> Sent {
        // A control with a non-finite number is never applied.
        self.0.offer(c.header.tick, control(c.u), cx.now_ns);
        Ok(())
    }

    fn poll(&mut self, cx: &Context, out: &mut Out<Self>) -> Result<Flow, TransferError> {
        if !cx.realtime {
            while let Some(a) = self.0.next_control(cx.last_tick) {
                self.apply(a, out, None)?;
            }
            return Ok(Flow::Wait(None));
        }
        let k = self.0.world.tick();
        let deadline = self.0.deadline_ns(cx.scenario.period_ns());
        let early = (self.0.schedule.has(k) && cx.now_ns < deadline).then_some(deadline);
        if early.is_none() && clock::now_ns() < deadline {
            return Ok(Flow::until(deadline));
        }
        // u(k), here early, or at the deadline the freshest u or the last
        // one held (a miss).
        self.apply(self.0.schedule.at_deadline(k), out, early)?;
        Ok(Flow::until(self.0.deadline_ns(cx.scenario.period_ns())))
    }

    fn report(&self, cx: &Context) -> Option<String> {
        self.0.report(cx.realtime)
    }
}

#[cfg(test)]
anticipate_ipc::graph_row_test!(Drive);
