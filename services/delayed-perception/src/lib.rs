//! `delayed-perception`: the `Stage` over `model::CheckedPerception`:
//! publishes x_tau(k) = x(k - d) and u_tau(k) = u(k - d). The u_tau it
//! publishes is the control the world reports having applied (carried in
//! each drive sample), the efference copy of a real robot. With a
//! `[camera]` it delays what `ball-tracker` measured instead of x itself.

use anticipate_contract::samples::{DriveSample, FLAG_BALL_NOT_FOUND, Header, MeasuredSample};
use anticipate_contract::samples::{PerceptSample, control, state};
use anticipate_ipc::ipc::{Flow, TransferError};
use anticipate_ipc::stage::{self, Context, Out, Sent, Stage};
use anticipate_model::{CheckedPerception, Percept, perception::Quality};

/// Everything the delay line carries from tick to tick.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Perception {
    line: CheckedPerception,
    /// The next tick to publish.
    next: u64,
    /// The newest drive sample read and not yet acted on.
    newest: Option<Header>,
    /// Real time: the last percept made of good inputs.
    last_good: Option<Percept>,
}

impl Stage for Perception {
    const NAME: &'static str = "delayed-perception";
    const ABOUT: &'static str =
        "The perception delay: publishes x_tau(k) = x(k - d) and u_tau(k) = u(k - d).";
    /// `drive`, or with the camera `measured` (`graph::GRAPH`).
    type Inputs = (DriveSample, MeasuredSample);
    type Outputs = (PerceptSample,);

    fn new(cx: &Context) -> Self {
        let line = CheckedPerception::for_scenario(&cx.scenario);
        Self {
            line,
            next: 0,
            newest: None,
            last_good: None,
        }
    }

    fn input(&mut self, _: &Context, s: stage::In<Self>, _: &mut Out<Self>) -> Sent {
        let (h, x, u) = either::for_both!(s, s => (s.header, s.x, s.u_applied));
        let found = s.is_left() || h.flags & FLAG_BALL_NOT_FOUND == 0; // (the tracker says)
        let k = h.tick;
        if !self.line.record(k, state(x), control(u), found) {
            eprintln!("delayed-perception: rejected input sample of tick {k} (non-finite number)");
        }
        self.newest = Some(stage::received(h));
        Ok(())
    }

    fn poll(&mut self, cx: &Context, out: &mut Out<Self>) -> Result<Flow, TransferError> {
        let Some(h) = self.newest.take() else {
            return Ok(Flow::Wait(None));
        };
        // Real time publishes tick k when x(k) arrives; lock-step as far
        // ahead as the delay allows (x_tau(k) needs only x(k - d)).
        let upto = if cx.realtime { h.tick } else { u64::MAX };
        while self.next <= upto.min(cx.last_tick) {
            let (percept, quality) = match self.line.percept(self.next) {
                Some((q, quality)) => (*self.last_good.insert(q), quality),
                // Lock-step waits for the missing input; real time repeats
                // the last good percept and says so.
                None if !cx.realtime => break,
                None => (self.last_good.unwrap_or_default(), Quality::MISSING),
            };
            let flags = PerceptSample::flags_of(quality);
            let header = Header::new(self.next, h.origin_ns, h.received_ns, flags);
            out.0.send(PerceptSample::new(header, &percept))?;
            self.next += 1;
        }
        Ok(Flow::Wait(None))
    }

    fn report(&self, _: &Context) -> Option<String> {
        let n = self.line.rejections();
        (n > 0).then(|| format!("{n} input samples rejected in all"))
    }
}

#[cfg(test)]
anticipate_ipc::graph_row_test!(Perception);
