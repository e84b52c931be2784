//! `adaptive-response`: the `Stage` over `model::AdaptiveResponse` (Chen and
//! Lu's rule, eq. 7): reads the percept, publishes y*(k), alpha(k) and V(k);
//! learns nothing from a percept flagged `FLAG_NOT_MEASURED` (the ball lost).

use anticipate_contract::samples::{
    AdaptiveSample, FLAG_INPUT_MISSING, FLAG_NOT_MEASURED, PerceptSample,
};
use anticipate_ipc::stage::{self, Context, Out, Sent, Stage};
use anticipate_model::{AdaptiveResponse, Ramp};

/// Everything the adaptive response carries from tick to tick.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Adaptive {
    model: AdaptiveResponse<Ramp>,
    /// The last output (held when an input is rejected).
    prev: Option<AdaptiveSample>,
}

impl Stage for Adaptive {
    const NAME: &'static str = "adaptive-response";
    const ABOUT: &'static str = "The adaptive response: learns alpha online (Chen and Lu) and publishes y*(k), alpha(k) and V(k).";
    type Inputs = (PerceptSample,);
    type Outputs = (AdaptiveSample,);

    fn new(cx: &Context) -> Self {
        let model = AdaptiveResponse::for_scenario(&cx.scenario);
        Self { model, prev: None }
    }

    fn input(&mut self, _: &Context, x: PerceptSample, out: &mut Out<Self>) -> Sent {
        let header = stage::received_keeping(x.header, FLAG_NOT_MEASURED | FLAG_INPUT_MISSING);
        let sample = match x.percept().filter(|_| !stage::rejected(&x)) {
            // Without a measurement nothing is learnt: the last output again.
            Some(p) if header.flags & FLAG_NOT_MEASURED != 0 => {
                AdaptiveSample::new(header, &self.model.pause(&p))
            }
            Some(p) => AdaptiveSample::new(header, &self.model.step(&p)),
            // Never let a non-finite number into the state: hold the last output.
            None => stage::held(self.prev, header),
        };
        self.prev = Some(sample);
        out.0.send(sample)
    }
}

#[cfg(test)]
anticipate_ipc::graph_row_test!(Adaptive);
