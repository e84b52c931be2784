//! `delayed-perception`: a thin shell over `model::DelayedPerception`. The
//! u_tau it publishes is the control the world reports having applied
//! (carried in each drive sample), the efference copy of a real robot.

use anticipation::ipc::{Exit, Flow, wait_loop};
use anticipation::model::DelayedPerception;
use anticipation::model::{Percept, State};
use anticipation::samples::{DriveState, FLAG_INPUT_REJECTED, Header, PerceptSample, all_finite};
use anticipation::stage::STARTUP;
use anticipation::stage::{self, Stage, StageArgs, StageError};
use std::time::Duration;

/// Runs the delay line until its last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "delayed-perception")?;
    let s = &st.scenario;
    let drive = st
        .ipc
        .subscribe::<DriveState>("delayed-perception", true, true)?;
    drive.await_publisher(STARTUP)?;
    let mut out = st.publish::<PerceptSample>()?;
    let mut line = DelayedPerception::new(
        s.perception.delay_ticks,
        s.perception.noise_std,
        s.perception.seed,
    );
    let realtime = st.realtime();
    let last = st.last_tick;
    let mut next = 0u64;
    let mut last_good: Option<Percept> = None;
    // Never let a non-finite number into the delay line: a rejected drive
    // sample is replaced by the last good one, and every percept made of it
    // is flagged, so that the next stages hold instead of learning from it.
    let mut held_x = State::zeros();
    let mut held_u = [0.0; 2];
    let mut rejected_ticks = anticipation::model::ring::TickRing::new(
        usize::try_from(2 * (s.perception.delay_ticks + 2)).unwrap_or(usize::MAX),
    );
    let mut rejections = 0u64;
    let mut done = false;

    let exit = wait_loop::<StageError>(&[&drive], |_| {
        let mut newest: Option<Header> = None;
        drive.drain::<StageError>(|x| {
            let h = x.header;
            let ok = all_finite(&x.x) && all_finite(&x.u_applied);
            if ok {
                held_x = State::from(x.x);
                held_u = x.u_applied;
            } else {
                rejections += 1;
                eprintln!(
                    "delayed-perception: rejected drive sample of tick {} (non-finite number)",
                    h.tick
                );
            }
            rejected_ticks.insert(h.tick, !ok);
            line.record_state(h.tick, held_x);
            if h.tick > 0 {
                line.record_control(h.tick - 1, stage::control(held_u));
            }
            newest = Some(Header {
                received_ns: anticipation::clock::now_ns(),
                ..h
            });
            Ok(())
        })?;
        let Some(h) = newest else {
            return Ok(Flow::Wait(None));
        };
        // Real time publishes tick k when x(k) arrives; lock-step as far
        // ahead as the delay allows (x_tau(k) needs only x(k - d)).
        let limit = if realtime { h.tick.min(last) } else { last };
        while next <= limit {
            let p = match line.percept(next) {
                Some(p) => {
                    last_good = Some(p);
                    (p, 0)
                }
                // Lock-step waits for the missing input; real time repeats
                // the last good percept and says so.
                None if !realtime => break,
                None => (
                    last_good.unwrap_or(Percept {
                        x_tau: State::zeros(),
                        u_tau: State::zeros(),
                    }),
                    FLAG_INPUT_REJECTED,
                ),
            };
            let (xs, us) = line.sources(next);
            let bad = |t: Option<u64>| t.and_then(|t| rejected_ticks.get(t)).unwrap_or(false);
            let flags = if bad(Some(xs)) || bad(us.map(|u| u + 1)) {
                FLAG_INPUT_REJECTED
            } else {
                p.1
            };
            let header = Header {
                tick: next,
                origin_ns: h.origin_ns,
                received_ns: h.received_ns,
                flags,
                ..Header::default()
            };
            out.send(PerceptSample {
                header,
                x_tau: stage::array4(&p.0.x_tau),
                u_tau: [p.0.u_tau[0], p.0.u_tau[1]],
            })?;
            next += 1;
        }
        out.flush()?;
        if next > last {
            done = true;
            return Ok(Flow::Stop);
        }
        Ok(Flow::Wait(None))
    })?;
    if rejections > 0 {
        eprintln!("delayed-perception: {rejections} drive samples rejected in all");
    }
    if !done {
        return Ok(exit);
    }
    drop(drive);
    Ok(stage::linger(&[&out], Duration::from_secs(10)))
}
