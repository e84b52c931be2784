//! `anticipating-response`: the `Stage` over `model::CameraControl` (the
//! anticipating response, eq. 14, and the controller, eq. 21). Tick k needs
//! the percept and the adaptive sample of tick k; it publishes y(k) and u(k).

use anticipate_contract::samples::{
    AdaptiveSample, ControlSample, FLAG_NOT_MEASURED, PerceptSample,
};
use anticipate_ipc::stage::{self, Context, In, Join, Out, Sent, Stage};
use anticipate_model::CameraControl;

/// Everything the anticipating response carries from tick to tick.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Anticipate {
    model: CameraControl,
    /// Percepts and adaptive samples waiting for their partner.
    join: Join<PerceptSample, AdaptiveSample>,
    /// The last output (held when an input is rejected).
    prev: Option<ControlSample>,
}

impl Stage for Anticipate {
    const NAME: &'static str = "anticipating-response";
    const ABOUT: &'static str =
        "The anticipating response and the camera controller: publishes y(k) and the control u(k).";
    type Inputs = (PerceptSample, AdaptiveSample);
    type Outputs = (ControlSample,);

    fn new(cx: &Context) -> Self {
        let model = CameraControl::for_scenario(&cx.scenario);
        let cap = anticipate_ipc::ipc::buffer_for_delay(cx.scenario.perception.delay_ticks);
        Self {
            model,
            join: Join::with_capacity(cap),
            prev: None,
        }
    }

    fn tick(&self) -> Option<u64> {
        self.prev.map(|p| p.header.tick)
    }

    fn input(&mut self, _: &Context, s: In<Self>, out: &mut Out<Self>) -> Sent {
        self.join.push(s);
        while let Some((x, a)) = self.join.pop() {
            let header = stage::received(x.header);
            let rejected = stage::rejected(&x) || stage::rejected(&a);
            let sample = match (x.percept(), a.output()) {
                (Some(p), Some(o)) if !rejected => {
                    let measured = x.header.flags & FLAG_NOT_MEASURED == 0;
                    let (y, u) = self.model.step(&p.x_tau, measured, &o.ystar, &o.alpha);
                    ControlSample::new(header, &y, &u)
                }
                // Never let a non-finite number into the state: hold the last output.
                _ => stage::held(self.prev, header),
            };
            self.prev = Some(sample);
            out.0.send(sample)?;
        }
        Ok(())
    }
}

#[cfg(test)]
anticipate_ipc::graph_row_test!(Anticipate);
