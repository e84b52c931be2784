//! `adaptive-response`: a thin shell over `model::AdaptiveResponse`.

use anticipate_ipc::ipc::{Exit, Flow, wait_loop};
use anticipate_ipc::samples::{AdaptiveSample, Header, PerceptSample, all_finite};
use anticipate_ipc::stage::STARTUP;
use anticipate_ipc::stage::{self, Checkpoints, Stage, StageArgs, StageError};
use anticipate_model::{AdaptiveResponse, Percept, Ramp, State};
use std::time::Duration;

/// Everything the adaptive response carries from tick to tick (what a checkpoint saves).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Progress {
    model: AdaptiveResponse<Ramp>,
    /// The last output (held when an input is rejected).
    prev: Option<AdaptiveSample>,
}

/// Runs the adaptive response until its last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "adaptive-response")?;
    let s = &st.scenario;
    let ckpt = Checkpoints::new(args, &st, "adaptive-response")?;
    let input = st
        .ipc
        .subscribe::<PerceptSample>("adaptive-response", true, true)?;
    input.await_publisher(STARTUP)?;
    let mut out = st.publish::<AdaptiveSample>()?;
    let mut p = Progress {
        model: AdaptiveResponse::new(Ramp, s.dt(), s.response.learning_rate),
        prev: None,
    };
    if let Some(saved) = ckpt.resume(&mut [&mut out], &[&input])? {
        p = saved;
    }
    ckpt.await_resume(&st.ipc)?;
    let last = st.last_tick;
    let mut done = false;

    let wake = ckpt.wake_set(&[&input]);
    let exit = wait_loop::<StageError>(&wake, |_| {
        ckpt.serve(&st.ipc, &[&input], &mut [&mut out])?;
        input.drain::<StageError>(|x| {
            let received_ns = anticipate_ipc::clock::now_ns();
            let header = Header {
                received_ns,
                flags: 0,
                ..x.header
            };
            let flagged = stage::rejected(&x);
            let sample = if !flagged && all_finite(&x.x_tau) && all_finite(&x.u_tau) {
                let a = p.model.step(&Percept {
                    x_tau: State::from(x.x_tau),
                    u_tau: stage::control(x.u_tau),
                });
                AdaptiveSample {
                    header,
                    ystar: stage::array4(&a.ystar),
                    alpha: [a.alpha[0], a.alpha[1]],
                    v: a.v,
                }
            } else {
                // Never let a non-finite number into the state: hold the last output.
                stage::held(p.prev, header)
            };
            p.prev = Some(sample);
            out.send(sample)?;
            let tick = x.header.tick;
            ckpt.save_if_due(tick, &[&out], &[&input], &p)?;
            done |= tick >= last;
            Ok(())
        })?;
        out.flush()?;
        Ok(if done { Flow::Stop } else { Flow::Wait(None) })
    })?;
    if !done {
        return Ok(exit);
    }
    drop(input);
    ckpt.linger(&st.ipc, &mut [&mut out], Duration::from_secs(10))
}
