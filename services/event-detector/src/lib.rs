//! `event-detector`: the `Stage` over `model::detect::Gated`: reads V,
//! publishes b(k) every tick and an event at each boundary; pauses on V
//! flagged `FLAG_NOT_MEASURED` (the ball lost).

use anticipate_contract::samples::{
    AdaptiveSample, DetectionSample, EventSample, FLAG_NOT_MEASURED,
};
use anticipate_ipc::stage::{self, Context, Out, Sent, Stage};
use anticipate_model::detect::Gated;

/// Everything the detector carries from tick to tick.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Detect {
    model: Gated,
    /// Events reported so far.
    count: u64,
}

impl Stage for Detect {
    const NAME: &'static str = "event-detector";
    const ABOUT: &'static str =
        "The event detector: publishes b(k) every tick and an event at each boundary.";
    type Inputs = (AdaptiveSample,);
    type Outputs = (DetectionSample, EventSample);

    fn new(cx: &Context) -> Self {
        let model = Gated::for_scenario(&cx.scenario);
        Self { model, count: 0 }
    }

    fn input(&mut self, _: &Context, a: AdaptiveSample, out: &mut Out<Self>) -> Sent {
        let header = stage::received(a.header);
        if !a.v.is_finite() || stage::rejected(&a) {
            // A held (rejected) V is not a new observation of the error.
            return out.0.send(DetectionSample::rejected(header));
        }
        let d = self
            .model
            .step(a.v, a.header.flags & FLAG_NOT_MEASURED == 0);
        out.0.send(DetectionSample::new(header, &d))?;
        if d.event {
            self.count += 1;
            out.1.send(EventSample::new(header, &d, a.v, self.count))?;
        }
        Ok(())
    }
}

#[cfg(test)]
anticipate_ipc::graph_row_test!(Detect);
