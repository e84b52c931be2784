//! A live camera and pan-tilt from ROS 2: a robot of the test's own
//! (tests/support/ros2_robot.py, rclpy over Fast DDS) renders a ball on the
//! report's planes, publishes the camera's images and moves its camera by
//! the control it hears; the pipeline runs on those images in real time,
//! with no simulator and no ground truth, and its events reach the robot
//! over ROS 2 (`anticipate ros2`). Everything runs inside a network
//! namespace of the test's own (DDS); without root, `ip` or the ROS 2 venv
//! the test says in one line what it skipped.

use super::ros2::{Netns, ros2_python, trace};
use anticipate_tests::*;

const CAMERA: &str = "/robot/camera/image_raw";
const PAN_TILT: &str = "/robot/pan_tilt/command";

/// The report's drive and detector (camera.toml's tracker, peak-ratio)
/// through a 320 x 240 mono8 camera, `seconds` long (its planes, the
/// robot's, change at 20 s and 40 s in the first test).
fn robot_scenario(dir: &std::path::Path, seconds: u32) -> std::path::PathBuf {
    let camera = camera_toml_sized(320, 240, 0.06, 0.18);
    let text = format!("[time]\nrate_hz = 100.0\nduration_s = {seconds}.0\n\n{camera}");
    scenario_file(dir, "robot.toml", &text)
}

/// `program` in `net` at nice -10: a robot's camera and control loop come
/// before the other tests' work on a shared host (the tests run three at a
/// time on 2 cores; a lock-step run beside is at nice 10, a browser or a
/// Python tracker at 0).
fn prioritised(net: &Netns, program: &std::path::Path) -> std::process::Command {
    let mut c = net.command(std::path::Path::new("nice"));
    c.args(["-n", "-10"]).arg(program);
    c
}

/// What a live run with the robot left: the robot's JSON, summary.json,
/// the run's folder, and everything said (for a failed assertion).
struct LiveRun {
    robot: serde_json::Value,
    summary: serde_json::Value,
    out: std::path::PathBuf,
    said: String,
}

/// The pipeline on `scenario` live from the robot (`robot_args` beside
/// the camera's), with `anticipate ros2` publishing its topics under
/// /robot/anticipate, all in `net`; each has succeeded.
fn live_run(
    tag: &str,
    net: &Netns,
    py: &std::path::Path,
    dir: &std::path::Path,
    scenario: &std::path::Path,
    robot_args: &[&str],
) -> LiveRun {
    let ns = namespace(tag);
    let out = dir.join("o");
    let mut run = prioritised(net, &bin("anticipate"));
    run.args(["launch", "--namespace", &ns, "--no-plots", "--scenario"])
        .arg(scenario)
        .args(["--camera", CAMERA, "--control", PAN_TILT, "--out"])
        .arg(&out);
    let run = Proc::spawn("the live pipeline", run);
    let mut tool = net.command(&bin("anticipate"));
    tool.args(["ros2", "--namespace", &ns, "--prefix", "/robot/anticipate"])
        .args(["--wait-s", "60"]);
    let tool = Proc::spawn("anticipate ros2", tool);
    let heard = dir.join("robot.json");
    let mut robot = prioritised(net, py);
    robot
        .arg(root().join("tests/support/ros2_robot.py"))
        .arg(&heard)
        .args(["--camera", CAMERA, "--control", PAN_TILT])
        .args(["--events", "/robot/anticipate/events", "--rate-hz", "100"])
        .args(["--width", "320", "--height", "240", "--mpp", "0.06"])
        .args(["--radius-m", "0.18"])
        .args(robot_args);
    let robot = Proc::spawn("the rclpy robot", robot).wait();
    let run = run.wait();
    let tool = tool.wait();
    assert_success("the rclpy robot", &robot);
    assert_ran("the live pipeline", &run, &out);
    assert_success("anticipate ros2", &tool);
    let r = read_json(&heard);
    let summary = read_json(&out.join("summary.json"));
    let said = format!(
        "{}\nrobot: {r}\nsummary: {summary}\n{}",
        show(&run),
        logs(&out)
    );
    assert_eq!(summary["ground_truth"], false, "{said}");
    assert_eq!(summary["mode"], "realtime", "{said}");
    LiveRun {
        robot: r,
        summary,
        out,
        said,
    }
}

/// camera-source's line of counts in the run's logs, and the number after
/// `after` in it.
fn source_count(out: &std::path::Path, after: &str) -> (String, u64) {
    let logs = logs(out);
    let line = logs
        .lines()
        .find(|l| l.contains("camera-source:") && l.contains("frames;"))
        .unwrap_or_default()
        .to_owned();
    let rest = line.split(after).nth(1).unwrap_or_default();
    let n: String = rest.chars().take_while(char::is_ascii_digit).collect();
    (line.clone(), n.parse().unwrap_or(u64::MAX))
}

/// The robot closes the loop through the pipeline: live, the pipeline
/// finds both changes of plane within tau + 10 ticks of the robot's own
/// change (by the images' stamps) and the robot hears each event over ROS 2
/// while it still runs; the run says it has no ground truth, and its
/// camera misses in summary.json are the source's, by cause.
#[test]
fn a_ros2_robot_closes_the_loop_live_and_hears_both_changes_within_tau_plus_10_ticks() {
    let (Some(py), Some(net)) = (ros2_python(), Netns::new()) else {
        return;
    };
    let tmp = tempdir();
    let scenario = robot_scenario(tmp.path(), 55);
    // Two seconds past the run: its last ticks have their frames.
    let robot_args = ["--segments", "15:20,30:20,15", "--duration-s", "57"];
    let LiveRun {
        robot: r,
        summary,
        out,
        said,
    } = live_run("live", &net, &py, tmp.path(), &scenario, &robot_args);
    let stamp = |v: &serde_json::Value| v.as_u64().unwrap_or_default();
    let changes: Vec<u64> = r["changes"]
        .as_array()
        .map(|c| c.iter().map(|c| stamp(&c[1])).collect())
        .unwrap_or_default();
    assert_eq!(changes.len(), 2, "{said}");
    let events = r["events"].as_array().cloned().unwrap_or_default();
    let tau = 65.0;
    // Which image an event's tick answered, bounded from above: its stamp
    // is its tick's image arrival on this host's clock, which comes after
    // that image went out, so the newest image out by then is that one or
    // a later one. (The arrival itself, taken for the image's stamp, also
    // counts the robot's own lateness: a loaded host once put a tau + 5
    // event beyond tau + 10 that way.)
    let sent: Vec<(u64, u64)> = r["sent"]
        .as_array()
        .map(|s| s.iter().map(|f| (stamp(&f[0]), stamp(&f[1]))).collect())
        .unwrap_or_default();
    let image = |e: &serde_json::Value| {
        let arrival = stamp(&e[0]);
        let out = sent.partition_point(|(_, at)| *at <= arrival);
        out.checked_sub(1).map_or(arrival, |i| sent[i].0)
    };
    for (i, change) in changes.iter().enumerate() {
        // The event after the change and within tau + 10 periods of it.
        let found = events.iter().find(|e| {
            let ticks = (image(e) as f64 - *change as f64) / 1e7;
            (0.0..=tau + 10.0 + 0.5).contains(&ticks)
        });
        let Some(e) = found else {
            panic!("no event within tau + 10 ticks of change {i} (stamp {change}): {said}");
        };
        // Heard as it happened: while the robot still ran.
        assert!(
            stamp(&e[1]) < stamp(&r["last_stamp_ns"]),
            "event of change {i} heard after the robot's last frame: {said}"
        );
    }
    // Other events (a false alarm after a stall of the host lost frames)
    // are said, not failed: detection under loss is docs/detection.md's.
    let others = events.len().saturating_sub(2);
    // The loop held the ball: the tracker found it in every frame that
    // came (the blank frames of missed ticks aside).
    let causes = &summary["deadline_miss_causes"];
    let field = |k: &str| causes[k].as_u64().unwrap_or(0);
    let blank = field("frame_late") + field("frame_refused");
    let not_found = summary["camera"]["ball_not_found"].as_u64();
    assert!(not_found <= Some(blank), "{said}");
    assert!(r["controls"].as_u64().unwrap_or_default() >= 5000, "{said}");
    // The trace has no truth, and a row for every tick but those the
    // collector could not assemble (counted).
    let (head, rows) = trace(&out.join("trace.csv"));
    let incomplete = summary["rows_incomplete"].as_u64().unwrap_or(u64::MAX);
    assert_eq!(rows.len() as u64 + incomplete, 5500, "{said}");
    let col = |n: &str| head.iter().position(|h| h == n).unwrap_or(usize::MAX);
    assert!(
        rows.iter()
            .all(|row| row[col("x2")].is_nan() && row[col("theta0")].is_nan())
    );
    let misses = summary["deadline_misses"].as_u64().unwrap_or(u64::MAX);
    // summary.json counts the misses whose (blank) frames reached the
    // collector through the tracker; camera-source counts every one. Under
    // load the tracker's two-frame reader can drop a blank frame of a burst:
    // then that tick's row is one of the incomplete ones.
    let (camera_said, late) = source_count(&out, "missed: ");
    let (_, refused) = source_count(&out, "late (none within 1.5 periods), ");
    let seen = field("frame_late") + field("frame_refused");
    assert!(
        seen <= late + refused && seen + incomplete >= late + refused,
        "{said}"
    );
    eprintln!(
        "ros2_live: {camera_said}; {misses} deadline misses; {others} other events; steps without their control: {}; the robot's frames published late: {} (worst {:.1} ms)",
        r["steps_without_the_last_frames_control"],
        r["frames_published_late"],
        r["worst_lateness_ms"].as_f64().unwrap_or(f64::NAN)
    );
}

/// A camera that loses frames and sends some the pipeline cannot read:
/// each such tick goes out blank, a miss counted by its cause (late: none
/// within 1.5 periods; refused: naming the encoding), and the run goes on
/// to its end with a row for every tick.
#[test]
fn a_live_camera_that_drops_frames_and_sends_bad_ones_misses_those_ticks_by_cause() {
    let (Some(py), Some(net)) = (ros2_python(), Netns::new()) else {
        return;
    };
    let tmp = tempdir();
    let scenario = robot_scenario(tmp.path(), 10);
    let robot_args = [
        "--segments",
        "15",
        "--duration-s",
        "12",
        "--drop",
        "100,250,251,252",
        "--yuv",
        "400,401",
    ];
    let run = live_run("livefault", &net, &py, tmp.path(), &scenario, &robot_args);
    let said = &run.said;
    let causes = &run.summary["deadline_miss_causes"];
    let field = |k: &str| causes[k].as_u64().unwrap_or(0);
    let (line, late) = source_count(&run.out, "missed: ");
    let (_, refused) = source_count(&run.out, "late (none within 1.5 periods), ");
    let seen = field("frame_late") + field("frame_refused");
    let incomplete = run.summary["rows_incomplete"].as_u64().unwrap_or(u64::MAX);
    assert!(
        seen <= late + refused && seen + incomplete >= late + refused,
        "{said}"
    );
    // The four dropped frames are late ticks; a refused frame that came
    // later than 1.5 periods (the VM stalled) is a late tick as well.
    assert!(late >= 4 && refused >= 1 && late + refused >= 6, "{said}");
    assert!(
        line.contains("first refusal: encoding \"yuv422\""),
        "{said}"
    );
    assert!(
        run.summary["deadline_misses"].as_u64() == Some(seen),
        "{said}"
    );
    let (_, rows) = trace(&run.out.join("trace.csv"));
    assert_eq!(rows.len() as u64 + incomplete, 1000, "{said}");
}

/// A live camera cannot run in lock-step: exit 2 saying why, nothing
/// written (no DDS is started).
#[test]
fn a_live_camera_in_lock_step_is_refused_saying_why() {
    let tmp = tempdir();
    let out = tmp.path().join("never");
    let camera = root().join("deploy/scenarios/camera.toml");
    let scen = camera.to_str().unwrap_or_default();
    for extra in [
        vec!["--lockstep", "--scenario", scen, "--camera", CAMERA],
        vec![
            "--lockstep",
            "--scenario",
            scen,
            "--camera",
            CAMERA,
            "--control",
            PAN_TILT,
        ],
    ] {
        let run = launch(&namespace("livels"), &out, &extra).wait();
        assert_eq!(code(&run.status), 2, "{}", show(&run));
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(
            err.contains("real time only") && err.contains(CAMERA),
            "{err}"
        );
        assert!(!out.exists());
    }
    // And without a [camera] it is refused as well.
    let run = launch(&namespace("livenc"), &out, &["--camera", CAMERA]).wait();
    assert_eq!(code(&run.status), 2, "{}", show(&run));
    assert!(
        String::from_utf8_lossy(&run.stderr).contains("needs a scenario with a [camera]"),
        "{}",
        show(&run)
    );
    assert!(!out.exists());
}
