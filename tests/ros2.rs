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
pub(crate) struct Netns(String);

impl Netns {
    pub(crate) fn new() -> Option<Self> {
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
    pub(crate) fn command(&self, program: &Path) -> Command {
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
pub(crate) fn ros2_python() -> Option<PathBuf> {
    let p = std::env::var_os("ANTICIPATE_ROS2_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target/ros2-python/bin/python"));
    let check = "import rclpy, sensor_msgs.msg, geometry_msgs.msg, mcap_ros2.writer, foxglove_schemas_protobuf";
    let ok = Command::new(&p)
        .args(["-c", check])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        skip(
            "PyPI's ROS 2 Jazzy wheels (rclpy, sensor_msgs, geometry_msgs) and mcap-ros2-support",
            "deploy/ros2-env.sh makes them",
        );
        return None;
    }
    Some(p)
}

/// trace.csv as rows of numbers by column name.
pub(crate) fn trace(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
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

/// The report's experiment through a 160 x 120 camera (a tenth of the VGA
/// recording's bytes; the same planes, the tracker as in camera.toml).
fn small_camera(dir: &Path) -> PathBuf {
    scenario_file(dir, "small.toml", &camera_toml_sized(160, 120, 0.12, 0.36))
}

/// The camera's topic in the bags tests/support/ros2_bag.py writes.
const CAMERA: &str = "/camera/image_raw";

/// `launch --lockstep --bag BAG --camera CAMERA` with `extra`, into `out`.
fn run_bag(
    ns: &str,
    scenario: &Path,
    bag: &Path,
    out: &Path,
    camera: &str,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "--lockstep",
        "--no-plots",
        "--scenario",
        scenario.to_str().unwrap_or_default(),
        "--bag",
        bag.to_str().unwrap_or_default(),
        "--camera",
        camera,
    ];
    args.extend_from_slice(extra);
    launch(ns, out, &args).wait()
}

/// trace.csv without the columns only a simulated world has (x, theta,
/// segment), one string a row.
fn without_truth(trace: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(trace).unwrap_or_default();
    text.lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let keep: Vec<&str> = f
                .iter()
                .enumerate()
                .filter(|(i, _)| !(2..6).contains(i) && !(25..28).contains(i))
                .map(|(_, v)| *v)
                .collect();
            keep.join(",")
        })
        .collect()
}

/// A rosbag2 MCAP written by PyPI's mcap-ros2-support from a camera run of
/// the report's experiment (its frames and its control, zstd chunks, and
/// lz4) runs open loop twice to the same trace, finds the events the run
/// found, and every column but the ground truth's is the run's own; each
/// broken bag exits 2 naming its topic and the message, with nothing
/// written.
#[test]
fn a_rosbag2_of_a_camera_run_runs_again_to_its_events_and_a_broken_one_is_refused() {
    let Some(py) = ros2_python() else {
        return;
    };
    let tmp = tempdir();
    let ns = namespace("bag");
    let scenario = small_camera(tmp.path());
    let orig = tmp.path().join("orig");
    let rec = tmp.path().join("run.mcap");
    let scen = ["--scenario", scenario.to_str().unwrap_or_default()];
    lossless_recording(&ns, &orig, &scen, &rec);
    let bag = |name: &str, extra: &[&str]| {
        let file = tmp.path().join(name);
        let mut c = Command::new(&py);
        c.arg(root().join("tests/support/ros2_bag.py"))
            .args([rec.as_os_str(), ns.as_ref(), file.as_os_str()])
            .args(extra);
        assert_success(
            "tests/support/ros2_bag.py",
            &Proc::spawn("ros2_bag.py", c).wait(),
        );
        file
    };
    let zstd = bag("zstd.mcap", &[]);
    let lz4 = bag("lz4.mcap", &["--compression", "lz4"]);
    let control = ["--control", "/pan_tilt/cmd"];
    let mut traces = Vec::new();
    for (i, file) in [&zstd, &zstd, &lz4].into_iter().enumerate() {
        let out = tmp.path().join(format!("bag{i}"));
        let run = run_bag(&ns, &scenario, file, &out, CAMERA, &control);
        assert_success("the bag's run", &run);
        assert!(
            String::from_utf8_lossy(&run.stderr).contains("(no ground truth)"),
            "{}",
            show(&run)
        );
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap_or_default())
                .unwrap_or_default();
        assert_eq!(summary["ground_truth"], false);
        assert!(summary.get("theta_final").is_none(), "{summary}");
        traces.push(std::fs::read(out.join("trace.csv")).unwrap_or_default());
        let events = |d: &Path| {
            let s: serde_json::Value =
                serde_json::from_slice(&std::fs::read(d.join("summary.json")).unwrap_or_default())
                    .unwrap_or_default();
            s["events"].clone()
        };
        // The events of the run it was made from, each with its image's
        // stamp (ros2_bag.py stamps tick k at 1.7e9 s + k periods).
        let mut got = events(&out);
        for e in got.as_array_mut().into_iter().flatten() {
            let tick = e["tick"].as_u64().unwrap_or_default();
            let want = 1_700_000_000_000_000_000 + tick * 10_000_000;
            assert_eq!(e["stamp_ns"].as_u64(), Some(want), "{e}");
            e.as_object_mut().map(|o| o.remove("stamp_ns"));
        }
        assert_eq!(got, events(&orig), "the events of the bag's run {i}");
        assert_eq!(
            without_truth(&out.join("trace.csv")),
            without_truth(&orig.join("trace.csv"))
        );
    }
    // A lossless recording of a bag's run holds every tick (tools attach on
    // `measured`, the first topic there is), and score refuses it.
    let out = tmp.path().join("recorded");
    let mut args = vec!["--scenario", scenario.to_str().unwrap_or_default()];
    args.extend([
        "--bag",
        zstd.to_str().unwrap_or_default(),
        "--camera",
        CAMERA,
    ]);
    args.extend(control);
    let again = tmp.path().join("bag-run.mcap");
    let r = lossless_recording(&ns, &out, &args, &again);
    let said = String::from_utf8_lossy(&r.stderr);
    let measured = said
        .lines()
        .find(|l| l.contains("/measured"))
        .unwrap_or_default();
    assert!(
        measured.split_whitespace().nth(1) == Some("10000"),
        "{said}"
    );
    assert!(!said.contains("/drive"), "{said}");
    let s = anticipate(&["score", "--from", again.to_str().unwrap_or_default()]);
    assert_eq!(code(&s.status), 2, "{}", show(&s));
    assert!(
        String::from_utf8_lossy(&s.stderr).contains("no ground truth"),
        "{}",
        show(&s)
    );
    assert!(traces[0].len() > 100_000);
    assert!(
        traces[0] == traces[1] && traces[1] == traces[2],
        "two runs of one bag, or its lz4 copy, differ"
    );

    // Broken bags: exit 2, naming the topic and the message; nothing written.
    let refused = |file: &Path, camera: &str, extra: &[&str], says: &[&str]| {
        let out = tmp.path().join("never");
        let run = run_bag(&ns, &scenario, file, &out, camera, extra);
        let err = String::from_utf8_lossy(&run.stderr);
        assert_eq!(code(&run.status), 2, "{}", show(&run));
        for s in says {
            assert!(err.contains(s), "{s:?} not in: {err}");
        }
        assert!(!out.exists(), "{} was written", out.display());
    };
    for (kind, says) in [
        ("encoding", "\"yuv422\""),
        ("stamp", "not after"),
        ("garbage", "does not decode"),
    ] {
        let file = bag(
            &format!("{kind}.mcap"),
            &["--break", kind, "--frames", "10"],
        );
        refused(
            &file,
            CAMERA,
            &control,
            &["/camera/image_raw, message 3", says],
        );
    }
    refused(&zstd, "/nope", &[], &["no message on /nope"]);
    refused(
        &zstd,
        CAMERA,
        &["--control", "/nope"],
        &["no message on /nope"],
    );
    // The control's topic given as the camera's: of the wrong type.
    refused(
        &zstd,
        "/pan_tilt/cmd",
        &[],
        &[
            "/pan_tilt/cmd, message 0",
            "geometry_msgs/msg/Vector3Stamped",
            "sensor_msgs/msg/Image",
        ],
    );
    refused(&zstd, CAMERA, &["--control", CAMERA], &["the same topic"]);
    let out = tmp.path().join("never");
    let rt = launch(
        &ns,
        &out,
        &[
            "--bag",
            zstd.to_str().unwrap_or_default(),
            "--camera",
            CAMERA,
        ],
    )
    .wait();
    assert_eq!(code(&rt.status), 2, "{}", show(&rt));
    assert!(
        String::from_utf8_lossy(&rt.stderr).contains("lock-step only"),
        "{}",
        show(&rt)
    );
}
