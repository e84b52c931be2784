//! `anticipating-response`: a thin shell over `model::AnticipatingResponse`
//! and `model::PdController`. Tick k needs the percept and the adaptive
//! sample of tick k; it publishes y(k) and u(k).

use anticipate_ipc::ipc::{Exit, Flow, wait_loop};
use anticipate_ipc::samples::{AdaptiveSample, ControlSample, Header, PerceptSample, all_finite};
use anticipate_ipc::stage::STARTUP;
use anticipate_ipc::stage::{self, Checkpoints, Stage, StageArgs, StageError};
use anticipate_model::{AnticipatingResponse, Params, PdController, Ramp, State};
use std::collections::VecDeque;
use std::time::Duration;

/// Everything the anticipating response carries from tick to tick (what a
/// checkpoint saves).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Progress {
    model: AnticipatingResponse<Ramp>,
    /// Percepts and adaptive samples waiting for their partner.
    pq: VecDeque<PerceptSample>,
    aq: VecDeque<AdaptiveSample>,
    /// The last output (held when an input is rejected).
    prev: Option<ControlSample>,
}

/// Runs the anticipating response and the controller until the last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "anticipating-response")?;
    let s = &st.scenario;
    let ckpt = Checkpoints::new(args, &st, "anticipating-response")?;
    let percepts = st
        .ipc
        .subscribe::<PerceptSample>("anticipating-response", true, true)?;
    let adaptives = st
        .ipc
        .subscribe::<AdaptiveSample>("anticipating-response", true, true)?;
    percepts.await_publisher(STARTUP)?;
    adaptives.await_publisher(STARTUP)?;
    let mut out = st.publish::<ControlSample>()?;
    let controller = PdController {
        kp: s.controller.kp,
        kd: s.controller.kd,
    };
    let anticipation = s.controller.anticipation;
    let last = st.last_tick;
    let cap = anticipate_ipc::ipc::buffer_for_delay(s.perception.delay_ticks);
    let mut p = Progress {
        model: AnticipatingResponse::new(
            Ramp,
            s.dt(),
            s.response.coupling_k,
            s.perception.delay_ticks,
        ),
        pq: VecDeque::with_capacity(cap),
        aq: VecDeque::with_capacity(cap),
        prev: None,
    };
    if let Some(saved) = ckpt.resume(&mut [&mut out], &[&percepts, &adaptives])? {
        p = saved;
    }
    ckpt.await_resume(&st.ipc)?;
    let mut done = false;

    let wake = ckpt.wake_set(&[&percepts, &adaptives]);
    let exit = wait_loop::<StageError>(&wake, |_| {
        ckpt.serve(&st.ipc, &[&percepts, &adaptives], &mut [&mut out])?;
        percepts.drain::<StageError>(|x| {
            p.pq.push_back(x);
            Ok(())
        })?;
        adaptives.drain::<StageError>(|a| {
            p.aq.push_back(a);
            Ok(())
        })?;
        // Join the two streams on the tick; a tick one of them lost (real
        // time only) is skipped.
        while let (Some(x), Some(a)) = (p.pq.front().copied(), p.aq.front().copied()) {
            if x.header.tick < a.header.tick {
                p.pq.pop_front();
                continue;
            }
            if a.header.tick < x.header.tick {
                p.aq.pop_front();
                continue;
            }
            p.pq.pop_front();
            p.aq.pop_front();
            let received_ns = anticipate_ipc::clock::now_ns();
            let header = Header {
                received_ns,
                flags: 0,
                ..x.header
            };
            let ok = all_finite(&x.x_tau) && all_finite(&a.alpha) && all_finite(&a.ystar);
            let rejected = stage::rejected(&x) || stage::rejected(&a);
            let sample = if ok && !rejected {
                let y = p.model.y();
                let alpha = Params::from(a.alpha);
                let fed = if anticipation {
                    y
                } else {
                    State::from(a.ystar)
                };
                let u = controller.control(&fed, &alpha);
                p.model.step(&State::from(x.x_tau), &alpha, &u);
                ControlSample {
                    header,
                    y: stage::array4(&y),
                    u: [u[0], u[1]],
                }
            } else {
                stage::held(p.prev, header)
            };
            p.prev = Some(sample);
            out.send(sample)?;
            let tick = x.header.tick;
            ckpt.save_if_due(tick, &[&out], &[&percepts, &adaptives], &p)?;
            done |= tick >= last;
        }
        out.flush()?;
        Ok(if done { Flow::Stop } else { Flow::Wait(None) })
    })?;
    if !done {
        return Ok(exit);
    }
    drop(percepts);
    drop(adaptives);
    ckpt.linger(&st.ipc, &mut [&mut out], Duration::from_secs(10))
}
