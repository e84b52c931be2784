//! `anticipating-response`: a thin shell over `model::AnticipatingResponse`
//! and `model::PdController`. Tick k needs the percept and the adaptive
//! sample of tick k; it publishes y(k) and u(k).

use anticipation::ipc::{Exit, Flow, wait_loop};
use anticipation::model::{AnticipatingResponse, Params, PdController, Ramp, State};
use anticipation::samples::{AdaptiveSample, ControlSample, Header, PerceptSample, all_finite};
use anticipation::stage::STARTUP;
use anticipation::stage::{self, Stage, StageArgs, StageError};
use std::collections::VecDeque;
use std::time::Duration;

/// Runs the anticipating response and the controller until the last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "anticipating-response")?;
    let s = &st.scenario;
    let percepts = st
        .ipc
        .subscribe::<PerceptSample>("anticipating-response", true, true)?;
    let adaptives = st
        .ipc
        .subscribe::<AdaptiveSample>("anticipating-response", true, true)?;
    percepts.await_publisher(STARTUP)?;
    adaptives.await_publisher(STARTUP)?;
    let mut out = st.publish::<ControlSample>()?;
    let mut model = AnticipatingResponse::new(
        Ramp,
        s.dt(),
        s.response.coupling_k,
        s.perception.delay_ticks,
    );
    let controller = PdController {
        kp: s.controller.kp,
        kd: s.controller.kd,
    };
    let anticipation = s.controller.anticipation;
    let last = st.last_tick;
    let cap = anticipation::ipc::buffer_for_delay(s.perception.delay_ticks);
    let mut pq: VecDeque<PerceptSample> = VecDeque::with_capacity(cap);
    let mut aq: VecDeque<AdaptiveSample> = VecDeque::with_capacity(cap);
    let mut prev: Option<ControlSample> = None;
    let mut done = false;

    let exit = wait_loop::<StageError>(&[&percepts, &adaptives], |_| {
        percepts.drain::<StageError>(|p| {
            pq.push_back(p);
            Ok(())
        })?;
        adaptives.drain::<StageError>(|a| {
            aq.push_back(a);
            Ok(())
        })?;
        // Join the two streams on the tick; a tick one of them lost (real
        // time only) is skipped.
        while let (Some(p), Some(a)) = (pq.front().copied(), aq.front().copied()) {
            if p.header.tick < a.header.tick {
                pq.pop_front();
                continue;
            }
            if a.header.tick < p.header.tick {
                aq.pop_front();
                continue;
            }
            pq.pop_front();
            aq.pop_front();
            let received_ns = anticipation::clock::now_ns();
            let header = Header {
                received_ns,
                flags: 0,
                ..p.header
            };
            let ok = all_finite(&p.x_tau) && all_finite(&a.alpha) && all_finite(&a.ystar);
            let rejected = stage::rejected(&p) || stage::rejected(&a);
            let sample = if ok && !rejected {
                let y = model.y();
                let alpha = Params::from(a.alpha);
                let fed = if anticipation {
                    y
                } else {
                    State::from(a.ystar)
                };
                let u = controller.control(&fed, &alpha);
                model.step(&State::from(p.x_tau), &alpha, &u);
                ControlSample {
                    header,
                    y: stage::array4(&y),
                    u: [u[0], u[1]],
                }
            } else {
                stage::held(prev, header)
            };
            prev = Some(sample);
            out.send(sample)?;
            done |= p.header.tick >= last;
        }
        out.flush()?;
        Ok(if done { Flow::Stop } else { Flow::Wait(None) })
    })?;
    if !done {
        return Ok(exit);
    }
    drop(percepts);
    drop(adaptives);
    Ok(stage::linger(&[&out], Duration::from_secs(10)))
}
