//! Nothing from outside a process is believed for its tick: a foreign local
//! iceoryx2 publisher in the pipeline's domain (a buggy tool, a stranger)
//! puts forged samples on the pipeline's topics, and the run completes with
//! its memory bounded and the forgeries counted.

use anticipate_contract::samples::{ControlSample, DriveSample, Header};
use anticipate_contract::topics::Namespace;
use anticipate_ipc::ipc::{self, Ipc, Mode, Outbox};
use anticipate_tests::*;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// A tick no run reaches.
const FAR: u64 = 1_000_000_000;

/// The launcher's resident memory now, KiB (0 once it is gone).
fn rss_kib(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn forged<T: Default + anticipate_contract::samples::HasHeader>(tick: u64) -> T {
    let mut s = T::default();
    *s.header_mut() = Header {
        tick,
        seq: tick,
        ..Header::default()
    };
    s
}

/// The forger: reads `drive` like a tool (which `--wait-for-tools` waits
/// for), then, once the world is past tick `from`, puts one forged control
/// and one forged drive sample of each tick in `ticks` plus one beyond the
/// run on the pipeline's topics. Returns how many it sent.
fn forge(ns: &str, mode: Mode, from: u64, ahead: &[u64], stop: &AtomicBool) -> u64 {
    let ns = Namespace::new(ns).unwrap_or_default();
    let me =
        Ipc::new(&ns, "forger", mode, ipc::buffer_for_delay(65)).unwrap_or_else(|e| panic!("{e}"));
    let drive_in = me
        .subscribe::<DriveSample>("forger", false, false)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut control: Outbox<ControlSample> = me.publish().unwrap_or_else(|e| panic!("{e}"));
    let mut drive: Outbox<DriveSample> = me.publish().unwrap_or_else(|e| panic!("{e}"));
    let mut newest = 0;
    let mut sent = 0;
    while !stop.load(Ordering::Relaxed) {
        let _ = drive_in.take_all(|s| newest = s.header.tick);
        if newest > from {
            for tick in ahead.iter().map(|a| newest + a).chain([FAR]) {
                let _ = control.forward(forged(tick));
                let _ = drive.forward(forged(tick));
                sent += 2;
            }
            let _ = control.flush();
            let _ = drive.flush();
            break;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    sent
}

/// Runs `launch` with `args` while `forge` runs beside it; returns the
/// launcher's output, the forger's count and the launcher's largest RSS.
fn launch_forged(
    ns: &str,
    out: &Path,
    args: &[&str],
    mode: Mode,
    from: u64,
    ahead: &'static [u64],
) -> (std::process::Output, u64, u64) {
    let l = launch(ns, out, args);
    let pid = l.pid();
    wait_until_up(ns);
    let stop = Arc::new(AtomicBool::new(false));
    let forger = {
        let (ns, stop) = (ns.to_owned(), Arc::clone(&stop));
        std::thread::spawn(move || forge(&ns, mode, from, ahead, &stop))
    };
    let mut max_rss = 0;
    while std::path::Path::new(&format!("/proc/{pid}")).exists()
        && !out.join("summary.json").exists()
    {
        max_rss = max_rss.max(rss_kib(pid));
        std::thread::sleep(Duration::from_millis(10));
    }
    let done = l.wait();
    stop.store(true, Ordering::Relaxed);
    let sent = forger.join().unwrap_or(0);
    (done, sent, max_rss)
}

/// Contract: in lock-step, forged control and drive samples from a foreign
/// publisher (500 ticks ahead of the world, within the run, and a tick
/// beyond the run) are refused before use: trace.csv equals `simulate`'s
/// byte for byte, the collector counts both reasons, and the launcher's RSS
/// stays under 256 MiB throughout.
#[test]
fn forged_ticks_from_a_local_publisher_leave_the_lockstep_trace_unchanged() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "s.toml", "[time]\nduration_s = 200.0\n");
    let want = simulate_into(&tmp.path().join("sim"), Some(&scen));
    let ns = namespace("forge-ls");
    let out = tmp.path().join("o");
    let sc = scen.to_str().unwrap_or_default();
    let args = [
        "--lockstep",
        "--no-plots",
        "--wait-for-tools",
        "1",
        "--scenario",
        sc,
    ];
    let (done, sent, max_rss) = launch_forged(&ns, &out, &args, Mode::LockStep, 3000, &[500]);
    assert_success("the forged lock-step run", &done);
    assert!(sent > 0, "the forger sent nothing");
    let (a, b) = (
        std::fs::read(&want).unwrap_or_default(),
        std::fs::read(out.join("trace.csv")).unwrap_or_default(),
    );
    assert!(
        !a.is_empty() && a == b,
        "trace differs from simulate's\n{}",
        show(&done)
    );
    let summary = read_json(&out.join("summary.json"));
    let refused = &summary["samples_refused"]["collector"];
    for reason in ["beyond_run", "not_next"] {
        assert!(
            refused[reason].as_u64().unwrap_or(0) > 0,
            "{reason}: {summary}"
        );
    }
    assert!(max_rss < 256 * 1024, "launcher RSS reached {max_rss} KiB");
    let world = std::fs::read_to_string(out.join("logs/world-simulator.log")).unwrap_or_default();
    assert!(world.contains("samples refused for their tick"), "{world}");
}

/// In real time one control and one drive sample of a tick far beyond the
/// run no longer hold the world's control nor grow the launcher: the run
/// completes, the world goes on applying the true controls (far fewer
/// deadline misses than ticks after the forgery) and the refusals are counted.
#[test]
fn one_forged_tick_in_real_time_neither_stops_the_loop_nor_grows_the_launcher() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "s.toml", SHORT_SCENARIO);
    let ns = namespace("forge-rt");
    let out = tmp.path().join("o");
    let sc = scen.to_str().unwrap_or_default();
    let args = ["--no-plots", "--scenario", sc];
    // A tool reads beside: it refuses the forgery too, and says so. (The
    // binaries are built first, so that its 10 s count from now.)
    let _ = bin("anticipate");
    let tap = {
        let ns = ns.clone();
        std::thread::spawn(move || {
            let start = std::time::Instant::now();
            loop {
                let tap = anticipate(&["tap", "drive", "--every", "1000", "--namespace", &ns]);
                let early = String::from_utf8_lossy(&tap.stderr).contains("no pipeline is running");
                if !early || start.elapsed() > Duration::from_secs(10) {
                    return tap;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    let (done, sent, max_rss) = launch_forged(&ns, &out, &args, Mode::RealTime, 100, &[]);
    assert_success("the forged real-time run", &done);
    let tap = tap
        .join()
        .unwrap_or_else(|_| panic!("the tap thread panicked"));
    assert_success("tap beside the forgery", &tap);
    let said = String::from_utf8_lossy(&tap.stderr);
    assert!(
        said.contains("refused for their tick: 1 beyond_run"),
        "the tap did not count the forgery: {said}"
    );
    assert!(sent > 0, "the forger sent nothing");
    let summary = read_json(&out.join("summary.json"));
    let ticks = summary["ticks"].as_u64().unwrap_or(0);
    assert!(ticks > 500, "{summary}");
    let misses = summary["deadline_misses"].as_u64().unwrap_or(u64::MAX);
    assert!(misses < ticks / 2, "the world held its control: {summary}");
    let refused = &summary["samples_refused"]["collector"]["beyond_run"];
    assert!(refused.as_u64().unwrap_or(0) >= 2, "{summary}");
    assert!(max_rss < 256 * 1024, "launcher RSS reached {max_rss} KiB");
}
