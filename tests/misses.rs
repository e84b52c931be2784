//! Deadline misses explained: a world the host does not run on time (here:
//! stopped with SIGSTOP for 300 ms) and controls that come too late (the
//! anticipating response stopped the same way) are told apart in
//! summary.json and in the end-of-run line, and the two add up.

use anticipate_tests::*;
use rustix::process::Signal;
use std::time::Duration;

/// A 4 s real-time run in which `service` is stopped for 300 ms 1.5 s in;
/// returns summary.json and the launcher's stdout.
fn run_with_a_stopped(tag: &str, service: &str) -> (serde_json::Value, String) {
    let (tmp, ns, launcher) = running_pipeline(tag, "[time]\nduration_s = 4.0\n");
    std::thread::sleep(Duration::from_millis(1500));
    signal_service(&ns, service, Signal::STOP);
    std::thread::sleep(Duration::from_millis(300));
    signal_service(&ns, service, Signal::CONT);
    let o = launcher.wait();
    assert_success("launch", &o);
    let s = read_json(&tmp.path().join("o/summary.json"));
    let c = &s["deadline_miss_causes"];
    let (world, control) = (c["world_late"].as_u64(), c["control_late"].as_u64());
    assert_eq!(
        world.zip(control).map(|(w, c)| w + c),
        s["deadline_misses"].as_u64(),
        "the causes do not add up: {s}"
    );
    (s, String::from_utf8_lossy(&o.stdout).into_owned())
}

#[test]
fn a_world_the_host_stopped_is_counted_as_world_late_with_its_stall() {
    let (s, stdout) = run_with_a_stopped("mw", "world-simulator");
    let c = &s["deadline_miss_causes"];
    assert!(c["world_late"].as_u64() >= Some(10), "{s}");
    let stall = s["longest_world_stall_ms"].as_f64().unwrap_or(0.0);
    assert!(
        stall >= 250.0,
        "longest world stall {stall} ms after a 300 ms stop: {s}"
    );
    assert!(
        stdout.contains("while the host did not run the world on time (longest stall"),
        "{stdout}"
    );
}

#[test]
fn controls_that_come_too_late_are_counted_as_control_late() {
    let (s, _) = run_with_a_stopped("mc", "anticipating-response");
    let c = &s["deadline_miss_causes"];
    assert!(c["control_late"].as_u64() >= Some(10), "{s}");
}
