//! Losing the ball (docs/camera.md, "Losing the ball"): a camera that loses
//! the ball holds, searches and finds it again instead of running away;
//! nothing is learnt or detected while it is lost, and the camera's limits
//! hold throughout.

use anticipate_model::output::{TraceRow, read_trace};
use anticipate_tests::*;

fn lost_ball_toml() -> std::path::PathBuf {
    root().join("deploy/scenarios/lost-ball.toml")
}

fn trace(dir: &std::path::Path) -> Vec<TraceRow> {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap_or_default();
    read_trace(&text).unwrap_or_else(|e| panic!("{e}"))
}

/// Contract (issue #40, item 1): deploy/scenarios/lost-ball.toml's frame is
/// small enough that the start's learning transient and the transients
/// after both changes of plane take the ball out of it. In lock-step (the
/// pipeline's processes, the same trace as `simulate` to the byte) the loop
/// stays bounded, finds the ball again every time it lost it, and finds
/// both changes within tau + 10 ticks; for every tick whose x_tau comes from
/// a frame the ball was out of, alpha and V are held and the detector says
/// nothing; the controller never exceeds the camera's limits (6 m/s^2,
/// 400 m/s, by the commands in the trace); summary.json counts the losses.
#[test]
fn a_lost_ball_is_found_again_in_lock_step_with_learning_paused_and_the_changes_found() {
    let tmp = tempdir();
    let sim = tmp.path().join("sim");
    simulate_into(&sim, Some(&lost_ball_toml()));
    let out = tmp.path().join("ls");
    let o = launch(
        &namespace("lost-ls"),
        &out,
        &[
            "--lockstep",
            "--no-plots",
            "--scenario",
            lost_ball_toml().to_str().unwrap_or_default(),
        ],
    )
    .wait();
    assert_ran("lock-step with a lost ball", &o, &out);
    let text = show(&o);
    assert!(
        std::fs::read(out.join("trace.csv")).ok() == std::fs::read(sim.join("trace.csv")).ok(),
        "lock-step's trace differs from simulate's"
    );
    let (a, b) = (
        read_json(&sim.join("summary.json")),
        read_json(&out.join("summary.json")),
    );
    assert_eq!(a["camera"], b["camera"]);
    let losses = b["camera"]["losses"].as_u64().unwrap_or(0);
    assert!(
        losses >= 3,
        "the ball was lost {losses} times: {}",
        b["camera"]
    );
    assert_eq!(b["camera"]["reacquisitions"], losses, "{}", b["camera"]);
    assert!(
        text.contains(&format!("lost {losses} times, found again {losses}")),
        "{text}"
    );
    let rows = trace(&out);
    assert_eq!(rows.len(), 10_000);
    // Bounded: never more than a frame's width from the centre (the
    // behaviour before ran to 10^5 m and beyond).
    let worst = rows
        .iter()
        .map(|r| r.x[2].abs().max(r.x[3].abs()))
        .fold(0.0, f64::max);
    assert!(worst < 9.6, "the ball got {worst} m from the image centre");
    // Both changes (33 s, 66 s) found within tau + 10 ticks, nothing else.
    let events: Vec<u64> = rows.iter().filter(|r| r.event).map(|r| r.tick).collect();
    assert_eq!(events.len(), 2, "events at {events:?}");
    for (e, change) in events.iter().zip([3300u64, 6600]) {
        assert!((change..=change + 65 + 10).contains(e), "{events:?}");
    }
    // While the ball is out of the frame (its centre outside 4.8 m x 3.6 m:
    // the tracker cannot find it), the percept d = 65 ticks later is not
    // measured: alpha and V held, b 0, no event.
    let d = 65usize;
    let out_of_frame = |r: &TraceRow| r.x[2].abs() > 4.8 || r.x[3].abs() > 3.6;
    let mut paused = 0;
    for k in (d + 1)..rows.len() {
        if out_of_frame(&rows[k - d]) {
            let (now, before) = (&rows[k], &rows[k - 1]);
            assert_eq!(now.alpha, before.alpha, "tick {k}: alpha learnt while lost");
            assert_eq!(now.v, before.v, "tick {k}: V moved while lost");
            assert!(now.b == 0.0 && !now.event, "tick {k}: detected while lost");
            paused += 1;
        }
    }
    assert!(
        paused > 300,
        "only {paused} ticks with the ball out of the frame"
    );
    // The camera's limits, from the commands (the camera starts at rest;
    // cddot = -u, by forward Euler as the world integrates it).
    let (mut vel, dt) = ([0.0f64; 2], 0.01);
    for r in &rows {
        for i in 0..2 {
            assert!(r.u[i].abs() <= 6.0, "tick {}: u = {:?}", r.tick, r.u);
            vel[i] += -r.u[i] * dt;
            assert!(vel[i].abs() <= 400.0, "tick {}: camera at {vel:?}", r.tick);
        }
    }
    let binding = rows.iter().filter(|r| r.u[0].abs() == 6.0).count();
    assert!(binding > 0, "the acceleration limit never bound");
}
