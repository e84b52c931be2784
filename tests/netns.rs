//! Links that fail the way networks fail. Two network namespaces joined by
//! a veth pair stand for two hosts (the launcher in one, `serve` in the
//! other, zenoh between them over 10.231.0.0/24, which exists only inside
//! them); a link that goes silent without closing is the veth's far end
//! set down; a slow link is a relay of this test's own on 127.0.0.1 that
//! passes one direction at a trickle (this machine has no `netem`). The
//! namespaces need root and `ip netns`; those tests skip (in one line)
//! without them.

use anticipate_tests::*;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The launcher's address inside its namespace, and its port there.
const HOST_A: &str = "10.231.0.1";
const PORT: u16 = 7447;

/// Two fresh network namespaces `a` and `b` joined by a veth pair, removed
/// (with the pair) when dropped.
struct Hosts {
    a: String,
    b: String,
    /// The veth end inside `b`.
    vb: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run ip: {e}"))?;
    match out.status.success() {
        true => Ok(()),
        false => Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        )),
    }
}

impl Hosts {
    /// None (the test skips) where this process cannot make namespaces.
    fn new() -> Option<Self> {
        static N: AtomicU32 = AtomicU32::new(0);
        if !rustix::process::geteuid().is_root() {
            skip("root", "network namespaces need CAP_SYS_ADMIN");
            return None;
        }
        let n = N.fetch_add(1, Ordering::Relaxed);
        let tag = format!("{}x{n}", std::process::id());
        let h = Self {
            a: format!("anta{tag}"),
            b: format!("antb{tag}"),
            vb: format!("vb{tag}"),
        };
        let va = format!("va{tag}");
        let set_up = || -> Result<(), String> {
            ip(&["netns", "add", &h.a])?;
            ip(&["netns", "add", &h.b])?;
            ip(&[
                "-n", &h.a, "link", "add", &va, "type", "veth", "peer", "name", &h.vb, "netns",
                &h.b,
            ])?;
            ip(&[
                "-n",
                &h.a,
                "addr",
                "add",
                &format!("{HOST_A}/24"),
                "dev",
                &va,
            ])?;
            ip(&["-n", &h.b, "addr", "add", "10.231.0.2/24", "dev", &h.vb])?;
            for (ns, dev) in [(&h.a, "lo"), (&h.a, &va), (&h.b, "lo"), (&h.b, &h.vb)] {
                ip(&["-n", ns, "link", "set", dev, "up"])?;
            }
            Ok(())
        };
        if let Err(e) = set_up() {
            skip("`ip netns`", &e);
            return None;
        }
        Some(h)
    }

    /// `anticipate --domain <tag><pid> COMMAND ARGS` run inside namespace `ns`.
    fn anticipate(&self, ns: &str, tag: &str, command: &str, args: &[&str]) -> Proc {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", ns])
            .arg(bin("anticipate"))
            .args(["--domain", &domain(tag), command])
            .args(args);
        Proc::spawn(&format!("anticipate {command} (in {ns})"), cmd)
    }

    /// The launcher in `a` (domain `hosta`), listening on the veth.
    fn launcher(&self, run_ns: &str, out: &Path, extra: &[&str]) -> Proc {
        let listen = format!("tcp/{HOST_A}:{PORT}");
        let out = out.to_str().unwrap_or_default();
        let mut args = vec!["--namespace", run_ns, "--out", out, "--no-plots"];
        args.extend_from_slice(&["--listen", &listen, "--insecure"]);
        args.extend_from_slice(extra);
        self.anticipate(&self.a, "hosta", "launch", &args)
    }

    /// `serve SERVICE` in `b` (domain `hostb`), connecting across the veth.
    fn serve(&self, run_ns: &str, service: &str, out: &Path) -> Proc {
        let connect = format!("tcp/{HOST_A}:{PORT}");
        let out = out.to_str().unwrap_or_default();
        let args = [
            service,
            "--namespace",
            run_ns,
            "--connect",
            &connect,
            "--out",
            out,
        ];
        self.anticipate(&self.b, "hostb", "serve", &args)
    }

    /// Sets the veth's end in `b` up or down: a link down, for both sides,
    /// that closes nothing (no FIN, no RST: packets just stop).
    fn link(&self, up: bool) {
        let state = if up { "up" } else { "down" };
        ip(&["-n", &self.b, "link", "set", &self.vb, state]).unwrap_or_else(|e| panic!("{e}"));
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Waits for `p` in a thread of its own: its output and when it ended.
fn ended(p: Proc) -> std::thread::JoinHandle<(Output, Instant)> {
    std::thread::spawn(move || {
        let out = p.wait();
        (out, Instant::now())
    })
}

/// Contract: a real-time run with `adaptive-response` served from the
/// other namespace; its link goes silent (the veth's far end down, nothing
/// closed). Both sides notice within zenoh's lease (1 s), name it, and end
/// as with a crash: the launcher names the remote service, writes its
/// outputs and exits 1; `serve` says the launcher is gone before the run's
/// end and exits 1. (The bound asserted is far above the lease, so that a
/// stalled VM does not fail it; the run would otherwise go on for 60 s.)
#[test]
fn a_link_that_goes_silent_is_noticed_on_both_sides_and_ends_the_run() {
    let Some(hosts) = Hosts::new() else { return };
    let tmp = tempdir();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let scen = scenario_file(tmp.path(), "s.toml", "[time]\nduration_s = 60.0\n");
    let scen = scen.to_str().unwrap_or_default();
    let run_ns = namespace("nssilent");
    let l = hosts.launcher(
        &run_ns,
        &a,
        &["--remote", "adaptive-response", "--scenario", scen],
    );
    let s = hosts.serve(&run_ns, "adaptive-response", &b);
    wait_for_rows(&a);
    std::thread::sleep(Duration::from_millis(500));
    hosts.link(false);
    let cut = Instant::now();
    let (l, s) = (ended(l), ended(s));
    let (lo, l_at) = l
        .join()
        .unwrap_or_else(|_| panic!("launcher wait panicked"));
    let (so, s_at) = s.join().unwrap_or_else(|_| panic!("serve wait panicked"));
    let (l_took, s_took) = (l_at - cut, s_at - cut);
    eprintln!("link down: the launcher ended after {l_took:?}, serve after {s_took:?}");
    assert_eq!(code(&lo.status), 1, "{}", show(&lo));
    assert!(
        stderr(&lo).contains("adaptive-response (remote) is gone"),
        "{}",
        show(&lo)
    );
    assert!(a.join("summary.json").exists(), "{}", show(&lo));
    assert_eq!(code(&so.status), 1, "{}", show(&so));
    assert!(
        stderr(&so).contains("the launcher's end of the link is gone before the run's end"),
        "{}",
        show(&so)
    );
    for took in [l_took, s_took] {
        assert!(took < Duration::from_secs(20), "noticed after {took:?}");
    }
}

/// Contract: lock-step with `adaptive-response` served from the other
/// namespace; the link goes silent for 300 ms in mid-run and comes back
/// (within the 1 s lease; TCP retransmits what was in flight). Nothing is
/// lost: the run completes and trace.csv is simulate's byte for byte.
#[test]
fn a_link_back_within_the_lease_loses_nothing_in_lockstep() {
    let Some(hosts) = Hosts::new() else { return };
    let tmp = tempdir();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    // Long enough that the outage falls inside the run (40,000 ticks:
    // about 9 s here; the link goes down a second or two in).
    let scen = scenario_file(tmp.path(), "s.toml", "[time]\nduration_s = 400.0\n");
    let sim = std::fs::read(simulate_into(&tmp.path().join("sim"), Some(&scen)));
    let scen = scen.to_str().unwrap_or_default();
    let run_ns = namespace("nsblip");
    let l = hosts.launcher(
        &run_ns,
        &a,
        &[
            "--lockstep",
            "--remote",
            "adaptive-response",
            "--scenario",
            scen,
        ],
    );
    let s = hosts.serve(&run_ns, "adaptive-response", &b);
    wait_for_rows(&a);
    hosts.link(false);
    // Rows collected when the link went down (the header aside).
    let rows = std::fs::read_to_string(a.join("trace.csv.partial"))
        .map_or(0, |t| t.lines().count().saturating_sub(1));
    std::thread::sleep(Duration::from_millis(300));
    hosts.link(true);
    let (lo, so) = (l.wait(), s.wait());
    assert_success("launch --lockstep across a link that blinked", &lo);
    assert_success("serve across a link that blinked", &so);
    let trace = std::fs::read(a.join("trace.csv"));
    assert!(
        trace.as_ref().ok() == sim.as_ref().ok() && trace.is_ok(),
        "trace differs from simulate's after the link blinked\n{}\n{}\n{}",
        show(&lo),
        show(&so),
        logs(&a)
    );
    assert!(stderr(&so).contains("(0 lost on the way)"), "{}", show(&so));
    assert!(
        rows > 0 && rows < 40_000,
        "the link went down at row {rows}, not inside the run: make the scenario longer"
    );
}

/// A TCP relay on 127.0.0.1 to `to`: what the connecting side sends goes
/// through as it comes, what comes back at most `rate` bytes a second (a
/// slow link, one way). Stops when dropped.
struct Relay {
    port: u16,
    stop: Arc<AtomicBool>,
}

impl Relay {
    fn start(to: SocketAddr, rate: usize) -> Self {
        let l = TcpListener::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("relay: {e}"));
        let port = l.local_addr().map(|a| a.port()).unwrap_or_default();
        let stop = Arc::new(AtomicBool::new(false));
        let halt = stop.clone();
        std::thread::spawn(move || {
            for client in l.incoming() {
                if halt.load(Ordering::Relaxed) {
                    break;
                }
                // A client that comes before the far side listens (the
                // launcher is still starting) is turned away, and the relay
                // waits for its next try: zenoh's client keeps trying.
                let Ok(client) = client else { continue };
                let Ok(up) = TcpStream::connect(to) else {
                    continue;
                };
                let (Ok(c2), Ok(u2)) = (client.try_clone(), up.try_clone()) else {
                    continue;
                };
                let (h1, h2) = (halt.clone(), halt.clone());
                std::thread::spawn(move || pump(client, up, None, &h1));
                std::thread::spawn(move || pump(u2, c2, Some(rate), &h2));
            }
        });
        Self { port, stop }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = TcpStream::connect(("127.0.0.1", self.port));
    }
}

/// Copies `from` to `to` (at most `rate` bytes a second if given, in bites
/// every 50 ms) until either closes or `stop`.
fn pump(mut from: TcpStream, mut to: TcpStream, rate: Option<usize>, stop: &AtomicBool) {
    let mut buf = vec![0u8; 64 * 1024];
    let bite = rate.map_or(buf.len(), |r| (r / 20).clamp(1, buf.len()));
    while !stop.load(Ordering::Relaxed) {
        let n = match from.read(&mut buf[..bite]) {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        if to.write_all(&buf[..n]).is_err() {
            break;
        }
        if rate.is_some() {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let _ = to.shutdown(std::net::Shutdown::Both);
}

/// The count before `marker` in the line of `text` that has it
/// ("... 12 dropped: ..." -> 12).
fn count_before(text: &str, marker: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.contains(marker))?;
    let head = &line[..line.find(marker)?];
    head.rsplit(|c: char| !c.is_ascii_digit())
        .find(|w| !w.is_empty())?
        .parse()
        .ok()
}

/// Contract: a real-time run with `event-detector` (beside the loop)
/// served over a link that passes what the launcher sends at 4 KB/s (the
/// `adaptive` samples it needs take about 16 KB/s). The launcher's bridge
/// keeps at most 32 samples on the way and drops the rest (about 900 of
/// the 1,200 sent), counted; the serving host counts them lost on the way;
/// the run at home ends when its 12 s are over (not when the link's
/// buffers have drained, minutes later as before the bound: the bound
/// asserted, 90 s from the spawn, is far above 12 s so that a loaded VM
/// does not fail it) and both sides exit 0, the last tick having gone
/// through.
#[test]
fn a_slow_link_in_real_time_drops_and_counts_and_the_loop_at_home_keeps_its_pace() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "s.toml", "[time]\nduration_s = 12.0\n");
    let run = SlowRun::start(tmp.path(), "nsslow", &scen, "event-detector", 4000);
    run.assert_dropped_and_lost(500);
}

/// Contract (issue #26): the camera's tracker served over a link that
/// passes 3 MB/s, a tenth of the 31 MB/s its VGA frames need at 100 Hz.
/// The launcher's bridge keeps at most 32 frames on the way and drops the
/// rest, counted (its end line and summary.json's `link`); the serving host
/// counts the gaps lost on the way; the run ends (not when the link's
/// buffers have drained) and both sides exit 0.
#[test]
fn frames_over_a_slow_link_in_real_time_are_dropped_and_counted() {
    let tmp = tempdir();
    let scen = scenario_file(tmp.path(), "cam.toml", &camera_toml_for(10.0));
    let run = SlowRun::start(tmp.path(), "nsframes", &scen, "ball-tracker", 3_000_000);
    run.assert_dropped_and_lost(300);
}

/// A real-time launch of `scenario` in domain `hosta` with `service`
/// served from `hostb` through a relay that passes `bytes_per_s`: both
/// sides' outputs and how long the whole took from the launcher's spawn.
struct SlowRun {
    dir: PathBuf,
    lo: Output,
    so: Output,
    took: Duration,
}

impl SlowRun {
    fn start(dir: &Path, tag: &str, scenario: &Path, service: &str, bytes_per_s: usize) -> Self {
        let ep = free_endpoint();
        let addr: SocketAddr = ep
            .trim_start_matches("tcp/")
            .parse()
            .unwrap_or_else(|e| panic!("{ep}: {e}"));
        let relay = Relay::start(addr, bytes_per_s);
        let run_ns = namespace(tag);
        let mut cmd = Command::new(bin("anticipate"));
        cmd.args([
            "--domain",
            &domain("hosta"),
            "launch",
            "--namespace",
            &run_ns,
        ])
        .arg("--out")
        .arg(dir.join("a"))
        .args(["--no-plots", "--listen", &ep, "--remote", service])
        .arg("--scenario")
        .arg(scenario);
        let started = Instant::now();
        let l = Proc::spawn("anticipate launch", cmd);
        let mut cmd = Command::new(bin("anticipate"));
        cmd.args(["--domain", &domain("hostb"), "serve", service])
            .args(["--namespace", &run_ns, "--connect"])
            .arg(format!("tcp/127.0.0.1:{}", relay.port))
            .arg("--out")
            .arg(dir.join("b"));
        let s = Proc::spawn("anticipate serve", cmd);
        let (lo, so) = (l.wait(), s.wait());
        let took = started.elapsed();
        drop(relay);
        Self {
            dir: dir.to_owned(),
            lo,
            so,
            took,
        }
    }

    /// Both sides exit 0; the launcher's bridge dropped more than `least`
    /// samples and counted them (its end line is summary.json's), the
    /// serving side counted more than `least` lost on the way, and the run
    /// ended when its time was over (the bound, 90 s from the spawn, is far
    /// above the runs' 10 and 12 s so that a loaded VM does not fail it).
    fn assert_dropped_and_lost(&self, least: u64) {
        assert_success("launch over a slow link", &self.lo);
        assert_success("serve over a slow link", &self.so);
        let dropped = count_before(&stderr(&self.lo), " dropped: the link was behind");
        let lost = count_before(&stderr(&self.so), " lost on the way");
        eprintln!(
            "slow link: the launcher dropped {dropped:?}, serve counted {lost:?} lost, run {:?}",
            self.took
        );
        assert!(dropped.is_some_and(|n| n > least), "{}", show(&self.lo));
        assert!(lost.is_some_and(|n| n > least), "{}", show(&self.so));
        let summary = read_json(&self.dir.join("a/summary.json"));
        assert_eq!(
            summary["link"]["dropped"].as_u64(),
            dropped,
            "summary.json's link: {summary}"
        );
        assert!(
            self.took < Duration::from_secs(90),
            "the run took {:?}",
            self.took
        );
    }
}
