//! `world-simulator`: a thin shell over `model::World`. It owns the scenario
//! clock: in real time tick k is published at t0 + k / rate_hz (absolute, no
//! drift) and the freshest u it has is applied at each deadline; in lock-step
//! x(k + 1) follows as soon as u(k) arrives.

use anticipate_ipc::clock;
use anticipate_ipc::ipc::{Exit, Flow, Inbox, Outbox, wait_loop};
use anticipate_ipc::samples::{
    ControlSample, DriveState, FLAG_DEADLINE_MISSED, GroundTruth, Header, all_finite,
};
use anticipate_ipc::stage::{self, Checkpoints, Stage, StageArgs, StageError};
use anticipate_model::{Control, World};
use std::collections::VecDeque;
use std::time::Duration;

/// Name of the bare event the launcher fires once every service is connected.
pub const START_EVENT: &str = "start";

/// A control received: (tick, u, when it arrived in ns).
type Received = (u64, Control, u64);

/// Everything the world carries from tick to tick (what a checkpoint saves).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Progress {
    world: World,
    /// When tick 0 was published (CLOCK_MONOTONIC ns, the same in every process).
    t0: u64,
    /// Real time: the freshest control received.
    freshest: Option<Received>,
    /// Lock-step: controls received ahead of use (u(k) for k >= world tick).
    queue: VecDeque<Received>,
    /// The control applied last.
    applied: [f64; 2],
    /// When that control arrived.
    received_ns: u64,
    /// Deadlines missed so far.
    misses: u64,
}

/// The world's two outputs.
struct Outputs {
    drive: Outbox<DriveState>,
    truth: Outbox<GroundTruth>,
}

impl Outputs {
    /// Publishes x(k) and the ground truth of the world's current tick.
    fn publish(&mut self, p: &Progress, flags: u32) -> Result<(), StageError> {
        let world = &p.world;
        let header = Header {
            tick: world.tick(),
            origin_ns: clock::now_ns(),
            received_ns: p.received_ns,
            flags,
            ..Header::default()
        };
        self.drive.send(DriveState {
            header,
            x: stage::array4(&world.x()),
            u_applied: p.applied,
        })?;
        self.truth.send(GroundTruth {
            header,
            theta: [world.theta()[0], world.theta()[1]],
            ball: stage::array4(&world.ball()),
            camera: stage::array4(&world.camera()),
            segment: u32::try_from(world.segment()).unwrap_or(u32::MAX),
            reserved: 0,
        })?;
        self.drive.flush()?;
        self.truth.flush()?;
        Ok(())
    }

    /// Saves `p` if a checkpoint is due.
    fn checkpoint(
        &self,
        ckpt: &Checkpoints,
        controls: &Inbox<ControlSample>,
        p: &Progress,
    ) -> Result<(), StageError> {
        ckpt.save_if_due(p.world.tick(), &[&self.drive, &self.truth], &[controls], p)
    }
}

/// Runs the world until its last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "world-simulator")?;
    let s = &st.scenario;
    let ckpt = Checkpoints::new(args, &st, "world-simulator")?;
    let controls = st
        .ipc
        .subscribe::<ControlSample>("world-simulator", true, true)?;
    let start = st.ipc.signal_listener(START_EVENT)?;
    let mut out = Outputs {
        drive: st.publish::<DriveState>()?,
        truth: st.publish::<GroundTruth>()?,
    };
    let period_ns = (1e9 / s.time.rate_hz).round() as u64;
    let realtime = st.realtime();
    let last = st.last_tick;

    let mut p = Progress {
        world: World::new(s.dt(), s.segments()),
        t0: 0,
        freshest: None,
        queue: VecDeque::new(),
        applied: [0.0; 2],
        received_ns: 0,
        misses: 0,
    };
    let resumed = ckpt.resume(&mut [&mut out.drive, &mut out.truth], &[&controls])?;
    // A restart goes on at once (the start event fired long ago), from the
    // beginning if it crashed before its first checkpoint.
    let mut started = resumed.is_some();
    let mut fresh_restart = args.resume && resumed.is_none();
    if let Some(saved) = resumed {
        p = saved;
    }
    ckpt.await_resume(&st.ipc)?;
    let mut done = false;

    let wake = ckpt.wake_set(&[&controls, &start]);
    let exit = wait_loop::<StageError>(&wake, |_wake| {
        ckpt.serve(&st.ipc, &[&controls], &mut [&mut out.drive, &mut out.truth])?;
        if !started {
            if !start.fired() && !std::mem::take(&mut fresh_restart) {
                return Ok(Flow::Wait(None));
            }
            started = true;
            p.t0 = clock::now_ns();
            p.received_ns = p.t0;
            out.publish(&p, 0)?;
            out.checkpoint(&ckpt, &controls, &p)?;
            if last == 0 {
                done = true;
                return Ok(Flow::Stop);
            }
        }
        let now = clock::now_ns();
        controls.drain::<StageError>(|c| {
            // A control with a non-finite number is never applied.
            if all_finite(&c.u) {
                let entry = (c.header.tick, stage::control(c.u), now);
                if realtime {
                    if p.freshest.is_none_or(|f| f.0 <= entry.0) {
                        p.freshest = Some(entry);
                    }
                } else {
                    p.queue.push_back(entry);
                }
            }
            Ok(())
        })?;
        if realtime {
            let k = p.world.tick();
            let deadline = p.t0 + (k + 1) * period_ns;
            let have_own = p.freshest.is_some_and(|f| f.0 == k);
            if have_own && now < deadline {
                // u(k) is here early: step exactly on the tick.
                clock::sleep_until_ns(deadline);
            } else if clock::now_ns() < deadline {
                return Ok(Flow::Wait(Some(Duration::from_nanos(
                    deadline - clock::now_ns(),
                ))));
            }
            // The tick's deadline: apply the freshest u (hold the last one if
            // none; after a restart this catches up, one missed tick at a time).
            let (u, flags) = match p.freshest {
                Some((t, u, at)) => {
                    p.received_ns = at;
                    (u, if t == k { 0 } else { FLAG_DEADLINE_MISSED })
                }
                None => (Control::zeros(), FLAG_DEADLINE_MISSED),
            };
            if flags != 0 {
                p.misses += 1;
            }
            p.applied = [u[0], u[1]];
            p.world.step(&u);
            out.publish(&p, flags)?;
            out.checkpoint(&ckpt, &controls, &p)?;
        } else {
            while let Some(&(t, u, at)) = p.queue.front() {
                if t < p.world.tick() {
                    p.queue.pop_front();
                    continue;
                }
                if t > p.world.tick() || p.world.tick() >= last {
                    break;
                }
                p.queue.pop_front();
                p.applied = [u[0], u[1]];
                p.received_ns = at;
                p.world.step(&u);
                out.publish(&p, 0)?;
                out.checkpoint(&ckpt, &controls, &p)?;
            }
        }
        if p.world.tick() >= last {
            done = true;
            return Ok(Flow::Stop);
        }
        if realtime {
            let deadline = p.t0 + (p.world.tick() + 1) * period_ns;
            Ok(Flow::Wait(Some(Duration::from_nanos(
                deadline.saturating_sub(clock::now_ns()),
            ))))
        } else {
            Ok(Flow::Wait(None))
        }
    })?;
    if realtime {
        eprintln!("world-simulator: {} deadline misses", p.misses);
    }
    if !done {
        return Ok(exit);
    }
    drop(controls);
    ckpt.linger(
        &st.ipc,
        &mut [&mut out.drive, &mut out.truth],
        Duration::from_secs(10),
    )
}
