//! `world-simulator`: a thin shell over `model::World`. It owns the scenario
//! clock: in real time tick k is published at t0 + k / rate_hz (absolute, no
//! drift) and the freshest u it has is applied at each deadline; in lock-step
//! x(k + 1) follows as soon as u(k) arrives.

use anticipation::clock;
use anticipation::ipc::{Exit, Flow, wait_loop};
use anticipation::model::{Control, World};
use anticipation::samples::{
    ControlSample, DriveState, FLAG_DEADLINE_MISSED, GroundTruth, Header, all_finite,
};
use anticipation::stage::{self, Stage, StageArgs, StageError};
use std::time::Duration;

/// Name of the bare event the launcher fires once every service is connected.
pub const START_EVENT: &str = "start";

/// Runs the world until its last tick is published and read.
pub fn run(args: &StageArgs) -> Result<Exit, StageError> {
    let st = Stage::open(args, "world-simulator")?;
    let s = &st.scenario;
    let controls = st
        .ipc
        .subscribe::<ControlSample>("world-simulator", true, true)?;
    let start = st.ipc.signal_listener(START_EVENT)?;
    let mut drive = st.publish::<DriveState>()?;
    let mut truth = st.publish::<GroundTruth>()?;
    let mut world = World::new(s.dt(), s.segments());
    let period_ns = (1e9 / s.time.rate_hz).round() as u64;
    let realtime = st.realtime();
    let last = st.last_tick;

    let mut started = false;
    let mut t0 = 0u64;
    // The freshest control received: (tick, u, when it arrived).
    let mut freshest: Option<(u64, Control, u64)> = None;
    // Controls received ahead of use, in lock-step (u(k) for k >= world tick).
    let mut queue: std::collections::VecDeque<(u64, Control, u64)> =
        std::collections::VecDeque::new();
    let mut applied = [0.0f64; 2];
    let mut received_ns = 0u64;
    let mut misses = 0u64;
    let mut done = false;

    let mut publish = |world: &World,
                       applied: [f64; 2],
                       received_ns: u64,
                       flags: u32|
     -> Result<(), StageError> {
        let k = world.tick();
        let header = Header {
            tick: k,
            origin_ns: clock::now_ns(),
            received_ns,
            flags,
            ..Header::default()
        };
        drive.send(DriveState {
            header,
            x: stage::array4(&world.x()),
            u_applied: applied,
        })?;
        truth.send(GroundTruth {
            header,
            theta: [world.theta()[0], world.theta()[1]],
            ball: stage::array4(&world.ball()),
            camera: stage::array4(&world.camera()),
            segment: u32::try_from(world.segment()).unwrap_or(u32::MAX),
            reserved: 0,
        })?;
        drive.flush()?;
        truth.flush()?;
        Ok(())
    };

    let exit = wait_loop::<StageError>(&[&controls, &start], |_wake| {
        if !started {
            if !start.fired() {
                return Ok(Flow::Wait(None));
            }
            started = true;
            t0 = clock::now_ns();
            publish(&world, applied, t0, 0)?;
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
                    if freshest.is_none_or(|f| f.0 <= entry.0) {
                        freshest = Some(entry);
                    }
                } else {
                    queue.push_back(entry);
                }
            }
            Ok(())
        })?;
        if realtime {
            let k = world.tick();
            let deadline = t0 + (k + 1) * period_ns;
            let have_own = freshest.is_some_and(|f| f.0 == k);
            if have_own && now < deadline {
                // u(k) is here early: step exactly on the tick.
                clock::sleep_until_ns(deadline);
            } else if clock::now_ns() < deadline {
                return Ok(Flow::Wait(Some(Duration::from_nanos(
                    deadline - clock::now_ns(),
                ))));
            }
            // The tick's deadline: apply the freshest u (hold the last one if none).
            let (u, flags) = match freshest {
                Some((t, u, at)) => {
                    received_ns = at;
                    (u, if t == k { 0 } else { FLAG_DEADLINE_MISSED })
                }
                None => (Control::zeros(), FLAG_DEADLINE_MISSED),
            };
            if flags != 0 {
                misses += 1;
            }
            applied = [u[0], u[1]];
            world.step(&u);
            publish(&world, applied, received_ns, flags)?;
        } else {
            while let Some(&(t, u, at)) = queue.front() {
                if t < world.tick() {
                    queue.pop_front();
                    continue;
                }
                if t > world.tick() || world.tick() >= last {
                    break;
                }
                queue.pop_front();
                applied = [u[0], u[1]];
                world.step(&u);
                publish(&world, applied, at, 0)?;
            }
        }
        if world.tick() >= last {
            done = true;
            return Ok(Flow::Stop);
        }
        if realtime {
            let deadline = t0 + (world.tick() + 1) * period_ns;
            Ok(Flow::Wait(Some(Duration::from_nanos(
                deadline.saturating_sub(clock::now_ns()),
            ))))
        } else {
            Ok(Flow::Wait(None))
        }
    })?;
    if realtime {
        eprintln!("world-simulator: {misses} deadline misses");
    }
    if !done {
        return Ok(exit);
    }
    drop(controls);
    Ok(stage::linger(&[&drive, &truth], Duration::from_secs(10)))
}
