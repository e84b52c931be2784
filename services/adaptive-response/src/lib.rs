//! `adaptive-response`: a thin shell over `model::AdaptiveResponse`.

use anticipation::ipc::{Exit, Flow, wait_loop};
use anticipation::model::{AdaptiveResponse, Percept, Ramp, State};
use anticipation::samples::{AdaptiveSample, Header, PerceptSample, all_finite};
use anticipation::stage::STARTUP;
use anticipation::stage::{self, Stage, StageArgs, StageError};
use std::time::Duration;

/// Runs the adaptive response until its last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "adaptive-response")?;
    let s = &st.scenario;
    let input = st
        .ipc
        .subscribe::<PerceptSample>("adaptive-response", true, true)?;
    input.await_publisher(STARTUP)?;
    let mut out = st.publish::<AdaptiveSample>()?;
    let mut model = AdaptiveResponse::new(Ramp, s.dt(), s.response.learning_rate);
    let last = st.last_tick;
    let mut prev: Option<AdaptiveSample> = None;
    let mut done = false;

    let exit = wait_loop::<StageError>(&[&input], |_| {
        input.drain::<StageError>(|p| {
            let received_ns = anticipation::clock::now_ns();
            let header = Header {
                received_ns,
                flags: 0,
                ..p.header
            };
            let flagged = stage::rejected(&p);
            let sample = if !flagged && all_finite(&p.x_tau) && all_finite(&p.u_tau) {
                let a = model.step(&Percept {
                    x_tau: State::from(p.x_tau),
                    u_tau: stage::control(p.u_tau),
                });
                AdaptiveSample {
                    header,
                    ystar: stage::array4(&a.ystar),
                    alpha: [a.alpha[0], a.alpha[1]],
                    v: a.v,
                }
            } else {
                // Never let a non-finite number into the state: hold the last output.
                stage::held(prev, header)
            };
            prev = Some(sample);
            out.send(sample)?;
            done |= p.header.tick >= last;
            Ok(())
        })?;
        out.flush()?;
        Ok(if done { Flow::Stop } else { Flow::Wait(None) })
    })?;
    if !done {
        return Ok(exit);
    }
    drop(input);
    Ok(stage::linger(&[&out], Duration::from_secs(10)))
}
