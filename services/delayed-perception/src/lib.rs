//! `delayed-perception`: a thin shell over `model::DelayedPerception`. The
//! u_tau it publishes is the control the world reports having applied
//! (carried in each drive sample), the efference copy of a real robot.

use anticipate_ipc::ipc::{Exit, Flow, wait_loop};
use anticipate_ipc::samples::{DriveState, FLAG_INPUT_REJECTED, Header, PerceptSample, all_finite};
use anticipate_ipc::stage::STARTUP;
use anticipate_ipc::stage::{self, Checkpoints, Stage, StageArgs, StageError};
use anticipate_model::ring::TickRing;
use anticipate_model::{DelayedPerception, Percept, State};
use std::time::Duration;

/// Everything the delay line carries from tick to tick (what a checkpoint saves).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Progress {
    line: DelayedPerception,
    /// The next tick to publish.
    next: u64,
    /// Real time: the last percept made of good inputs.
    last_good: Option<Percept>,
    /// The last finite drive state and control (stand-ins for a rejected one).
    held_x: State,
    held_u: [f64; 2],
    /// Which recent drive samples were rejected.
    rejected_ticks: TickRing<bool>,
    rejections: u64,
}

/// Runs the delay line until its last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "delayed-perception")?;
    let s = &st.scenario;
    let ckpt = Checkpoints::new(args, &st, "delayed-perception")?;
    let drive = st
        .ipc
        .subscribe::<DriveState>("delayed-perception", true, true)?;
    drive.await_publisher(STARTUP)?;
    let mut out = st.publish::<PerceptSample>()?;
    let mut p = Progress {
        line: DelayedPerception::new(
            s.perception.delay_ticks,
            s.perception.noise_std,
            s.perception.seed,
        ),
        next: 0,
        last_good: None,
        // Never let a non-finite number into the delay line: a rejected drive
        // sample is replaced by the last good one, and every percept made of
        // it is flagged, so that the next stages hold instead of learning from it.
        held_x: State::zeros(),
        held_u: [0.0; 2],
        rejected_ticks: TickRing::new(
            usize::try_from(2 * (s.perception.delay_ticks + 2)).unwrap_or(usize::MAX),
        ),
        rejections: 0,
    };
    if let Some(saved) = ckpt.resume(&mut [&mut out], &[&drive])? {
        p = saved;
    }
    ckpt.await_resume(&st.ipc)?;
    let realtime = st.realtime();
    let last = st.last_tick;
    let mut done = false;

    let wake = ckpt.wake_set(&[&drive]);
    let exit = wait_loop::<StageError>(&wake, |_| {
        ckpt.serve(&st.ipc, &[&drive], &mut [&mut out])?;
        let mut newest: Option<Header> = None;
        drive.drain::<StageError>(|x| {
            let h = x.header;
            let ok = all_finite(&x.x) && all_finite(&x.u_applied);
            if ok {
                p.held_x = State::from(x.x);
                p.held_u = x.u_applied;
            } else {
                p.rejections += 1;
                eprintln!(
                    "delayed-perception: rejected drive sample of tick {} (non-finite number)",
                    h.tick
                );
            }
            p.rejected_ticks.insert(h.tick, !ok);
            p.line.record_state(h.tick, p.held_x);
            if h.tick > 0 {
                p.line.record_control(h.tick - 1, stage::control(p.held_u));
            }
            newest = Some(Header {
                received_ns: anticipate_ipc::clock::now_ns(),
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
        while p.next <= limit {
            let next = p.next;
            let percept = match p.line.percept(next) {
                Some(q) => {
                    p.last_good = Some(q);
                    (q, 0)
                }
                // Lock-step waits for the missing input; real time repeats
                // the last good percept and says so.
                None if !realtime => break,
                None => (
                    p.last_good.unwrap_or(Percept {
                        x_tau: State::zeros(),
                        u_tau: State::zeros(),
                    }),
                    FLAG_INPUT_REJECTED,
                ),
            };
            let (xs, us) = p.line.sources(next);
            let bad = |t: Option<u64>| t.and_then(|t| p.rejected_ticks.get(t)).unwrap_or(false);
            let flags = if bad(Some(xs)) || bad(us.map(|u| u + 1)) {
                FLAG_INPUT_REJECTED
            } else {
                percept.1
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
                x_tau: stage::array4(&percept.0.x_tau),
                u_tau: [percept.0.u_tau[0], percept.0.u_tau[1]],
            })?;
            p.next += 1;
        }
        out.flush()?;
        // A consistent cut: every drive sample read is in the line, every
        // percept it allows is published.
        ckpt.save_if_due(h.tick, &[&out], &[&drive], &p)?;
        if p.next > last {
            done = true;
            return Ok(Flow::Stop);
        }
        Ok(Flow::Wait(None))
    })?;
    if p.rejections > 0 {
        eprintln!(
            "delayed-perception: {} drive samples rejected in all",
            p.rejections
        );
    }
    if !done {
        return Ok(exit);
    }
    drop(drive);
    ckpt.linger(&st.ipc, &mut [&mut out], Duration::from_secs(10))
}
