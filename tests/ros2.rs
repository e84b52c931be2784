//! Our topics on real ROS 2: rclpy over Fast DDS (PyPI's Jazzy wheels,
//! deploy/ros2-env.sh) against `anticipate ros2` (RustDDS). DDS finds its
//! peers by multicast and binds the host's addresses, so every DDS process
//! here runs inside a network namespace this test makes (loopback only);
//! the pipeline runs outside it, and iceoryx2's shared memory joins them.
//! Without root, `ip` or the ROS 2 venv each test says in one line what it
//! skipped.

use anticipate_tests::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

/// A network namespace of this test's own with loopback up, removed when
/// dropped.
struct Netns(String);

impl Netns {
    fn new() -> Option<Self> {
        static N: AtomicU32 = AtomicU32::new(0);
        if !rustix::process::geteuid().is_root() {
            skip("root", "DDS runs in a network namespace of the test's own");
            return None;
        }
        let name = format!(
            "antr{}x{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let ip = |args: &[&str]| {
            Command::new("ip")
                .args(args)
                .output()
                .is_ok_and(|o| o.status.success())
        };
        if !(ip(&["netns", "add", &name]) && ip(&["-n", &name, "link", "set", "lo", "up"])) {
            let _ = ip(&["netns", "del", &name]);
            skip("`ip netns`", "cannot make a network namespace");
            return None;
        }
        Some(Self(name))
    }

    /// `program args` inside the namespace.
    fn command(&self, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.0]).arg(program);
        c.env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
        c
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["netns", "del", &self.0]).output();
    }
}

/// The python of deploy/ros2-env.sh's venv (or `ANTICIPATE_ROS2_PYTHON`).
fn ros2_python() -> Option<PathBuf> {
    let p = std::env::var_os("ANTICIPATE_ROS2_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target/ros2-python/bin/python"));
    let ok = Command::new(&p)
        .args(["-c", "import rclpy, sensor_msgs.msg, geometry_msgs.msg"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        skip(
            "PyPI's ROS 2 Jazzy wheels (rclpy, sensor_msgs, geometry_msgs)",
            "deploy/ros2-env.sh makes them",
        );
        return None;
    }
    Some(p)
}

/// trace.csv as rows of numbers by column name.
fn trace(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines = text.lines();
    let head: Vec<String> = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(str::to_owned)
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    (head, rows)
}

/// A plain rclpy subscriber of our own receives the events, the measured
/// and anticipated states, the control, the learned parameters and the
/// frames of a lock-step camera run as stock messages; every value it got
/// equals trace.csv's at the tick of its stamp (lock-step stamps are the
/// run's own clock, docs/ros2.md).
#[test]
fn an_rclpy_subscriber_receives_a_lockstep_run_as_stock_messages_equal_to_its_trace() {
    let (Some(py), Some(net)) = (ros2_python(), Netns::new()) else {
        return;
    };
    let tmp = tempdir();
    let ns = namespace("ros2");
    let prefix = format!("/t{}", std::process::id());
    let heard_file = tmp.path().join("heard.json");
    let mut listen = net.command(&py);
    listen
        .arg(root().join("tests/support/ros2_listen.py"))
        .arg(&prefix)
        .arg(&heard_file);
    let listener = Proc::spawn("the rclpy listener", listen);
    let out = tmp.path().join("o");
    let scenario = root().join("deploy/scenarios/camera.toml");
    let run = launch(
        &ns,
        &out,
        &[
            "--lockstep",
            "--scenario",
            scenario.to_str().unwrap_or_default(),
            "--wait-for-tools",
            "1",
            "--no-plots",
        ],
    );
    let mut tool = net.command(&bin("anticipate"));
    tool.args([
        "ros2",
        "--namespace",
        &ns,
        "--prefix",
        &prefix,
        "--lossless",
    ])
    .args(["--wait-for-subscribers", "6", "--wait-s", "60"]);
    let tool = Proc::spawn("anticipate ros2", tool).wait();
    assert_success("anticipate ros2", &tool);
    assert_success("the pipeline", &run.wait());
    let heard = listener.wait();
    assert_success("the rclpy listener", &heard);
    let text = std::fs::read_to_string(&heard_file).unwrap_or_default();
    let got: BTreeMap<String, Vec<(u64, serde_json::Value)>> = serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("the listener's JSON: {e}\n{}", show(&heard)));

    let (head, rows) = trace(&out.join("trace.csv"));
    let col = |name: &str| {
        head.iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in trace.csv"))
    };
    let at = |stamp: u64| {
        assert_eq!(stamp % 10_000_000, 0, "stamp {stamp} is not on a tick");
        &rows[(stamp / 10_000_000) as usize]
    };
    let nums = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
            .unwrap_or_default()
    };
    let received = |topic: &str| {
        let m = got.get(topic).cloned().unwrap_or_default();
        assert!(
            !m.is_empty(),
            "nothing received on {prefix}/{topic}:\n{}",
            show(&tool)
        );
        m
    };
    // The anticipated state y and the control u (sensor_msgs/JointState).
    for (stamp, j) in received("anticipated") {
        let r = at(stamp);
        let y: Vec<f64> = ["y0", "y1", "y2", "y3", "u0", "u1"]
            .iter()
            .map(|c| r[col(c)])
            .collect();
        assert_eq!(j[0], serde_json::json!(["axis1", "axis2"]));
        assert_eq!(nums(&j[1]), [y[2], y[3]], "positions at {stamp}");
        assert_eq!(nums(&j[2]), [y[0], y[1]], "velocities at {stamp}");
        assert_eq!(nums(&j[3]), [y[4], y[5]], "u at {stamp}");
    }
    for (stamp, v) in received("control") {
        let r = at(stamp);
        assert_eq!(nums(&v), [r[col("u0")], r[col("u1")], 0.0], "u at {stamp}");
    }
    for (stamp, v) in received("adaptive/alpha") {
        let r = at(stamp);
        let want = [r[col("alpha0")], r[col("alpha1")], r[col("V")]];
        assert_eq!(nums(&v), want, "alpha, V at {stamp}");
    }
    // The tracker's measurement: within its tracking error of the truth.
    for (stamp, j) in received("measured") {
        let r = at(stamp);
        let p = nums(&j[1]);
        for (k, c) in ["x2", "x3"].iter().enumerate() {
            assert!((p[k] - r[col(c)]).abs() < 0.01, "measured {p:?} at {stamp}");
        }
    }
    // Every event, reliably, at the trace's event ticks.
    let events: Vec<u64> = received("events")
        .iter()
        .map(|(s, _)| s / 10_000_000)
        .collect();
    let want: Vec<u64> = rows
        .iter()
        .filter(|r| r[col("event")] == 1.0)
        .map(|r| r[col("tick")] as u64)
        .collect();
    assert_eq!(events, want, "events");
    assert_eq!(events.len(), 2);
    for (stamp, v) in received("events") {
        let r = at(stamp);
        assert_eq!(
            nums(&v)[..2],
            [r[col("b")], r[col("V")]],
            "event at {stamp}"
        );
    }
    // The frames: VGA mono8 as sensor_msgs/Image, not all alike.
    let frames = received("frame");
    let mut sums = std::collections::BTreeSet::new();
    for (_, f) in &frames {
        let a = f.as_array().cloned().unwrap_or_default();
        let head = serde_json::Value::from(a.iter().take(5).cloned().collect::<Vec<_>>());
        assert_eq!(head, serde_json::json!([640, 480, "mono8", 640, 307_200]));
        sums.insert(a.get(5).and_then(serde_json::Value::as_u64));
    }
    assert!(sums.len() > 1, "every frame the same");
    let said = String::from_utf8_lossy(&tool.stdout);
    assert!(
        said.contains("messages published (0 failed)"),
        "{}",
        show(&tool)
    );
}
